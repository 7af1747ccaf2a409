#!/usr/bin/env bash
# Calibration and report tests (issue 5): headless Chromium renders the validation report
# (calibration/tests/report_render.rs); scipy (scripts/requirements-test.txt, installed by
# 10-python.sh) generates the Welch/CSD fixtures.
set -euo pipefail
apt_install chromium fonts-dejavu-core
