"""The orchestrator of a run spread over several machines.

``subcdm run --connect tcp/ROUTER:7447 --run-id RUN --external-agents
[--external-world]`` starts no robot processes (and, with
``--external-world``, no world or range gate): it serves the run's config and
a claim queryable for robot ids (orchestrator/deployment/claims.py) and waits for the
processes started elsewhere to join (``python -m agent`` / ``agent.launcher``
/ ``world`` / ``world.gate_node`` with the same router and run id).

On top of the emulator's result it says what became of every robot lost
mid-run (a cut link, a dead host): ``lost_robot_outcomes`` maps each lost id
to ``"rejoined"`` (its liveliness token came back during the run; it carries
on with the controller state it had) or ``"lost"``; ``rejoined_robots``
lists each return with its tick and wall time.
"""
from __future__ import annotations

import os
import time

from core import protocol as P
from orchestrator.deployment.claims import IdClaims, read_passwords
from orchestrator.running.emulator import Emulator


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
                self._spawn_agent(rid)

    def _on_alive(self, sample):
        super()._on_alive(sample)
        parts = str(sample.key_expr).split("/")
        if len(parts) < 4 or parts[-2] != "agent" or sample.kind == sample.kind.DELETE:
            return
        try:
            rid = int(parts[-1])
        except ValueError:
            return
        with self.lock:
            losses = sum(1 for x in self.lost if x["id"] == rid)
            returns = sum(1 for x in self.rejoined if x["id"] == rid)
            if not self.stopping and losses > returns:
                self.rejoined.append({"id": rid, "tick": max(self.tick, 0), "seen_at": time.time()})

    def run(self) -> dict:
        result = super().run()
        with self.lock:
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


# -- the command line (orchestrator/cli_emulator.py) --------------------------
def add_flags(p):
    p.add_argument("--run-id", help="fixed run id (the processes started elsewhere need it; "
                                    "default: a new one)")
    p.add_argument("--external-agents", action="store_true",
                   help="start no robot processes: wait for them to join (python -m agent "
                        "or agent.launcher on any host, same router and run id)")
    p.add_argument("--external-world", action="store_true",
                   help="start no world or range-gate process: wait for them to join")
    p.add_argument("--start-timeout", type=float,
                   help="seconds to wait for every process to join (emulator.start_timeout_s)")


def check_flags(args):
    """The flags' own errors (exit 2), before anything starts."""
    from core.config import ConfigError
    if getattr(args, "run_id", None):
        try:
            P.root(args.run_id)
        except ValueError as exc:
            raise ConfigError(f"--run-id: {exc}") from None
    external = getattr(args, "external_agents", False) or getattr(args, "external_world", False)
    if external and not getattr(args, "connect", None):
        raise ConfigError("--external-agents/--external-world need --connect "
                          "tcp/HOST:7447, a router the other processes can reach (the embedded "
                          "one listens on a random loopback port)")


def emulator_for(args, cfg, **kw):
    """The Emulator for ``subcdm run``'s flags (plain, or one that waits for
    processes started elsewhere)."""
    from core.config import build
    check_flags(args)
    if getattr(args, "connect", None):
        os.environ.setdefault("SUBCDM_USER", "orchestrator")   # its Zenoh user (deploy/README.md)
    else:
        # The embedded router has no authentication, and a Zenoh client that
        # presents a user/password to such a router is refused (measured with
        # zenoh 1.10): the children it spawns must not use credentials.
        for name in ("SUBCDM_CREDENTIALS", "SUBCDM_PASSWORD"):
            os.environ.pop(name, None)
    if getattr(args, "start_timeout", None) is not None:
        cfg = build({"emulator": {"start_timeout_s": args.start_timeout}}, "command line", base=cfg)
    if getattr(args, "run_id", None):
        kw["run_id"] = args.run_id
    external = getattr(args, "external_agents", False) or getattr(args, "external_world", False)
    if not (external or getattr(args, "run_id", None)):
        return Emulator(cfg, **kw)
    return ExternalEmulator(cfg, spawn_world=not args.external_world,
                            spawn_agents=not args.external_agents, **kw)
