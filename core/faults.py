"""The fault schedule of a run, drawn once from the root seed.

Both engines and every process read the same schedule, so a fault happens at
the same tick everywhere and lock-step runs stay deterministic:
- ``down``: robot id -> [(from_tick, to_tick)], ticks in which the robot is
  down (frozen: no motion, no radio); malfunctions, the leader's loss, and a
  crashed robot until it respawns (or for ever);
- ``crashes``: [(robot id, tick, respawn tick or None)].
"""
from __future__ import annotations

from core.seeding import stream


def fault_schedule(cfg, leader_id=None) -> dict:
    f = cfg.faults
    rate = cfg.tick_rate
    end = cfg.max_ticks + 1
    rng = stream(cfg.seed, "faults")
    down = {}
    if f.malfunction_prob > 0:
        for rid in range(cfg.robots):
            # three draws per robot, whether or not it fails, so robot k's
            # schedule does not depend on the robots before it
            hit, start, length = rng.random(), rng.random(), rng.random()
            if hit < f.malfunction_prob:
                a = int(start * f.malfunction_window_s * rate)
                dur = f.malfunction_min_s + length * (f.malfunction_max_s - f.malfunction_min_s)
                down.setdefault(rid, []).append((a, a + max(1, int(round(dur * rate)))))
    if f.leader_down_at_s >= 0 and leader_id is not None:
        a = int(round(f.leader_down_at_s * rate))
        down.setdefault(leader_id, []).append((a, a + max(1, int(round(f.leader_down_s * rate)))))
    crashes = []
    if f.crash_robots > 0:
        victims = rng.sample(range(cfg.robots), min(f.crash_robots, cfg.robots))
        c = int(round(f.crash_at_s * rate))
        back = c + int(round(f.respawn_after_s * rate)) if f.respawn_after_s >= 0 else None
        for rid in sorted(victims):
            crashes.append((rid, c, back))
            down.setdefault(rid, []).append((c, back if back is not None else end))
    for rid in down:
        down[rid].sort()
    return {"down": down, "crashes": crashes}


def longest_down_s(schedule: dict, tick_rate: int) -> float:
    return max((b - a for ivs in schedule["down"].values() for a, b in ivs), default=0) / tick_rate


def is_down(down: dict, rid: int, tick: int) -> bool:
    """Whether a fault schedule (robot id -> [(from_tick, to_tick)]) has the
    robot down at ``tick``."""
    return any(a <= tick < b for a, b in down.get(rid, ()))
