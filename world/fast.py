"""Which tick the in-process engine runs: the compiled one (world/csrc/,
``subcdm.world._native``, built by ``pip install`` when a C compiler is there)
or the pure-Python one. Both give the same traces (tests/test_native.py,
tests/test_reference_traces.py).

SUBCDM_PURE_PYTHON=1 in the environment chooses the pure-Python path (the
fallback, and what the tests compare the compiled one with). A build older
than the C sources beside it (an editable install whose C changed since
``pip install -e .``) is not used: it could compute what the sources no
longer say; a warning names the fix.
"""
from __future__ import annotations

import glob
import hashlib
import os
import warnings

INTERFACE_VERSION = 1    # world/csrc/module.c's


def _sources_hash(folder: str) -> str:
    """setup.py's source_hash() of the C sources in ``folder``."""
    h = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(folder, "*.c")) + glob.glob(os.path.join(folder, "*.h"))):
        with open(path, "rb") as fh:
            h.update(os.path.basename(path).encode() + b"\0" + fh.read())
    return h.hexdigest()


HERE_SOURCES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "csrc")


def _stale(module, folder: str = HERE_SOURCES) -> str:
    """Why the built module must not be used ('' if it may): another
    interface, or other sources than ``folder``'s (where there are sources:
    an installed wheel has none)."""
    if module.version() != INTERFACE_VERSION:
        return f"interface {module.version()}, this code needs {INTERFACE_VERSION}"
    if os.path.isdir(folder) and module.source_hash() != _sources_hash(folder):
        return f"built from other C sources than {folder}'s"
    return ""


try:
    from subcdm.world import _native as _built
except ImportError:      # no compiler at install time: the pure-Python path
    _built = None
if _built is not None:
    _why = _stale(_built)
    if _why:
        warnings.warn(f"subcdm.world._native is a stale build ({_why}): the pure-Python path "
                      f"runs (same results, slower); run pip install -e . again", RuntimeWarning)
        _built = None


def native():
    """The compiled module, or None for the pure-Python path."""
    if os.environ.get("SUBCDM_PURE_PYTHON") == "1":
        return None
    return _built


def built() -> bool:
    """Whether the compiled module is installed and current (whatever
    SUBCDM_PURE_PYTHON says)."""
    return _built is not None
