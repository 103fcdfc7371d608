"""core/ names no strategy (issue 29, "built-ins are plugins"): every
strategy, built-in or plugin, reaches the config, the wire check, the run
plan and the engines only through its class's hooks (core/strategies.py), so
nothing in core/ may name one. Read with ``ast``, for every built-in (this
distribution's entry points, so a new built-in is covered too):

  - a string constant equal to its name, its config section, or naming its
    module (``subcdm.agent.controllers.<x>``);
  - an attribute or a name equal to its config section (``cfg.controller.leader``)
    or to its class's or its Params' name (``LeaderParams``).

Two uses of the word are not a strategy and stay: a seeded stream's name
(``stream(seed, "leader")``: renaming it would change every trace) and the
role names (``ROLE_NAMES``: the roles any strategy reports, ROLE_LEADER among
them). Config keys that hold the word (``leader_id``, ``faults.leader_down_at_s``,
``decision.steady = "leader-final"``) are contracts and are not names of a
strategy either.
"""
from __future__ import annotations

import ast
import os

from subcdm.core import strategies

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def strategy_words() -> tuple:
    """(strings, attribute names, class names, modules) that name a built-in
    strategy. A plain variable called ``leader`` (a robot id) is not one."""
    strings, attrs, classes = set(), set(), set()
    for name, cls in strategies.builtin_classes().items():
        strings.add(name)
        section = getattr(cls, "CONFIG_SECTION", None)
        if section:
            strings.add(section)
            attrs.add(section)
        classes.add(cls.__name__)
        if getattr(cls, "Params", None) is not None:
            classes.add(cls.Params.__name__)
    modules = {ref.partition(":")[0] for ref in strategies.BUILTIN_REFS.values()}
    return strings, attrs | classes, classes, modules


def _exempt_constants(tree) -> set:
    """ids of the string constants that are not a strategy's name: the name
    argument of stream(...) and the items of ROLE_NAMES."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            fname = f.id if isinstance(f, ast.Name) else getattr(f, "attr", None)
            if fname == "stream" and len(node.args) >= 2:
                out.add(id(node.args[1]))
        elif isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "ROLE_NAMES" for t in node.targets):
            out.update(id(c) for c in ast.walk(node.value))
    return out


def strategy_names_in(path: str) -> list:
    """(line, what) of every place the file names a built-in strategy."""
    strings, attrs, classes, modules = strategy_words()
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    exempt = _exempt_constants(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) in exempt:
                continue
            if node.value in strings:
                found.append((node.lineno, f"the string {node.value!r}"))
            elif any(m in node.value for m in modules):
                found.append((node.lineno, f"a built-in's module in {node.value[:60]!r}"))
        elif isinstance(node, ast.Attribute) and node.attr in attrs:
            found.append((node.lineno, f"the attribute .{node.attr}"))
        elif isinstance(node, ast.Name) and node.id in classes:
            found.append((node.lineno, f"the name {node.id}"))
        elif isinstance(node, (ast.ImportFrom, ast.Import)):
            for alias in node.names:
                mod = getattr(node, "module", None) or ""
                if alias.name in classes or any(m in (mod, alias.name) for m in modules):
                    found.append((node.lineno, f"an import of {mod or alias.name}"))
    return found


def core_files():
    for dirpath, _, files in os.walk(os.path.join(ROOT, "core")):
        for f in sorted(files):
            if f.endswith(".py"):
                yield os.path.join(dirpath, f)


def test_core_names_no_strategy():
    assert len(strategies.BUILTIN) == 3      # the words are known, not an empty set
    bad = [f"{os.path.relpath(p, ROOT)}:{line}: {what}"
           for p in core_files() for line, what in strategy_names_in(p)]
    assert not bad, "core/ names a strategy (use the strategy's hooks):\n" + "\n".join(bad)


def test_the_check_sees_a_named_strategy(tmp_path):
    """Negative control: the switches this issue removed are each found."""
    src = tmp_path / "core_like.py"
    src.write_text(
        "from subcdm.agent.controllers.leader import LeaderParams\n"
        "from subcdm.core.seeding import stream\n"
        "def leader_of(cfg):\n"
        "    if cfg.strategy != 'leader' or cfg.controller.leader.election == 'start':\n"
        "        return None\n"
        "    return stream(cfg.seed, 'leader').randrange(cfg.robots)\n"
        "PRIMARY = {'swarm': 'subset', 'distributed': 'subset'}\n"
        "BUILTIN_REFS = {'x': 'subcdm.agent.controllers.swarm:SwarmController'}\n"
        "ROLE_NAMES = ('idle', 'leader')\n"
        "p = LeaderParams()\n")
    found = strategy_names_in(str(src))
    lines = sorted({line for line, _ in found})
    assert lines == [1, 4, 7, 8, 10], found
    whats = " ".join(w for _, w in found)
    for w in ("'leader'", ".leader", "'swarm'", "'distributed'", "a built-in's module",
              "the name LeaderParams", "an import of subcdm.agent.controllers.leader"):
        assert w in whats, (w, found)
    # the exempt uses (line 6: a stream's name, line 9: role names) are not found
    assert 6 not in lines and 9 not in lines
