"""Decision detectors and run metrics, fed one tick at a time by either engine.

- subset: >= threshold of the current S_DM (roles decision-making/leader)
  hold one opinion for >= hold_s: the paper's final decision, for every
  method, so the primary detector of all three strategies (for the whole
  swarm S_DM is every robot that is up);
- whole swarm: the same rule over all robots, down ones included;
- leader: the leader's own final decision (k consistent step decisions),
  recorded as a detector and an event, not the end of the run.
The primary detector ends the run.
"""
from __future__ import annotations

from itertools import compress
from statistics import median

from subcdm.core import strategies
from subcdm.core.params import DM_ROLES, ROLE_DM, ROLE_DOWN, ROLE_LEADER
from subcdm.core.run_plan import leader_of

_IS_DM = frozenset(DM_ROLES).__contains__



class HoldDetector:
    """Fires once a share >= threshold of one opinion has held for hold_ticks."""

    def __init__(self, threshold: float, hold_ticks: int, min_size: int = 1):
        self.threshold, self.hold_ticks, self.min_size = threshold, hold_ticks, min_size
        self.opinion = None
        self.since = None
        self.decision = None
        self.onset_tick = None
        self.tick = None

    def observe(self, tick: int, opinions) -> bool:
        if self.decision is not None:
            return True
        n = len(opinions)
        current = None
        if n >= self.min_size and n > 0:
            white = sum(opinions)
            if white >= self.threshold * n:
                current = 1
            elif n - white >= self.threshold * n:
                current = 0
        if current is None or current != self.opinion:
            self.opinion = current
            self.since = tick if current is not None else None
        if current is not None and tick - self.since + 1 >= self.hold_ticks:
            self.decision, self.onset_tick, self.tick = current, self.since, tick
            return True
        return False

    def summary(self, tick_rate: int) -> dict:
        return {"decision": self.decision,
                "time_s": None if self.tick is None else (self.tick + 1) / tick_rate,
                "onset_s": None if self.onset_tick is None else self.onset_tick / tick_rate}


