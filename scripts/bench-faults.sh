#!/usr/bin/env bash
# Fault-detection benchmark (issue 15): each fault kind at three magnitudes and SEEDS seeds on
# the monitoring duty, plus HEALTHY_HOURS of healthy runs, on VARIANT. Prints the Markdown table
# of BENCHMARKS.md ("Fault detection"). Full run: scripts/bench-faults.sh 5 10 default 200
# (about 60 + 540 s of CPU per variant on an idle core).
set -euo pipefail
cd "$(dirname "$0")/.."
# `scripts/bench-faults.sh cost`: the detector's per-sample cost beside the twin.
if [ "${1:-}" = cost ]; then
    exec cargo run --release --locked -q -p rig_io --example bench_faults -- cost
fi
SEEDS=${1:-5}
HOURS=${2:-10}
VARIANT=${3:-default}
RUN_S=${4:-200}
cargo run --release --locked -q -p rig_io --example bench_faults -- "$SEEDS" "$HOURS" "$VARIANT" "$RUN_S"
