"""The packages' import direction (README, "Architecture"): every import in
the source, at module level or inside a function, read with ``ast``.

    core/          imports nothing of the project (stdlib, zenoh)
    agent/         core only: the robot, as it would run on a robot
    world/         core only: the arena, physics, sensors, radio
    orchestrator/  anything: the experimenter (engines, observers, CLI)

and the controllers import no zenoh, pymunk, rerun or numpy. A run is built in
one place (core/run_plan.py: opinions, leader, fault schedule, radio stream,
the floor's tiles),
the processes share their node code through core/ (not each other's files),
and a handler reads a message through core/protocol.receive.
"""
from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ("core", "agent", "world", "orchestrator", "subcdm")
# subcdm: the public API on top of everything (nothing of the project imports it)
ALLOWED = {"core": set(), "agent": {"core"}, "world": {"core"},
           "orchestrator": {"core", "agent", "world"},
           "subcdm": {"core", "agent", "world", "orchestrator"}}
THIRD_PARTY_BANNED_IN_CONTROLLERS = {"zenoh", "pymunk", "rerun", "numpy"}


def modules_of(package: str):
    for dirpath, _, files in os.walk(os.path.join(ROOT, package)):
        for f in files:
            if f.endswith(".py"):
                yield os.path.join(dirpath, f)


OLD_NAMES = ("core", "agent", "world", "orchestrator")   # installed only as subcdm.<name>


def package_of(module: str) -> str:
    """The project package an absolute import names: 'subcdm.agent.node' ->
    'agent', 'subcdm.strategy' -> 'subcdm'; a bare old name ('agent.node')
    -> 'bare agent' (a violation: nothing is installed under it); a third
    party's top-level name as it is."""
    parts = module.split(".")
    if parts[0] == "subcdm":
        return parts[1] if len(parts) > 1 and parts[1] in OLD_NAMES else "subcdm"
    if parts[0] in OLD_NAMES:
        return f"bare {parts[0]}"
    return parts[0]


