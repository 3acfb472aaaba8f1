"""An independent reader of a layoutd recording (record_replay.rs runs it in a
venv with the `mcap` and `mcap-protobuf-support` packages from PyPI).

    python mcap_check.py complete FILE   # every channel, schema, count; decodes every protobuf message
    python mcap_check.py cut FILE        # a cut file, read front to back until it ends

Prints one JSON object on stdout: {"channels": {topic: {"schema": name,
"schema_encoding": e, "message_encoding": e, "count": n}}, "decoded": n,
"metadata": [names], "error": text or null}.
"""

import json
import sys

from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory


def check_point_cloud(m):
    assert m.frame_id == "lidar", m.frame_id
    assert m.point_stride == 20, m.point_stride
    assert [f.name for f in m.fields] == ["x", "y", "z", "intensity", "range"]
    assert len(m.data) % 20 == 0


def check_transforms(m):
    assert m.transforms[0].parent_frame_id == "map"
    assert m.transforms[0].child_frame_id == "lidar"
    for t in m.transforms[1:]:
        assert (t.parent_frame_id, t.child_frame_id) == ("lidar", "camera")


def check_image(m):
    assert m.format == "jpeg" and m.data[:2] == b"\xff\xd8", m.format


CHECKS = {
    "foxglove.PointCloud": check_point_cloud,
    "foxglove.FrameTransforms": check_transforms,
    "foxglove.CompressedImage": check_image,
}


def main():
    mode, path = sys.argv[1], sys.argv[2]
    out = {"channels": {}, "decoded": 0, "metadata": [], "error": None}
    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        if mode == "complete":
            reader = make_reader(f, decoder_factories=[factory])
            summary = reader.get_summary()
            assert summary is not None, "a complete file has a summary"
            for m in reader.iter_metadata():
                out["metadata"].append(m.name)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                c = out["channels"].setdefault(
                    channel.topic,
                    {
                        "schema": schema.name if schema else "",
                        "schema_encoding": schema.encoding if schema else "",
                        "message_encoding": channel.message_encoding,
                        "count": 0,
                    },
                )
                c["count"] += 1
                if channel.message_encoding == "protobuf":
                    dec = decoders.get(schema.id)
                    if dec is None:
                        dec = factory.decoder_for(channel.message_encoding, schema)
                        decoders[schema.id] = dec
                    msg = dec(message.data)
                    CHECKS.get(schema.name, lambda _m: None)(msg)
                    out["decoded"] += 1
                elif channel.message_encoding == "json":
                    json.loads(message.data)
                    out["decoded"] += 1
            # The summary's statistics agree with what was read.
            stats = summary.statistics
            assert stats.message_count == sum(c["count"] for c in out["channels"].values())
        else:
            reader = NonSeekingReader(f, validate_crcs=True)
            try:
                for schema, channel, message in reader.iter_messages(log_time_order=False):
                    c = out["channels"].setdefault(
                        channel.topic,
                        {
                            "schema": schema.name if schema else "",
                            "schema_encoding": schema.encoding if schema else "",
                            "message_encoding": channel.message_encoding,
                            "count": 0,
                        },
                    )
                    c["count"] += 1
            except Exception as e:  # the cut: where reading ends
                out["error"] = f"{type(e).__name__}: {e}"
    print(json.dumps(out))


if __name__ == "__main__":
    main()
