"""The CAN contract as package data: ``fourwics.dbc`` (the only message schema).

Found through :mod:`importlib.resources` (``firmware_py.comm.codec.DBC_PATH``), so an
installed wheel works from any directory.
"""

DBC_FILE = "fourwics.dbc"
