"""Robustness scenarios: TOML files of config overrides (same keys as a config
file). Built-in ones live beside this module; a path to a file works too."""
from __future__ import annotations

import os

from subcdm.core.config import ConfigError, build, read_toml

HERE = os.path.dirname(os.path.abspath(__file__))


def builtin() -> dict:
    """name -> (path, first comment line as description)."""
    out = {}
    for fn in sorted(os.listdir(HERE)):
        if fn.endswith(".toml"):
            path = os.path.join(HERE, fn)
            with open(path) as fh:
                first = fh.readline().strip().lstrip("#").strip()
            out[fn[:-5]] = (path, first)
    return out


def path_of(name_or_path: str) -> str:
    if os.path.exists(name_or_path):
        return name_or_path
    known = builtin()
    if name_or_path in known:
        return known[name_or_path][0]
    raise ConfigError(f"unknown scenario {name_or_path!r}: not a file, and not one of "
                      f"{', '.join(known)}")


def load_scenario(name_or_path: str) -> dict:
    return read_toml(path_of(name_or_path), "scenario file")


def apply_scenario(cfg, name_or_path: str, partial: bool = False):
    """The config with the scenario's overrides (checked like a config file)."""
    return build(load_scenario(name_or_path), path_of(name_or_path), base=cfg, partial=partial)