def imports_of(path: str) -> list:
    """(line, package) of every import in the file (package_of)."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, package_of(a.name)) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, package_of(node.module)))
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_follow_the_direction(package):
    bad = []
    for path in modules_of(package):
        for line, name in imports_of(path):
            if name.startswith("bare ") or (
                    name in PACKAGES and name != package and name not in ALLOWED[package]):
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports {name}")
    assert not bad, "imports against the direction:\n" + "\n".join(bad)


def test_controllers_are_pure():
    bad = []
    for path in modules_of(os.path.join("agent", "controllers")):
        for line, name in imports_of(path):
            if name in THIRD_PARTY_BANNED_IN_CONTROLLERS or name in ("world", "orchestrator") \
                    or name.startswith("bare "):
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_violation(tmp_path, monkeypatch):
    """The scan itself works: a file importing against the direction is caught."""
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "x.py").write_text("def f():\n    from subcdm.orchestrator.cli import main\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match="core/x.py:2 imports orchestrator"):
        test_imports_follow_the_direction("core")


def test_the_check_sees_an_old_bare_name(tmp_path, monkeypatch):
    """``import agent`` would load a second copy (or someone else's agent)."""
    (tmp_path / "world").mkdir()
    (tmp_path / "world" / "x.py").write_text("from core.protocol import encode\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match="world/x.py:1 imports bare core"):
        test_imports_follow_the_direction("world")


def calls_in(path: str) -> list:
    """(line, name) of every call of a plain or dotted name in the file."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = (f.id if isinstance(f, ast.Name)
                    else f.attr if isinstance(f, ast.Attribute) else None)
            if name:
                out.append((node.lineno, name, node))
    return out


def all_modules():
    for package in PACKAGES:
        yield from modules_of(package)


# what a run is made of, drawn from the seed: built by core/run_plan.py alone
PLAN_PARTS = {"fixed": {"fault_schedule", "initial_opinions", "initial_leader"},
              # streams of the root seed the plan derives (derive_seed(seed, NAME))
              "streams": {"radio", "tiles"}}
# the floor's tiles are laid out from the plan's FloorPlan (world/floor.py Floor.of_plan)
FLOOR_MAKERS = {os.path.join("world", "floor.py")}


def plan_violations(root: str = None) -> list:
    """Calls outside core/run_plan.py that derive what the run plan derives:
    its parts, a derive_seed of one of its streams, or a Floor laid out by
    hand (not Floor.of_plan) outside world/floor.py."""
    root = root or ROOT
    bad = []
    for package in PACKAGES:
        for dirpath, _, files in os.walk(os.path.join(root, package)):
            for f in sorted(files):
                if not f.endswith(".py"):
                    continue
                path = os.path.join(dirpath, f)
                rel = os.path.relpath(path, root)
                if rel == os.path.join("core", "run_plan.py"):
                    continue
                for line, name, node in calls_in(path):
                    stream = name == "derive_seed" and any(
                        isinstance(a, ast.Constant) and a.value in PLAN_PARTS["streams"]
                        for a in node.args)
                    floor = (name == "Floor" and isinstance(node.func, (ast.Name, ast.Attribute))
                             and rel not in FLOOR_MAKERS)
                    if name in PLAN_PARTS["fixed"] or stream or floor:
                        bad.append(f"{rel}:{line} calls {name} (the run plan's: core/run_plan.py)")
    return bad


def test_a_run_is_planned_in_one_place():
    bad = plan_violations()
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("source,called", [
    ("from subcdm.core.seeding import derive_seed\n"
     "def floor_seed(cfg):\n    return derive_seed(cfg.seed, 'tiles')\n", "derive_seed"),
    ("from subcdm.core.seeding import derive_seed\nSEED = derive_seed(7, 'radio')\n",
     "derive_seed"),
    ("import numpy as np\nfrom subcdm.world.floor import Floor\n"
     "def f(cfg, seed):\n    return Floor(8.0, 0.2, 0.44, np.random.default_rng(seed))\n",
     "Floor"),
    ("from subcdm.core.initial import initial_opinions\nOPS = initial_opinions(7, 10)\n",
     "initial_opinions"),
])
def test_the_plan_check_sees_a_second_derivation(tmp_path, source, called):
    """Its negative control: a module that derives the floor's seed, the radio's,
    lays out a floor or draws the opinions itself is named, line and call."""
    (tmp_path / "orchestrator").mkdir()
    (tmp_path / "orchestrator" / "x.py").write_text(source)
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "run_plan.py").write_text(source)     # the plan may
    bad = plan_violations(str(tmp_path))
    assert len(bad) == 1 and bad[0].startswith(os.path.join("orchestrator", "x.py") + ":")
    assert f"calls {called}" in bad[0], bad


def test_the_processes_share_node_code_through_core():
    bad = []
    for path in all_modules():
        rel = os.path.relpath(path, ROOT)
        tree = ast.parse(open(path, encoding="utf-8").read(), path)
        for node in ast.walk(tree):
            if (isinstance(node, ast.ImportFrom) and node.module in ("subcdm.world.node", "subcdm.agent.node",
                                                                     "subcdm.world.gate_node")
                    and rel.startswith(("core", "agent", "world"))
                    and os.path.basename(rel) != "__main__.py"):     # a process's entry
                bad.append(f"{rel}:{node.lineno} imports {node.module}")
    assert not bad, "\n".join(bad)


def test_handlers_read_messages_through_receive():
    """``decode`` of a subscriber's sample is written once (core/protocol.receive);
    the other callers decode a query's reply (config, claims)."""
    decoders = set()
    for path in all_modules():
        for line, name, node in calls_in(path):
            f = node.func
            if name == "decode" and (isinstance(f, ast.Name) or (
                    isinstance(f.value, ast.Name) and f.value.id in ("P", "protocol"))):
                decoders.add(os.path.relpath(path, ROOT))
    assert decoders == {os.path.join(*p.split("/")) for p in (
        "core/protocol.py", "core/node_main.py", "agent/identity.py",
        "orchestrator/deployment/claims.py")}, decoders
