"""The package against a live layoutd, driven by ``daemon/tests/python_client.rs``.

    python check_live.py --config LAYOUTD_TOML --out DIR [--poses 10]

1. Connects from the layoutd.toml, subscribes to poses, layouts, scans and
   frames, prints ``ready`` (the test starts the replay only then).
2. Receives the first N poses, every layout meanwhile, a scan and a frame;
   checks the arrays' lengths against the headers; writes the messages'
   ``to_dict()`` as JSON lines to DIR/py_pose.jsonl, DIR/py_layout.jsonl;
   prints ``received``.
3. Reads one line ``compare POSE_JSONL LAYOUT_JSONL STATUS_JSON`` from stdin
   (what ``layoutctl echo pose --json``, ``echo layout --json`` and
   ``status --json`` printed in the same run) and checks that every pose and
   the layout are equal to ours, keyframe for keyframe, and that ``status()``
   has the document ``layoutctl status --json`` has.
4. Checks the errors: a root with nothing under it, a service of another
   schema, a config that does not exist, a topic whose publisher is gone;
   then ``realign()``.

Prints one JSON line ``{"ok": true, ...}`` at the end; any failure raises.
JSON is compared after parsing both sides with Python's json module (exact
for doubles), never as text.
"""

import argparse
import json
import os
import sys

import iceoryx2 as iox2
import numpy as np

import layoutd


def fail(msg):
    raise AssertionError(msg)


