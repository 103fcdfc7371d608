"""The packages' import direction (README, "Architecture"): every import in
the source, at module level or inside a function, read with ``ast``.

    core/          imports nothing of the project (stdlib, zenoh)
    agent/         core only: the robot, as it would run on a robot
    world/         core only: the arena, physics, sensors, radio
    orchestrator/  anything: the experimenter (engines, observers, CLI)

and the controllers import no zenoh, pymunk, rerun or numpy.
"""
from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("core", "agent", "world", "orchestrator")
ALLOWED = {"core": set(), "agent": {"core"}, "world": {"core"},
           "orchestrator": {"core", "agent", "world"}}
THIRD_PARTY_BANNED_IN_CONTROLLERS = {"zenoh", "pymunk", "rerun", "numpy"}


def modules_of(package: str):
    for dirpath, _, files in os.walk(os.path.join(ROOT, package)):
        for f in files:
            if f.endswith(".py"):
                yield os.path.join(dirpath, f)


def imports_of(path: str) -> list:
    """(line, top-level name) of every import in the file."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module.split(".")[0]))
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_follow_the_direction(package):
    bad = []
    for path in modules_of(package):
        for line, name in imports_of(path):
            if name in PACKAGES and name != package and name not in ALLOWED[package]:
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports {name}")
    assert not bad, "imports against the direction:\n" + "\n".join(bad)


def test_controllers_are_pure():
    bad = []
    for path in modules_of(os.path.join("agent", "controllers")):
        for line, name in imports_of(path):
            if name in THIRD_PARTY_BANNED_IN_CONTROLLERS or name in ("world", "orchestrator"):
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_violation(tmp_path, monkeypatch):
    """The scan itself works: a file importing against the direction is caught."""
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "x.py").write_text("def f():\n    from orchestrator.cli import main\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match="core/x.py:2 imports orchestrator"):
        test_imports_follow_the_direction("core")
