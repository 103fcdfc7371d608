"""SubCDM's public Python API: run experiments from a script or a notebook.

    import subcdm
    r = subcdm.simulate(strategy="distributed", black=0.44, seed=7)
    r.decision, r.dm_robots_steady, r.dm_robots_per_s    # the last one a numpy array

- ``simulate(...)``: the in-process engine (one process, fast);
- ``run(...)``: the emulator (one OS process per robot over Zenoh);
- ``sweep(spec_or_path, ...)``: many in-process runs, resumable (a JSONL store);
- ``load(path)``: a result JSON (``Result``) or a sweep store (``Sweep``).

A strategy is a built-in name (swarm, leader, distributed), an installed
plugin's name (entry points ``subcdm.strategies``) or ``module:Class``; what
a plugin imports is ``subcdm.strategy``. The attributes are loaded on first
use, so ``import subcdm.strategy`` in a robot process pulls in no numpy.
"""
from __future__ import annotations

__all__ = ["LoadError", "Result", "Sweep", "config", "load", "run", "simulate", "sweep"]


def __getattr__(name):
    if name in __all__:
        from subcdm import api
        return getattr(api, name)
    raise AttributeError(f"module 'subcdm' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
