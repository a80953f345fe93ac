"""Where the simulated car meets the ECUs: the wiring both plant runners share.

:mod:`plant_sim` (the car) and :mod:`firmware_py` (the ECUs) import nothing of each
other; the rig connects them: the simulated sensor ECUs (a plant sample -> the ECUs'
typed measurements -> DBC frames), the wheel ECUs on the car's actuators, and the one
calibration loader (a calibration checked against the vehicle it runs on, and the loop
settings it implies). Used by the offline runner (:mod:`hil.sim.offline`), the plant node
(:mod:`hil.nodes.plant`) and the command line.
"""
