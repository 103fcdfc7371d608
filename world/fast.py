"""Which tick the in-process engine runs: the compiled one (world/csrc/,
``subcdm.world._native``, built by ``pip install`` when a C compiler is there)
or the pure-Python one. Both give the same traces (tests/test_native.py).

SUBCDM_PURE_PYTHON=1 in the environment chooses the pure-Python path (the
fallback, and what the tests compare the compiled one with).
"""
from __future__ import annotations

import os

INTERFACE_VERSION = 1    # world/csrc/module.c's: a stale build is not used

try:
    from subcdm.world import _native as _built
except ImportError:      # no compiler at install time: the pure-Python path
    _built = None
if _built is not None and _built.version() != INTERFACE_VERSION:
    raise ImportError(f"subcdm.world._native is a stale build (interface {_built.version()}, "
                      f"this code needs {INTERFACE_VERSION}): run pip install -e . again")


def native():
    """The compiled module, or None for the pure-Python path."""
    if os.environ.get("SUBCDM_PURE_PYTHON") == "1":
        return None
    return _built


def built() -> bool:
    """Whether the compiled module is installed (whatever SUBCDM_PURE_PYTHON says)."""
    return _built is not None
