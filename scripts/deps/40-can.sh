#!/usr/bin/env bash
# SocketCAN tests (tests/can_vcan.rs): the host kernel of this project's machines has no CAN, so
# the tests boot a Debian kernel under qemu (scripts/vcan-vm.sh) with can-utils inside.
# The Python peers (cantools, python-can) are pinned in scripts/requirements-test.txt.
set -euo pipefail
apt_install qemu-system-x86 linux-image-amd64 can-utils busybox-static cpio iproute2 kmod xz-utils
