"""firmware_py/comm package."""
