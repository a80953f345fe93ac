"""The CAN bus side of the harness: opening buses, topology, the stamped UDP interface, schedule.

Shipped in firmware bundles (:mod:`hil.can.bus`): keep this file free of imports.
"""
