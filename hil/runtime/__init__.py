"""HIL runtime: run configuration, clocks, rate keeping, the node base and runners."""
