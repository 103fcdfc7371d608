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
from agent.messages import Output, Telemetry
from agent.params import ROLE_DM, ROLE_IDLE, ROLE_LEADER


class LeaderEvaluation:
    """The leader's subset evaluation: n_op, r_op, tau_op, k and the time limit."""

    __slots__ = ("p", "tick_rate", "s", "opinions", "hold", "hold_opinion",
                 "since_s", "decisions", "final", "events")

    def __init__(self, p, tick_rate: int):
        self.p, self.tick_rate = p, tick_rate
        self.s = 1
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
        if self.final is not None:
            return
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
    def __init__(self, robot_id, params, rng, opinion, is_leader: bool):
        super().__init__(robot_id, params, rng, opinion)
        p = params.leader
        self.lp = p
        self.is_leader = is_leader
        self.leader_id = robot_id if is_leader else None
        self.hop = p.leader_hop if is_leader else None
        self.age = 0                      # ticks since the route was last supported
        self.s = 1
        self.member = False
        self.role_remaining = 0           # evaluate the role on the first tick
        self.timeout = p.hop_timeout_s * self.tick_rate
        self.evaluation = LeaderEvaluation(p, self.tick_rate) if is_leader else None

    def update_route(self, inbox):
        if self.is_leader:
            self.hop, self.age = self.lp.leader_hop, 0
            self.s = self.evaluation.s
            return
        self.age += 1
        best = None
        for m in inbox:
            pl = m[3]
            h = pl.get("h")
            if h is None or pl.get("a", 0) >= self.timeout:
                continue
            leader = pl["L"]
            if self.leader_id is None:
                self.leader_id = leader
            elif leader != self.leader_id:
                if leader < self.leader_id:
                    continue
                self.leader_id, self.hop, self.s = leader, None, 1
            if pl["s"] > self.s:
                self.s = pl["s"]
            if best is None or h < best:
                best = h
        if best is not None and best + 1 <= self.lp.max_hops:
            if self.hop is None or best + 1 <= self.hop:
                self.hop, self.age = best + 1, 0
        if self.hop is not None and self.age > self.timeout:
            self.hop = None

    def step(self, sense, inbox) -> Output:
        self.update_route(inbox)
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
        broadcast = {"L": self.leader_id, "h": self.hop, "a": self.age, "s": self.s} \
            if self.hop is not None else {}
        if diss:
            broadcast["o"] = op
            broadcast["d"] = 1
        role = ROLE_LEADER if self.is_leader else (ROLE_DM if self.member else ROLE_IDLE)
        final = self.evaluation.final if self.evaluation is not None else None
        return Output(command, broadcast or None, Telemetry(op, role, self.s, None, final))
