#!/bin/bash
# Submit a sharded Monte Carlo study as a job array and its merge as a dependent job.
#   N=8 SAMPLES=10000 OUT=$PWD/mc ./submit.sh
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
N=${N:-4}
export OUT=${OUT:-$PWD/evdp-shards} EVDP=${EVDP:-evdp}
array=$(sbatch --parsable --array=0-$((N - 1)) "$here/array.sbatch" \
    study uncertainty --param motor.kt,motor.inertia --samples "${SAMPLES:-1000}")
merge=$(sbatch --parsable --dependency=afterok:"${array%%;*}" "$here/merge.sbatch" study)
echo "array job $array, merge job $merge; result: $OUT/merged.json, $OUT/report/index.html"
