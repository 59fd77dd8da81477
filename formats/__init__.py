"""execmodel.formats."""
