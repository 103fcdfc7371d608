"""The experimenter: configuration, engines, launch, faults, metrics, CLI."""
