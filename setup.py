"""The compiled part of subcdm: ``subcdm.world._native`` (world/csrc/), the
in-process engine's tick in C (docs/speed.md). Everything else is in
pyproject.toml.

The extension is optional: without a C compiler (or with SUBCDM_NO_NATIVE=1
at install time) the install goes on and the engine runs its pure-Python path,
which gives the same traces (tests/test_native.py checks both).
"""
import glob
import os

from setuptools import Extension, setup

ext = [] if os.environ.get("SUBCDM_NO_NATIVE") == "1" else [
    Extension("subcdm.world._native", sources=sorted(glob.glob("world/csrc/*.c")),
              depends=sorted(glob.glob("world/csrc/*.h")), include_dirs=["world/csrc"],
              # no -ffast-math and no FMA contraction: the C must do exactly the
              # IEEE operations of the Python and numpy code it replaces
              extra_compile_args=["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"],
              optional=True),
]
setup(ext_modules=ext)
