#!/usr/bin/env bash
# Batch runners for the sharded-study tests (tests/shard_cli.rs): a single-node Slurm cluster
# (slurmctld, slurmd, munged; started by the test in a temporary directory, bound to 127.0.0.1)
# and GNU parallel.
set -euo pipefail
apt_install slurm-wlm munge parallel
