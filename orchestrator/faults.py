"""The fault schedule of a run, drawn once from the root seed.

Both engines and every process read the same schedule, so a fault happens at
the same tick everywhere and lock-step runs stay deterministic:
- ``down``: robot id -> [(from_tick, to_tick)], ticks in which the robot is
  down (frozen: no motion, no radio); malfunctions, the leader's loss, and a
  crashed robot until it respawns (or for ever);
- ``crashes``: [(robot id, tick, respawn tick or None)].
"""
from __future__ import annotations

from agent.plan import is_down  # noqa: F401  (re-exported for the engines)
from agent.seeding import stream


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


RESUME_EARLY_TICKS = 10


class FaultInjector:
    """Real faults on robot processes, timed by the ticks the orchestrator sees.

    The schedule already tells world and gate who is down at which tick, so
    the exact moment of a signal does not change the run: a robot is frozen
    (SIGSTOP) once it has answered the tick before its fault, resumed
    (SIGCONT) once the tick before its return is seen, killed (SIGKILL) at a
    crash and, if the scenario says so, respawned at once with a fresh
    controller (the schedule keeps it down until its return tick).
    """

    def __init__(self, schedule: dict, signal_fn, respawn_fn, event_fn):
        import signal as _signal
        self.actions = {}      # observed tick -> [(kind, rid)]
        for rid, ivs in schedule["down"].items():
            for a, b in ivs:
                if any(c == rid and t == a for c, t, _ in schedule["crashes"]):
                    continue
                # resumed a little before its return tick, still down by the
                # schedule, so that its Zenoh link is surely live again by then
                self.actions.setdefault(a - 1, []).append(("freeze", rid))
                self.actions.setdefault(max(a, b - RESUME_EARLY_TICKS) - 1, []).append(("resume", rid))
        for rid, c, back in schedule["crashes"]:
            self.actions.setdefault(c - 1, []).append(("crash", rid))
            if back is not None:
                self.actions.setdefault(c - 1, []).append(("respawn", rid))
        self.signal_fn, self.respawn_fn, self.event_fn = signal_fn, respawn_fn, event_fn
        self.sig = _signal
        self.lives = {}
        self.done_until = -2

    def on_tick(self, tick: int):
        """Run every action due at or before the observed ``tick``."""
        for t in range(self.done_until + 1, tick + 1):
            for kind, rid in self.actions.get(t, ()):
                if kind == "freeze":
                    self.signal_fn(rid, self.sig.SIGSTOP)
                    self.event_fn(t + 1, f"robot {rid} down (frozen, SIGSTOP)")
                elif kind == "resume":
                    self.signal_fn(rid, self.sig.SIGCONT)
                    self.event_fn(t + 1, f"robot {rid} up (SIGCONT)")
                elif kind == "crash":
                    self.signal_fn(rid, self.sig.SIGKILL)
                    self.event_fn(t + 1, f"robot {rid} crashed (SIGKILL)")
                elif kind == "respawn":
                    life = self.lives[rid] = self.lives.get(rid, 0) + 1
                    self.respawn_fn(rid, life)
                    self.event_fn(t + 1, f"robot {rid} respawned (life {life})")
        self.done_until = max(self.done_until, tick)
