#!/usr/bin/env bash
# ROS 2 tests (tests/ros2_netns.rs): `ip` for the network namespaces every DDS test runs in.
# The Python DDS peer (`cyclonedds`, its wheel bundles the C library) is pinned in
# scripts/requirements-test.txt and installed into .venv by 10-python.sh.
set -euo pipefail
apt_install iproute2
