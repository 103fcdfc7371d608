"""The wire contract is true (issue 18): every field a controller broadcasts
is in core/protocol.py's shared BROADCAST_FIELDS or its own class's
BROADCAST_FIELDS (issue 29: the built-ins declare theirs as a plugin does),
with the shape it documents, and every entry there is sent; every repository
path the docs name exists."""
from __future__ import annotations

import io
import glob
import os
import re
import subprocess
import tokenize

import orjson
import pytest

from subcdm.core import protocol as P
from subcdm.core import strategies
from subcdm.orchestrator.running.inprocess import InProcessEngine

from conftest import cfg_for

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# runs that between them send every kind of broadcast: DMVD opinions, the
# leader's heartbeats and routes, an election (from the start: every robot
# stands), the distributed members and relays
RUNS = {
    "swarm": dict(strategy="swarm"),
    "leader": dict(strategy="leader"),
    "leader, elected from the start": dict(strategy="leader",
                                           leader={"election": "start"}),
    "distributed": dict(strategy="distributed"),
}


def broadcasts_of(run: dict, max_time=30.0) -> list:
    """Every broadcast payload of an in-process run, as the wire carries it
    (JSON there and back). The Python path's: the compiled tick
    (orchestrator/running/native_tick.py) holds its payloads in C and sends
    none through the gate; the robot processes run these controllers."""
    pure = os.environ.get("SUBCDM_PURE_PYTHON")
    os.environ["SUBCDM_PURE_PYTHON"] = "1"       # the engine chooses its path when built
    try:
        engine = InProcessEngine(cfg_for(max_time=max_time, **run))
    finally:
        if pure is None:
            del os.environ["SUBCDM_PURE_PYTHON"]
        else:
            os.environ["SUBCDM_PURE_PYTHON"] = pure
    assert engine.native is None
    seen = []
    send = engine.gate.send

    def recording_send(tick, poses, outboxes, *rest):
        seen.extend(orjson.loads(orjson.dumps(b)) for b in outboxes.values())
        return send(tick, poses, outboxes, *rest)
    engine.gate.send = recording_send
    engine.run()
    return seen


@pytest.fixture(scope="module")
def sent():
    return {name: broadcasts_of(run) for name, run in RUNS.items()}


def test_the_shapes_table_covers_the_fields_table():
    assert set(P.BROADCAST_SHAPES) == set(P.BROADCAST_FIELDS)


def own_keys(strategy: str) -> set:
    """The shared keys and the strategy's own (its class's BROADCAST_FIELDS)."""
    return set(P.BROADCAST_FIELDS) | set(getattr(strategies.resolve(strategy).cls,
                                                 "BROADCAST_FIELDS", None) or {})


@pytest.mark.parametrize("name", list(RUNS))
def test_every_broadcast_field_is_in_the_contract_with_its_shape(sent, name):
    assert sent[name], f"{name}: nothing broadcast"
    strategy = strategies.resolve(RUNS[name]["strategy"])
    problems = sorted({p for b in sent[name] for p in strategy.broadcast_problems(b)})
    assert not problems, f"{name}: " + "; ".join(problems[:10])
    # and only its own keys: no strategy leans on another's
    stray = {k for b in sent[name] for k in b} - own_keys(strategy.name)
    assert not stray, f"{name} sends keys it does not declare: {sorted(stray)}"


def test_every_field_of_the_contract_is_sent(sent):
    for strategy in strategies.BUILTIN:
        keys = {k for name, payloads in sent.items() if RUNS[name]["strategy"] == strategy
                for b in payloads for k in b}
        want = own_keys(strategy)
        assert keys == want, (
            f"{strategy}: documented, never sent: {sorted(want - keys)}; "
            f"sent, not documented: {sorted(keys - want)}")


def test_the_shape_check_sees_a_wrong_field():
    assert P.broadcast_problems({"o": 1, "d": 1}) == []
    assert P.broadcast_problems({"T": 3}) == ["'T' is not in BROADCAST_FIELDS"]
    # the built-ins' own keys are theirs, not core's
    assert P.broadcast_problems({"E": [1, 2]}) == ["'E' is not in BROADCAST_FIELDS"]
    leader, distributed = strategies.resolve("leader"), strategies.resolve("distributed")
    assert leader.broadcast_problems({"E": [7]}) == ["'E' = [7] is not [id, age >= 0]"]
    assert distributed.broadcast_problems({"r": [[1, 2, 0]]}) != []
    assert distributed.broadcast_problems({"r": [[1, 1, 0]], "m": 0}) == []


# -- repository paths in the docs ---------------------------------------------------
EXTENSIONS = ("py", "md", "toml", "json5", "json", "sh", "yaml", "yml", "txt", "jsonl",
              "csv", "png", "rrd", "gz")
