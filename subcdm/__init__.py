"""SubCDM's public Python API (issue 19): run, sweep and load experiments."""
