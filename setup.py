"""The compiled part of subcdm: ``subcdm.world._native`` (world/csrc/), the
in-process engine's tick in C (docs/speed.md). Everything else is in
pyproject.toml.

The extension is optional: without a C compiler (or with SUBCDM_NO_NATIVE=1
at install time) the install goes on and the engine runs its pure-Python path,
which gives the same traces (tests/test_native.py checks both).
"""
import glob
import hashlib
import os

from setuptools import Extension, setup

SOURCES = sorted(glob.glob("world/csrc/*.c"))
HEADERS = sorted(glob.glob("world/csrc/*.h"))


def source_hash() -> str:
    """The SHA-256 of the C sources, built into the module: world/fast.py
    refuses a build older than the sources beside it (an editable install
    whose C changed since ``pip install -e .``)."""
    h = hashlib.sha256()
    for path in sorted(SOURCES + HEADERS):
        with open(path, "rb") as fh:
            h.update(os.path.basename(path).encode() + b"\0" + fh.read())
    return h.hexdigest()


ext = [] if os.environ.get("SUBCDM_NO_NATIVE") == "1" else [
    Extension("subcdm.world._native", sources=SOURCES, depends=HEADERS,
              include_dirs=["world/csrc"],
              define_macros=[("SUBCDM_SOURCE_HASH", '"%s"' % source_hash())],
              # no -ffast-math and no FMA contraction: the C must do exactly the
              # IEEE operations of the Python and numpy code it replaces
              extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"],
              optional=True),
]
setup(ext_modules=ext)