PATH = re.compile(r"(?<![\w./$<{*-])((?:[A-Za-z_][\w-]*/)+[\w.*-]*[\w*])")


def tracked() -> list:
    out = subprocess.run(["git", "-C", ROOT, "ls-files"], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return [f for f in out.stdout.split("\n") if f and os.path.exists(os.path.join(ROOT, f))]


def ignored_dirs(files) -> set:
    """Folders the runs write into (results/, deploy/secrets/ ...): a .gitignore's
    ``name/`` lines, relative to its folder (the root's: anywhere)."""
    out = set()
    for f in files:
        if os.path.basename(f) == ".gitignore":
            base = os.path.dirname(f)
            for line in open(os.path.join(ROOT, f)):
                line = line.strip()
                if line.endswith("/") and not line.startswith("#"):
                    out.add(os.path.join(base, line.rstrip("/")) if base else line.rstrip("/"))
    return out


def prose_of(path: str):
    """(line, text) of a Python file's comments and string literals (its
    docstrings among them), or of every line of a markdown file."""
    text = open(os.path.join(ROOT, path), encoding="utf-8").read()
    if not path.endswith(".py"):
        yield from enumerate(text.split("\n"), 1)
        return
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            yield tok.start[0], tok.string
        elif tok.type == tokenize.STRING and tok.string.lstrip("rbuRBU").startswith(('"""',
                                                                                      "'''")):
            for k, line in enumerate(tok.string.split("\n")):
                yield tok.start[0] + k, line


def names_a_missing_path(token: str, where: str, tops: set, ignored: set, keys: set) -> bool:
    first = token.split("/")[0]
    if first.isupper() or "*" in token or token in keys or "<" in token:
        return False            # a placeholder (DIR/...), a glob, a Zenoh key
    if first == P.PREFIX and not token.endswith(".py"):
        return False            # a Zenoh key subcdm/<run>/... (the package subcdm/ holds .py files)
    if first not in tops and not token.rsplit(".", 1)[-1] in EXTENSIONS:
        return False            # not a repository path: a/b in prose
    for base in ("", os.path.dirname(where)):
        p = os.path.join(base, token)
        if os.path.exists(os.path.join(ROOT, p)) or os.path.exists(os.path.join(ROOT, p + ".gz")):
            return False        # (a sweep store a command writes, committed gzipped)
        module = re.sub(r"\.\w+$", "", p)      # module.attribute
        if module != p and os.path.exists(os.path.join(ROOT, module + ".py")):
            return False
        if any(p == d or p.startswith(d + "/") or f"/{d}/" in f"/{p}" for d in ignored):
            return False        # what a run writes
    return True


def stale_paths(docs) -> list:
    """``file:line: path`` of every repository path that ``docs`` name and the
    repository does not hold ("all": every tracked Python file outside tests/)."""
    files = tracked()
    tops = {f.split("/")[0] for f in files if "/" in f}
    ignored = ignored_dirs(files)
    keys = {k for k in P.KEYS if "<" not in k}
    if docs == "all":
        docs = [f for f in files if f.endswith(".py") and not f.startswith("tests/")]
    stale = []
    for f in docs:
        for line, text in prose_of(f):
            for token in PATH.findall(text):
                if names_a_missing_path(token.rstrip("."), f, tops, ignored, keys):
                    stale.append(f"{f}:{line}: {token}")
    return stale


def test_every_repository_path_named_in_a_docstring_or_comment_exists():
    stale = stale_paths("all")
    assert not stale, "paths that are not in the repository:\n" + "\n".join(stale)


def test_every_repository_path_named_in_deploy_readme_exists():
    stale = stale_paths(["deploy/README.md"])
    assert not stale, "paths that are not in the repository:\n" + "\n".join(stale)


def test_every_repository_path_named_in_readme_and_docs_exists():
    docs = ["README.md"] + sorted(os.path.relpath(p, ROOT) for p in
                                  glob.glob(os.path.join(ROOT, "docs", "*.md")))
    stale = stale_paths(docs)
    assert not stale, "paths that are not in the repository:\n" + "\n".join(stale)


def test_the_path_check_sees_a_stale_path():
    assert names_a_missing_path("agent/zenoh_session.py", "x.py", {"agent"}, set(), set())
    assert names_a_missing_path("shared/design/notes.md", "x.py", {"agent"}, set(), set())
    assert not names_a_missing_path("core/zenoh_session.py", "x.py", {"core"}, set(), set())
    assert not names_a_missing_path("world/rangegate.RangeGate", "x.py", {"world"}, set(), set())
    assert not names_a_missing_path("world/frame", "x.py", {"world"}, set(), {"world/frame"})
    assert not names_a_missing_path("results/run.json", "x.py", set(), {"results"}, set())
