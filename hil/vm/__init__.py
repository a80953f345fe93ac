"""Run the ``vcan``-marked tests on a real SocketCAN ``vcan`` interface.

The development machines' kernel has no SocketCAN, so :mod:`hil.vm.runner` boots the
Debian kernel (which ships ``vcan.ko``) on the host's root file system with virtme-ng,
creates ``vcan0``... inside, and runs ``pytest -m vcan`` there. On a host that already
has vcan the same tests run directly. :mod:`hil.vm.probe` lets tests ask whether vcan
is present and whether they run inside the VM.

Entry points: ``python -m hil.vm`` and ``hil/vm/run-vcan-tests.sh``.
"""
