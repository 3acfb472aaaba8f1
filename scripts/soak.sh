#!/usr/bin/env bash
# make soak: long simulated driving through layoutd, faster than real time,
# watching its memory and dropped keyframes.
#   1. the simulator writes a closed loop (sim/scenarios/soak_loop.toml: the
#      path ends where, and heading as, it starts), once;
#   2. replay-driver --loop publishes it lap after lap at SOAK_RATE keyframes
#      per second of wall time (real-time pacing, not lockstep: the daemon must
#      keep up or drop), layoutd runs as its own process;
#   3. every SOAK_SAMPLE_S seconds: layoutd's VmRSS (/proc/PID/status) and its
#      status over the control service (keyframes, dropped), into samples.csv;
#   4. a summary: wall and simulated duration, keyframes processed, dropped,
#      RSS after the warm-up and at the end, growth, load average.
#
# Environment (all optional):
#   SOAK_SECONDS   simulated driving time, s (default 3600: an hour)
#   SOAK_RATE      keyframes per second of wall time (default 5)
#   SOAK_WARMUP_S  wall seconds before the RSS baseline (default 120)
#   SOAK_SAMPLE_S  sampling period, s (default 5)
#   SCENARIO       scenario TOML or built-in name (default the closed loop)
#   OUT            output folder (default out/soak); the dataset is kept there
#                  and reused while the scenario file is unchanged
#   SOAK_NO_BUILD  1: use the release binaries as they are (no cargo build)
#   SOAK_WRAP      a command prefix to run layoutd under, e.g.
#                  "heaptrack -o /tmp/soak-heap" (the RSS is still layoutd's
#                  own; a profiler's overhead shows in it)
# Exit status: 0 when RSS grew less than 5 % after the warm-up and no keyframe
# was dropped, 1 otherwise (the figures are printed either way).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=target/release
OUT=${OUT:-out/soak}
SCENARIO=${SCENARIO:-sim/scenarios/soak_loop.toml}
SOAK_SECONDS=${SOAK_SECONDS:-3600}
SOAK_RATE=${SOAK_RATE:-5}
SOAK_WARMUP_S=${SOAK_WARMUP_S:-120}
SOAK_SAMPLE_S=${SOAK_SAMPLE_S:-5}
ROOT="soak$$"
mkdir -p "$OUT"
command -v jq >/dev/null || { echo "soak: needs jq" >&2; exit 2; }
[ "${SOAK_NO_BUILD:-0}" = 1 ] || cargo build --release -p layoutd -p layoutctl -p layoutd-drivers --bins

# 1. The dataset (regenerated only when the scenario changed).
DATASET="$OUT/dataset"
stamp="$(cksum < "$SCENARIO" 2>/dev/null || echo "$SCENARIO")"
if [ ! -f "$DATASET/truth.json" ] || [ "$(cat "$OUT/dataset.stamp" 2>/dev/null)" != "$stamp" ]; then
    rm -rf "$DATASET"
    "$BIN/layoutctl" sim --scenario "$SCENARIO" --out "$DATASET"
    echo "$stamp" > "$OUT/dataset.stamp"
fi
# The recorded time between keyframes: a lap's duration over its keyframes.
read -r LAP_KF INTERVAL < <(jq -r '.keyframes | "\(length) \(((.[-1].frame_ns - .[0].frame_ns) / (length - 1)) / 1e9)"' "$DATASET/truth.json")
SPEED=$(awk -v i="$INTERVAL" -v r="$SOAK_RATE" 'BEGIN { printf "%.4f", i * r }')
WALL_S=$(awk -v s="$SOAK_SECONDS" -v p="$SPEED" 'BEGIN { printf "%d", s / p + 0.5 }')
echo "== soak: $LAP_KF keyframes per lap, ${INTERVAL} s apart (simulated); replay at ${SPEED}x = $SOAK_RATE keyframes/s"
echo "   $SOAK_SECONDS s of simulated driving = $WALL_S s of wall time; warm-up $SOAK_WARMUP_S s"

