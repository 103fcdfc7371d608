"""Reference traces: fixed runs whose trace hashes must not change.

A speed-up or a restructuring must leave every trace bit-identical; these
hashes were computed with the code of commit e1a9144 (before the speed and
restructuring work of issues 10 and 12). A change of behaviour that is meant
(a model fix) updates them in the same commit and says why in its message.
Each case: 30 robots in a 4.4 m arena (the paper's density is 100 in 8 m;
this is denser, so more contacts and messages), seed 3, black 0.44, 120 s.
"""
from __future__ import annotations

import pytest

from core.config import build
from orchestrator.running.inprocess import InProcessEngine
from orchestrator.experiments.scenarios import apply_scenario

REFERENCE = {
    "swarm/baseline": (1200, "0c5d324046e2fa8f8afc9ddd7960afe1496a3f9d3f50c3de59bd8798ac3b526b"),
    "swarm/faulty-robots": (1200, "13bfcf5914675b90f6849dee24866a9f85e09695c2f9b6214a9f821fa07e1aec"),
    "swarm/crash": (1200, "422659703d5be3f7289dc014a3201f2ba854d4eaa011e9f8ca1c5c1013d21675"),
    "swarm/noise-10": (1200, "583a313a8ef134fd524770d927df768166a6d89fd8670a30744ee279d6c6e4b1"),
    "swarm/comm-reduced": (1200, "d0f373447155573f14bddab6bbbc6572765766c4d367d12801dd715747d0a7e1"),
    "leader/baseline": (1200, "68802b4a3e3a9cd1eeefb31830d776244b477c91a88ea04f660500008b2bc808"),
    "leader/faulty-robots": (1200, "b620de494c16254143f9d92b77d53195debaaecbd61de22bae46c7bd841eaa5e"),
    "leader/crash": (1200, "c8e5c3470c08b3b148178454688ea6c9f08ee3fdafb6c834929edab573488b7d"),
    "leader/noise-10": (1200, "4a6fdc0cdd1740afad72b2dbd5cd581653accccf3248a0726508fc9dc2bd268a"),
    "leader/comm-reduced": (1200, "13bda0b625c3644d56d13f6ddc4cc68c4037a8ace392203ae12fba25184b6581"),
    "distributed/baseline": (1200, "cc6b5ea057b7b42da7cb7cccf06508438c8d07dc71b0145ae8a8456b50e8e697"),
    "distributed/faulty-robots": (1200, "0eb8e2b4ec957a2c2ac0802a3e6f15c7eebeb99c51924cd5f6a29725045a5e64"),
    "distributed/crash": (1200, "4c5292ed203ae76964d050e40a6e8f8dcb10f206f18c30026d61e595ccc34954"),
    "distributed/noise-10": (1200, "4bb82cc9e4542d18cd91dea9a278fc6fc9e193a73185eb23d7e7d717c00a5568"),
    "distributed/comm-reduced": (1200, "e031c8bb1d07cfd9e96d7dab6d98e3c16a70a5ca6c0f5fd65eeea5a386dedffd"),
    "leader/leader-loss": (1200, "4daba707c49bc796c73807f8eede1624523f50da23724994f06821ef216087fb"),
}


def reference_config(case: str):
    strategy, scenario = case.split("/")
    cfg = build({"strategy": strategy, "robots": 30, "seed": 3, "black": 0.44,
                 "max_time": 120.0, "arena": {"size": 4.4}})
    return apply_scenario(cfg, scenario) if scenario != "baseline" else cfg


@pytest.mark.parametrize("case", sorted(REFERENCE))
def test_reference_trace_unchanged(case):
    ticks, digest = REFERENCE[case]
    result = InProcessEngine(reference_config(case)).run()
    assert (result["ticks"], result["trace_sha256"]) == (ticks, digest)
