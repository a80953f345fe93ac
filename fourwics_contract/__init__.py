"""The few facts the simulated car and the ECUs share, defined once.

Imported by :mod:`firmware_py` (the ECUs) and :mod:`plant_sim` (the car), which import
nothing of each other; the wiring between them (the sensor ECUs, the wheel ECUs'
actuators) lives in the harness (:mod:`hil.rig`). Plain constants only: no imports, no
dataclasses, so that it runs unchanged on MicroPython (the portable local ECU core
imports it; the MicroPython build copies this file next to it).
"""

# The four corners, in the order of every per-wheel tuple and array (right before left,
# front before rear): the wheel ECUs WHEEL_x, the locals LOCAL_x, the road tracks.
WHEELS = ("FR", "FL", "RR", "RL")

# CycleIndex is 4 bits: the control cycle number k modulo 16 (the DBC's [0|15] range)
CYCLE_MOD = 16
