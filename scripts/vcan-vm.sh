#!/usr/bin/env bash
# Run a command inside a throw-away Debian-kernel VM that has SocketCAN and a `vcan0`.
#
#   scripts/vcan-vm.sh [--share DIR] [--timeout SECS] [--mem MB] [--smp N] [--env NAME]... -- CMD [ARG]...
#
# Why: the host kernel of this project's machines has no CAN support (see
# ../shared/design/ENVIRONMENT.md). A Debian `linux-image-*-amd64` kernel under qemu does.
#
# How:
# - the kernel is the newest /boot/vmlinuz-VERSION whose /lib/modules/VERSION has vcan
#   (override with EVDP_VCAN_KERNEL=/path/to/vmlinuz-VERSION); the version is globbed, never
#   hard-coded;
# - a tiny initramfs (static busybox + the virtio/9p modules, cached under
#   ${XDG_CACHE_HOME:-~/.cache}/evdp-vcan-vm/) mounts the host root read-only over virtio-9p
#   (tag `hostroot`) and `chroot`s into it, so test binaries, Python venvs and /lib/modules are
#   visible unchanged at their host paths;
# - DIR (default: a fresh temporary directory) is shared writable (tag `results`) at the same
#   path inside the guest, and TMPDIR points there: files the command writes there are on the
#   host afterwards. /tmp and /run in the guest are tmpfs, except that a current directory
#   under /tmp (a checkout cloned there) stays visible: its top folder /tmp/NAME is bound
#   (read-only, as the rest of the host) over the guest's tmpfs at the same path;
# - in the guest: modprobe can can-raw can-dev vcan, `ip link add vcan0 type vcan`, up;
# - CMD runs in the current directory with PATH, HOME, LANG, TERM=dumb, RUST_*, EVDP_*, PYTHON*
#   and every --env NAME passed through, plus EVDP_IN_VCAN_VM=1 and PYTHONDONTWRITEBYTECODE=1;
#   its stdout/stderr come back on this script's stdout/stderr (not a tty: pass `--color never`
#   to test binaries anyway);
# - qemu exits 0 whatever the guest did, so the command's exit code comes back through a file in
#   DIR; this script exits with it (124 on timeout, 125 when the VM could not run the command).
#
# qemu runs with `-accel tcg,thread=multi` (KVM is present on these machines but hangs; MTTCG:
# one host thread per vCPU, so `--smp 2`, the default, gives the guest two CPUs that really run
# in parallel, checked: two CPU-bound processes take 1.2x the time of one) and `-nic none`.
# Needs: qemu-system-x86 linux-image-amd64 busybox-static cpio (scripts/deps/40-can.sh).
set -euo pipefail

share=""
timeout_s=600
mem_mb=2048
smp=2
extra_env=()
while [ $# -gt 0 ]; do
  case "$1" in
    --share) share="$2"; shift 2 ;;
    --timeout) timeout_s="$2"; shift 2 ;;
    --mem) mem_mb="$2"; shift 2 ;;
    --smp) smp="$2"; shift 2 ;;
    --env) extra_env+=("$2"); shift 2 ;;
    --) shift; break ;;
    -h|--help) sed -n '2,31p' "$0"; exit 0 ;;
    *) break ;;
  esac
