"""One run plan (core/run_plan.py): what the orchestrator builds from the
config is what every process rebuilds from the config message."""
from __future__ import annotations

import orjson

from subcdm.core import protocol as P
from subcdm.core.faults import fault_schedule
from subcdm.core.run_plan import RunPlan, leader_of, respawns_of
from subcdm.orchestrator.experiments.scenarios import apply_scenario

from conftest import cfg_for


def over_the_wire(plan: RunPlan) -> RunPlan:
    """The plan a process builds from the orchestrator's config message."""
    data = P.encode("config", "r1", 0, **plan.to_message())
    return RunPlan.of_message(P.decode(data, "config", "r1"))


def test_a_process_rebuilds_the_orchestrators_plan():
    for scenario in ("baseline", "faulty-robots", "crash", "leader-loss"):
        cfg = cfg_for("leader", robots=20, max_time=120.0)
        if scenario != "baseline":
            cfg = apply_scenario(cfg, scenario)
        plan, theirs = RunPlan.of(cfg), over_the_wire(RunPlan.of(cfg))
        assert theirs.cfg == plan.cfg
        assert theirs.opinions == plan.opinions
        assert theirs.leader_id == plan.leader_id
        assert theirs.down == plan.down, scenario
        assert theirs.crashes == plan.crashes and theirs.return_ticks == plan.return_ticks
        assert theirs.radio_seed == plan.radio_seed and theirs.stall_s == plan.stall_s
        assert theirs.floor == plan.floor
        assert theirs.robot_lease_ms == plan.robot_lease_ms


def test_the_plan_is_the_seeds():
    cfg = apply_scenario(cfg_for("leader", robots=20, max_time=120.0), "leader-loss")
    plan = RunPlan.of(cfg)
    assert plan.leader_id == leader_of(cfg) is not None
    assert plan.schedule == fault_schedule(cfg, plan.leader_id)
    assert plan.leader_id in plan.down          # the leader-loss scenario's fault
    assert RunPlan.of(cfg).opinions == plan.opinions
    assert leader_of(cfg_for("distributed")) is None
    assert leader_of(cfg_for("leader", leader={"election": "start"})) is None


def test_the_floor_is_the_plans_in_the_world_and_the_view():
    """The world's tiles and the Rerun view's are laid out from the plan's
    FloorPlan: one seed ("tiles"), one shuffle; another seed, another floor."""
    import numpy as np
    from subcdm.core.seeding import derive_seed
    from subcdm.orchestrator.observing.rerun_draw import floor_of
    from subcdm.world.floor import Floor
    from subcdm.world.world import World
    cfg = cfg_for("leader", robots=20, black=0.34)
    plan = RunPlan.of(cfg)
    assert plan.floor == (cfg.arena.size, cfg.arena.tile, 0.34, derive_seed(cfg.seed, "tiles"))
    tiles = Floor.of_plan(plan.floor).black
    assert np.array_equal(World.of_run(cfg).floor.black, tiles)
    assert np.array_equal(floor_of(cfg).black, tiles)
    assert tiles.sum() == round(0.34 * tiles.size)
    other = RunPlan.of(cfg_for("leader", robots=20, black=0.34, seed=cfg.seed + 1))
    assert not np.array_equal(Floor.of_plan(other.floor).black, tiles)


def test_respawns_are_counted_once_per_robot():
    crashes = [(4, 100, 150), (2, 100, None), (4, 300, 350)]
    assert respawns_of(crashes) == [(4, 100, 150, 1), (4, 300, 350, 2)]
    plan = RunPlan.of(apply_scenario(cfg_for("swarm", max_time=120.0), "crash"))
    back = plan.respawn_at
    assert back and all(life == 1 for v in back.values() for _, life in v)
    assert sorted(r for v in back.values() for r, _ in v) == sorted(
        r for r, _, b in plan.crashes if b is not None)


def test_the_config_message_is_json():
    plan = RunPlan.of(apply_scenario(cfg_for("swarm", max_time=120.0), "faulty-robots"))
    body = orjson.loads(orjson.dumps(plan.to_message()))
    assert set(body) == {"config", "leader_id", "down_schedule", "crashes"}
    assert all(isinstance(k, str) for k in body["down_schedule"])