# 2. Processes. A local config: iceoryx2's files under $OUT (no root needed),
# every replayed scan a keyframe (the loop's keyframes are 10-20 cm apart on
# the straights, 4.7 cm and 1-10 degrees apart in the turns).
IOX="$(realpath "$OUT")/iox2/"
printf '[global]\nroot-path = "%s"\n' "$IOX" > "$OUT/iceoryx2.toml"
sed -e 's|^iceoryx2_config = .*|iceoryx2_config = "iceoryx2.toml"|' \
    -e '/^\[daemon.keyframe\]/,/^\[/ s|^distance_m = .*|distance_m = 0.05|' \
    -e '/^\[daemon.keyframe\]/,/^\[/ s|^rotation_rad = .*|rotation_rad = 0.01|' \
    config/layoutd.toml > "$OUT/layoutd.toml"
CFG="$OUT/layoutd.toml"
STATE="$OUT/state"
rm -rf "$STATE"; mkdir -p "$STATE"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT
ctl() { "$BIN/layoutctl" --config "$CFG" --root "$ROOT" "$@"; }

# shellcheck disable=SC2086 # SOAK_WRAP is a command prefix, split on purpose
${SOAK_WRAP:-} "$BIN/layoutd" --config "$CFG" --root "$ROOT" --state-dir "$STATE" 2> "$OUT/layoutd.log" &
LAYOUTD=$!
if [ -n "${SOAK_WRAP:-}" ]; then
    # The wrapper's child is layoutd itself: sample and stop that one (a
    # profiler writes its data when its client exits).
    inner=""
    for _ in $(seq 100); do
        inner=$(pgrep -P "$LAYOUTD" -x layoutd || true)
        [ -n "$inner" ] && break
        sleep 0.1   # waiting for the wrapper to start layoutd, not a synchronisation of data
    done
    [ -n "$inner" ] || { echo "soak: no layoutd under $SOAK_WRAP" >&2; exit 2; }
    LAYOUTD=$inner
fi
pids+=("$LAYOUTD")
ctl echo alignment --count 1 --timeout 20 > /dev/null
"$BIN/replay-driver" --config "$CFG" --root "$ROOT" --dataset "$DATASET" --loop \
    --interval-s "$INTERVAL" --speed "$SPEED" 2> "$OUT/replay.log" &
pids+=($!)

# 3. Samples: wall s, RSS kB, keyframes, dropped, 1-min load.
rss() { awk '/^VmRSS:/ { print $2 }' "/proc/$LAYOUTD/status"; }
status() { ctl status --json --timeout-s 5 2>/dev/null | jq -r '"\(.status.keyframe_id) \(.status.dropped_keyframes)"' || echo "- -"; }
echo "wall_s,rss_kb,keyframes,dropped,load1" > "$OUT/samples.csv"
load_start=$(cut -d' ' -f1-3 /proc/loadavg)
t0=$(date +%s)
base_rss=""
next_print=60
while :; do
    now=$(( $(date +%s) - t0 ))
    kill -0 "$LAYOUTD" 2>/dev/null || { echo "soak: layoutd died (see $OUT/layoutd.log)" >&2; exit 1; }
    read -r kf dropped < <(status)
    r=$(rss)
    echo "$now,$r,$kf,$dropped,$(cut -d' ' -f1 /proc/loadavg)" >> "$OUT/samples.csv"
    if [ -z "$base_rss" ] && [ "$now" -ge "$SOAK_WARMUP_S" ]; then
        base_rss=$r
        echo "   warm-up done at ${now} s: RSS ${r} kB, keyframes $kf, dropped $dropped"
    fi
    if [ "$now" -ge "$next_print" ]; then
        echo "   ${now} s: RSS ${r} kB, keyframes $kf, dropped $dropped, load $(cut -d' ' -f1-3 /proc/loadavg)"
        next_print=$(( next_print + 60 ))
    fi
    [ "$now" -ge "$WALL_S" ] && break
    sleep "$SOAK_SAMPLE_S"   # the sampling period, not a synchronisation