done
if [ $# -eq 0 ]; then
  echo "vcan-vm.sh: no command given (usage: vcan-vm.sh [options] -- CMD [ARG]...)" >&2
  exit 2
fi

die() { echo "vcan-vm.sh: $*" >&2; exit 125; }

# --- the kernel ---------------------------------------------------------------------------
kernel="${EVDP_VCAN_KERNEL:-}"
if [ -z "$kernel" ]; then
  for k in $(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V); do
    v="${k#/boot/vmlinuz-}"
    if compgen -G "/lib/modules/$v/kernel/drivers/net/can/vcan.ko*" >/dev/null; then kernel="$k"; fi
  done
fi
[ -n "$kernel" ] && [ -r "$kernel" ] || die "no Debian kernel with vcan found (/boot/vmlinuz-* with /lib/modules/*/kernel/drivers/net/can/vcan.ko*): apt-get install linux-image-amd64"
kver="${kernel##*/vmlinuz-}"
moddir="/lib/modules/$kver"
[ -d "$moddir" ] || die "$moddir missing for kernel $kernel"
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found: apt-get install qemu-system-x86"
busybox=""
for b in /usr/bin/busybox /bin/busybox; do [ -x "$b" ] && busybox="$b"; done
[ -n "$busybox" ] || die "static busybox not found: apt-get install busybox-static"

cache="${XDG_CACHE_HOME:-${HOME:-/root}/.cache}/evdp-vcan-vm"
mkdir -p "$cache"

# --- an uncompressed vmlinux for a direct PVH boot (saves ~5 s of BIOS and in-guest
# decompression under TCG); falls back to the bzImage when it cannot be extracted ---------
boot_image="$kernel"
if grep -qs '^CONFIG_PVH=y' "/boot/config-$kver" 2>/dev/null; then
  vmlinux="$cache/vmlinux-$kver"
  if [ ! -s "$vmlinux" ] || [ "$vmlinux" -ot "$kernel" ]; then
    for fmt in xz zstd gzip; do
      case $fmt in
        xz) magic=$'\xfd7zXZ\x00'; dec=(xz -dc --single-stream) ;;
        zstd) magic=$'\x28\xb5\x2f\xfd'; dec=(zstd -dcq) ;;
        gzip) magic=$'\x1f\x8b\x08'; dec=(gzip -dc) ;;
      esac
      command -v "${dec[0]}" >/dev/null || continue
      off="$(LC_ALL=C grep -abo "$magic" "$kernel" 2>/dev/null | head -n 1 | cut -d: -f1 || true)"
      [ -n "$off" ] || continue
      tail -c +"$((off + 1))" "$kernel" | "${dec[@]}" >"$vmlinux.tmp.$$" 2>/dev/null || true
      if [ "$(head -c 4 "$vmlinux.tmp.$$" 2>/dev/null | od -An -c | tr -d ' ')" = '177ELF' ]; then
        mv "$vmlinux.tmp.$$" "$vmlinux"; break
      fi
      rm -f "$vmlinux.tmp.$$"
    done
  fi
  [ -s "$vmlinux" ] && boot_image="$vmlinux"
fi

# --- the initramfs (cached per kernel version and busybox) ---------------------------------
# the cache key covers this script (the init below lives in it), so an edited init is rebuilt
key="$(cat "$0" "$busybox" | md5sum | cut -c1-12)"
initrd="$cache/initramfs-$kver-$key.cpio.gz"
if [ ! -s "$initrd" ]; then
  rm -f "$cache"/initramfs-"$kver"-*.cpio.gz
  command -v cpio >/dev/null || die "cpio not found: apt-get install cpio"
  build="$(mktemp -d)"
  mkdir -p "$build"/{bin,mods,proc,sys,dev,host}
  cp "$busybox" "$build/bin/busybox"
  for m in virtio_ring virtio virtio_pci_legacy_dev virtio_pci_modern_dev virtio_pci 9pnet 9pnet_virtio netfs fscache 9p; do
    f="$(find "$moddir/kernel" -name "$m.ko*" -print -quit)"
    [ -n "$f" ] || continue  # built into this kernel
    case "$f" in
      *.ko.xz) xz -dc "$f" >"$build/mods/$m.ko" ;;
      *.ko.zst) zstd -dcq "$f" >"$build/mods/$m.ko" ;;
      *.ko.gz) gzip -dc "$f" >"$build/mods/$m.ko" ;;
      *) cp "$f" "$build/mods/$m.ko" ;;
    esac
  done
  cat >"$build/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox mkdir -p /usr/bin /sbin /usr/sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in virtio_ring virtio virtio_pci_legacy_dev virtio_pci_modern_dev virtio_pci 9pnet 9pnet_virtio netfs fscache 9p; do
  [ -f /mods/$m.ko ] && insmod /mods/$m.ko 2>/dev/null
done
fail() { echo "vcan-vm init: $*"; poweroff -f; }
share="$(sed -n 's/.*evdp_share=\([^ ]*\).*/\1/p' /proc/cmdline)"
mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=512000,cache=loose hostroot /host || fail "cannot mount the host root"
mount -t proc proc /host/proc
mount -t sysfs sys /host/sys
mount -t devtmpfs dev /host/dev
mkdir -p /host/dev/pts /host/dev/shm 2>/dev/null
mount -t devpts devpts /host/dev/pts 2>/dev/null
mount -t tmpfs shm /host/dev/shm 2>/dev/null
keep="$(sed -n 's/.*evdp_keep=\([^ ]*\).*/\1/p' /proc/cmdline)"
if [ -n "$keep" ]; then
  mkdir -p /keep && mount -o bind "/host$keep" /keep || fail "cannot keep $keep"
fi
mount -t tmpfs tmp /host/tmp
if [ -n "$keep" ]; then
  mkdir -p "/host$keep" && mount -o bind /keep "/host$keep" || fail "cannot bind $keep"
fi
mount -t tmpfs run /host/run 2>/dev/null
mkdir -p "/host$share" 2>/dev/null
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144 results "/host$share" || fail "cannot mount the results share at $share"
chroot /host /bin/bash "$share/.vm/guest.sh" </dev/null
sync
poweroff -f
INIT
  chmod +x "$build/init"
  (cd "$build" && find . | cpio -o -H newc --quiet | gzip -1) >"$initrd.tmp.$$"
  mv "$initrd.tmp.$$" "$initrd"
  rm -rf "$build"
