"""What runs on a deployed target: the lean ECU runner of a firmware bundle and its builder.

:mod:`hil.target.runner` and :mod:`hil.target.main` need only python-can, msgpack and
cantools (with :mod:`firmware_py`, :mod:`hil.can.bus` and the rate/clock modules of
:mod:`hil.runtime`); :mod:`hil.target.build` runs on the host and writes the bundle.
"""
