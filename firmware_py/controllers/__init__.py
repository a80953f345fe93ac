"""firmware_py/controllers package."""
