#!/usr/bin/env bash
# Speed figures for BENCHMARKS.md: builds release, then times the whole-program paths.
# The criterion benches (`cargo bench -p twin --bench step`, `cargo bench -p recordings --bench
# writer`) give the per-step and writer figures; run them separately (they take minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -q
B=./target/release/evdp
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
wall() { local t0 t1; t0=$(date +%s.%N); "$@" >/dev/null 2>&1; t1=$(date +%s.%N); echo "$t1 - $t0" | bc -l; }

echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
w=$(wall $B simulate --preset evdp37kw --duty evdp37kw-reference --quiet --summary "$T/s.json")
printf "simulate evdp37kw-reference 1800 s: %.2f s wall, real-time factor %.0f\n" "$w" "$(echo "1800 / $w" | bc -l)"
w=$(wall $B simulate --preset prototype --duty frequency-sweep --quiet --summary "$T/p.json" --no-bandwidth-probe)
printf "simulate prototype frequency-sweep 187.8 s: %.2f s wall, real-time factor %.0f\n" "$w" "$(echo "187.8 / $w" | bc -l)"
$B rig emulate --preset evdp37kw --duty evdp37kw-reference --duration 600 --record "$T/ten.mcap" --quiet
w=$(wall $B replay "$T/ten.mcap" --speed max)
printf "replay 10 min at 1 kHz (600000 RigSample), no output: %.2f s wall, %.0f samples/s, real-time factor %.0f\n" "$w" "$(echo "600000 / $w" | bc -l)" "$(echo "600 / $w" | bc -l)"
w=$(wall $B replay "$T/ten.mcap" --speed max --record "$T/out.mcap")
printf "replay 10 min at 1 kHz with --record (1.8 M messages written): %.2f s wall, %.0f samples/s, real-time factor %.0f\n" "$w" "$(echo "600000 / $w" | bc -l)" "$(echo "600 / $w" | bc -l)"
w=$(wall $B study uncertainty --param motor.kt,motor.inertia --spread 0.2 --samples 100 --quiet --json "$T/u.json")
printf "study uncertainty, 101 cases of ~18.5 s simulated each: %.1f s wall\n" "$w"
