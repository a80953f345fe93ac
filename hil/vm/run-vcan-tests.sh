#!/bin/bash
# Run the project's vcan-marked pytest tests on a real SocketCAN vcan0.
# On a host with vcan they run directly; otherwise this boots a small virtme-ng VM
# (installing qemu, a Debian kernel with vcan.ko, busybox-static, can-utils if missing).
#
# Usage: bash hil/vm/run-vcan-tests.sh [harness options] [pytest args, e.g. -k smoke]
#        bash hil/vm/run-vcan-tests.sh --help
# Python: $FOURWICS_PYTHON, else <repo>/.venv/bin/python (with the dev extra installed).
set -euo pipefail

repo_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
python=${FOURWICS_PYTHON:-$repo_dir/.venv/bin/python}
if [ ! -x "$python" ]; then
    echo "[vcan-vm] ERROR: no python at $python; create the venv first" \
        "(python3 -m venv .venv && .venv/bin/pip install -e '.[dev]') or set FOURWICS_PYTHON" >&2
    exit 97
fi
cd "$repo_dir"
exec "$python" -m hil.vm "$@"
