#!/usr/bin/env bash
# The whole test suite, from a fresh Debian machine with Rust installed.
# Installs what the tests need (Python reference tools in a venv under .venv/), then runs
# every workspace test in release mode (several tests integrate whole duty cycles).
set -euo pipefail
cd "$(dirname "$0")/.."

# --- system packages (only what is missing; needs root or sudo) -------------------------
need_pkgs=()
python3 -c 'import venv, ensurepip' 2>/dev/null || need_pkgs+=(python3-venv python3-pip)
if [ ${#need_pkgs[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_pkgs[@]}"
fi

# --- Python reference tools (independent oracles for the tests) ---------------------------
VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r scripts/requirements-test.txt

export EVDP_PYTHON="$PWD/$VENV/bin/python"
export EVDP_REQUIRE_PYTHON=1   # a missing oracle is a failure here, not a skip

# --- Rust tests -------------------------------------------------------------------------
cargo test --release --workspace --locked "$@"
