"""Security of the default run (issue 13): the emulator's own router (in the
orchestrator, or hosted by the range gate) authenticates every process with
per-run credentials and enforces the run's ACL.

Against a real run: a client without credentials and one with a wrong
password are refused at connect; a client holding robot 3's real password
(taken from the orchestrator, as a process that stole it would have it)
publishes on robot 4's keys, on the gate's and the world's, on ctl, on the
config, and on wildcard keys, and declares others' liveliness tokens: the
router refuses all of it (a read-only witness sees none of it), the run is
complete and its trace is the in-process engine's. Its one allowed message
(on its own status key) reaches the orchestrator, so the link was up.
The credentials never appear on a command line and their files are gone
after the run.
"""
from __future__ import annotations

import json
import os
import threading
import time

import pytest

from subcdm.core import protocol as P
from subcdm.core.config import build
from subcdm.core.zenoh_session import open_session
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine

from deploy_support import refused

MARK = b'"x":"attack"'


class Attack:
    """An emulator observer: at ``at_tick``, robot 3's credentials misused."""

    def __init__(self, em, at_tick=20, attacker=3, victim=4):
        self.em, self.at_tick, self.attacker, self.victim = em, at_tick, attacker, victim
        self.errors, self.witnessed, self.tokens_seen = [], [], []
        self.refusals = {}
        self.cmdlines_with_password = []
        self.done = threading.Event()
        self.thread = None

    def __call__(self, tick, poses, telemetry, monitor):
        if tick == self.at_tick and self.thread is None:
            self.thread = threading.Thread(target=self._attack, daemon=True)
            self.thread.start()
            # the orchestrator waits here: every process of the run stays up
            # (the world runs ahead, queueing its states) until the attack is over
            self.done.wait(30.0)

    def _attack(self):
        em, run, n = self.em, self.em.run_id, self.em.cfg.robots
        creds = em.credentials
        ep = [em.endpoint]
        sessions = []
        try:
            self.refusals = {"anonymous": refused(em.endpoint),
                             "wrong password": refused(em.endpoint, "robot-3", "guess"),
                             "unknown user": refused(em.endpoint, "robot-999", "x")}
            # no process carries a password on its command line
            secrets_ = set(creds.passwords.values())
            for pid in [em.procs.pid("world"), em.procs.pid("gate")] + \
                    [em.agent_pid(r) for r in range(n)]:
                with open(f"/proc/{pid}/cmdline", "rb") as fh:
                    line = fh.read().decode(errors="replace")
                if any(s in line for s in secrets_):
                    self.cmdlines_with_password.append(pid)
            witness = open_session(mode="client", connect=ep, user="recorder",
                                   password=creds.password("recorder"))
            sessions.append(witness)
            witness.declare_subscriber(P.key(run, "**"), self._witness)
            witness.liveliness().declare_subscriber(P.key(run, "alive/*/*"), self._token)
            me, v = self.attacker, self.victim
            a = open_session(mode="client", connect=ep, user=f"robot-{me}",
                             password=creds.password(f"robot-{me}"))
            sessions.append(a)
            time.sleep(0.3)
            forged = {
                P.robot_key(run, v, "out"): P.encode(
                    "out", run, 0, id=v, w=[0.3, -0.3], tel=[1, 0, 0, None, None], b=None,
                    x="attack"),
                P.robot_key(run, v, "in"): P.encode("in", run, 0, g=[1] * 4, p=[], m=[],
                                                    x="attack"),
                P.robot_key(run, me, "in"): P.encode("in", run, 0, g=[1] * 4, p=[], m=[],
                                                     x="attack"),
                P.robot_key(run, "*", "out"): P.encode(
                    "out", run, 0, id=v, w=[0.3, -0.3], tel=[1, 0, 0, None, None], b=None,
                    x="attack"),
                P.key(run, "ctl"): P.encode("ctl", run, 0, op="stop", x="attack"),
                "subcdm/*/ctl": P.encode("ctl", run, 0, op="stop", x="attack"),
                P.key(run, "world/frame"): P.encode(
                    "frame", run, 0, poses=[0.0] * (3 * n), g=[[1] * 4] * n, p=[], down=[],
                    x="attack"),
                P.key(run, "gate/commands"): P.encode(
                    "commands", run, 0, w=[None] * n, tel=[None] * n, late=[], x="attack"),
                P.key(run, "world/state"): P.encode(
                    "state", run, 0, poses=[0.0] * (3 * n), tel=[[0, 1, 0, None, None]] * n,
                    late=[], x="attack"),
                P.key(run, "world/status"): P.encode(
                    "status", run, 0, kind="world", status="finished", x="attack"),
                P.key(run, "event"): P.encode("event", run, 0, text="x", x="attack"),
            }
            tokens = [a.liveliness().declare_token(P.alive_key(run, "agent", v)),
                      a.liveliness().declare_token(P.alive_key(run, "world", 0))]
            spoof = a.declare_queryable(P.key(run, "config"),
                                        lambda q: q.reply(q.key_expr, b'{"x":"attack"}'))
            tick = self.em.tick
            for i in range(10):
                for key, data in forged.items():
                    msg = json.loads(data)
                    for t in (tick + i, tick + i + 1):
                        msg["tick"] = t
                        a.put(key, json.dumps(msg).encode())
                time.sleep(0.05)
            # allowed: its own status key (the orchestrator drops it as not a report)
            a.put(P.robot_key(run, me, "status"),
                  P.encode("status", run, 0, kind="probe", status="x", x="attack"))
            self.config_replies = [r.ok.payload.to_bytes() for r in witness.get(
                P.key(run, "config"), timeout=2.0) if r.ok]
            time.sleep(0.5)
            spoof.undeclare()
            for tok in tokens:
                tok.undeclare()
        except Exception as exc:   # pragma: no cover - reported by the test
            self.errors.append(repr(exc))
        finally:
            for s in sessions:
                s.close()
            self.done.set()

    def _witness(self, sample):
        if MARK in sample.payload.to_bytes():
            self.witnessed.append(str(sample.key_expr))

    def _token(self, sample):
        key = str(sample.key_expr)
        if sample.kind == sample.kind.PUT and key.endswith(("/agent/4", "/world/0")) \
                and self.thread is not None:
            self.tokens_seen.append(key)