class RunMonitor:
    def __init__(self, cfg):
        self.cfg = cfg
        self.tick_rate = cfg.tick_rate
        d = cfg.decision
        hold = int(round(d.hold_s * self.tick_rate))
        self.swarm = HoldDetector(d.threshold, hold)
        self.subset = HoldDetector(d.threshold, hold, d.min_subset)
        self.leader_decision = None
        self.leader_tick = None
        self.primary = "subset"       # every strategy's decision: the subset rule
        # the strategy's own hooks (core/strategies.py, docs/api.md)
        self.own = strategies.run_params(cfg)
        self.summary_of = strategies.hook(cfg.strategy, "summary")
        # see DecisionParams.steady: a strategy whose waits_for_final hook says
        # so (leader-based, with an evaluation) ends one steady window after
        # its leader's final decision
        self.window = max(1, int(round(d.steady_window_s)))
        waits = strategies.hook(cfg.strategy, "waits_for_final")
        self.after_leader = (d.steady == "leader-final" and waits is not None
                             and bool(waits(self.own)))
        self.tracks_leaders = bool(strategies.hook(cfg.strategy, "TRACKS_LEADERS", False))
        self.min_ticks = int(round(d.min_time_s * self.tick_rate))
        self.dm_per_s = []
        self.white_dm_per_s = []
        self.white_all_per_s = []
        self.down_per_s = []
        self.down_robot_ticks = 0   # robots down, summed over every tick
        self.last = None
        # robots leading (a leader that is down still counts), from the
        # initial one: a leader down at tick 0 that comes up is no change
        first = leader_of(cfg) if self.tracks_leaders else None
        self.leaders = frozenset() if first is None else frozenset({first})
        self.leader_changes = 0      # robots that took the lead after the start
        self.ticks = 0
        self.events = []   # (tick, text) for logs and recordings

    def observe(self, tick: int, telemetry: list, columns=None) -> bool:
        """Feed one tick; True once the primary detector has fired.
        ``columns``: ``tuple(zip(*telemetry))`` if the caller has it."""
        self.ticks = tick + 1
        self.last = telemetry
        # columns of the telemetry tuples in one C-level transposition (this
        # runs every tick over every robot)
        if columns is None:
            columns = zip(*telemetry) if telemetry else ((),) * 5
        all_ops, roles, _, _, finals = columns
        if roles.count(ROLE_DM) == len(roles):      # the whole swarm decides
            dm_ops = all_ops
        else:
            dm_ops = list(compress(all_ops, map(_IS_DM, roles)))
        self.down_robot_ticks += roles.count(ROLE_DOWN)
        if self.swarm.observe(tick, all_ops) and self.swarm.tick == tick:
            self.events.append((tick, f"whole swarm decided {self.swarm.decision}"))
        if self.subset.observe(tick, dm_ops) and self.subset.tick == tick:
            self.events.append((tick, f"subset decided {self.subset.decision}"))
        if self.leader_decision is None and finals.count(None) != len(finals):
            for t in telemetry:
                if t.role != ROLE_DOWN and t.final is not None:
                    self.leader_decision, self.leader_tick = t.final, tick
                    self.events.append((tick, f"leader decided {t.final}"))
                    break
        if self.tracks_leaders:
            self._follow_leaders(tick, roles)
        if tick % self.tick_rate == 0:
            self.dm_per_s.append(len(dm_ops))
            self.white_dm_per_s.append(round(sum(dm_ops) / len(dm_ops), 4) if dm_ops else None)
            self.white_all_per_s.append(round(sum(all_ops) / len(all_ops), 4))
            self.down_per_s.append(sum(1 for t in telemetry if t.role == ROLE_DOWN))
        return self.done

    def _follow_leaders(self, tick: int, roles):
        """Count the robots that take the lead after the start (a recording
        shows each change as an event, derived from the same telemetry)."""
        if roles.count(ROLE_LEADER) == 1:           # the usual case: one leader
            now = {roles.index(ROLE_LEADER)}
        else:
            now = {i for i, r in enumerate(roles) if r == ROLE_LEADER}
        now.update(i for i in self.leaders if roles[i] == ROLE_DOWN)
        if now != self.leaders:
            if tick > 0:
                self.leader_changes += len(now - self.leaders)
            self.leaders = frozenset(now)

    @property
    def done(self) -> bool:
        """The run may end: its decision is in (and, see DecisionParams, the
        leader's own one a steady window ago; the minimum time is over)."""
        if self.decision_tick is None or self.ticks < self.min_ticks:
            return False
        if self.after_leader:
            return (self.leader_tick is not None
                    and self.ticks >= self.leader_tick + self.window * self.tick_rate)
        return True

    @property
    def decision(self):
        if self.primary == "swarm":
            return self.swarm.decision
        if self.primary == "subset":
            return self.subset.decision
        return self.leader_decision

    @property
    def decision_tick(self):
        if self.primary == "swarm":
            return self.swarm.tick
        if self.primary == "subset":
            return self.subset.tick
        return self.leader_tick

    def summary(self) -> dict:
        cfg = self.cfg
        correct_colour = None if cfg.black == 0.5 else (0 if cfg.black > 0.5 else 1)
        decision = self.decision
        window = self.window
        tail = self.dm_per_s[-window:]
        if self.decision_tick is None:
            at_decision = None
        else:                  # the window that ends at the primary decision
            end = self.decision_tick // self.tick_rate + 1
            at = self.dm_per_s[max(0, end - window):end]
            at_decision = median(at) if at else None
        out = {
            "decision": decision,
            "correct": None if decision is None or correct_colour is None
            else decision == correct_colour,
            "decision_time_s": None if self.decision_tick is None
            else (self.decision_tick + 1) / self.tick_rate,
            "dm_robots_steady": median(tail) if tail else None,
            # the same median over the window that ends at the decision (for a
            # leader-based run under decision.steady = "leader-final" the
            # steady window is later, after its leader's final decision)
            "dm_robots_at_decision": at_decision,
            # the mean over a fixed stretch of time, 100-450 s (None if the run
            # ended before): not moved by when the decision fires, which
            # faults and reduced communication delay
            "dm_robots_mean_100_450s": round(sum(self.dm_per_s[100:450]) / 350, 3)
            if len(self.dm_per_s) >= 450 else None,
            "dm_robots_per_s": self.dm_per_s,
            "white_share_dm_per_s": self.white_dm_per_s,
            "white_share_all_per_s": self.white_all_per_s,
            "robots_down_per_s": self.down_per_s,
            # over every tick of the run: robots down on average, and that as
            # a share of robot-time (the faulty-robots scenario's 10 %)
            "robots_down_mean": round(self.down_robot_ticks / self.ticks, 4) if self.ticks else None,
            "robot_time_down_fraction": round(self.down_robot_ticks / (self.ticks * cfg.robots), 5)
            if self.ticks and cfg.robots else None,
            "detectors": {
                "swarm": self.swarm.summary(self.tick_rate),
                "subset": self.subset.summary(self.tick_rate),
                "leader": {"decision": self.leader_decision,
                           "time_s": None if self.leader_tick is None
                           else (self.leader_tick + 1) / self.tick_rate},
                "primary": self.primary,
            },
        }
        last = self.last or []
        if self.summary_of is not None:      # the strategy's own keys (final_s, ...)
            out.update(self.summary_of(self.own, last, self.leader_changes))
        else:
            out["final_s"] = None
        return out
