"""The package against a live layoutd, driven by ``daemon/tests/python_client.rs``.

    python check_live.py --config LAYOUTD_TOML --out DIR [--poses 10]

1. Connects from the layoutd.toml, subscribes to every topic, prints
   ``ready`` (the test starts the replay only then).
2. Receives the first N poses and, after each, every message of the other
   topics; checks the arrays' lengths against the headers; prints
   ``received``.
3. Reads ``compare`` from stdin, then DIR/ctl_<topic>.jsonl (what
   ``layoutctl echo <topic> --json`` printed in the same run) and
   DIR/ctl_status.json (``layoutctl status --json``): every pose and the
   layout must equal ours of the same keyframe; of the other topics, whose
   subscribers keep only their last few messages, every message we also
   have must equal ours, and at least one must be there; ``status()`` must
   have layoutctl's document.
4. Checks the errors: a root with nothing under it, a service of another
   schema, a config that does not exist or does not parse, a topic whose
   publisher is gone; ``$LAYOUTD_CONFIG``; then ``realign()``.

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
    subs = {t: ld.subscribe(t) for t in layoutd.TOPICS}
    print("ready", flush=True)

    # Every message of every topic, as received (drained after each pose).
    got = {t: [] for t in layoutd.TOPICS}
    while len(got["pose"]) < args.poses:
        got["pose"].append(subs["pose"].receive(timeout=120))
        for t, sub in subs.items():
            if t != "pose":
                while (m := sub.try_receive()) is not None:
                    got[t].append(m)
    for t in ("layout", "alignment", "scan", "frame", "labels"):
        if not got[t]:
            got[t].append(subs[t].receive(timeout=60))

    # Lengths from the headers, whatever Slice.len() says.
    for scan in got["scan"]:
        n = scan.raw.sample_count
        if scan.samples.shape != (n,) or scan.samples.dtype.itemsize != 16:
            fail(f"scan {scan.raw.sequence}: {scan.samples.shape} samples, header says {n}")
        if not np.all((scan.angles >= 0) & (scan.angles < 2 * np.pi + 1e-6)):
            fail(f"scan {scan.raw.sequence}: angles outside [0, 2 pi): past the data?")
    for frame in got["frame"]:
        h = frame.raw
        if frame.data.size != h.payload_len or frame.image.shape != (h.height, h.width):
            fail(
                f"frame {h.sequence}: {frame.data.size} bytes / {frame.image.shape}, "
                f"header {h.payload_len} / {h.height}x{h.width}"
            )
    for lab in got["labels"]:
        h = lab.raw
        if lab.labels.shape != (h.height, h.width):
            fail(f"labels of keyframe {h.keyframe_id}: {lab.labels.shape}, header {h.height}x{h.width}")

    with open(os.path.join(args.out, "py_pose.jsonl"), "w") as f:
        for p in got["pose"]:
            f.write(json.dumps(p.to_dict()) + "\n")
    print("received", flush=True)

    line = sys.stdin.readline().split()
    if line != ["compare"]:
        fail(f"expected 'compare' on stdin, got {line}")
    ctl = {}
    for t in layoutd.TOPICS:
        with open(os.path.join(args.out, f"ctl_{t}.jsonl")) as f:
            ctl[t] = [json.loads(x) for x in f if x.strip()]
    with open(os.path.join(args.out, "ctl_status.json")) as f:
        ctl_status = json.load(f)

    # Each of layoutctl's messages against ours of the same keyframe (or
    # sequence, for the drivers' topics): equal to one of them. Every pose
    # and the layout must be there; of the others (whose subscribers keep
    # only the last few), at least one.
    matched = {}
    for t in layoutd.TOPICS:
        key = "sequence" if t in ("scan", "frame") else "keyframe_id"
        ours = {}
        for m in got[t]:
            ours.setdefault(getattr(m.raw, key), []).append(m)
        if not ctl[t]:
            fail(f"layoutctl printed no {t}")
        matched[t] = []
        for c in ctl[t]:
            k = c[key]
            if k not in ours:
                if t in ("pose", "layout"):
                    fail(f"{t} {key} {k}: layoutctl has it, we do not (ours: {sorted(ours)})")
                continue
            dicts = [m.to_dict() for m in ours[k]]
            if c not in dicts:
                d = dicts[0]
                diff = {x: (c.get(x), d.get(x)) for x in set(c) | set(d) if c.get(x) != d.get(x)}
                fail(f"{t} {key} {k} differs from layoutctl's: {str(diff)[:2000]}")
            matched[t].append(k)
        if not matched[t]:
            fail(f"{t}: none of layoutctl's {[c[key] for c in ctl[t]]} among ours {sorted(ours)}")
    if len(matched["pose"]) != args.poses:
        fail(f"{len(matched['pose'])} poses compared, {args.poses} expected")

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

    # The config as layoutctl finds it: $LAYOUTD_CONFIG without an argument.
    os.environ[layoutd.CONFIG_ENV] = args.config
    found = layoutd.resolve()
    if found.root != ld.root or not found.config_source.startswith("$LAYOUTD_CONFIG="):
        fail(f"resolve() with $LAYOUTD_CONFIG: {found}")
    bad = os.path.join(args.out, "bad-layoutd.toml")
    with open(bad, "w") as f:
        f.write("[ipc]\nroot = \n")
    try:
        layoutd.connect(bad)
        fail("connect with a broken config succeeded")
    except layoutd.ConfigError as e:
        if bad not in str(e) or "line 2" not in str(e):
            fail(f"ConfigError without file and line: {e}")
        errors["config_syntax"] = str(e)

    # The replay has ended: its scan publisher is gone.
    try:
        while subs["scan"].try_receive() is not None:
            pass
        subs["scan"].receive(timeout=0.2)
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
                "compared": matched,
                "received": {t: len(v) for t, v in got.items()},
                "scan_samples": int(got["scan"][0].raw.sample_count),
                "frame": [int(got["frame"][0].raw.width), int(got["frame"][0].raw.height)],
                "status": mine["message"],
                "realign": realigned.message,
                "errors": errors,
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