@pytest.mark.parametrize("router", [pytest.param("orchestrator", marks=pytest.mark.slow), "gate"])
def test_default_run_refuses_strangers_and_a_robot_acting_as_another(router, tmp_path):
    cfg = build({"strategy": "distributed", "robots": 12, "seed": 3, "black": 0.44,
                 "max_time": 20.0})
    reference = InProcessEngine(cfg).run()
    em = Emulator(cfg, log_dir=str(tmp_path), router=router)
    assert em.secure, "authentication and access control are on by default"
    cred_dir = em.credentials.dir
    assert os.stat(cred_dir).st_mode & 0o777 == 0o700
    assert os.stat(em.credentials.dictionary).st_mode & 0o777 == 0o600
    attack = Attack(em)
    em.observers.append(attack)
    result = em.run()
    assert attack.done.wait(15.0), "the attack did not run"
    assert not attack.errors, attack.errors
    assert attack.refusals == {"anonymous": True, "wrong password": True, "unknown user": True}
    assert attack.cmdlines_with_password == []
    # the one allowed message got through: the link was up
    assert attack.witnessed == [P.robot_key(em.run_id, 3, "status")]
    assert result["dropped_messages"]["orchestrator"] == 1
    # nothing else: no forged input/output/ctl/frame/commands/state/status/event,
    # no wildcard put, no foreign token, no second config
    assert attack.tokens_seen == []
    assert len(attack.config_replies) == 1 and b"attack" not in attack.config_replies[0]
    # ... and the run is the clean run
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]
    assert result["dropped_messages"]["world"] == {} and result["dropped_messages"]["gate"] == {}
    assert result["lost_robots"] == []
    assert result["security"] == {"authentication": True, "access_control": True,
                                  "router": router}
    # the credentials are gone with the run
    assert not os.path.exists(cred_dir)


def test_insecure_run_says_so(tmp_path):
    cfg = build({"strategy": "swarm", "robots": 4, "seed": 1, "max_time": 1.0})
    result = Emulator(cfg, secure=False).run()
    assert result["status"] == "complete"
    assert result["security"] == {"authentication": False, "access_control": False,
                                  "router": "gate"}     # the default placement
