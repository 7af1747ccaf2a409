#!/bin/bash
# The merge step, as a job that depends on the array:
#
#   sbatch --dependency=afterok:$ARRAY_JOB_ID merge.sbatch study    # or: batch
#
# Writes $OUT/merged.json (the same bytes as the unsharded run's --json) and, for a study,
# the page $OUT/report/index.html. Fails naming every missing or damaged case.
#SBATCH --job-name=evdp-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=00:10:00
#SBATCH --output=evdp-merge-%j.out
set -euo pipefail
EVDP=${EVDP:-evdp}
OUT=${OUT:-evdp-shards}
what=${1:?give study or batch}
case "$what" in
  study) exec "$EVDP" study merge "$OUT" --json "$OUT/merged.json" --out "$OUT/report" --quiet ;;
  batch) exec "$EVDP" batch merge "$OUT" --json "$OUT/merged.json" --quiet ;;
  *) echo "merge.sbatch: give study or batch, not $what" >&2; exit 2 ;;
esac
