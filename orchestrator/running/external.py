"""The emulator of a run spread over several machines: an engine, so it
lives with the engines (deployment gives it the id claims it serves).

``subcdm run --connect tcp/ROUTER:7447 --run-id RUN --external-agents
[--external-world]`` starts no robot processes (and, with
``--external-world``, no world or range gate): it serves the run's config and
a claim queryable for robot ids (orchestrator/deployment/claims.py) and waits for the
processes started elsewhere to join (``python -m subcdm.agent`` / ``subcdm.agent.launcher``
/ ``subcdm.world`` / ``subcdm.world.gate_node`` with the same router and run id).

On top of the emulator's result it says what became of every robot lost
mid-run (a cut link, a dead host): ``lost_robot_outcomes`` maps each lost id
to ``"rejoined"`` (it came back during the run; it carries on with the
controller state it had) or ``"lost"``; ``rejoined_robots`` lists each return
with its tick and wall time. Both are the gate's word (world/gate_node.py
Membership, the one authority on who is lost: its final status's ``back``),
not a rule of this process's.
"""
from __future__ import annotations

import os
import time

from subcdm.core import protocol as P
from subcdm.orchestrator.deployment.claims import IdClaims, read_passwords
from subcdm.orchestrator.running.emulator import Emulator


class ExternalEmulator(Emulator):
    def __init__(self, cfg, spawn_world=True, spawn_agents=True, credentials=None, **kw):
        super().__init__(cfg, spawn_agents=spawn_agents, **kw)
        self.spawn_world = spawn_world
        self.rejoined = []
        path = credentials or os.environ.get("SUBCDM_CREDENTIALS")
        robots = {u: p for u, p in read_passwords(path).items() if u.startswith("robot-")}
        self.claims = IdClaims(self.run_id, cfg.robots, self._alive_robot_ids, passwords=robots)

    def _alive_robot_ids(self) -> set:
        with self.lock:
            return {int(r) for r in self.alive["agent"]}

    def _open(self):
        super()._open()
        self.handles.append(self.session.declare_queryable(P.key(self.run_id, "claim"),
                                                           self.claims.on_query))

    def _spawn(self):
        if self.spawn_world:
            return super()._spawn()
        self._t_spawn = time.perf_counter()
        if self.spawn_agents:
            for rid in range(self.cfg.robots):
                self._check_stop()
                self._spawn_agent(rid)

    def run(self) -> dict:
        result = super().run()
        with self.lock:
            self.rejoined = self._returns_in_run(self.statuses.get("gate", {}))
            outcomes = {}
            for x in self.lost:
                rid = x["id"]
                back = (sum(1 for r in self.rejoined if r["id"] == rid)
                        >= sum(1 for l in self.lost if l["id"] == rid))
                outcomes[str(rid)] = "rejoined" if back else "lost"
            result["rejoined_robots"] = list(self.rejoined)
            result["lost_robot_outcomes"] = dict(sorted(outcomes.items(), key=lambda kv: int(kv[0])))
            result["external"] = {"world": not self.spawn_world, "agents": not self.spawn_agents}
            result["claims"] = {"granted": len(self.claims.by_nonce),
                                "refused": self.claims.refused}
        return result

    def _returns_in_run(self, status) -> list:
        """The returns of lost robots the gate recorded (its final status's
        ``back``) before the run ended, each {"id", "tick", "seen_at"}; none
        without its final word (every lost robot stays lost). Call with the lock held."""
        back = status.get("back")
        if not isinstance(back, list):
            return []
        lost = {x["id"] for x in self.lost}
        return [{"id": x["id"], "tick": max(x["tick"], 0), "seen_at": x["time"]}
                for x in back
                if isinstance(x, dict) and x.get("id") in lost and type(x.get("tick")) is int
                and isinstance(x.get("time"), (int, float))
                and (self.stop_time is None or x["time"] < self.stop_time)]


def make_emulator(cfg, *, connect=None, run_id=None, external_agents=False,
                  external_world=False, **kw):
    """The Emulator of a run: plain, or one that waits for processes started
    elsewhere (and serves robot ids to claim) when some are external or the
    run id is fixed (processes started elsewhere need it)."""
    if run_id:
        kw["run_id"] = run_id
    if not (external_agents or external_world or run_id):
        return Emulator(cfg, connect=connect, **kw)
    return ExternalEmulator(cfg, connect=connect, spawn_world=not external_world,
                            spawn_agents=not external_agents, **kw)
