#!/usr/bin/env bash
# Replay speed with and without --foxglove (issue 14 item 4): no server, a server nobody
# watches, and a server with one subscribed client (tests/py/foxglove_client.py --count-only,
# a Python websockets client). Loopback only (127.0.0.1, port 0). Best of N runs each.
# Usage: scripts/bench-foxglove.sh [N] [RECORDING]   (default 5, the bundled frequency sweep)
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-5}
IN=${2:-recordings/samples/frequency-sweep.mcap}
PY=${EVDP_PYTHON:-.venv/bin/python}
cargo build --release --locked --bin evdp -q
B=target/release/evdp
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
samples=$($B recording info "$IN" --json | "$PY" -c 'import json,sys; print(sum(c["count"] for c in json.load(sys.stdin)["channels"] if c["topic"]=="/evdp/rig/sample"))')
# each run prints "WALL CPU": evdp's own "replayed N samples in X s" (the replay loop, without
# start-up, the --foxglove-wait and the server's linger) and the process's user+sys CPU, s
run() {
  local log="$T/evdp.log"
  /usr/bin/time -f "cpu %U %S" -o "$T/time" "$@" 2>"$log" >/dev/null &
  local pid=$!
  if [ "${CLIENT:-0}" = 1 ]; then
    local addr=""
    for _ in $(seq 1000); do
      addr=$(sed -n 's/^foxglove: serving ws:\/\///p' "$log" | head -1)
      [ -n "$addr" ] && break
      sleep 0.02
    done
    "$PY" tests/py/foxglove_client.py listen "ws://$addr" "$T/r.json" --timeout 120 --count-only >/dev/null
  fi
  wait "$pid"
  local w c
  w=$(sed -n 's/^replayed [0-9]* samples in \([0-9.]*\) s.*/\1/p' "$log")
  c=$(awk '/^cpu/ {print $2 + $3}' "$T/time")
  echo "$w $c"
}
measure() {
  local label=$1; shift
  for _ in $(seq "$N"); do run "$@"; done >"$T/runs"
  local w c
  w=$(cut -d' ' -f1 "$T/runs" | sort -g | head -1)
  c=$(cut -d' ' -f2 "$T/runs" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
  printf "%-42s best %5.2f s wall (%7.0f samples/s), median CPU %5.2f s\n" "$label" "$w" "$(echo "$samples / $w" | bc -l)" "$c"
}
echo "input: $IN ($samples RigSample), $N runs each, $(nproc) cores, load $(cut -d' ' -f1 /proc/loadavg)"
measure "replay --speed max" $B replay "$IN" --speed max
measure "  --foxglove 127.0.0.1:0, no client" $B replay "$IN" --speed max --foxglove 127.0.0.1:0
# one client: evdp waits for its subscription, then replays as fast as it can
CLIENT=1 measure "  --foxglove 127.0.0.1:0, one client" $B replay "$IN" --speed max --foxglove 127.0.0.1:0 --foxglove-wait 60 --summary "$T/s.json"
"$PY" - "$T/s.json" "$T/r.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["foxglove"]
r = json.load(open(sys.argv[2]))
print(f"  last run: published {f['published']}, sent {f['sent']}, dropped {f['dropped']} (queue full), received by the client {r['messages']}")
PY
