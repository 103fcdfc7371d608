"""Reference traces: fixed runs whose trace hashes must not change.

A speed-up or a restructuring must leave every trace bit-identical; these
hashes were computed with the code of commit e1a9144 (before the speed and
restructuring work of issues 10 and 12). A change of behaviour that is meant
(a model fix) updates them in the same commit and says why in its message.
Changed on purpose since (issue 9), each with the commit that changed the model:
- distributed/*: alpha_i moves once per observed dissemination bout.
- */faulty-robots: the scenario is intermittent (every robot, ~10 % of the time down).
- leader/comm-reduced: the election after Vasudevan et al. (heartbeats, not routes, decide).
- */faulty-robots (issue 17): a robot back from a spell down counts the spell in the ages
  it holds (heartbeat, route, candidate; relayed entries).
- distributed/* (issue 17): the default reading of alpha is the authors' code's (per tick,
  s_i rises after 50 s below the threshold); the per-observation reading with no hold
  (distributed.alpha_update = "per-observation", alpha_hold_s = 0) gives the former hashes.
Each case: 30 robots in a 4.4 m arena (the paper's density is 100 in 8 m;
this is denser, so more contacts and messages), seed 3, black 0.44, 120 s
(the full 120 s: no detector ends a case).
"""
from __future__ import annotations

import pytest

from subcdm.core.config import build
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.orchestrator.experiments.scenarios import apply_scenario

REFERENCE = {
    "swarm/baseline": (1200, "0c5d324046e2fa8f8afc9ddd7960afe1496a3f9d3f50c3de59bd8798ac3b526b"),
    "swarm/faulty-robots": (1200, "dfc8e4c8964920a8ae72df850abe4bcdab95cbadb4c4bd2021868dac0827bb2b"),
    "swarm/crash": (1200, "422659703d5be3f7289dc014a3201f2ba854d4eaa011e9f8ca1c5c1013d21675"),
    "swarm/noise-10": (1200, "583a313a8ef134fd524770d927df768166a6d89fd8670a30744ee279d6c6e4b1"),
    "swarm/comm-reduced": (1200, "d0f373447155573f14bddab6bbbc6572765766c4d367d12801dd715747d0a7e1"),
    "leader/baseline": (1200, "68802b4a3e3a9cd1eeefb31830d776244b477c91a88ea04f660500008b2bc808"),
    "leader/faulty-robots": (1200, "c066a50e8b2c869e09f0f3f82214e8efdd1e8a287c249e4048bf06b20a9dfe6a"),
    "leader/crash": (1200, "c8e5c3470c08b3b148178454688ea6c9f08ee3fdafb6c834929edab573488b7d"),
    "leader/noise-10": (1200, "4a6fdc0cdd1740afad72b2dbd5cd581653accccf3248a0726508fc9dc2bd268a"),
    "leader/comm-reduced": (1200, "da48a81487617221741890c0623b6e33a290dd2f9ddcf7d81411aca76cc9d480"),
    "distributed/baseline": (1200, "484f397c551210752b9e3e212dfc2fde97a843bcdd1b0e2d0b4d725b48d2e480"),
    "distributed/faulty-robots": (1200, "93dcdeded40f6cbf6a300e685f335aa2d64dcb6852504f4a08a56df97c77cdab"),
    "distributed/crash": (1200, "f461d7ba1d7fbc48a74b37fdfe50e34b69b4ce6630249501a4034ea9f24e1fa7"),
    "distributed/noise-10": (1200, "8d22cbc0306dba790d3dc41a4824740b1441e0f800a23d54dcd3dbfdcf0d8a54"),
    "distributed/comm-reduced": (1200, "2860c9b2721788285512ef3e890a5adeb0b682a8bed87aa013796bbbe94c3349"),
    "leader/leader-loss": (1200, "4daba707c49bc796c73807f8eede1624523f50da23724994f06821ef216087fb"),
}


def reference_config(case: str):
    strategy, scenario = case.split("/")
    # hold_s: every case runs its 120 s whatever is decided (in this dense
    # arena the subset rule can fire at 30 s on a leader's first few members);
    # what a detector decides never changes the trace
    cfg = build({"strategy": strategy, "robots": 30, "seed": 3, "black": 0.44,
                 "max_time": 120.0, "arena": {"size": 4.4}, "decision": {"hold_s": 1000.0}})
    return apply_scenario(cfg, scenario) if scenario != "baseline" else cfg


# the fast tier: every strategy's baseline and every scenario once; the full suite: all 16
FAST = {"swarm/baseline", "leader/baseline", "distributed/baseline", "swarm/noise-10",
        "leader/comm-reduced", "distributed/faulty-robots", "leader/crash", "leader/leader-loss"}


# Each case on both paths (issue 27): the compiled tick where it is built and
# runs the strategy (world/csrc/, orchestrator/running/native_tick.py), and
# the pure-Python fallback (SUBCDM_PURE_PYTHON=1), which the fast tier leaves
# to the full suite.
@pytest.mark.parametrize("path", ["compiled", pytest.param("python", marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", [c if c in FAST else pytest.param(c, marks=pytest.mark.slow)
                                  for c in sorted(REFERENCE)])
def test_reference_trace_unchanged(case, path, monkeypatch):
    if path == "python":
        monkeypatch.setenv("SUBCDM_PURE_PYTHON", "1")
    else:
        monkeypatch.delenv("SUBCDM_PURE_PYTHON", raising=False)
    ticks, digest = REFERENCE[case]
    engine = InProcessEngine(reference_config(case))
    assert (engine.native is None) == (path == "python" or not native_runs(case))
    result = engine.run()
    assert (result["ticks"], result["trace_sha256"]) == (ticks, digest)


def native_runs(case: str) -> bool:
    """Whether the compiled tick runs this case's strategy here."""
    from subcdm.world import fast
    return fast.built() and hasattr(fast.native(), BANKS[case.split("/")[0]])


BANKS = {"swarm": "SwarmBank", "leader": "LeaderBank", "distributed": "DistributedBank"}


def test_the_compiled_tick_is_built_where_a_compiler_is():
    """setup.py's extension is optional (no compiler: the pure-Python path);
    where there is one, a failed build would hide behind that fallback."""
    import shutil
    import sysconfig
    from subcdm.world import fast
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        pytest.skip(f"no C compiler ({cc}): the pure-Python path is the only one")
    assert fast.built(), "a C compiler is here, yet subcdm.world._native was not built"
