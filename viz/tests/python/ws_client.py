"""An independent Foxglove WebSocket client for layoutd-viz's test.

Speaks the Foxglove WebSocket protocol with the `websockets` package, decodes the protobuf messages with Google's
`protobuf` package from the FileDescriptorSet each channel's advertisement
carries, and the JPEG images with Pillow. Nothing of layoutd's or the
Foxglove SDK's code is used.

    ws_client.py URL --out SUMMARY.json [--deadline S]
    ws_client.py URL --drain

With --drain (the daemon's latency bench, a viewer attached): subscribes to
every channel, prints "ready" and reads and decodes everything until the
server closes the connection or the process is killed.

The Foxglove SDK's server negotiates the protocol under the name
`foxglove.sdk.v1` (the same messages as the older name
`foxglove.websocket.v1`, which it no longer accepts): the client first
offers the old name alone and records the refusal, then offers both.
Connects, reads serverInfo and the advertised channels, subscribes to every
channel, prints "ready" once subscribed, then collects until it has decoded
3 point clouds, 5 transform messages of which one has lidar -> camera, an
image and a calibration check (or the deadline passes) and writes what it
decoded to SUMMARY.json: the server info, the channels, the point clouds
(every point's x and y), the transforms, the images' format and decoded
size, the status. Exit code 0 once written, whatever was collected: the
Rust test asserts on the content.
"""

import argparse
import asyncio
import base64
import io
import json
import struct
import sys
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from PIL import Image

LEGACY = "foxglove.websocket.v1"
SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01


