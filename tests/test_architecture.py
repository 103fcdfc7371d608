"""The packages' import direction (docs/architecture.md, "Packages and
their imports", whose table this file's ``ALLOWED`` is): every import in the
source, at module level or inside a function, read with ``ast``, and every
module loaded by name (``importlib.import_module`` strings, ``python -m``
module strings, strategy references and pyproject.toml's entry points).

    core/          imports nothing of the project (stdlib, zenoh)
    agent/         core only: the robot, as it would run on a robot
    world/         core only: the arena, physics, sensors, radio
    orchestrator/  the experimenter, in departments that are peers with one
                   job each (running, observing, experiments, reports,
                   deployment, cli), each importing only those below it
    subcdm/        the public API on top (nothing of the project imports it)

No module is in an import cycle, and the controllers import no zenoh, pymunk,
rerun or numpy. A run is built in one place (core/run_plan.py: opinions,
leader, fault schedule, radio stream, the floor's tiles), the processes share
their node code through core/ (not each other's files), and a handler reads a
message through core/protocol.receive.
"""
from __future__ import annotations

import ast
import os
import re
import tomllib

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPOSITORY = ROOT              # ROOT itself is a tmp tree in the negative controls
PACKAGES = ("core", "agent", "world", "orchestrator", "subcdm")
DEPARTMENTS = ("running", "observing", "experiments", "reports", "deployment", "cli")
LOWER = {"core", "agent", "world"}
# unit -> the units it may import. A unit is a package folder, or one of the
# orchestrator's departments (orchestrator/<department>/); "orchestrator" is
# that package's own modules (entry.py, __main__.py). docs/architecture.md
# shows this table (test_the_docs_show_the_allowed_imports).
ALLOWED = {
    "core": set(),
    "agent": {"core"},
    "world": {"core"},
    "orchestrator/observing": LOWER,
    "orchestrator/deployment": LOWER,
    "orchestrator/running": LOWER | {"orchestrator/observing", "orchestrator/deployment"},
    "orchestrator/experiments": LOWER | {"orchestrator/running", "orchestrator/observing"},
    "orchestrator/reports": LOWER | {"orchestrator/experiments", "orchestrator/observing"},
    "orchestrator/cli": LOWER | {f"orchestrator/{d}" for d in DEPARTMENTS if d != "cli"},
    "orchestrator": LOWER | {"orchestrator/cli"},
    # the library: everything but the CLI (flags stay in cli/)
    "subcdm": LOWER | {"orchestrator"} | {f"orchestrator/{d}" for d in DEPARTMENTS if d != "cli"},
}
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


def unit_of(module: str):
    """The unit (ALLOWED's key) an absolute module name belongs to:
    'subcdm.orchestrator.running.emulator' -> 'orchestrator/running',
    'subcdm.orchestrator.entry' -> 'orchestrator', 'subcdm.api' -> 'subcdm';
    a bare old name -> 'bare <name>' (a violation); a third party's: None."""
    parts = module.split(".")
    if parts[0] in OLD_NAMES:
        return f"bare {parts[0]}"
    if parts[0] != "subcdm":
        return None
    if len(parts) == 1 or parts[1] not in OLD_NAMES:
        return "subcdm"
    if parts[1] == "orchestrator" and len(parts) > 2 and parts[2] in DEPARTMENTS:
        return f"orchestrator/{parts[2]}"
    return parts[1]


def unit_of_path(rel: str) -> str:
    """The unit of a source file, by its path in the repository."""
    parts = rel.replace(os.sep, "/").split("/")
    if parts[0] == "orchestrator" and len(parts) > 2 and parts[1] in DEPARTMENTS:
        return f"orchestrator/{parts[1]}"
    return parts[0]


def module_of_path(rel: str) -> str:
    """The absolute module name of a source file: core/x.py -> subcdm.core.x
    (pyproject's package-dir), subcdm/api.py -> subcdm.api."""
    parts = rel.replace(os.sep, "/")[:-3].split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts if parts[0] == "subcdm" else ["subcdm"] + parts)


