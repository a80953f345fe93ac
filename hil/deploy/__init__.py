"""What runs on a deployed target: the lean ECU runner of a firmware bundle and its builder.

:mod:`hil.deploy.runner` and :mod:`hil.deploy.main` need only python-can, msgpack and
cantools (with :mod:`firmware_py`, :mod:`hil.can.bus` and the rate/clock modules of
:mod:`hil.runtime`); :mod:`hil.deploy.build` runs on the host and writes the bundle.
"""
