"""Access control of the deploy/ router config (issue 6): against a router
running deploy/zenoh/router.json5 (zenohd, and the embedded Python router
as subcdm.orchestrator.deployment.router), a client holding robot 3's credentials tries to
publish on robot 4's keys, on the control key and on the world's keys, to
declare others' liveliness tokens, to serve the run's config and to eavesdrop
on robot 4. The router refuses all of it: a witness allowed to see everything
sees none of it, the eavesdropper receives nothing, and the run's trace is
the in-process engine's. Its one allowed message (on its own status key)
gets through, so the attack did reach the router. Two topologies: every
process spawned by the orchestrator (zenohd), and the compose/Kubernetes one
(python router): world and gate with only their own credentials, robots with
only the ``claim`` credential, each given its id and password on claiming."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest

from subcdm.core import protocol as P
from subcdm.core.zenoh_session import open_session
from deploy_support import (credentials, free_port, measured, refused, router_argv, stop,
                            wait_listening)
from deploy_support import zenohd  # noqa: F401  (fixture)
from subcdm.core.config import build
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.orchestrator.running.external import ExternalEmulator

MARK = b'"x":"attack"'


class Attack:
    """Robot 3's credentials misused while the run goes on, and a witness
    (the read-only recorder user: allowed to receive everything) watching the
    run's keys."""

    def __init__(self, endpoint, run, passwords, robots, attacker=3, victim=4, at_tick=15):
        self.run, self.attacker, self.victim, self.at_tick = run, attacker, victim, at_tick
        self.robots = robots
        self.witnessed = []          # (key, kind) of every attack message the witness saw
        self.tokens_seen = []
        self.eavesdropped = 0
        self.errors = []
        self.done = threading.Event()
        self.thread = None
        ep = [endpoint]
        self.witness = open_session(mode="client", connect=ep, user="recorder",
                                    password=passwords["recorder"])
        self.attacker_s = open_session(mode="client", connect=ep, user=f"robot-{attacker}",
                                       password=passwords[f"robot-{attacker}"])
        self.claimer = open_session(mode="client", connect=ep, user="claim",
                                    password=passwords["claim"])
        w = self.witness
        self.handles = [
            w.declare_subscriber(P.key(run, "**"), self._witness),
            # (alive/*/*: what the recorder user may watch; alive/** is refused)
            w.liveliness().declare_subscriber(P.key(run, "alive/*/*"), self._token),
        ]
        for a in (self.attacker_s, self.claimer):
            for key in (P.robot_key(run, victim, "in"), P.robot_key(run, victim, "out"),
                        P.key(run, "world/frame"), P.key(run, "gate/commands"),
                        P.key(run, "**"), "**"):
                self.handles.append(a.declare_subscriber(key, self._eavesdrop))

    def _witness(self, sample):
        if MARK in sample.payload.to_bytes():
            self.witnessed.append(str(sample.key_expr))

    def _token(self, sample):
        key = str(sample.key_expr)
        if key.endswith(("/agent/50", "/world/1")):
            self.tokens_seen.append(key)

    def _eavesdrop(self, sample):
        if MARK not in sample.payload.to_bytes():   # its own puts loop back locally
            self.eavesdropped += 1

    def __call__(self, tick, poses, telemetry, monitor):   # an emulator observer
        if tick == self.at_tick and self.thread is None:
            self.thread = threading.Thread(target=self._attack, args=(tick,), daemon=True)
            self.thread.start()

    def _attack(self, tick):
        try:
            run, v, me = self.run, self.victim, self.attacker
            a = self.attacker_s
            n = self.robots
            forged = {
                P.robot_key(run, v, "out"): lambda t: P.encode(
                    "out", run, t, id=v, w=[0.3, -0.3], tel=[1, 0, 0, None, None], b=None,
                    x="attack"),
                P.robot_key(run, v, "in"): lambda t: P.encode(
                    "in", run, t, g=[1, 1, 1, 1], p=[], m=[], x="attack"),
                P.robot_key(run, me, "in"): lambda t: P.encode(
                    "in", run, t, g=[1, 1, 1, 1], p=[], m=[], x="attack"),
                P.robot_key(run, "*", "out"): lambda t: P.encode(          # a wildcard put
                    "out", run, t, id=v, w=[0.3, -0.3], tel=[1, 0, 0, None, None], b=None,
                    x="attack"),
                P.key(run, "ctl"): lambda t: P.encode("ctl", run, t, op="stop", x="attack"),
                "subcdm/*/ctl": lambda t: P.encode("ctl", run, t, op="stop", x="attack"),
                P.key(run, "world/frame"): lambda t: P.encode(
                    "frame", run, t, poses=[0.0] * (3 * n), g=[[1, 1, 1, 1]] * n, p=[], down=[],
                    x="attack"),
                P.key(run, "gate/commands"): lambda t: P.encode(
                    "commands", run, t, w=[None] * n, tel=[None] * n, late=[], x="attack"),
                P.key(run, "world/state"): lambda t: P.encode(
                    "state", run, t, poses=[0.0] * (3 * n), tel=[[0, 1, 0, None, None]] * n,
                    late=[], x="attack"),
                P.key(run, "world/status"): lambda t: P.encode(
                    "status", run, t, kind="world", status="finished", x="attack"),
                P.key(run, "event"): lambda t: P.encode("event", run, t, text="x", x="attack"),
            }
            # the shared claim credential may only claim: it tries all the same
            c = self.claimer
            tokens, spoofs = [], []
            for s in (a, c):
                tokens += [s.liveliness().declare_token(P.alive_key(run, "agent", 50)),
                           s.liveliness().declare_token(P.alive_key(run, "world", 1))]
                spoofs.append(s.declare_queryable(
                    P.key(run, "config"), lambda q: q.reply(q.key_expr, b'{"x":"attack"}')))
            for i in range(10):
                for key, make in forged.items():
                    for t in (tick + i, tick + i + 1):
                        a.put(key, make(t))
                        c.put(key, make(t))
                c.put(P.robot_key(run, v, "status"),
                      P.encode("status", run, tick, kind="probe", status="x", x="attack"))
                time.sleep(0.05)
            # nor read the run's config (it carries nothing secret, but the
            # claim user needs only its claim)
            # what it may do: claim (a malformed claim here, answered with an
            # error by the orchestrator of the external topology): its link is up
            self.claim_answers = [r.err is not None for r in c.get(
                P.key(run, "claim"), payload=b"{}", timeout=2.0)]
            # (its own spoofing queryable answers it locally: not the run's)
            self.claimer_config_replies = [
                r.ok.payload.to_bytes() for r in c.get(P.key(run, "config"), timeout=2.0)
                if r.ok is not None and MARK not in r.ok.payload.to_bytes()]
            # allowed: robot 3's own status key (the orchestrator drops it as
            # not a report, and counts it)
            a.put(P.robot_key(run, me, "status"),
                  P.encode("status", run, tick, kind="probe", status="x", x="attack"))
            replies = [r.ok.payload.to_bytes() for r in self.witness.get(P.key(run, "config"),
                                                                         timeout=2.0) if r.ok]
            self.config_replies = replies
            time.sleep(0.5)
            for h in spoofs + tokens:
                h.undeclare()
        except Exception as exc:   # pragma: no cover - reported by the test
            self.errors.append(repr(exc))
        finally:
            self.done.set()

    def close(self):
        for h in self.handles:
            try:
                h.undeclare()
            except Exception:
                pass
        for s in (self.witness, self.attacker_s, self.claimer):
            s.close()