def message_class(schema_name, schema_b64):
    """The protobuf class of `schema_name` from a base64 FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    # Add files once their dependencies are in (the set's order is not promised).
    while pending:
        progressed = False
        for f in list(pending):
            try:
                pool.Add(f)
            except TypeError:
                continue
            pending.remove(f)
            progressed = True
        if not progressed:
            raise RuntimeError(f"{schema_name}: unresolvable FileDescriptorSet")
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode_points(pc):
    fields = {f.name: f.offset for f in pc.fields}
    stride = pc.point_stride
    data = bytes(pc.data)
    pts = []
    for i in range(0, len(data) - stride + 1, stride):
        (x,) = struct.unpack_from("<f", data, i + fields["x"])
        (y,) = struct.unpack_from("<f", data, i + fields["y"])
        pts.append([x, y])
    return pts


def stamp_ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos  # google.protobuf.Timestamp


def image_summary(m):
    img = Image.open(io.BytesIO(bytes(m.data)))
    img.load()  # a full decode, not only the header
    return {
        "format": m.format,
        "frame_id": m.frame_id,
        "width": img.width,
        "height": img.height,
        "mode": img.mode,
        "timestamp_ns": stamp_ns(m.timestamp),
    }


async def drain(url):
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        channels = {}
        while not channels:
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                for ch in msg["channels"]:
                    channels[ch["id"]] = ch
        classes = {}
        subs = []
        for sub_id, (cid, ch) in enumerate(sorted(channels.items()), start=1):
            if ch["encoding"] == "protobuf":
                classes[sub_id] = message_class(ch["schemaName"], ch["schema"])
            subs.append({"id": sub_id, "channelId": cid})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        print("ready", flush=True)
        async for raw in ws:
            if isinstance(raw, bytes) and raw[0] == OP_MESSAGE_DATA:
                (sub_id,) = struct.unpack_from("<I", raw, 1)
                cls = classes.get(sub_id)
                if cls is not None:
                    cls.FromString(raw[13:])  # a viewer decodes what it shows


async def run(url, out, deadline_s):
    t_end = time.monotonic() + deadline_s
    summary = {"complete": False}
    try:
        async with websockets.connect(url, subprotocols=[LEGACY]) as ws:
            summary["legacy_only"] = f"accepted as {ws.subprotocol}"
    except websockets.exceptions.InvalidStatus as e:
        summary["legacy_only"] = f"refused: HTTP {e.response.status_code}"
    async with websockets.connect(url, subprotocols=[LEGACY, SUBPROTOCOL], max_size=None) as ws:
        summary["subprotocol"] = ws.subprotocol
        channels = {}
        server_info = None
        # serverInfo, then the advertisement(s) of the channels.
        while server_info is None or not channels:
            raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, t_end - time.monotonic()))
            if isinstance(raw, bytes):
                continue
            msg = json.loads(raw)
            if msg["op"] == "serverInfo":
                server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    channels[ch["id"]] = ch
        summary["server_info"] = {
            "name": server_info.get("name"),
            "metadata": server_info.get("metadata", {}),
        }
        classes = {}
        subs = []
        for sub_id, (cid, ch) in enumerate(sorted(channels.items()), start=1):
            if ch["encoding"] == "protobuf":
                classes[sub_id] = (ch, message_class(ch["schemaName"], ch["schema"]))
            else:
                classes[sub_id] = (ch, None)
            subs.append({"id": sub_id, "channelId": cid})
        summary["channels"] = [
            {
                "topic": ch["topic"],
                "encoding": ch["encoding"],
                "schemaName": ch["schemaName"],
                "schemaEncoding": ch.get("schemaEncoding"),
            }
            for ch in channels.values()
        ]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        print("ready", flush=True)

        scans, tfs, images, checks, status = [], [], [], [], []
        counts = {}

        def done():
            return (
                len(scans) >= 3
                and len(tfs) >= 5
                and any(len(t["transforms"]) == 2 for t in tfs)
                and images
                and checks
            )

        while not done() and time.monotonic() < t_end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, t_end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if not isinstance(raw, bytes):
                continue  # advertise/unadvertise/status updates
            if raw[0] != OP_MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", raw, 1)
            payload = raw[13:]
            ch, cls = classes[sub_id]
            topic = ch["topic"]
            counts[topic] = counts.get(topic, 0) + 1
            if cls is None:
                if topic == "/alignment/status" and len(status) < 50:
                    status.append(json.loads(payload))
                continue
            m = cls.FromString(payload)
            if topic == "/lidar/points" and len(scans) < 3:
                scans.append(
                    {
                        "log_time": log_time,
                        "timestamp_ns": stamp_ns(m.timestamp),
                        "frame_id": m.frame_id,
                        "point_stride": m.point_stride,
                        "fields": [f.name for f in m.fields],
                        "points": decode_points(m),
                    }
                )
            elif topic == "/tf" and len(tfs) < 200:
                tfs.append(
                    {
                        "log_time": log_time,
                        "transforms": [
                            {
                                "parent": t.parent_frame_id,
                                "child": t.child_frame_id,
                                "timestamp_ns": stamp_ns(t.timestamp),
                                "translation": [t.translation.x, t.translation.y, t.translation.z],
                                "rotation": [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
                            }
                            for t in m.transforms
                        ],
                    }
                )
            elif topic == "/camera/image/compressed" and len(images) < 3:
                images.append(image_summary(m))
            elif topic == "/calibration/check" and len(checks) < 3:
                checks.append(image_summary(m))
        summary.update(
            {
                "complete": bool(done()),
                "counts": counts,
                "scans": scans,
                "tfs": tfs,
                "images": images,
                "checks": checks,
                "status": status,
            }
        )
    with open(out, "w") as f:
        json.dump(summary, f)
    print("summary written", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("url")
    ap.add_argument("--out")
    ap.add_argument("--drain", action="store_true")
    ap.add_argument("--deadline", type=float, default=240.0)
    a = ap.parse_args()
    if a.drain:
        asyncio.run(drain(a.url))
    elif a.out:
        asyncio.run(run(a.url, a.out, a.deadline))
    else:
        ap.error("--out or --drain")
    return 0


if __name__ == "__main__":
    sys.exit(main())