fi

# --- the share and the guest script --------------------------------------------------------
own_share=0
if [ -z "$share" ]; then
  share="$(mktemp -d "${TMPDIR:-/tmp}/evdp-vcan-vm.XXXXXX")"
  own_share=1
fi
mkdir -p "$share"
share="$(cd "$share" && pwd -P)"
case "$share" in *" "*) die "share path must not contain spaces: $share" ;; esac
vm="$share/.vm"
rm -rf "$vm"
mkdir -p "$vm"
{
  echo '#!/bin/bash'
  echo 'set -u'
  for name in PATH HOME LANG LC_ALL RUST_BACKTRACE RUST_LOG RUST_TEST_THREADS "${extra_env[@]}"; do
    [ -n "${!name+x}" ] && printf 'export %s=%q\n' "$name" "${!name}"
  done
  while IFS='=' read -r name _; do
    case "$name" in EVDP_*|PYTHON*|CARGO_*) printf 'export %s=%q\n' "$name" "${!name}" ;; esac
  done < <(env)
  printf 'export TMPDIR=%q EVDP_IN_VCAN_VM=1 PYTHONDONTWRITEBYTECODE=1 TERM=dumb\n' "$share"
  printf 'export EVDP_VCAN_SHARE=%q\n' "$share"
  echo 'modprobe -a can can-raw can-dev vcan >"$EVDP_VCAN_SHARE/.vm/modprobe.log" 2>&1 || { echo 125 >"$EVDP_VCAN_SHARE/.vm/rc"; exit 0; }'
  echo 'ip link add dev vcan0 type vcan && ip link set vcan0 up || { echo 125 >"$EVDP_VCAN_SHARE/.vm/rc"; exit 0; }'
  echo 'ip link set lo up 2>/dev/null'
  printf 'cd %q || exit 0\n' "$PWD"
  printf '%q ' "$@"
  echo '>"$EVDP_VCAN_SHARE/.vm/stdout" 2>"$EVDP_VCAN_SHARE/.vm/stderr"'
  echo 'echo $? >"$EVDP_VCAN_SHARE/.vm/rc.tmp"'
  echo 'mv "$EVDP_VCAN_SHARE/.vm/rc.tmp" "$EVDP_VCAN_SHARE/.vm/rc"'
} >"$vm/guest.sh"

# --- what of the host's /tmp stays visible ---------------------------------------------------
# the guest mounts a fresh tmpfs over /tmp; a current directory under it (a clone in /tmp) is
# bound back in, so the command finds its checkout and test binaries
keep=""
here="$(pwd -P)"
case "$here" in
  /tmp/*)
    rest="${here#/tmp/}"; keep="/tmp/${rest%%/*}"
    case "$keep" in *" "*) die "a checkout under /tmp must not have spaces in its path: $keep" ;; esac
    ;;
esac

# --- boot ---------------------------------------------------------------------------------
started=$(date +%s.%N)
set +e
timeout --kill-after=10 "$timeout_s" qemu-system-x86_64 \
  -accel tcg,thread=multi -cpu max -smp "$smp" -m "$mem_mb" -nic none \
  -kernel "$boot_image" -initrd "$initrd" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off tsc=reliable rdinit=/init evdp_share=$share${keep:+ evdp_keep=$keep}" \
  -virtfs local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap \
  -virtfs "local,path=$share,mount_tag=results,security_model=none,multidevs=remap" \
  -display none -monitor none -serial "file:$vm/console.log" -no-reboot </dev/null
qrc=$?
set -e
took=$(awk -v a="$started" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}')
[ -f "$vm/stdout" ] && cat "$vm/stdout"
[ -f "$vm/stderr" ] && cat "$vm/stderr" >&2
rc=125
if [ "$qrc" -eq 124 ] || [ "$qrc" -eq 137 ]; then
  echo "vcan-vm.sh: timed out after ${timeout_s} s (kernel $kver)" >&2
  rc=124
elif [ -s "$vm/rc" ]; then
  rc="$(cat "$vm/rc")"
  [ "$rc" = 125 ] && { echo "vcan-vm.sh: the guest could not set up CAN:" >&2; cat "$vm/modprobe.log" >&2 2>/dev/null || true; }
else
  echo "vcan-vm.sh: the VM did not run the command (qemu exit $qrc); console:" >&2
  tail -n 40 "$vm/console.log" >&2 2>/dev/null || true
fi
echo "vcan-vm.sh: kernel $kver, ${took} s wall, exit $rc" >&2
if [ "$own_share" = 1 ]; then rm -rf "$share"; else rm -rf "$vm"; fi
exit "$rc"
