#!/usr/bin/env bash
# The whole test suite, from a fresh Debian machine with Rust installed.
# Installs what the tests need (Python reference tools in a venv under .venv/), then runs
# every workspace test in release mode (several tests integrate whole duty cycles).
set -euo pipefail
cd "$(dirname "$0")/.."

# --- what the tests need: every scripts/deps/*.sh, in name order -------------------------
# (each installs one group of tools; apt_install installs Debian packages only if missing)
apt_install() {
  local missing=()
  for p in "$@"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
  [ ${#missing[@]} -eq 0 ] && return 0
  local sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}
export -f apt_install
for dep in scripts/deps/*.sh; do
  bash "$dep"
done
VENV=.venv

export EVDP_PYTHON="$PWD/$VENV/bin/python"
export EVDP_REQUIRE_PYTHON=1   # a missing oracle is a failure here, not a skip
export EVDP_REQUIRE_NETNS=1    # DDS tests run in network namespaces they create (needs root)
export EVDP_REQUIRE_VCAN=1     # vcan tests run directly where AF_CAN exists, else in a qemu VM
export EVDP_REQUIRE_SLURM=1    # sharded runs under a real single-node Slurm (slurmctld+slurmd+munged the test starts) and GNU parallel

# --- lints: clippy on every crate and target, warnings are errors ------------------------
# (clippy ships with rustup's default profile; a minimal profile lacks it)
if ! cargo clippy --version >/dev/null 2>&1; then
  echo "scripts/test.sh: cargo clippy is missing (rustup component add clippy)" >&2
  exit 1
fi
cargo clippy --workspace --all-targets --release --locked -- -D warnings

# --- Rust tests -------------------------------------------------------------------------
cargo test --release --workspace --locked "$@"
