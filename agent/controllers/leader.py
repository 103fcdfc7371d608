"""Leader-based SubCDM: a hop-count structure from a leader defines the subset.

Followers keep their shortest hop count to the leader, h = min(h, h_j + 1),
refreshed by any neighbour whose fresh route supports it and cleared after
``hop_timeout_s`` without support. S_DM = {h <= s}, re-evaluated every
Exp(tau_role). The leader collects opinions of disseminating neighbours and
raises s until k consecutive step decisions agree.
"""
from __future__ import annotations

from agent.controllers.base import Controller, disseminated
from agent.controllers.walk import exp_ticks
from core.messages import Output, Telemetry
from core.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER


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
    """Follower, candidate or leader. Routes and elections are ordered by
    (term, leader id): a newer term wins, then the higher id, so a leader
    elected while the old one was silent keeps its place when it returns."""

    def __init__(self, robot_id, params, rng, opinion, is_leader: bool):
        super().__init__(robot_id, params, rng, opinion)
        p = params.leader
        self.lp = p
        self.timeout = p.hop_timeout_s * self.tick_rate
        self.term = 0
        self.leader_id = None
        self.hop = None
        self.age = 0                      # ticks since the route was last supported
        self.s = p.fixed_s or 1
        self.member = False
        self.role_remaining = 0           # evaluate the role on the first tick
        self.is_leader = False
        self.evaluation = None
        # election state: best candidate (term, id) known, and since when
        self.candidate = None
        self.candidate_since = 0
        self.no_route = 0
        self.election_timeout = p.election_timeout_s * self.tick_rate
        if p.election == "start":
            self.candidate = (1, robot_id)   # everyone proposes itself at once
        self.settle = p.election_settle_s * self.tick_rate
        self.now = 0
        if is_leader:
            self.lead(0)

    def lead(self, term: int):
        self.is_leader, self.term, self.leader_id = True, term, self.id
        self.hop, self.age = self.lp.leader_hop, 0
        self.evaluation = LeaderEvaluation(self.lp, self.tick_rate)
        self.s = self.evaluation.s
        self.candidate = None
        self.member = True

    def follow(self, term: int, leader: int, s: int):
        """Switch to a better (term, leader); a leader hearing one abdicates."""
        if self.is_leader:
            self.is_leader, self.evaluation = False, None
        self.term, self.leader_id, self.hop, self.s = term, leader, None, s
        self.candidate = None

    def update_route(self, inbox):
        if self.is_leader:
            self.hop, self.age = self.lp.leader_hop, 0
            self.s = self.evaluation.s
        else:
            self.age += 1
        best = None
        for m in inbox:
            pl = m[3]
            election = pl.get("E")
            if election is not None:
                cand = (election[0], election[1])
                if self.candidate is None or cand > self.candidate:
                    if (self.leader_id is None or cand > (self.term, self.leader_id)) \
                            and not self.is_leader:
                        self.candidate, self.candidate_since = cand, self.now
            h = pl.get("h")
            if h is None or pl.get("a", 0) >= self.timeout:
                continue
            mine = (self.term, self.leader_id if self.leader_id is not None else -1)
            theirs = (pl.get("T", 0), pl["L"])
            if theirs < mine:
                continue                  # a stale leader's structure
            if theirs > mine:
                self.follow(theirs[0], theirs[1], pl["s"])
            if self.is_leader:
                continue
            if pl["s"] > self.s and not self.lp.fixed_s:
                self.s = pl["s"]
            route = (h + 1, pl.get("a", 0) + 1)
            if best is None or route < best:
                best = route
        if self.is_leader:
            return
        # ``age`` is how old the leader's information behind our hop count is:
        # it grows by one per tick and per hop, so routes that only support
        # each other (the leader gone) age out instead of counting to infinity.
        if best is not None and best[0] <= self.lp.max_hops:
            if self.hop is None or best[0] < self.hop or self.age > self.timeout:
                self.hop, self.age = best
            elif best[0] == self.hop:
                self.age = min(self.age, best[1])
            if self.candidate is not None and self.candidate <= (self.term, self.leader_id):
                self.candidate = None     # a leader at least as good exists: join it
        if self.hop is not None and self.age > self.timeout:
            self.hop = None

    def update_election(self):
        """Extrema-finding: a robot without a route for too long proposes
        (newer term, own id); candidates flood, the largest wins; a robot that
        stays the best candidate for the settle time becomes the leader."""
        if self.is_leader:
            return
        self.no_route = self.no_route + 1 if self.hop is None else 0
        if self.candidate is None and self.no_route > self.election_timeout:
            self.candidate, self.candidate_since = (self.term + 1, self.id), self.now
        if (self.candidate is not None and self.candidate[1] == self.id
                and self.now - self.candidate_since >= self.settle):
            self.lead(self.candidate[0])

    def step(self, sense, inbox) -> Output:
        self.now += 1
        self.update_route(inbox)
        self.update_election()
        self.role_remaining -= 1
        if self.role_remaining <= 0:
            self.role_remaining = exp_ticks(self.rng, self.lp.role_mean_s * self.tick_rate)
            was = self.member
            self.member = self.is_leader or (self.hop is not None and self.hop <= self.s)
            if self.member and not was:
                self.dmvd.start()
        diss = False
        if self.member:
            heard = disseminated(inbox)
            diss = self.dmvd.step(self.colour(sense), heard)
            if self.evaluation is not None:
                self.evaluation.step(self.dmvd.opinion, heard)
                self.s = self.evaluation.s
        command = self.walk.step(sense.proximity)
        op = self.dmvd.opinion
        broadcast = {"L": self.leader_id, "h": self.hop, "a": self.age, "s": self.s,
                     "T": self.term} if self.hop is not None else {}
        if self.candidate is not None:
            broadcast["E"] = list(self.candidate)
        if diss:
            broadcast["o"] = op
            broadcast["d"] = 1
        role = ROLE_LEADER if self.is_leader else (ROLE_DM if self.member else ROLE_IDLE)
        final = self.evaluation.final if self.evaluation is not None else None
        return Output(command, broadcast or None, Telemetry(op, role, self.s, None, final))
