"""Reports: the HIL run report, offline, sweep and sim reports, the timing report."""
