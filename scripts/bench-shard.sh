#!/usr/bin/env bash
# Sharded studies (issue 18): overhead per case of a shard task (process start-up, study set-up,
# reading and writing case files) and the scaling of wall time with the shard count, with GNU
# parallel as the runner (every shard one process with --jobs 1, at most `nproc` at a time).
#   ./scripts/bench-shard.sh [SAMPLES]   (default 40; needs GNU parallel: scripts/deps/60-slurm.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p evdp
E=$PWD/target/release/evdp
S=${1:-40}
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
STUDY=(study uncertainty --param motor.kt,motor.inertia --samples "$S" --quiet)
now() { date +%s.%N; }
el() { awk -v a="$1" -v b="$2" 'BEGIN { print b - a }'; }
n=$((S + 1))

# 1) overhead per case: every case its own process (the worst case: one case per array task).
# Wall and CPU (user+sys) time; CPU time is the less disturbed by other load on a shared machine.
TIMEFORMAT='%R %U %S'
tm() { { time "$@" >/dev/null 2>/dev/null; } 2>&1; }
each_case() { for i in $(seq 0 $((n - 1))); do "$E" "${STUDY[@]}" --jobs 1 --shard "$i/$n" --out "$W/each"; done; }
read -r one_w one_u one_s < <(tm "$E" "${STUDY[@]}" --jobs 1 --json "$W/whole.json")
read -r each_w each_u each_s < <(tm each_case)
read -r re_w re_u re_s < <(tm each_case)
read -r m_w _ _ < <(tm "$E" study merge "$W/each" --json "$W/m.json" --quiet)
cmp "$W/whole.json" "$W/m.json"
calc() { awk "BEGIN { printf \"%.1f\", $1 }"; }
echo "$n cases, 1 thread: unsharded $one_w s wall, $(calc "$one_u+$one_s") s CPU ($(calc "1000*($one_u+$one_s)/$n") ms CPU/case)"
echo "one process per case: $each_w s wall, $(calc "$each_u+$each_s") s CPU"
echo "overhead per case (start-up, set-up, writing the case file): $(calc "1000*($each_w-$one_w)/$n") ms wall, $(calc "1000*($each_u+$each_s-$one_u-$one_s)/$n") ms CPU"
echo "rerun with every case done (start-up, set-up, reading the case file): $(calc "1000*$re_w/$n") ms wall per task"
echo "merge of $n case files: $m_w s wall"

# 2) scaling with the shard count (GNU parallel, -j nproc): wall and CPU of all shards + merge,
# best of 3 (the machine is shared: the minimum is the least disturbed)
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
read -r w u s_ < <(tm "$E" "${STUDY[@]}" --json "$W/w2.json")
echo "unsharded, rayon on $(nproc) threads: $w s wall, $(calc "$u+$s_") s CPU"
shards() {
  rm -rf "$W/s$1"
  parallel --will-cite -j "$(nproc)" "$E" "${STUDY[@]}" --jobs 1 --shard {}/"$1" --out "$W/s$1" ::: $(seq 0 $(($1 - 1)))
  "$E" study merge "$W/s$1" --json "$W/s$1.json" --quiet
  cmp "$W/whole.json" "$W/s$1.json"
}
echo "shards  wall_s  cpu_s  (best of 3)"
for N in 1 2 4 8 16 32; do
  bw=1e9; bc=1e9
  for rep in 1 2 3; do
    read -r w u s_ < <(tm shards "$N")
    bw=$(awk -v a="$bw" -v b="$w" 'BEGIN { print (b < a) ? b : a }')
    bc=$(awk -v a="$bc" -v b="$(calc "$u+$s_")" 'BEGIN { print (b < a) ? b : a }')
  done
  printf '%6d  %6.2f  %5.2f\n' "$N" "$bw" "$bc"
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"

# 3) batch replay: overhead per case (one process per recording) against one process for all
mkdir -p "$W/rec"
"$E" rig emulate --preset prototype --bus none --protocol flow-angle --record "$W/rec/fa.mcap" --quiet
: > "$W/list.txt"; for i in $(seq 1 16); do echo "$W/rec/fa.mcap" >> "$W/list.txt"; done
read -r bw bu bs < <(tm "$E" batch replay --list "$W/list.txt" --jobs 1 --json "$W/b.json" --quiet)
each_rec() { for i in $(seq 0 15); do "$E" batch replay --list "$W/list.txt" --jobs 1 --shard "$i/16" --out "$W/bs" --quiet; done; }
read -r ew eu es < <(tm each_rec)
"$E" batch merge "$W/bs" --json "$W/bm.json" --quiet >/dev/null
cmp "$W/b.json" "$W/bm.json"
echo "batch replay, 16 cases of a 21 s 1 kHz recording, 1 thread: one process $bw s wall, $(calc "$bu+$bs") s CPU; one process per case $ew s wall, $(calc "$eu+$es") s CPU"
echo "batch overhead per case: $(calc "1000*($ew-$bw)/16") ms wall, $(calc "1000*($eu+$es-$bu-$bs)/16") ms CPU"
