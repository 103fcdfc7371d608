"""Leader-based SubCDM: a hop-count structure from a leader defines the subset.

Followers keep their shortest hop count to the leader, h = min(h, h_j + 1),
refreshed by any neighbour whose fresh route supports it and cleared after
``hop_timeout_s`` without support. S_DM = {h <= s}, re-evaluated every
Exp(tau_role). The leader collects opinions of disseminating neighbours and
raises s until k consecutive step decisions agree. A leader that is lost is
replaced by an election (``LeaderController``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from subcdm.agent.controllers.base import Controller, disseminated, make_output, make_telemetry
from subcdm.agent.controllers.dmvd import DISSEMINATE, ground_colour
from subcdm.agent.controllers.walk import exp_ticks
from subcdm.core.constraints import count, flag, integer, non_negative, one_of, probability
from subcdm.core.messages import Output
from subcdm.core.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER
from subcdm.core.params import S_MAX


def _count(x) -> bool:
    return type(x) is int and x >= 0


# The config section [leader] (CONFIG_SECTION below): every key with its
# default and what it may be (core/constraints.py; core/config.py checks a
# value set for it against that).
@dataclass(frozen=True)
class LeaderParams:
    role_mean_s: float = non_negative(20.0)  # tau_role
    hop_timeout_s: float = non_negative(5.0)  # route cleared after this long unsupported
    # the leader's own hop count: 0 in the paper, 1 in the authors' code; its
    # direct neighbours are at hop 1 either way (the code stores hop 1 in the
    # leader and in them), so S_DM = {h <= s} is the same set
    leader_hop: int = count(0)
    # authors' code: the leader takes opinions into its evaluation only while
    # it disseminates itself (the paper: from disseminating neighbours)
    collect_while_disseminating: bool = flag(False)
    max_hops: int = integer(30)
    n_op: int = integer(10)
    r_op: float = probability(0.8)
    tau_op_s: float = non_negative(10.0)
    k: int = integer(2)
    s_time_limit_s: float = non_negative(150.0)
    max_opinions: int = integer(20)  # distinct opinions the leader keeps
    s_max: int = integer(30, high=S_MAX)
    fixed_s: int = count(0)          # > 0: hold s at this value (no evaluation steps)
    # Leader election (after Vasudevan, Kurose and Towsley 2004; value = id):
    # "off": a random initial leader and no election (the paper's baseline);
    # "fixed": the same initial leader, and an election in a component that
    # lost it (the robustness scenarios); "start": no leader at first, elected.
    election: str = one_of("off", ("off", "fixed", "start"))
    # no heartbeat of the leader for this long -> election
    election_timeout_s: float = non_negative(20.0)
    election_settle_s: float = non_negative(5.0)  # a candidate unopposed this long leads


class LeaderEvaluation:
    """The leader's subset evaluation: n_op, r_op, tau_op, k and the time limit."""

    __slots__ = ("p", "tick_rate", "s", "opinions", "hold", "hold_opinion",
                 "since_s", "decisions", "final", "events")

    def __init__(self, p, tick_rate: int):
        self.p, self.tick_rate = p, tick_rate
        self.s = p.fixed_s or 1
        self.opinions = {}
        self.hold = 0
        self.hold_opinion = None
        self.since_s = 0
        self.decisions = []
        self.final = None
        self.events = []   # (kind, value) since the last step, for telemetry/logs

    def raise_s(self, reason: str):
        if self.s < self.p.s_max:
            self.s += 1
        self.opinions.clear()
        self.hold = 0
        self.hold_opinion = None
        self.since_s = 0
        self.events.append((reason, self.s))

    def step(self, own_opinion: int, heard) -> None:
        if self.final is not None or self.p.fixed_s:
            return      # decided, or fixed-s mode: s never changes
        self.since_s += 1
        for rid, op in heard:
            if rid in self.opinions or len(self.opinions) < self.p.max_opinions:
                self.opinions[rid] = op
        step_decision = None
        if len(self.opinions) >= self.p.n_op:
            white = sum(self.opinions.values()) + own_opinion
            n = len(self.opinions) + 1
            share = max(white, n - white) / n
            if share > self.p.r_op:
                step_decision = 1 if white * 2 > n else 0
        if step_decision is not None and step_decision == self.hold_opinion:
            self.hold += 1
        else:
            self.hold = 1 if step_decision is not None else 0
            self.hold_opinion = step_decision
        if step_decision is not None and self.hold > self.p.tau_op_s * self.tick_rate:
            self.decisions.append(step_decision)
            last = self.decisions[-self.p.k:]
            if len(last) == self.p.k and all(d == step_decision for d in last):
                self.final = step_decision
                self.events.append(("final", step_decision))
            else:
                self.raise_s("inconsistent")
        elif self.since_s > self.p.s_time_limit_s * self.tick_rate:
            self.raise_s("time-limit")