def against_direction(rel: str, target: str) -> bool:
    """Importing ``target`` (a unit, or None for a third party) from file ``rel``."""
    if target is None:
        return False
    if target.startswith("bare "):
        return True
    unit = unit_of_path(rel)
    return target != unit and target not in ALLOWED[unit]


def imported_modules(path: str) -> list:
    """(line, absolute module name) of every import in the file, relative ones
    resolved; ``from m import n`` as m.n (n may be a module or a name in m)."""
    rel = os.path.relpath(path, ROOT)
    here = module_of_path(rel).split(".")
    if not rel.endswith("__init__.py"):
        here = here[:-1]                      # the file's package
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = here[:len(here) - node.level + 1]
                base = ".".join(pkg + ([base] if base else []))
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names if a.name != "*"]
    return out


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_follow_the_direction(package):
    """ALLOWED, unit by unit: the orchestrator's departments too."""
    bad = {}
    for path in modules_of(package):
        rel = os.path.relpath(path, ROOT)
        for line, name in imported_modules(path):
            target = unit_of(name)
            if against_direction(rel, target):
                bad.setdefault(f"{rel}:{line} imports {target}", name)   # the module, not its names
    assert not bad, "imports against the direction:\n" + "\n".join(
        f"{where} ({name})" for where, name in sorted(bad.items()))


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


def test_the_check_sees_a_department_importing_against_the_direction(tmp_path, monkeypatch):
    """The departments' table is enforced: deployment importing an engine
    (the arrow back up that orchestrator/deployment/external.py was) fails."""
    (tmp_path / "orchestrator" / "deployment").mkdir(parents=True)
    (tmp_path / "orchestrator" / "deployment" / "x.py").write_text(
        "from subcdm.orchestrator.running.emulator import Emulator\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match="orchestrator/deployment/x.py:1 imports "
                                             "orchestrator/running"):
        test_imports_follow_the_direction("orchestrator")


# -- no module in an import cycle -------------------------------------------------

def source_files():
    for package in PACKAGES:
        for path in modules_of(package):
            yield os.path.relpath(path, ROOT)


def module_graph() -> dict:
    """module -> {(module it imports or loads by name, where)}: every project
    module of the source, imports at module level or inside a function."""
    files = {module_of_path(rel): rel for rel in source_files()}
    graph = {m: set() for m in files}
    for m, rel in files.items():
        path = os.path.join(ROOT, rel)
        named = [(line, name) for line, name in imported_modules(path)]
        named += [(line, name.partition(":")[0]) for line, name, _ in loaded_by_name(path)]
        for line, name in named:
            # the module itself (from m import name-in-m: its longest known prefix)
            while name and name not in files:
                name = name.rpartition(".")[0]
            if name and name != m:
                graph[m].add((name, f"{rel}:{line}"))
    return graph


