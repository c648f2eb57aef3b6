"""Top floor: CLI, runner and run modes, demo."""
