"""The fault schedule of a run, drawn once from the root seed.

Both engines and every process read the same schedule, so a fault happens at
the same tick everywhere and lock-step runs stay deterministic:
- ``down``: robot id -> [(from_tick, to_tick)], sorted, not overlapping:
  ticks in which the robot is down (frozen: no motion, no radio);
  malfunctions (once, or intermittent), the leader's loss, and a crashed
  robot until it respawns (or for ever);
- ``crashes``: [(robot id, tick, respawn tick or None)].
"""
from __future__ import annotations

from bisect import bisect_right

from subcdm.core.seeding import stream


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
    if f.malfunction_down_mean_s > 0:
        for rid in range(cfg.robots):
            for iv in intermittent_spells(stream(cfg.seed, f"faults/intermittent/{rid}"),
                                          f.malfunction_up_mean_s, f.malfunction_down_mean_s,
                                          cfg.max_ticks, rate):
                down.setdefault(rid, []).append(iv)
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
        down[rid] = merged(down[rid])
    return {"down": down, "crashes": crashes}


def intermittent_spells(rng, up_mean_s: float, down_mean_s: float, ticks: int, rate: int):
    """Down intervals (ticks) of an alternating renewal process, up Exp(up mean)
    and down Exp(down mean), over ticks 0..ticks-1. It starts in its stationary
    state: down with probability down / (up + down), for a residual time that is
    again exponential (memoryless), so the share of time down is the same at
    every moment of the run. Each robot draws from its own stream, so robot k's
    spells do not depend on the others'."""
    down = rng.random() < down_mean_s / (up_mean_s + down_mean_s)
    t = 0.0
    out = []
    end = ticks / rate
    while t < end:
        length = rng.expovariate(1.0 / (down_mean_s if down else up_mean_s))
        if down:
            a, b = int(round(t * rate)), int(round((t + length) * rate))
            if b > a:
                out.append((a, b))
        t += length
        down = not down
    return out


def merged(intervals) -> list:
    """Sorted intervals with overlapping or touching ones joined."""
    out = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            if b > out[-1][1]:
                out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def down_fraction(schedule: dict, robots: int, ticks: int) -> float:
    """Share of robot-ticks 0..ticks-1 that the schedule has down."""
    total = sum(min(b, ticks) - a for ivs in schedule["down"].values() for a, b in ivs if a < ticks)
    return total / (robots * ticks) if robots and ticks else 0.0


def longest_down_s(schedule: dict, tick_rate: int) -> float:
    return max((b - a for ivs in schedule["down"].values() for a, b in ivs), default=0) / tick_rate


def is_down(down: dict, rid: int, tick: int) -> bool:
    """Whether a fault schedule (robot id -> [(from_tick, to_tick)], sorted and
    not overlapping) has the robot down at ``tick``. A bisection: with
    intermittent faults a robot has tens of intervals, asked about every tick."""
    ivs = down.get(rid)
    if not ivs:
        return False
    i = bisect_right(ivs, tick, key=_start)
    return i > 0 and tick < ivs[i - 1][1]


def _start(interval):
    return interval[0]