def cycles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan's
    algorithm, iterative), each sorted."""
    index, low, on, stack, out = {}, {}, set(), [], []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(t for t, _ in graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            node, it = work[-1]
            nxt = next(it, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on.add(nxt)
                    work.append((nxt, iter(sorted(t for t, _ in graph[nxt]))))
                elif nxt in on:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_no_module_is_in_an_import_cycle():
    """A circle (as sweep_runner <-> sweep_cluster was) means neither side has
    one job: each cycle is named with the imports that make it."""
    graph = module_graph()
    found = cycles(graph)
    text = []
    for comp in found:
        members = set(comp)
        edges = sorted(f"{where} -> {t}" for m in comp for t, where in graph[m] if t in members)
        text.append(" <-> ".join(comp) + ":\n  " + "\n  ".join(edges))
    assert not found, "import cycles:\n" + "\n".join(text)


def test_the_cycle_check_sees_a_circle(tmp_path, monkeypatch):
    """Two modules importing each other, one of them only inside a function."""
    d = tmp_path / "orchestrator" / "experiments"
    d.mkdir(parents=True)
    (d / "a.py").write_text("from subcdm.orchestrator.experiments.b import g\n")
    (d / "b.py").write_text("def g():\n    from subcdm.orchestrator.experiments import a\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match=r"subcdm.orchestrator.experiments.a <-> "
                                             r"subcdm.orchestrator.experiments.b"):
        test_no_module_is_in_an_import_cycle()


# -- modules loaded by name -------------------------------------------------------

LOADERS = {"import_module", "__import__", "find_spec"}   # f(<module name>, ...)
PROJECT_MODULE = re.compile(r"subcdm\.(core|agent|world|orchestrator)(\.\w+)*")
STRATEGY_REF = re.compile(r"subcdm(\.\w+)+:\w+(\.\w+)*")
# entry-point group -> the unit whose processes load it (its targets may import
# what that unit may). core/strategies.py reads "subcdm.strategies" in every
# robot process, so a strategy may be built of agent and core only.
ENTRY_POINT_GROUPS = {"subcdm.strategies": "agent"}


def loaded_by_name(path: str) -> list:
    """(line, name, how) of every project module a file names to be loaded:
    how is "import" (import_module / __import__ / find_spec of a string),
    "-m" (a ``python -m`` module: "-m" then the name in a list, or a
    ProcessGroup ``spawn(name, module, ...)``), "ref" (a strategy reference
    ``module:Class``, what the registry imports) or "name" (any other string
    that is a project module's dotted name, e.g. a list of packages).
    Docstrings are prose, not loads."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    docs = {id(n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
    how = {}

    def text(node):
        return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None

    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and node.args:
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if name in LOADERS and text(node.args[0]):
                how[id(node.args[0])] = "import"
            elif name == "spawn" and len(node.args) > 1 and text(node.args[1]):
                how[id(node.args[1])] = "-m"
        elif isinstance(node, (ast.List, ast.Tuple)):
            for a, b in zip(node.elts, node.elts[1:]):
                if text(a) == "-m" and text(b):
                    how[id(b)] = "-m"
    out = []
    for node in ast.walk(tree):
        value = text(node)
        if value is None or id(node) in docs:
            continue
        kind = how.get(id(node))
        if kind is None:
            kind = ("ref" if STRATEGY_REF.fullmatch(value) else
                    "name" if PROJECT_MODULE.fullmatch(value) else None)
        if kind is not None and (kind == "ref" or value == "subcdm" or value.startswith("subcdm.")):
            out.append((node.lineno, value, kind))
    return sorted(out)


def module_file(name: str):
    """The source file of a project module under ROOT (pyproject's
    package-dir: subcdm.core -> core/, subcdm.api -> subcdm/api.py), or None."""
    parts = name.split(".")
    if parts[0] != "subcdm":
        return None
    if len(parts) > 1 and parts[1] in OLD_NAMES:
        parts = parts[1:]
    base = os.path.join(ROOT, *parts)
    for candidate in (base + ".py", os.path.join(base, "__init__.py")):
        if os.path.isfile(candidate):
            return candidate
    return None


def defines(path: str, attr: str) -> bool:
    """Whether a module's top level binds ``attr`` (a class, function, assignment or import)."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == attr:
            return True
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == attr for t in targets):
                return True
        if isinstance(node, (ast.Import, ast.ImportFrom)) and any(
                (a.asname or a.name.split(".")[0]) == attr for a in node.names):
            return True
    return False


def resolve_problem(name: str, how: str):
    """Why a by-name load would fail (None: it resolves in the source tree)."""
    module, _, attr = name.partition(":")
    path = module_file(module)
    if path is None:
        return f"no module {module}"
    if how == "-m" and path.endswith("__init__.py") and not os.path.isfile(
            os.path.join(os.path.dirname(path), "__main__.py")):
        return f"python -m {module}: a package without __main__.py"
    if attr and not defines(path, attr.split(".")[0]):
        return f"{module} has no {attr}"
    return None


def ref_problem(name: str, group: str):
    """A strategy reference or entry point of ``group``: its target must
    resolve, and be a module its loading unit may import."""
    why = resolve_problem(name, "ref")
    if why:
        return why
    loader = ENTRY_POINT_GROUPS.get(group)
    if loader is None:
        return f"entry-point group {group!r} has no loading unit in ENTRY_POINT_GROUPS"
    target = unit_of(name.partition(":")[0])
    if target != loader and target not in ALLOWED[loader]:
        return f"loaded by {loader} processes, it is {target}'s (allowed: {sorted(ALLOWED[loader])})"
    return None


def test_modules_loaded_by_name_resolve_and_follow_the_direction():
    """A module named in a string is imported all the same: it must exist
    (a -m package must have __main__.py) and obey ALLOWED as an import
    would. Naming a package that holds the file itself loads nothing new (the
    code fingerprint's package list). A strategy reference (module:Class) is
    imported by the registry in each robot process: agent's direction."""
    bad, seen = [], 0
    for rel in source_files():
        mine = module_of_path(rel)
        for line, name, how in loaded_by_name(os.path.join(ROOT, rel)):
            seen += 1
            where = f"{rel}:{line} loads {name!r} by name ({how})"
            if how == "ref":
                why = ref_problem(name, "subcdm.strategies")
            else:
                why = resolve_problem(name, how)
                enclosing = (mine + ".").startswith(name + ".")
                if why is None and not enclosing and against_direction(rel, unit_of(name)):
                    why = f"against the direction ({unit_of_path(rel)} -> {unit_of(name)})"
            if why:
                bad.append(f"{where}: {why}")
    assert not bad, "\n".join(bad)
    assert seen, "no by-name load found: the scan is broken"
    if ROOT == REPOSITORY:      # and the installed package agrees with the source tree
        import importlib.util
        missing = [name for rel in source_files()
                   for _, name, how in loaded_by_name(os.path.join(ROOT, rel))
                   if importlib.util.find_spec(name.partition(":")[0]) is None]
        assert not missing, f"not importable here: {missing}"


def test_the_by_name_check_sees_violations(tmp_path, monkeypatch):
    """Its controls: core loading the CLI by import_module, an engine running
    a module that is not there, a package without __main__.py, a strategy
    reference into the orchestrator, a strategy class a module lacks."""
    for rel in ("core/__init__.py", "orchestrator/__init__.py", "orchestrator/cli/__init__.py",
                "orchestrator/cli/main.py", "orchestrator/running/__init__.py", "world/__init__.py",
                "agent/__init__.py", "agent/c.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("class C:\n    pass\n" if rel.endswith(("c.py", "main.py")) else "")
    (tmp_path / "core" / "x.py").write_text(
        "import importlib\n"
        "def f():\n"
        "    return importlib.import_module('subcdm.orchestrator.cli.main')\n"
        "REFS = {'a': 'subcdm.orchestrator.cli.main:C', 'b': 'subcdm.agent.c:D',\n"
        "        'c': 'subcdm.agent.c:C'}\n")
    (tmp_path / "orchestrator" / "running" / "e.py").write_text(
        "import sys\n"
        "ARGV = [sys.executable, '-m', 'subcdm.world.nodee']\n"
        "def spawn(procs):\n"
        "    procs.spawn('world', 'subcdm.world', [])\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError) as err:
        test_modules_loaded_by_name_resolve_and_follow_the_direction()
    text = str(err.value)
    assert "core/x.py:3 loads 'subcdm.orchestrator.cli.main' by name (import): against the " \
           "direction (core -> orchestrator/cli)" in text, text
    assert "'subcdm.orchestrator.cli.main:C' by name (ref): loaded by agent processes" in text, text
    assert "'subcdm.agent.c:D' by name (ref): subcdm.agent.c has no D" in text, text
    assert "'subcdm.agent.c:C'" not in text, text
    assert "orchestrator/running/e.py:2 loads 'subcdm.world.nodee' by name (-m): no module " \
           "subcdm.world.nodee" in text, text
    assert "orchestrator/running/e.py:4 loads 'subcdm.world' by name (-m): python -m " \
           "subcdm.world: a package without __main__.py" in text, text


def entry_points(pyproject: str) -> list:
    """(group, name, target) of pyproject.toml's console scripts and entry points."""
    with open(pyproject, "rb") as fh:
        project = tomllib.load(fh)["project"]
    out = [("console_scripts", n, t) for n, t in project.get("scripts", {}).items()]
    out += [("gui_scripts", n, t) for n, t in project.get("gui-scripts", {}).items()]
    for group, eps in project.get("entry-points", {}).items():
        out += [(group, n, t) for n, t in eps.items()]
    return out


def test_the_entry_points_resolve_and_follow_the_direction():
    """pyproject.toml's scripts (called from outside: any unit, but they must
    be there) and entry points (loaded by the unit ENTRY_POINT_GROUPS names)."""
    eps = entry_points(os.path.join(ROOT, "pyproject.toml"))
    bad = []
    for group, name, target in eps:
        target = target.replace(" ", "")
        if group in ("console_scripts", "gui_scripts"):
            why = resolve_problem(target, "ref")
        else:
            why = ref_problem(target, group)
        if why:
            bad.append(f"pyproject.toml: [{group}] {name} = {target!r}: {why}")
    assert not bad, "\n".join(bad)
    assert any(g == "console_scripts" for g, _, _ in eps), "no console script read"


def test_the_entry_point_check_sees_violations(tmp_path, monkeypatch):
    """Its controls: a strategy entry point into the orchestrator, one to a
    module that is not there, a script to a missing function, an unknown group."""
    for rel in ("orchestrator/__init__.py", "orchestrator/entry.py",
                "orchestrator/observing/__init__.py", "orchestrator/observing/w.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("class W:\n    pass\n" if rel.endswith("w.py") else "")
    (tmp_path / "pyproject.toml").write_text(
        '[project]\nname = "x"\n[project.scripts]\nsubcdm = "subcdm.orchestrator.entry:main"\n'
        '[project.entry-points."subcdm.strategies"]\n'
        'drawn = "subcdm.orchestrator.observing.w:W"\nmissing = "subcdm.agent.nothere:X"\n'
        '[project.entry-points."subcdm.other"]\nz = "subcdm.orchestrator.observing.w:W"\n')
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError) as err:
        test_the_entry_points_resolve_and_follow_the_direction()
    text = str(err.value)
    assert "[console_scripts] subcdm = 'subcdm.orchestrator.entry:main': " \
           "subcdm.orchestrator.entry has no main" in text, text
    assert "[subcdm.strategies] drawn = 'subcdm.orchestrator.observing.w:W': loaded by agent " \
           "processes, it is orchestrator/observing's" in text, text
    assert "[subcdm.strategies] missing = 'subcdm.agent.nothere:X': no module " \
           "subcdm.agent.nothere" in text, text
    assert "[subcdm.other] z = 'subcdm.orchestrator.observing.w:W': entry-point group " \
           "'subcdm.other' has no loading unit" in text, text


# -- docs/architecture.md shows this -----------------------------------------------

DOC = os.path.join("docs", "architecture.md")
TABLE_BEGIN = "<!-- allowed imports: generated from tests/test_architecture.py ALLOWED -->"
TABLE_END = "<!-- end of the allowed imports -->"


def unit_label(unit: str) -> str:
    return "`orchestrator/` (entry.py, \\_\\_main\\_\\_.py)" if unit == "orchestrator" else f"`{unit}/`"


def allowed_imports_markdown() -> str:
    """The docs' table of ALLOWED (python tests/test_architecture.py prints it)."""
    rows = ["| package | may import (besides itself) |", "|---|---|"]
    for unit, allowed in ALLOWED.items():
        named = ", ".join(f"`{u}/`" if u != "orchestrator" else "`orchestrator/` (its own modules)"
                          for u in ALLOWED if u in allowed) or "nothing of the project"
        rows.append(f"| {unit_label(unit)} | {named} |")
    return "\n".join([TABLE_BEGIN] + rows + [TABLE_END])


def doc_text() -> str:
    return open(os.path.join(ROOT, DOC), encoding="utf-8").read()


def test_the_docs_show_the_allowed_imports():
    text = doc_text()
    assert TABLE_BEGIN in text and TABLE_END in text, f"{DOC}: no allowed-imports table"
    shown = text[text.index(TABLE_BEGIN):text.index(TABLE_END) + len(TABLE_END)]
    assert shown == allowed_imports_markdown(), (
        f"{DOC}'s allowed-imports table is not ALLOWED's; replace it with the output of "
        f"`python tests/test_architecture.py`:\n{allowed_imports_markdown()}")


LAYOUT_UNIT = re.compile(r"^(\w+/(?:\w+/)?)\s")     # a line of the picture that starts a unit


def layout_of_docs() -> dict:
    """unit -> the module file names docs/architecture.md's package picture
    (its first code block) gives it."""
    text = doc_text()
    block = text.split("```")[1]
    out, unit = {}, None
    for line in block.splitlines():
        m = LAYOUT_UNIT.match(line)
        if m:
            unit = m.group(1).rstrip("/")
            out.setdefault(unit, set())
        if unit is not None:
            out[unit] |= set(re.findall(r"\b(\w+\.py)\b", line)) - {"__init__.py"}
    return out


def layout_of_code() -> dict:
    """unit -> the base names of its module files (not __init__.py)."""
    out = {}
    for rel in source_files():
        names = out.setdefault(unit_of_path(rel), set())
        if os.path.basename(rel) != "__init__.py":
            names.add(os.path.basename(rel))
    return out


def test_the_docs_picture_every_package_and_module():
    """The picture names every unit of ALLOWED and every module file of each,
    and no file that is not there."""
    docs, code = layout_of_docs(), layout_of_code()
    bad = [f"{DOC}: no section for {u}/" for u in code if u not in docs]
    bad += [f"{DOC}: a section for {u}/, which is no package" for u in docs if u not in code]
    for u in sorted(set(docs) & set(code)):
        bad += [f"{DOC}: {u}/ does not name {f}" for f in sorted(code[u] - docs[u])]
        bad += [f"{DOC}: {u}/ names {f}, which is not there" for f in sorted(docs[u] - code[u])]
    assert not bad, "\n".join(bad)


def test_the_docs_checks_see_a_stale_doc(tmp_path, monkeypatch):
    """Their controls: a table that allows what ALLOWED does not, a picture
    missing a module and naming one that is gone."""
    (tmp_path / "docs").mkdir()
    for rel in ("core/__init__.py", "core/protocol.py", "core/new_part.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    table = allowed_imports_markdown().replace("| `core/` | nothing of the project |",
                                               "| `core/` | `agent/` |")
    (tmp_path / DOC).write_text("# A\n\n```\ncore/   protocol.py (the wire), gone.py\n```\n\n"
                                + table + "\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", str(tmp_path))
    with pytest.raises(AssertionError, match="allowed-imports table is not ALLOWED's"):
        test_the_docs_show_the_allowed_imports()
    with pytest.raises(AssertionError) as err:
        test_the_docs_picture_every_package_and_module()
    text = str(err.value)
    assert "core/ does not name new_part.py" in text and "core/ names gone.py" in text, text
    assert "no section for agent/" not in text       # only the units that are there


if __name__ == "__main__":
    print(allowed_imports_markdown())
