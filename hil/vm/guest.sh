#!/bin/bash
# Runs inside the virtme-ng guest (started by hil/vm/runner.py): create the vcan
# interfaces, then run the project's vcan tests with the host venv's python.
# Usage: guest.sh PYTHON VCAN_COUNT SPEC_DIR
#   SPEC_DIR/env          NUL-separated NAME=VALUE pairs to export
#   SPEC_DIR/pytest-args  NUL-separated arguments for pytest (after "-m vcan")
#   SPEC_DIR/fast-dirs    NUL-separated read-only 9p exports (vng --rodir) to remount
#                         with cache=loose: python's many stat/open calls are 2-3x faster
# (Files, not the command line: virtme passes --exec on the kernel command line, which
# is limited to 2048 bytes.)
# Exit codes: pytest's own, or 96 when vcan cannot be set up in the guest.
set -u

# The host measures boot time up to this line; /proc/uptime is the guest kernel's view.
echo "FOURWICS_VM_GUEST_UP uptime_s=$(cut -d' ' -f1 /proc/uptime)"

python=$1
count=$2
spec_dir=$3

fail() {
    echo "FOURWICS_VM_ERROR: $*" >&2
    exit 96
}

modprobe vcan || fail "modprobe vcan failed inside the guest (kernel $(uname -r))"
for ((i = 0; i < count; i++)); do
    if [ ! -e "/sys/class/net/vcan$i" ]; then
        ip link add dev "vcan$i" type vcan || fail "ip link add vcan$i failed"
    fi
    # mtu 72: CAN FD frames (the DBC's 12- and 20-byte commands, targets and sensors)
    ip link set "vcan$i" mtu 72 || fail "ip link set vcan$i mtu 72 (CAN FD) failed"
    ip link set up "vcan$i" || fail "ip link set up vcan$i failed"
done
echo "FOURWICS_VM_VCAN_READY interfaces=$count uptime_s=$(cut -d' ' -f1 /proc/uptime)"

# virtme mounts its 9p exports uncached; python start-up does thousands of lookups.
# If a remount fails the same files stay visible through the (uncached) host root.
cached=()
while IFS= read -r -d '' dir; do
    tag=$(awk -v d="$dir" '$2 == d && $3 == "9p" { t = $1 } END { print t }' /proc/mounts)
    [ -n "$tag" ] || continue
    if umount "$dir" && mount -t 9p -o ro,trans=virtio,version=9p2000.L,cache=loose,msize=512000 \
        "$tag" "$dir"; then
        cached+=("$dir")
    else
        echo "FOURWICS_VM_WARNING: cached remount of $dir failed" >&2
    fi
done <"$spec_dir/fast-dirs"
echo "FOURWICS_VM_CACHED ${cached[*]:-none}"

while IFS= read -r -d '' assignment; do
    export "${assignment?}"
done <"$spec_dir/env"
mapfile -d '' pytest_args <"$spec_dir/pytest-args"

# HOME and the repo are tmpfs overlays in the guest; keep tool caches in /tmp anyway.
export FOURWICS_IN_VM=1
export PYTHONUNBUFFERED=1
export MPLCONFIGDIR=/tmp/fourwics-mpl
export XDG_CACHE_HOME=/tmp/fourwics-cache
exec "$python" -m pytest -m vcan "${pytest_args[@]}"