def start_external(endpoint, run_id, creds, robots, tmp_path) -> dict:
    """The compose/Kubernetes topology: world and gate as processes of their
    own, each with only its own credential, and robots that hold only the
    ``claim`` credential (they get their id and password from the orchestrator)."""
    procs = {}
    for name, argv in (("world", ["-m", "subcdm.world"]), ("gate", ["-m", "subcdm.world.gate_node"]),
                       ("robots", ["-m", "subcdm.agent.launcher", "--claim", str(robots)])):
        env = dict(os.environ, SUBCDM_CREDENTIALS=creds["claim" if name == "robots" else name])
        env.pop("SUBCDM_USER", None)
        procs[name] = subprocess.Popen(
            [sys.executable, *argv, "--connect", endpoint, "--run", run_id], env=env,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=open(tmp_path / f"{name}.log", "wb"), start_new_session=True)
    return procs


@pytest.mark.timeout(3600)   # a fresh machine first builds zenohd (~8-40 min)
@pytest.mark.slow          # real routers and runs (the fast tier: test_security.py's ACL run)
@pytest.mark.parametrize("kind,topology", [("zenohd", "spawned"), ("python", "external")])
def test_robot_credentials_cannot_publish_on_other_keys(kind, topology, tmp_path, monkeypatch,
                                                         request):
    zenohd_bin = request.getfixturevalue("zenohd") if kind == "zenohd" else None
    creds = credentials(tmp_path)
    passwords = dict(line.rstrip("\n").split(":", 1) for line in open(creds["router"]))
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(tmp_path / "router.log", "wb")
    router = subprocess.Popen(router_argv(kind, endpoint, creds["router"], zenohd_bin),
                              stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)
    attack = None
    others, codes = {}, {}
    try:
        wait_listening("127.0.0.1", port, router)
        # no credentials, a wrong password, an unknown user: refused at the door
        assert refused(endpoint)
        assert refused(endpoint, "robot-3", "not-the-password")
        assert refused(endpoint, "robot-1000", "x")

        cfg = build({"strategy": "distributed", "robots": 12, "seed": 3, "black": 0.44,
                     "max_time": 20.0})
        reference = InProcessEngine(cfg).run()
        monkeypatch.setenv("SUBCDM_USER", "orchestrator")
        if topology == "spawned":
            # the processes it spawns find their own lines (a user is a role)
            monkeypatch.setenv("SUBCDM_CREDENTIALS", creds["router"])
            em = Emulator(cfg, connect=endpoint)
        else:
            monkeypatch.setenv("SUBCDM_CREDENTIALS", creds["orchestrator"])
            em = ExternalEmulator(cfg, connect=endpoint, run_id=f"acl-{os.getpid()}",
                                  spawn_world=False, spawn_agents=False)
            others = start_external(endpoint, em.run_id, creds, cfg.robots, tmp_path)
        attack = Attack(endpoint, em.run_id, passwords, cfg.robots)
        em.observers.append(attack)
        t0 = time.monotonic()
        result = em.run()
        for name, p in others.items():
            codes[name] = p.wait(15)
        measured(f"ACL run through {kind}, {topology} ({cfg.robots} robots, "
                 f"{cfg.max_ticks} ticks)",
                 f"{time.monotonic() - t0:.1f} s")
        assert attack.done.wait(10.0), "the attack did not run"
        assert not attack.errors, attack.errors
    finally:
        if attack is not None:
            attack.close()
        for p in others.values():
            stop(p)
        stop(router)
        log.close()

    # the one allowed message got through: the attacker's link was up
    assert attack.witnessed == [P.robot_key(em.run_id, 3, "status")]
    assert result["dropped_messages"]["orchestrator"] == 1
    # nothing else: no forged out/in/ctl/frame/commands/state/status/event, no
    # foreign liveliness token, no second config, nothing overheard
    assert attack.tokens_seen == []
    assert len(attack.config_replies) == 1 and b"attack" not in attack.config_replies[0]
    assert attack.eavesdropped == 0
    assert attack.claimer_config_replies == []
    # ... and the run is unaffected
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]
    assert result["ticks"] == reference["ticks"]
    assert result["dropped_messages"]["world"] == {}
    assert result["dropped_messages"]["gate"] == {}
    assert result["lost_robots"] == []
    if topology == "external":
        # every robot got its id and its own password from the orchestrator
        assert result["claims"] == {"granted": cfg.robots, "refused": 1}
        assert attack.claim_answers == [True], "the claim user's one allowed query"
        assert codes == {"world": 0, "gate": 0, "robots": 0}, "each ends cleanly with the run"
    print(json.dumps({"kind": kind, "witnessed": attack.witnessed}))


def test_the_python_router_takes_the_deploy_config_with_its_endpoint_and_dictionary(tmp_path):
    """subcdm.orchestrator.deployment.router's config: deploy/zenoh/router.json5 with
    the given listen endpoint, dictionary file and lease on top, as a router."""
    from deploy_support import ROUTER_CONFIG
    from subcdm.orchestrator.deployment.router import router_config
    conf = router_config(ROUTER_CONFIG, ["tcp/127.0.0.1:17447"], str(tmp_path / "d.txt"), 2500)

    def get(path):
        return json.loads(conf.get_json(path))
    assert get("mode") == "router"
    assert get("listen/endpoints") == ["tcp/127.0.0.1:17447"]
    assert get("transport/auth/usrpwd/dictionary_file") == str(tmp_path / "d.txt")
    assert get("transport/link/tx/lease") == 2500
    assert get("access_control/enabled") is True
