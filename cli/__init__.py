"""execmodel.cli."""
