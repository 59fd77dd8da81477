"""execmodel.core."""