class LeaderController(Controller):
    """Follower, candidate or leader.

    Two kinds of leader information travel in every broadcast of a robot that
    has them: the leader's heartbeat ("L" its id, "b" the age of the freshest
    heartbeat behind it, "s") and, when the robot has one, its route ("h" hop,
    "a" age of the information behind that hop). The hop route defines S_DM
    and is cleared after ``hop_timeout_s``; the heartbeat, which travels by
    any path, decides who leads.

    Election after Vasudevan, Kurose and Towsley (2004), value = robot id: a
    robot that has heard no heartbeat of its leader for ``election_timeout_s``
    has lost it and starts an election in its component: it proposes itself,
    candidates flood ("E": [id, age]) among the robots that lost their leader,
    the highest id wins, and a candidate that stays the best it knows for
    ``election_settle_s`` leads. A robot with a live heartbeat ignores
    candidates, and a candidate that hears a live heartbeat joins that leader:
    a robot that merely lost its route (its leader's heartbeat still reaches
    it) displaces nobody. When components meet, the higher-valued leader
    wins: a robot (or leader) hearing a live heartbeat of a higher-valued
    leader follows it.
    """

    # ---- the strategy's hooks (docs/api.md, "On the class"): what the
    # config, the wire check, the run plan, the detectors, the Rerun view and
    # the result read from this class, the same hooks a plugin has
    Params = LeaderParams
    CONFIG_SECTION = "leader"         # its keys are [leader] (not [strategy.<name>])
    PROFILES = {"reference-code": {"role_mean_s": 5.0, "leader_hop": 1, "r_op": 0.75,
                                   "n_op": 11, "collect_while_disseminating": True}}
    # key -> (shape, check of the value as JSON gives it back, meaning)
    BROADCAST_FIELDS = {
        "L": ("a robot id", _count, "the id of the leader whose heartbeat the sender has"),
        "b": ("an integer >= 0", _count,
              "age (ticks) of the freshest heartbeat of that leader the sender has"),
        "h": ("an integer >= 0", _count, "the sender's hop count to that leader (0: the leader)"),
        "a": ("an integer >= 0", _count,
              "age (ticks) of the leader's information behind the route"),
        "s": ("an integer >= 1", lambda s: type(s) is int and 1 <= s <= S_MAX,
              "the subset parameter s the sender knows"),
        "E": ("[id, age >= 0]", lambda e: type(e) is list and len(e) == 2 and all(map(_count, e)),
              "election: [id, age] of the best candidate the sender knows (the highest id) "
              "and the age (ticks) of that news"),
    }
    TRACKS_LEADERS = True             # the run monitor counts leader changes
    RERUN_LAYERS = ("leader-s",)      # the leader's s: plot, and "s a -> b" events

    @staticmethod
    def config_problem(p):
        """(key, what is wrong) of values that only clash together, or None."""
        if p.fixed_s > p.s_max:
            return "fixed_s", f"{p.fixed_s} is more than [leader] s_max = {p.s_max}"
        return None

    @staticmethod
    def has_initial_leader(p) -> bool:
        """A designated initial leader (drawn from the seed, or leader_id), but
        for an election from the start."""
        return p.election != "start"

    @staticmethod
    def waits_for_final(p) -> bool:
        """Under decision.steady = "leader-final" the run ends one steady
        window after the leader's own final decision: only while s adapts."""
        return not p.fixed_s

    @staticmethod
    def summary(p, last, leader_changes) -> dict:
        """The result's own keys, from the last tick's telemetry."""
        leaders = [t for t in last if t.role == ROLE_LEADER]
        return {"final_s": leaders[0].s if leaders else max((t.s for t in last), default=None),
                "leader_changes": leader_changes}

    @staticmethod
    def fixed_s(p) -> int:
        """The run's fixed s (0: adaptive), for reports."""
        return p.fixed_s

    @classmethod
    def from_setup(cls, setup):
        return cls(setup.robot_id, setup.params, setup.rng, setup.opinion,
                   setup.robot_id == setup.leader_id, setup.strategy_params)

    def __init__(self, robot_id, params, rng, opinion, is_leader: bool, own=None):
        super().__init__(robot_id, params, rng, opinion)
        # its own Params (setup.strategy_params); built directly (tests), the
        # run's [leader] section
        p = own if own is not None else params.leader
        self.lp = p
        self.timeout = p.hop_timeout_s * self.tick_rate
        self.leader_id = None
        self.hop = None
        self.age = 0                      # ticks since the route was last supported
        self.s = p.fixed_s or 1
        self.member = False
        self.role_remaining = 0           # evaluate the role on the first tick
        self.is_leader = False
        self.evaluation = None
        self.elections = p.election != "off"
        self.election_timeout = p.election_timeout_s * self.tick_rate
        self.settle = p.election_settle_s * self.tick_rate
        # ticks since the freshest heartbeat of leader_id. With a designated
        # leader a robot first assumes it exists (its heartbeat is on its way);
        # with "start" there is none: everyone has lost it at once.
        self.beat = self.election_timeout + 1 if p.election == "start" else 0
        self.candidate = None             # best candidate id known in an election ...
        self.candidate_age = 0            # ... the age of that information ...
        self.candidate_since = 0          # ... and since when it is the best
        self.now = 0
        self.last_tick = None             # the tick of the last step (see resume)
        if is_leader:
            self.lead()

    @property
    def lost(self) -> bool:
        """No live heartbeat: no leader known, or silent for the timeout."""
        return self.beat > self.election_timeout

    def lead(self):
        self.is_leader, self.leader_id = True, self.id
        self.hop, self.age, self.beat = self.lp.leader_hop, 0, 0
        self.evaluation = LeaderEvaluation(self.lp, self.tick_rate)
        self.s = self.evaluation.s
        self.candidate = None
        self.member = True

    def follow(self, leader: int, beat: int, s: int):
        """Take ``leader`` (a leader hearing a better one abdicates): a new
        structure, so no route yet, and its s."""
        if self.is_leader:
            self.is_leader, self.evaluation = False, None
        self.leader_id, self.beat, self.hop, self.s = leader, beat, None, s
        self.candidate = None

    def update_leader(self, inbox):
        """Heartbeats, merges and the hop route, from this tick's inbox."""
        if self.is_leader:
            self.hop, self.age, self.beat = self.lp.leader_hop, 0, 0
            self.s = self.evaluation.s
        else:
            self.beat += 1
            self.age += 1
        live = self.election_timeout
        timeout = self.timeout
        # attributes read for every message, as locals (follow() changes
        # leader_id and is_leader: they are read again after it)
        leader_id, is_leader = self.leader_id, self.is_leader
        best = None
        for m in inbox:
            pl = m[3]
            leader = pl.get("L")
            if leader is None:
                continue
            beat = pl["b"] + 1
            if leader != leader_id:
                if beat > live:
                    continue              # dead news
                if is_leader:
                    if leader < self.id:
                        continue          # a lower-valued leader: it will follow us
                elif not (leader_id is None or self.lost or leader > leader_id):
                    continue              # ours is live and higher-valued
                self.follow(leader, beat, pl["s"])
                leader_id, is_leader = self.leader_id, self.is_leader
                best = None               # routes heard so far were the old leader's
            elif beat < self.beat:
                self.beat = beat
            if is_leader:
                continue
            h = pl.get("h")
            if h is None:
                continue
            a = pl["a"]
            if a >= timeout:
                continue
            route = (h + 1, a + 1, pl["s"])
            if best is None or route < best:
                best = route
        if self.is_leader:
            return
        # ``age`` is how old the leader's information behind our hop count is:
        # it grows by one per tick and per hop, so routes that only support
        # each other (the leader gone) age out instead of counting to infinity.
        # s comes with the route: it is the leader's s as recent as the route.
        if best is not None and best[0] <= self.lp.max_hops:
            if self.hop is None or best[0] < self.hop or self.age > self.timeout:
                self.hop, self.age, s = best
            elif best[0] == self.hop and best[1] <= self.age:
                _, self.age, s = best
            else:
                s = self.s
            if not self.lp.fixed_s:
                self.s = s
        if self.hop is not None and self.age > self.timeout:
            self.hop = None

    def update_election(self, inbox):
        """Extrema-finding among the robots that lost their leader."""
        if self.is_leader or not self.elections:
            return
        if not self.lost:
            self.candidate = None
            return
        if self.candidate is not None:
            self.candidate_age += 1
        for m in inbox:
            e = m[3].get("E")
            if e is None:
                continue
            cand, age = e[0], e[1] + 1
            if self.candidate is None or cand > self.candidate or (
                    cand == self.candidate and age < self.candidate_age):
                if cand != self.candidate:
                    self.candidate_since = self.now
                self.candidate, self.candidate_age = cand, age
        # news of a better candidate that went quiet (it found a leader, or
        # left) ages out, and the robot stands again
        if self.candidate is not None and self.candidate_age > self.settle:
            self.candidate = None
        if self.candidate is None or self.candidate < self.id:
            self.candidate, self.candidate_age, self.candidate_since = self.id, 0, self.now
        elif self.candidate == self.id:
            self.candidate_age = 0
            if self.now - self.candidate_since >= self.settle:
                self.lead()

    def resume(self, missed: int):
        """Back after ``missed`` ticks without a step (the robot was down: it
        neither moved nor communicated). The information it holds aged while
        it was away: the paper's "time since its last disconnection" counts
        the spell, so a robot that was down cannot hand the swarm a heartbeat
        or a route that looks as young as when it stopped (measured before
        this: the freshest heartbeat in the swarm never aged past 7.4 s while
        the leader was down for 57 s, so no election ever took over)."""
        self.now += missed
        self.beat += missed
        self.age += missed
        if self.candidate is not None:
            self.candidate_age += missed

    def step(self, sense, inbox) -> Output:
        tick = sense.tick
        if self.last_tick is not None and tick > self.last_tick + 1 and not self.is_leader:
            self.resume(tick - self.last_tick - 1)
        self.last_tick = tick
        self.now += 1
        self.update_leader(inbox)
        self.update_election(inbox)
        self.role_remaining -= 1
        if self.role_remaining <= 0:
            self.role_remaining = exp_ticks(self.rng, self.lp.role_mean_s * self.tick_rate)
            was = self.member
            self.member = self.is_leader or (self.hop is not None and self.hop <= self.s)
            if self.member and not was:
                self.dmvd.start()
        diss = False
        if self.member:
            dmvd = self.dmvd
            # DMVD listens only while disseminating and the leader's evaluation
            # always: the inbox is not scanned for an exploring follower
            heard = (disseminated(inbox) if self.evaluation is not None
                     or dmvd.state == DISSEMINATE else ())
            # (before this tick's DMVD step, as the authors' code reads its
            # packets before it updates its state)
            collecting = not self.lp.collect_while_disseminating or dmvd.state == DISSEMINATE
            diss = dmvd.step(ground_colour(sense.ground, self.rng), heard)
            if self.evaluation is not None:
                self.evaluation.step(self.dmvd.opinion, heard if collecting else ())
                self.s = self.evaluation.s
        command = self.walk.step(sense.proximity)
        op = self.dmvd.opinion
        broadcast = {}
        if self.leader_id is not None and not self.lost:
            broadcast = {"L": self.leader_id, "b": self.beat, "s": self.s}
            if self.hop is not None:
                # the leader's neighbours are at hop 1 whatever hop the leader
                # counts itself at (leader_hop)
                broadcast["h"] = 0 if self.is_leader else self.hop
                broadcast["a"] = self.age
        if self.candidate is not None:
            broadcast["E"] = [self.candidate, self.candidate_age]
        if diss:
            broadcast["o"] = op
            broadcast["d"] = 1
        role = ROLE_LEADER if self.is_leader else (ROLE_DM if self.member else ROLE_IDLE)
        final = self.evaluation.final if self.evaluation is not None else None
        return make_output((command, broadcast or None,
                            make_telemetry((op, role, self.s, None, final))))
