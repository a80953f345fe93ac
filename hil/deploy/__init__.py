"""Firmware bundles: what runs on a deployed target and the host tools that build it.

:mod:`hil.deploy.runner` and :mod:`hil.deploy.main` need only python-can, msgpack and
cantools (with :mod:`firmware_py`, :mod:`hil.can.bus` and the ECU runner and clock of
:mod:`hil.runtime`); :mod:`hil.deploy.build` and :mod:`hil.deploy.micropython` run on the
host and write the bundles. The package imports only firmware, can and runtime.
"""
