"""Distributed SubCDM: every robot joins S_DM with probability p_i = 0.1 s_i.

Non-members relay up to ``relay_slots`` (id, opinion, age) entries; each robot
keeps a convergence confidence alpha_i, and every ``alpha_step`` it loses
raises its own s_i by one, once alpha_i has stayed below the threshold for
``alpha_hold_s`` (50 s, the authors' code). alpha_i moves on every message
heard, i.e. per tick, as the authors' code does (the default);
``alpha_update = "per-observation"`` moves it once per observation instead: a
disseminating member's message carries its bout number, so the ~20 identical
ticks of one bout are one observation.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from subcdm.agent.controllers.base import Controller, make_output, make_telemetry
from subcdm.agent.controllers.dmvd import DISSEMINATE, ground_colour
from subcdm.agent.controllers.walk import exp_ticks
from subcdm.core.constraints import count, flag, integer, non_negative, one_of, probability
from subcdm.core.messages import Output
from subcdm.core.params import ROLE_DM, ROLE_RELAY, S_MAX


def _count(x) -> bool:
    return type(x) is int and x >= 0


def _bit(x) -> bool:
    return type(x) is int and x in (0, 1)


# The config section [distributed] (CONFIG_SECTION below): every key with its
# default and what it may be (core/constraints.py).
@dataclass(frozen=True)
class DistributedParams:
    role_mean_s: float = non_negative(20.0)  # tau_role
    p_step: float = probability(0.1)  # p_i = p_step * s_i
    relay_slots: int = integer(3)
    relay_max_age_s: float = non_negative(5.0)  # entries older than this are dropped
    gamma: float = probability(0.01)
    alpha_step: float = probability(0.05)
    # "per-tick" (the default, as the authors' code does): alpha_i moves once
    # per tick per disseminating member heard (a bout reaches a neighbour as
    # ~20 identical ticks); "per-observation" (this project's first reading of
    # the text): once per opinion observed, i.e. per neighbour's bout heard.
    # The text is ambiguous; the code made the paper's figures, and the
    # verdicts over all claims favour it (docs/fidelity.md, "The default
    # reading of alpha").
    alpha_update: str = one_of("per-tick", ("per-observation", "per-tick"))
    alpha_hold_s: float = non_negative(50.0)  # code: s_i rises after 500 ticks below; 0: at once
    s_max: int = integer(10, high=S_MAX)
    virtual_opinion: bool = flag(False)  # code: non-members compare with a virtual opinion
    fixed_s: int = count(0)          # > 0: every s_i held at this value
class Confidence:
    """alpha_i and s_i. ``update`` takes the opinions of disseminating members
    heard this tick; s_i rises while alpha_i is below 1 - step * s_i for longer
    than the hold time (50 s in the authors' code; 0: at once)."""

    __slots__ = ("p", "alpha", "s", "below", "hold_ticks", "events", "settled", "_gamma",
                 "_s_max", "_step")

    def __init__(self, p, tick_rate: int):
        self.p = p
        self.alpha = 1.0
        self.s = p.fixed_s or 1
        self.below = 0
        self.hold_ticks = p.alpha_hold_s * tick_rate
        self.events = []
        # True when the last update left alpha above the threshold of s (or s
        # fixed): an update that observes nothing then changes nothing, so
        # callers may skip it (most robots hear no member on most ticks).
        self.settled = False
        # read every tick by every robot: cached off the (frozen) parameters
        self._gamma, self._s_max, self._step = p.gamma, p.s_max, p.alpha_step

    def update(self, reference: int, observed) -> None:
        """One update per opinion in ``observed``, compared with ``reference``."""
        self.update_agreements([op == reference for op in observed])

    def update_agreements(self, agreements) -> None:
        """One update per observation: True if it agreed with the reference."""
        g = self._gamma
        a = self.alpha
        for agree in agreements:
            a = a + g * (1.0 - a) if agree else a - g * a
        self.alpha = a
        self.settled = False
        if self.p.fixed_s:
            self.settled = True
            return
        while self.s < self._s_max and a < 1.0 - self._step * self.s - 1e-12:
            self.below += 1
            if self.below <= self.hold_ticks:
                return
            self.s += 1
            self.below = 0
            self.events.append(("s_i", self.s))
        self.below = 0
        self.settled = True


class RelayTable:
    """Up to ``slots`` freshest (id, opinion, age) entries of decision-makers.

    An entry is kept as (stamp, id, opinion) with stamp = age - now, ``now``
    counting the updates: a kept entry ages by one per update while its
    stamp stays put, so an update copies the table instead of rebuilding
    every entry (this runs for every relay every tick), and the tuples sort
    by (age, id) as they are. ``entries`` shows it as id -> (opinion, age).
    """

    __slots__ = ("slots", "max_age", "now", "table")

    def __init__(self, slots: int, max_age: int):
        self.slots, self.max_age = slots, max_age
        self.now = 0
        self.table = {}     # id -> (stamp, id, opinion), in (age, id) order

    @property
    def entries(self) -> dict:
        """id -> (opinion, age)."""
        now = self.now
        return {rid: (op, stamp + now) for stamp, rid, op in self.table.values()}

    @entries.setter
    def entries(self, value: dict) -> None:
        now = self.now
        self.table = {rid: (age - now, rid, op) for rid, (op, age) in value.items()}

    def update(self, own_id: int, direct, relayed) -> list:
        """Merge one tick's news; returns the new payload (as ``payload()``),
        built from the kept entries at once: this runs for every relay every tick."""
        now = self.now = self.now + 1
        table = self.table
        if not (direct or relayed or table):
            return []
        # rid -> (stamp, rid, op): kept entries are one tick older by the new
        # ``now`` alone; a relayed entry is one hop older than it was sent
        merged = dict(table)
        get = merged.get
        hop = 1 - now
        for rid, op, age in relayed:
            stamp = age + hop
            old = get(rid)
            if (old is None or stamp < old[0]) and rid != own_id:
                merged[rid] = (stamp, rid, op)
        stamp = -now
        for rid, op in direct:
            merged[rid] = (stamp, rid, op)
        # the freshest ``slots``; entries older than max_age sort last
        top = sorted(merged.values())[:self.slots]
        oldest = self.max_age - now
        while top and top[-1][0] > oldest:
            top.pop()
        self.table = {t[1]: t for t in top}
        return [[rid, op, stamp + now] for stamp, rid, op in top]

    def payload(self) -> list:
        now = self.now
        return [[rid, op, stamp + now] for stamp, rid, op in self.table.values()]


class DistributedController(Controller):
    # ---- the strategy's hooks (docs/api.md, "On the class"), as a plugin has them
    Params = DistributedParams
    CONFIG_SECTION = "distributed"    # its keys are [distributed]
    DEFAULT = True                    # the strategy of a config that names none
    PROFILES = {"reference-code": {"role_mean_s": 10.0, "relay_slots": 5,
                                   "alpha_update": "per-tick", "alpha_hold_s": 50.0,
                                   "virtual_opinion": True, "s_max": 10}}
    # key -> (shape, check of the value as JSON gives it back, meaning)
    BROADCAST_FIELDS = {
        "m": ("0 or 1", _bit, "1 if the sender is a decision-making member, 0 a relay"),
        "r": ("[[id, 0 or 1, age >= 0], ...]",
              lambda r: type(r) is list and all(type(e) is list and len(e) == 3 and _count(e[0])
                                                and _bit(e[1]) and _count(e[2]) for e in r),
              "a relay's table, [[id, opinion, age], ...]"),
    }
    RERUN_LAYERS = ("s-distribution", "alpha")   # s_i mean/min/max, alpha, "s_i up" events

    @staticmethod
    def config_problem(p):
        """(key, what is wrong) of values that only clash together, or None."""
        if p.fixed_s > p.s_max:
            return "fixed_s", f"{p.fixed_s} is more than [distributed] s_max = {p.s_max}"
        return None

    @staticmethod
    def summary(p, last, leader_changes) -> dict:
        """The result's own keys, from the last tick's telemetry."""
        counts = Counter(t.s for t in last)
        return {"s_distribution": {str(k): counts[k] for k in sorted(counts)},
                "final_s": round(sum(t.s for t in last) / len(last), 3) if last else None}

    @staticmethod
    def fixed_s(p) -> int:
        """The run's fixed s (0: adaptive), for reports."""
        return p.fixed_s

    @classmethod
    def from_setup(cls, setup):
        return cls(setup.robot_id, setup.params, setup.rng, setup.opinion,
                   setup.strategy_params)

    def __init__(self, robot_id, params, rng, opinion, own=None):
        super().__init__(robot_id, params, rng, opinion)
        # its own Params (setup.strategy_params); built directly (tests), the
        # run's [distributed] section
        p = own if own is not None else params.distributed
        self.dp = p
        self.member = False
        self.role_remaining = 0
        self.confidence = Confidence(p, self.tick_rate)
        self.relay = RelayTable(p.relay_slots, int(round(p.relay_max_age_s * self.tick_rate)))
        self.virtual = opinion
        self.per_tick = p.alpha_update == "per-tick"
        self.seen = {}          # member id -> (bout, opinion) last observed
        self.last_tick = None   # the tick of the last step

    def step(self, sense, inbox) -> Output:
        tick = sense.tick
        if self.last_tick is not None and tick > self.last_tick + 1:
            # back from a spell down: the relayed entries aged while it was
            # away (the same rule as the leader-based routes, see
            # LeaderController.resume), so stale ones are not passed on as fresh
            self.relay.now += tick - self.last_tick - 1
        self.last_tick = tick
        # One pass over the inbox (this runs for every robot every tick):
        # (id, opinion) of members disseminating, as ``disseminated`` gives,
        # and every relayed [id, opinion, age] entry, in inbox order.
        direct = []
        relayed = []
        observed = []           # opinions that count as observations for alpha
        per_tick, seen = self.per_tick, self.seen
        for m in inbox:
            pl = m[3]
            r = pl.get("r")
            if r is not None:       # a relay's table (a relay never disseminates)
                relayed += r
                continue
            bout = pl.get("d")
            if bout is not None:
                op = pl["o"]
                direct.append((m[0], op))
                if per_tick:
                    observed.append(op)
                elif seen.get(m[0]) != (bout, op):   # a new bout, or a changed opinion
                    seen[m[0]] = (bout, op)
                    observed.append(op)
        # Convergence confidence from disseminating members heard directly.
        confidence = self.confidence
        if observed or not confidence.settled:
            if self.dp.virtual_opinion and not self.member:
                # authors' code: a non-member compares with a virtual opinion,
                # the last differing opinion it heard (it takes each one after
                # comparing)
                agreements = []
                for op in observed:
                    agreements.append(op == self.virtual)
                    self.virtual = op
                confidence.update_agreements(agreements)
            else:
                confidence.update(self.dmvd.opinion, observed)
        self.role_remaining -= 1
        if self.role_remaining <= 0:
            self.role_remaining = exp_ticks(self.rng, self.dp.role_mean_s * self.tick_rate)
            was = self.member
            self.member = self.rng.random() <= min(1.0, self.dp.p_step * self.confidence.s)
            if self.member and not was:
                self.dmvd.start()
            elif was and not self.member:
                self.relay.entries = {}
        if self.member:
            dmvd = self.dmvd
            colour = ground_colour(sense.ground, self.rng)
            # DMVD listens only while disseminating; building the list of
            # everything heard is skipped while it explores.
            if dmvd.state == DISSEMINATE:
                heard = direct + [(rid, op) for rid, op, _ in relayed if rid != self.id]
            else:
                heard = ()
            diss = dmvd.step(colour, heard)
            # "d": the bout number, so listeners count a bout once
            broadcast = {"m": 1, "o": self.dmvd.opinion, "d": dmvd.bouts} if diss else {"m": 1}
            role = ROLE_DM
        else:
            broadcast = {"m": 0, "r": self.relay.update(self.id, direct, relayed)}
            role = ROLE_RELAY
        command = self.walk.step(sense.proximity)
        c = self.confidence
        return make_output((command, broadcast,
                            make_telemetry((self.dmvd.opinion, role, c.s, c.alpha, None))))