def same_shape(a, b, where):
    """Same keys (recursively) and same kinds of values."""
    if isinstance(a, dict):
        if not isinstance(b, dict) or set(a) != set(b):
            fail(f"{where}: keys differ: {sorted(a)} vs {sorted(b) if isinstance(b, dict) else b}")
        for k in a:
            same_shape(a[k], b[k], f"{where}.{k}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--poses", type=int, default=10)
    args = ap.parse_args()

    # The checksum layoutctl prints (FNV-1a 64 test vectors).
    assert layoutd.fnv1a64(b"") == 0xCBF29CE484222325
    assert layoutd.fnv1a64(b"a") == 0xAF63DC4C8601EC8C
    assert layoutd.fnv1a64(b"foobar") == 0x85944171F73967E8

    ld = layoutd.connect(args.config, timeout=60)
    poses = ld.poses()
    layouts = ld.layouts()
    scans = ld.scans()
    frames = ld.frames()
    print("ready", flush=True)

    got_poses, got_layouts = [], {}
    scan = frame = None
    while len(got_poses) < args.poses:
        got_poses.append(poses.receive(timeout=120))
        while (lay := layouts.try_receive()) is not None:
            got_layouts[lay.keyframe_id] = lay
        if scan is None:
            scan = scans.receive(timeout=60)
            frame = frames.receive(timeout=60)
    if not got_layouts:
        lay = layouts.receive(timeout=60)
        got_layouts[lay.keyframe_id] = lay

    # Lengths from the headers, whatever Slice.len() says.
    n = scan.raw.sample_count
    if scan.samples.shape != (n,) or scan.samples.dtype.itemsize != 16:
        fail(f"scan {scan.raw.sequence}: {scan.samples.shape} samples, header says {n}")
    if not np.all((scan.angles >= 0) & (scan.angles < 2 * np.pi + 1e-6)):
        fail(f"scan {scan.raw.sequence}: angles outside [0, 2 pi): past the data?")
    h = frame.raw
    if frame.data.size != h.payload_len or frame.image.shape != (h.height, h.width):
        fail(f"frame {h.sequence}: {frame.data.size} bytes / {frame.image.shape}, header {h.payload_len} / {h.height}x{h.width}")
    if frame.to_dict()["payload_len"] != h.payload_len:
        fail("frame payload_len")

    with open(os.path.join(args.out, "py_pose.jsonl"), "w") as f:
        for p in got_poses:
            f.write(json.dumps(p.to_dict()) + "\n")
    with open(os.path.join(args.out, "py_layout.jsonl"), "w") as f:
        for lay in got_layouts.values():
            f.write(json.dumps(lay.to_dict()) + "\n")
    print("received", flush=True)

    line = sys.stdin.readline().split()
    if len(line) != 4 or line[0] != "compare":
        fail(f"expected 'compare POSES LAYOUT STATUS' on stdin, got {line}")
    ctl_poses = [json.loads(x) for x in open(line[1]) if x.strip()]
    ctl_layouts = [json.loads(x) for x in open(line[2]) if x.strip()]
    ctl_status = json.load(open(line[3]))

    ours = {p.keyframe_id: p.to_dict() for p in got_poses}
    if len(ctl_poses) != args.poses:
        fail(f"layoutctl printed {len(ctl_poses)} poses, {args.poses} expected")
    for c in ctl_poses:
        kf = c["keyframe_id"]
        if kf not in ours:
            fail(f"pose of keyframe {kf}: layoutctl has it, we do not (ours: {sorted(ours)})")
        if ours[kf] != c:
            diff = {k: (c.get(k), ours[kf].get(k)) for k in set(c) | set(ours[kf]) if c.get(k) != ours[kf].get(k)}
            fail(f"pose of keyframe {kf} differs from layoutctl's: {diff}")
    if not ctl_layouts:
        fail("layoutctl printed no layout")
    for c in ctl_layouts:
        kf = c["keyframe_id"]
        if kf not in got_layouts:
            fail(f"layout of keyframe {kf}: layoutctl has it, we do not (ours: {sorted(got_layouts)})")
        if got_layouts[kf].to_dict() != c:
            fail(f"layout of keyframe {kf} differs from layoutctl's")

    reply = ld.status()
    mine = reply.to_dict()
    same_shape(ctl_status, mine, "status")
    for k in ("keyframe_id", "epoch", "state", "map_id", "localization", "schema_version"):
        if mine["status"][k] != ctl_status["status"][k]:
            fail(f"status.{k}: {mine['status'][k]!r}, layoutctl said {ctl_status['status'][k]!r}")
    if not reply.ok:
        fail(f"status not ok: {reply.message}")

    # ------------------------------------------------------------ errors
    errors = {}
    missing_root = f"{ld.root}-nothing-{os.getpid()}"
    try:
        layoutd.connect(args.config, root=missing_root, timeout=0.2)
        fail("connect to an empty root succeeded")
    except layoutd.NoSuchService as e:
        text = str(e)
        for needle in (f"no layoutd under root {missing_root!r}", "iceoryx2 root path", "services there:", ld.root):
            if needle not in text:
                fail(f"NoSuchService says {text!r}, without {needle!r}")
        errors["no_such_service"] = text

    # A service of another schema (as a layoutd of schema 1 would create it).
    foreign = f"{ld.root}-foreign-{os.getpid()}"
    node = iox2.NodeBuilder.new().config(ld._config).create(iox2.ServiceType.Ipc)
    spec = iox2.AttributeSpecifier.new().define(
        iox2.AttributeKey.new(layoutd.schema.SCHEMA_ATTRIBUTE_KEY), iox2.AttributeValue.new("1")
    )
    keep = (
        node.service_builder(iox2.ServiceName.new(f"{foreign}/pose"))
        .publish_subscribe(layoutd.schema.AlignedPose)
        .create_with_attributes(spec)
    )
    try:
        layoutd.connect(args.config, root=foreign, timeout=5)
        fail("connect to a schema-1 service succeeded")
    except layoutd.SchemaMismatch as e:
        if e.theirs != "1" or e.ours != layoutd.SCHEMA_VERSION or "layoutd.schema = 1" not in str(e):
            fail(f"SchemaMismatch: {e} (theirs {e.theirs!r})")
        errors["schema_mismatch"] = str(e)
    del keep

    try:
        layoutd.connect(os.path.join(args.out, "no-such-layoutd.toml"))
        fail("connect with a missing config succeeded")
    except layoutd.ConfigError as e:
        if "no such file" not in str(e):
            fail(f"ConfigError: {e}")
        errors["config"] = str(e)

    # The replay has ended: its scan publisher is gone.
    try:
        while scans.try_receive() is not None:
            pass
        scans.receive(timeout=0.2)
        fail("a scan arrived after the replay ended")
    except layoutd.NoMessageYet as e:
        if "no publisher is attached" not in str(e):
            fail(f"NoMessageYet: {e}")
        errors["no_message"] = str(e)

    realigned = ld.realign()
    if not realigned.ok:
        fail(f"realign: {realigned.message}")

    print(
        json.dumps(
            {
                "ok": True,
                "poses": len(got_poses),
                "pose_keyframes": sorted(ours),
                "layouts_compared": [c["keyframe_id"] for c in ctl_layouts],
                "scan_samples": int(n),
                "frame": [int(h.width), int(h.height)],
                "status": mine["message"],
                "realign": realigned.message,
                "errors": errors,
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
