#!/usr/bin/env bash
# Python reference tools (independent oracles) in .venv/.
set -euo pipefail
python3 -c 'import venv, ensurepip' 2>/dev/null || apt_install python3-venv python3-pip
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check -r scripts/requirements-test.txt
