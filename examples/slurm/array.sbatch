#!/bin/bash
# One shard of a sharded evdp study or batch per Slurm array task.
#
#   sbatch --array=0-3 array.sbatch study uncertainty --param motor.kt,motor.inertia --samples 1000
#   sbatch --array=0-3 array.sbatch batch calibrate --list recordings.txt
#
# The arguments are the evdp command without --shard/--out; each task adds
# `--shard N --out "$OUT"` with N = SLURM_ARRAY_TASK_COUNT, and evdp takes its 0-based index
# from SLURM_ARRAY_TASK_ID. Shards are 0-based: the array must be 0-(N-1). A task that is run
# again (requeue, resubmission of failed indices with --array=2,5) computes only the cases
# whose files are missing or damaged.
#SBATCH --job-name=evdp-shard
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
#SBATCH --output=evdp-shard-%A_%a.out
set -euo pipefail
EVDP=${EVDP:-evdp}          # the evdp binary (absolute path, or on PATH on the compute nodes)
OUT=${OUT:-evdp-shards}     # the case directory (on a file system every node sees)
: "${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=0-(N-1)}"
exec "$EVDP" "$@" --shard "${SLURM_ARRAY_TASK_COUNT}" --out "$OUT" \
    --jobs "${SLURM_CPUS_PER_TASK:-1}" --quiet