done
load_end=$(cut -d' ' -f1-3 /proc/loadavg)
read -r kf dropped < <(status)
end_rss=$(rss)
[ -n "$base_rss" ] || base_rss=$end_rss
published=$(grep -o 'published=[0-9]*' "$OUT/replay.log" | tail -1 | cut -d= -f2 || true)
unpaired=$(grep -o 'unpaired=[0-9]*' "$OUT/layoutd.log" | tail -1 | cut -d= -f2 || true)
cleanup
trap - EXIT

# 4. Summary. The RSS swings by a few MB within a keyframe (frames, image
# pyramids), so the baseline is the median of the minute after the warm-up
# and the end the median of the last minute; slope: least squares over all
# samples after the warm-up.
wall=$(( $(date +%s) - t0 ))
median() { sort -n | awk '{ v[NR] = $1 } END { if (NR) print v[int((NR + 1) / 2)]; else print "" }'; }
base_med=$(awk -F, -v w="$SOAK_WARMUP_S" 'NR > 1 && $1 >= w && $1 < w + 60 && $2 != "" { print $2 }' "$OUT/samples.csv" | median)
last_t=$(tail -1 "$OUT/samples.csv" | cut -d, -f1)
end_med=$(awk -F, -v t="$last_t" 'NR > 1 && $1 > t - 60 && $2 != "" { print $2 }' "$OUT/samples.csv" | median)
[ -n "$base_med" ] || base_med=$base_rss
[ -n "$end_med" ] || end_med=$end_rss
growth=$(awk -v a="$base_med" -v b="$end_med" 'BEGIN { printf "%.2f", (b - a) * 100 / a }')
slope=$(awk -F, -v w="$SOAK_WARMUP_S" 'NR > 1 && $1 >= w && $2 != "" { n++; sx += $1; sy += $2; sxx += $1 * $1; sxy += $1 * $2 }
    END { if (n > 1 && n * sxx - sx * sx > 0) printf "%.0f", (n * sxy - sx * sy) / (n * sxx - sx * sx) * 3600; else print "-" }' "$OUT/samples.csv")
max_rss=$(awk -F, -v w="$SOAK_WARMUP_S" 'NR > 1 && $1 >= w && $2 > m { m = $2 } END { print m }' "$OUT/samples.csv")
sim_s=$(awk -v w="$wall" -v p="$SPEED" 'BEGIN { printf "%.0f", w * p }')
laps=$(awk -v n="${published:-0}" -v l="$LAP_KF" 'BEGIN { printf "%.1f", n / l }')
echo "== soak summary"
echo "   wall time              ${wall} s (replay at ${SPEED}x real time, $SOAK_RATE keyframes/s)"
echo "   simulated driving      ${sim_s} s (${laps} laps of $LAP_KF keyframes)"
echo "   keyframes processed    $((kf + 1)) (scans published by the replay: ${published:-?} at the last log line)"
echo "   dropped keyframes      $dropped (engine behind); unpaired frames ${unpaired:-0}"
echo "   RSS after warm-up      ${base_med} kB (median of ${SOAK_WARMUP_S}-$((SOAK_WARMUP_S + 60)) s; ${base_rss} kB at ${SOAK_WARMUP_S} s)"
echo "   RSS at the end         ${end_med} kB (median of the last minute; ${end_rss} kB last; max after warm-up ${max_rss} kB)"
echo "   RSS growth             ${growth} % (trend after warm-up: ${slope} kB/h)"
echo "   load average           start ${load_start}, end ${load_end} ($(nproc) cores)"
echo "   samples                $OUT/samples.csv; logs $OUT/layoutd.log, $OUT/replay.log"
awk -v g="$growth" -v d="$dropped" 'BEGIN { exit !(g < 5 && d == 0) }'
