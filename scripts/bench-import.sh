#!/usr/bin/env bash
# Import speed for BENCHMARKS.md ("evdp import"): a candump -l log of FRAMES frames (default
# 3 M; `FRAMES=21000000` makes the ~1 GB trace) of the rig's sample groups at 1 kHz, written by
# a small generator (python3, no modules), then `evdp import` timed with /usr/bin/time (wall,
# CPU, peak resident memory). The trace is made in $BENCH_DIR (default a temporary directory
# under /tmp, removed at the end). `THREADS=1` runs the import once more under `perf record`
# (software clock, where perf exists) and prints each thread's share of the CPU time: on a
# machine shared with other work the per-thread CPU seconds are the steadier figure.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -q
B=$PWD/target/release/evdp
FRAMES=${FRAMES:-3000000}
T=${BENCH_DIR:-$(mktemp -d)}
mkdir -p "$T"
[ -n "${BENCH_DIR:-}" ] || trap 'rm -rf "$T"' EXIT
python3 - "$T/trace.log" "$FRAMES" <<'PY'
import sys
out, frames = sys.argv[1], int(sys.argv[2])
t0 = 1_797_000_000_000_000
with open(out, "w", buffering=1 << 20) as f:
    n = k = 0
    while n < frames:
        t = t0 + 1000 * k
        c = k % 16
        lines = []
        if k % 100 == 0:
            lines.append(f"({t // 1000000}.{t % 1000000:06d}) can0 110#007D\n")
        s = k % 65536
        lines.append(f"({t // 1000000}.{t % 1000000:06d}) can0 100#{c | 0x90:02X}0148F463094006\n")
        u = t + 100
        lines.append(f"({u // 1000000}.{u % 1000000:06d}) can0 101#{c | 0x80:02X}6D40067C00C2FF\n")
        u = t + 200
        lines.append(f"({u // 1000000}.{u % 1000000:06d}) can0 102#{c | 0x40:02X}C4107D1000{s & 255:02X}{s >> 8:02X}\n")
        f.writelines(lines)
        n += len(lines)
        k += 1
PY
size=$(stat -c %s "$T/trace.log")
lines=$(wc -l < "$T/trace.log")
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'); load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "trace: $lines frames, $size bytes"
/usr/bin/time -f "%e %U %S %M" -o "$T/time" "$B" import "$T/trace.log" --out "$T/out.mcap" --quiet
read -r wall user sys rss < "$T/time"
printf "evdp import candump: %.2f s wall (%.2f s user + %.2f s sys CPU over its 2 threads), %.2f M frames/s wall, %.2f M frames/s per CPU second, peak RSS %.0f MB, output %s bytes\n" \
  "$wall" "$user" "$sys" "$(echo "$lines / $wall / 1000000" | bc -l)" "$(echo "$lines / ($user + $sys) / 1000000" | bc -l)" "$(echo "$rss / 1024" | bc -l)" "$(stat -c %s "$T/out.mcap")"
if [ "${THREADS:-0}" = 1 ] && command -v perf >/dev/null; then
  rm -f "$T/out.mcap"
  perf record -q -e cpu-clock -F 999 -o "$T/perf.data" "$B" import "$T/trace.log" --out "$T/out.mcap" --quiet 2>/dev/null
  perf report -q -i "$T/perf.data" --sort comm 2>/dev/null | awk -v cpu="$(echo "$user + $sys" | bc -l)" \
    '{ gsub("%", "", $1); printf "thread %s: %.1f %% of the CPU time (about %.2f s)\n", $2, $1, $1 / 100 * cpu }'
  rm -f "$T/perf.data"
fi
