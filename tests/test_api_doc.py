"""docs/api.md's plugin reference cannot rot (issue 28): its skeleton is
extracted from the page and run in the in-process engine (and its own broadcast
key and parameters go through the real config check), every name
``subcdm.strategy`` exports is documented there, and each signature the page
gives is the code's."""
from __future__ import annotations

import dataclasses
import inspect
import os
import re
import sys

import pytest

import subcdm
import subcdm.strategy as plugin_api
from subcdm.core.config import ConfigError

DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "api.md")


def reference() -> str:
    text = open(DOC, encoding="utf-8").read()
    start = text.index("## Plugin reference: `subcdm.strategy`")
    return text[start:text.index("\n## ", start + 1)]


def skeleton() -> str:
    ref = reference()
    after = ref[ref.index("### A skeleton"):]
    return re.search(r"```python\n(.*?)```", after, re.S).group(1)


@pytest.fixture
def skeleton_module(tmp_path):
    name = "recruit_doc_skeleton"
    (tmp_path / f"{name}.py").write_text(skeleton())
    sys.path.insert(0, str(tmp_path))
    try:
        yield name
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop(name, None)


def test_the_skeleton_runs_in_the_in_process_engine(skeleton_module):
    code = skeleton()
    assert len(code.splitlines()) <= 40, "the skeleton should stay short"
    assert "random-subset" not in code and "RandomSubset" not in code   # not the example
    strategy = f"{skeleton_module}:Recruit"
    r = subcdm.simulate(strategy=strategy, black=0.44, seed=3, robots=30, max_time=60,
                        strategy_params={"p_join": 0.1})
    assert r.status == "complete", r.raw.get("error")
    assert r.sim_time_s == pytest.approx(60.0, abs=0.2)
    # what it says it does: 5 founders, and the subset grows by invitation
    assert r.dm_robots_per_s[0] == 5
    assert r.dm_robots_per_s[-1] > 5
    # its class attributes are what the engines read: its own key, its own parameters
    resolved = plugin_api.resolve(strategy)
    assert "inv" in resolved.shapes and resolved.params.__name__ == "RecruitParams"
    assert resolved.broadcast_problems({"o": 1, "d": 1, "inv": 2})       # the check can fail
    with pytest.raises(ConfigError, match="p_jon"):
        subcdm.simulate(strategy=strategy, robots=30, max_time=5, strategy_params={"p_jon": 0.1})


def missing_names(ref: str) -> list:
    return [n for n in plugin_api.__all__ if f"`{n}`" not in ref]


def _names(params: str) -> list:
    return [p.split("=")[0].strip() for p in params.split(",") if p.strip()]


def signature_problems(ref: str):
    """(how many signatures the reference's tables give, those that are not the code's)."""
    ref = ref[:ref.index("### A skeleton")]
    checked, problems = 0, []
    # a row `Name` or `Name.attr`, then `Name(args)` / `.attr(args)` (callables)
    # or `(fields)` (named tuples and dataclasses)
    for name, attr, rest in re.findall(r"^\| `(\w+)(?:\.(\w+))?` \|(.*)$", ref, re.M):
        obj = getattr(plugin_api, name, None)
        if obj is None:
            continue
        if attr:
            obj = getattr(obj, attr)
        sig = re.match(r"\s*`(?:\w+|\.\w+)\(([^)]*)\)", rest)
        fields = re.match(r"\s*`\(([^)]*)\)`", rest)
        if sig and callable(obj):
            got = [p for p in inspect.signature(obj).parameters if p != "self"]
        elif fields and inspect.isclass(obj):
            got = (list(obj._fields) if hasattr(obj, "_fields")
                   else [f.name for f in dataclasses.fields(obj)])
        else:
            continue
        want = _names((sig or fields).group(1))
        checked += 1
        if want != got:
            problems.append(f"{name}{'.' + attr if attr else ''}: doc {want}, code {got}")
    return checked, problems


def test_every_exported_name_is_in_the_reference():
    assert missing_names(reference()) == []
    # the check can fail: a reference without Dmvd's row
    assert "Dmvd" in missing_names(reference().replace("`Dmvd`", "Dmvd"))


def test_the_signatures_in_the_reference_are_the_codes():
    checked, problems = signature_problems(reference())
    assert problems == []
    assert checked >= 15, f"only {checked} signatures found in the reference"
    # the check can fail: a wrong constructor and wrong named-tuple fields
    wrong = (reference().replace("`Dmvd(p, rng, tick_rate, opinion)`", "`Dmvd(p, rng, opinion)`")
             .replace("`(opinion, role, s, alpha, final=None)`", "`(opinion, role, s, alpha)`"))
    assert len(signature_problems(wrong)[1]) == 2
