"""The HIL nodes: plant (vehicle + wheel ECUs + body ECU), center, locals, centralized, logger."""
