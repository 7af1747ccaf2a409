#!/usr/bin/env bash
# Latency of the live path, from a sample in to the twin's prediction out (p50/p99/max), and
# overruns, at the rig's 1 kHz:
#   - natively, through the in-process link (`evdp live --bus mcap:FILE`: an emulator
#     recording's samples handed to the live loop at their own pace; "in" = when a sample is
#     due, so the twin thread's wake-up latency counts),
#   - over ROS 2 (emulator and twin in a network namespace of their own; "in" = DDS receive
#     time),
# each without and with the real-time options (--rt-priority, --cpu, --mlock).
# Figures: the twin's own summary (latency_s, overruns); a table on stdout.
#   EVDP_BENCH_LIVE_S (default 60) seconds per run; EVDP_BENCH_CPU (1), EVDP_BENCH_PRIO (80);
#   EVDP_BENCH_ROS2=0 skips the ROS 2 runs (they need root for `ip netns`).
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${EVDP_BENCH_LIVE_S:-60}
CPU=${EVDP_BENCH_CPU:-1}
PRIO=${EVDP_BENCH_PRIO:-80}
ROS2=${EVDP_BENCH_ROS2:-1}
EVDP=$PWD/target/release/evdp
cargo build --release --locked -q
out=$(mktemp -d)
ns=""
cleanup() {
  [ -n "$ns" ] && ip netns del "$ns" 2>/dev/null || true
  rm -rf "$out"
}
trap cleanup EXIT
RT=(--rt-priority "$PRIO" --cpu "$CPU" --mlock)

echo "# bench-live: $(date -u +%F' '%H:%M' UTC'), $(nproc) CPUs ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)), load average $(cut -d' ' -f1-3 /proc/loadavg), ${SECS} s per run"
"$EVDP" rig emulate --bus none --preset prototype --protocol all --duration "$SECS" \
  --record "$out/rig.mcap" --quiet

report() { # label summary.json
  python3 - "$1" "$2" <<'PY'
import json, sys
label, path = sys.argv[1], sys.argv[2]
s = json.load(open(path))
l = s["latency_s"]
us = lambda x: "-" if x is None else f"{x * 1e6:.0f}"
print(f"| {label} | {s['samples']} | {us(l['p50'])} | {us(l['p99'])} | {us(l['max'])} | {s['overruns']} | {s['late_samples']} | {s['realtime']} |")
PY
}

echo "| run | samples | p50 us | p99 us | max us | overruns | late (> 1 ms) | real-time settings |"
echo "|---|---|---|---|---|---|---|---|"
"$EVDP" live --bus "mcap:$out/rig.mcap" --preset prototype --quiet --summary "$out/native.json"
report "in-process link" "$out/native.json"
"$EVDP" live --bus "mcap:$out/rig.mcap" --preset prototype --quiet --summary "$out/native-rt.json" "${RT[@]}"
report "in-process link, RT" "$out/native-rt.json"

if [ "$ROS2" = 1 ]; then
  ns="evdpbench$$"
  ip netns add "$ns"
  ip -n "$ns" link set lo up
  for mode in plain rt; do
    extra=()
    [ "$mode" = rt ] && extra=("${RT[@]}")
    ip netns exec "$ns" "$EVDP" live --bus ros2:7 --preset prototype --quiet \
      --duration $((SECS + 6)) --summary "$out/ros2-$mode.json" "${extra[@]}" &
    twin=$!
    sleep 1
    ip netns exec "$ns" "$EVDP" rig emulate --bus ros2:7 --preset prototype --protocol all \
      --duration "$SECS" --quiet
    wait "$twin"
    label="ROS 2 (netns)"
    [ "$mode" = rt ] && label="ROS 2 (netns), RT"
    report "$label" "$out/ros2-$mode.json"
  done
fi
