"""Real faults on robot processes: the emulator's side of the fault schedule
(core/faults.py) - signals, crashes and respawns, timed by observed ticks."""
from __future__ import annotations

from subcdm.core.run_plan import respawns_of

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
        self.actions = {}      # observed tick -> [(kind, rid, life of a respawn)]
        for rid, ivs in schedule["down"].items():
            for a, b in ivs:
                # an interval that starts with a crash is the crash's (a
                # malfunction merged into it is covered by it); a malfunction
                # that runs into a crash is frozen first and killed at the crash
                if any(c == rid and t == a for c, t, _ in schedule["crashes"]):
                    continue
                # resumed a little before its return tick, still down by the
                # schedule, so that its Zenoh link is surely live again by then
                self.actions.setdefault(a - 1, []).append(("freeze", rid, None))
                resume = max(a, b - RESUME_EARLY_TICKS) - 1
                self.actions.setdefault(resume, []).append(("resume", rid, None))
        lives = {(rid, c): life for rid, c, _, life in respawns_of(schedule["crashes"])}
        for rid, c, back in schedule["crashes"]:
            self.actions.setdefault(c - 1, []).append(("crash", rid, None))
            if back is not None:
                self.actions.setdefault(c - 1, []).append(("respawn", rid, lives[rid, c]))
        self.signal_fn, self.respawn_fn, self.event_fn = signal_fn, respawn_fn, event_fn
        self.sig = _signal
        self.done_until = -2

    def _signal(self, t: int, rid: int, sig, text: str):
        """Signal robot ``rid``; if its process is gone, say so in the events
        (the schedule still counts it down: world and gate follow the schedule)."""
        try:
            self.signal_fn(rid, sig)
        except ProcessLookupError as exc:
            self.event_fn(t + 1, f"robot {rid}: {sig.name} not delivered: {exc}")
            return
        self.event_fn(t + 1, text)

    def on_tick(self, tick: int):
        """Run every action due at or before the observed ``tick``."""
        for t in range(self.done_until + 1, tick + 1):
            for kind, rid, life in self.actions.get(t, ()):
                if kind == "freeze":
                    self._signal(t, rid, self.sig.SIGSTOP, f"robot {rid} down (frozen, SIGSTOP)")
                elif kind == "resume":
                    self._signal(t, rid, self.sig.SIGCONT, f"robot {rid} up (SIGCONT)")
                elif kind == "crash":
                    self._signal(t, rid, self.sig.SIGKILL, f"robot {rid} crashed (SIGKILL)")
                elif kind == "respawn":
                    self.respawn_fn(rid, life)
                    self.event_fn(t + 1, f"robot {rid} respawned (life {life})")
        self.done_until = max(self.done_until, tick)
