"""A HIL run as a whole: orchestrator, run folder, load generator, transport floor."""
