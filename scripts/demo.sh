#!/usr/bin/env bash
# make demo: the whole system on a machine with no hardware.
#   1. the simulator writes a dataset (or DATA=path uses the paper's data);
#   2. replay-driver publishes it into the scan and frame services, layoutd
#      runs as its own process, `layoutctl echo` shows poses and status live;
#   3. the offline runner writes the floor plan (SVG), overlays and the
#      alignment; `layoutctl eval` prints the errors against the ground truth.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release
OUT=${OUT:-out/demo}
SCENARIO=${SCENARIO:-room}
ROOT="demo$$"
mkdir -p "$OUT"
cargo build --release -p layoutd -p layoutctl -p layoutd-drivers --bins

if [ -n "${DATA:-}" ]; then
    DATASET="$DATA"
else
    DATASET="$OUT/dataset"
    "$BIN/layoutctl" sim --scenario "$SCENARIO" --out "$DATASET"
fi

STATE="$OUT/state"
mkdir -p "$STATE"
# A demo-local config: iceoryx2's files under $OUT so no root is needed.
IOX="$(realpath "$OUT")/iox2/"
printf '[global]\nroot-path = "%s"\n' "$IOX" > "$OUT/iceoryx2.toml"
sed 's|^iceoryx2_config = .*|iceoryx2_config = "iceoryx2.toml"|' config/layoutd.toml > "$OUT/layoutd.toml"
CFG="$OUT/layoutd.toml"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

echo "== layoutd (root $ROOT) and replay-driver as separate processes"
"$BIN/layoutd" --config "$CFG" --root "$ROOT" --state-dir "$STATE" 2> "$OUT/layoutd.log" &
pids+=($!)
"$BIN/layoutctl" --config "$CFG" --root "$ROOT" echo alignment --count 1 --timeout 10 > /dev/null 2>&1 || true
"$BIN/layoutctl" --config "$CFG" --root "$ROOT" echo pose --json --count 20 --timeout 120 > "$OUT/poses.jsonl" &
echo_pid=$!
"$BIN/replay-driver" --config "$CFG" --dataset "$DATASET" --speed 1 --interval-s 0.5 --root "$ROOT" 2> "$OUT/replay.log"
wait "$echo_pid" || true
echo "first poses published by layoutd:"
head -n 5 "$OUT/poses.jsonl" || true
"$BIN/layoutctl" --config "$CFG" --root "$ROOT" status || true
cleanup
trap - EXIT

echo "== offline run and evaluation (floor plan SVG, overlays, alignment)"
"$BIN/layoutctl" run --dataset "$DATASET" --out "$OUT/run"
"$BIN/layoutctl" eval --dataset "$DATASET" --out "$OUT/run" || true
overlays=$(find "$OUT/run/overlays" -name '*.jpg' 2>/dev/null | wc -l)
echo "pictures: $OUT/run/floorplan.svg, $OUT/run/overlays/ ($overlays overlays)"
if [ "$overlays" -eq 0 ]; then
    echo "demo: no overlay was written (see the run's log above)" >&2
    exit 1
fi
