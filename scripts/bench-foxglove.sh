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
best() { sort -g | head -1; }
wall() { local t0 t1; t0=$(date +%s.%N); "$@" >/dev/null 2>&1; t1=$(date +%s.%N); echo "$t1 - $t0" | bc -l; }
report() { printf "%-44s %6.3f s wall, %8.0f samples/s\n" "$1" "$2" "$(echo "$samples / $2" | bc -l)"; }
echo "input: $IN ($samples RigSample), best of $N, $(nproc) cores, load $(cut -d' ' -f1 /proc/loadavg)"
w=$(for _ in $(seq "$N"); do wall $B replay "$IN" --speed max --quiet; done | best)
report "replay --speed max" "$w"
w=$(for _ in $(seq "$N"); do wall $B replay "$IN" --speed max --quiet --foxglove 127.0.0.1:0; done | best)
report "replay --speed max --foxglove, no client" "$w"
# one client: evdp waits for its subscription (--foxglove-wait), the clock starts at the
# first sample (evdp's own "replayed ... in X s" line, printed without --quiet)
one_client() {
  local log="$T/evdp.log"
  $B replay "$IN" --speed max --foxglove 127.0.0.1:0 --foxglove-wait 60 --summary "$T/s.json" 2>"$log" &
  local pid=$!
  local addr=""
  for _ in $(seq 500); do
    addr=$(sed -n 's/^foxglove: serving ws:\/\///p' "$log" | head -1)
    [ -n "$addr" ] && break
    sleep 0.02
  done
  "$PY" tests/py/foxglove_client.py listen "ws://$addr" "$T/r.json" --timeout 120 --count-only >/dev/null
  wait "$pid"
  sed -n 's/^replayed [0-9]* samples in \([0-9.]*\) s.*/\1/p' "$log"
}
w=$(for _ in $(seq "$N"); do one_client; done | best)
report "replay --speed max --foxglove, one client" "$w"
"$PY" - "$T/s.json" "$T/r.json" <<'PY'
import json, sys
f = json.load(open(sys.argv[1]))["foxglove"]
r = json.load(open(sys.argv[2]))
print(f"  last run: published {f['published']}, sent {f['sent']}, dropped {f['dropped']} (queue full), received by the client {r['messages']}")
PY
