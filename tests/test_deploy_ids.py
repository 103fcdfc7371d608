"""Robot ids and credentials for processes started anywhere (issue 6): id
specs, host-name ordinals, id ranges, the orchestrator's claim rules, the
credential files, and the launcher with one OS process per robot."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from subcdm.agent.identity import hostname_ordinal, parse_id_spec, parse_ids
from subcdm.core.zenoh_session import make_config, password_for
from subcdm.orchestrator.deployment.claims import IdClaims, read_passwords


def test_id_specs(monkeypatch):
    monkeypatch.delenv("SUBCDM_ROBOT_ID", raising=False)
    monkeypatch.delenv("SUBCDM_ROBOT_ID_OFFSET", raising=False)
    assert parse_id_spec("17") == (17, False, 17)
    assert parse_id_spec("claim") == (None, True, -1)
    assert parse_id_spec("claim:5") == (None, True, 5)
    monkeypatch.setenv("HOSTNAME", "subcdm-agent-42")
    assert parse_id_spec("hostname") == (42, False, 42)
    assert parse_id_spec("claim:hostname") == (None, True, 42)
    monkeypatch.setenv("SUBCDM_ROBOT_ID_OFFSET", "100")
    assert hostname_ordinal() == 142
    monkeypatch.setenv("SUBCDM_ROBOT_ID", "claim")
    assert parse_id_spec(None) == (None, True, -1)
    for bad in ("", "-1", "x", "claim:x"):
        monkeypatch.setenv("SUBCDM_ROBOT_ID", bad)
        with pytest.raises(ValueError):
            parse_id_spec(None)
    with pytest.raises(ValueError):
        hostname_ordinal("agent")
    assert hostname_ordinal("subcdm-agent-7.subcdm-agent.subcdm.svc") == 107


def test_id_ranges():
    assert parse_ids("0-3,7,9-10") == [0, 1, 2, 3, 7, 9, 10]
    assert parse_ids("5, 5, 4") == [4, 5]
    for bad in ("", "3-1", "-2", "a"):
        with pytest.raises(ValueError):
            parse_ids(bad)


def test_claims_grant_only_unclaimed_ids_and_one_per_claimant():
    alive = set()
    c = IdClaims("r", 4, lambda: set(alive), passwords={"robot-2": "pw2"})
    assert c.grant("n0000000") == 0
    assert c.grant("n0000000") == 0, "a retried claim (or a restart) gets the same id"
    assert c.grant("n1111111", want=2) == 2, "a wanted id, if free"
    assert c.grant("n2222222", want=2) == 1, "else the lowest free one"
    alive.add(3)                      # a fixed-id robot joined
    assert c.grant("n3333333") is None, "an alive id is not free"
    assert c.refused == 1
    # robot 0's claimant never joined: its id stays its own, never re-granted
    assert c.grant("n4444444", want=0) is None
    assert c.grant("n0000000") == 0
    # a claimant whose robot is alive gets nothing more: its password is not
    # handed to a second process with the same nonce
    alive.add(2)
    assert c.grant("n1111111") is None
    alive.discard(2)                  # it went down: its claimant may come back
    assert c.grant("n1111111") == 2
    assert c.refused == 3
    assert sorted(c.granted) == [0, 1, 2] and len(c.by_nonce) == 3


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_restarted_claiming_robot_gets_its_own_id_back(tmp_path):
    """Real claims over the embedded router: ``subcdm.agent.launcher --claim 4
    --restart`` joins a run; one robot is killed mid-run and restarted by the
    launcher as the same claimant (its slot's nonce): it gets its own id back
    and rejoins, and no fifth id is handed out."""
    import threading
    from subcdm.core.config import build
    from subcdm.orchestrator.running.external import ExternalEmulator
    from proctable import children_of, wait_until
    # long enough for the restart (~1-2 s wall) and no decision ending it first
    cfg = build({"strategy": "swarm", "robots": 4, "seed": 3, "max_time": 400.0,
                 "decision": {"hold_s": 10000.0}})
    # no authentication on the embedded router: the launcher here joins with no
    # credential (claims with credentials: test_deploy_acl.py, external topology)
    em = ExternalEmulator(cfg, spawn_agents=False, run_id=f"claims-{os.getpid()}", secure=False)
    launcher = {}

    def start_launcher():
        ep = wait_until(lambda: em.endpoint, 60)
        env = dict(os.environ)
        env.pop("SUBCDM_CREDENTIALS", None)          # the embedded router has no auth
        launcher["proc"] = subprocess.Popen(
            [sys.executable, "-m", "subcdm.agent.launcher", "--connect", ep, "--run", em.run_id,
             "--claim", "4", "--restart", "--log-dir", str(tmp_path / "logs")],
            env=env, stderr=subprocess.DEVNULL, start_new_session=True)
    killed = {}

    def kill_one(tick, poses, telemetry, monitor):
        if tick == 50 and not killed:
            kids = children_of(launcher["proc"].pid)
            pid = sorted(kids)[1]
            os.kill(pid, signal.SIGKILL)
            killed["pid"] = pid
    em.observers.append(kill_one)
    t = threading.Thread(target=start_launcher, daemon=True)
    t.start()
    try:
        result = em.run()
    finally:
        t.join(5)
        p = launcher.get("proc")
        if p is not None and p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    assert killed, "no robot was killed"
    assert result["status"] == "complete", result.get("error")
    [lost] = result["lost_robots"]
    assert result["lost_robot_outcomes"] == {str(lost["id"]): "rejoined"}
    assert result["claims"]["granted"] == 4, "the restart was the same claimant"


def test_credentials_files(tmp_path, monkeypatch):
    f = tmp_path / "c.txt"
    f.write_text("robot-1:pw:with:colons\nworld:w\n")
    monkeypatch.setenv("SUBCDM_CREDENTIALS", str(f))
    monkeypatch.delenv("SUBCDM_PASSWORD", raising=False)
    assert password_for("robot-1") == "pw:with:colons"
    assert password_for("robot-2") is None
    monkeypatch.setenv("SUBCDM_PASSWORD", "fallback")
    assert password_for("robot-2") == "fallback"
    assert read_passwords(str(f)) == {"robot-1": "pw:with:colons", "world": "w"}
    conf = make_config(mode="client", connect=["tcp/127.0.0.1:1"], user="world")
    assert '"world"' in conf.get_json("transport/auth/usrpwd/user")
    # a router never presents credentials
    conf = make_config(mode="router", listen=["tcp/127.0.0.1:1"], user="world")
    assert conf.get_json("transport/auth/usrpwd/user") == "null"


def _threads(pid: int) -> int:
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


@pytest.mark.parametrize("how", ["SIGTERM to the launcher", "Ctrl-C to the group"])
def test_launcher_runs_one_process_per_robot_and_stops_them(tmp_path, how):
    """No router listening: each robot waits to connect; SIGTERM to the
    launcher (or SIGINT to its process group) ends every one of them at once
    and the launcher exits 0. The signal comes once every robot is inside
    Zenoh's open() (its runtime threads exist), where a Python signal handler
    cannot run: such robots used to be SIGKILLed after the 3 s grace (exit 1;
    seen once on a loaded machine, where the robots got that far first)."""
    env = dict(os.environ, SUBCDM_CONNECT="tcp/127.0.0.1:9", PYTHONUNBUFFERED="1")
    env.pop("SUBCDM_CREDENTIALS", None)
    p = subprocess.Popen([sys.executable, "-m", "subcdm.agent.launcher", "--run", "lt1", "--ids", "0-2,5"],
                         env=env, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        from proctable import children_of, wait_until

        def robots_connecting():
            # (a child caught between fork and exec still has the launcher's argv)
            kids = {pid: argv for pid, argv in children_of(p.pid).items() if "--id" in argv}
            return kids if len(kids) == 4 and all(_threads(k) > 1 for k in kids) else None
        kids = wait_until(robots_connecting, 30, step=0.05)
        assert kids, f"the 4 robots did not start: {children_of(p.pid)}"
        ids = sorted(argv[argv.index("--id") + 1] for argv in kids.values())
        assert ids == ["0", "1", "2", "5"]
        assert all(argv[argv.index("--run") + 1] == "lt1" for argv in kids.values())
        t0 = time.monotonic()
        if how == "SIGTERM to the launcher":
            p.send_signal(signal.SIGTERM)
        else:
            os.killpg(p.pid, signal.SIGINT)
        assert p.wait(10) == 0, p.stderr.read()
        elapsed = time.monotonic() - t0
        assert elapsed < 2.0, f"the robots took {elapsed:.1f} s: killed after the grace?"
        for pid in kids:
            assert not os.path.exists(f"/proc/{pid}") or open(f"/proc/{pid}/stat").read().split()[2] == "Z"
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


# -- claimant nonces that another credential holder cannot predict -----------------
def test_a_claimant_nonce_is_random_unless_given_and_kept_in_its_file(tmp_path, monkeypatch):
    import re
    import socket
    from subcdm.agent.identity import claimant_nonce
    monkeypatch.delenv("SUBCDM_CLAIM_NONCE", raising=False)
    monkeypatch.delenv("SUBCDM_CLAIM_NONCE_FILE", raising=False)
    a, b = claimant_nonce(), claimant_nonce()
    assert a != b and re.fullmatch(r"[0-9a-f]{32}", a), a       # secrets.token_hex(16)
    # a container's nonce: made once, 0600, the same after a restart of its process,
    # and nothing of the host name or pid in it
    path = tmp_path / "claim-nonce"
    monkeypatch.setenv("SUBCDM_CLAIM_NONCE_FILE", str(path))
    first = claimant_nonce()
    assert re.fullmatch(r"[0-9a-f]{32}", first)
    assert (path.stat().st_mode & 0o777) == 0o600
    assert claimant_nonce() == first
    assert socket.gethostname() not in first and str(os.getpid()) not in first
    # an explicit one wins
    monkeypatch.setenv("SUBCDM_CLAIM_NONCE", "given-nonce-1")
    assert claimant_nonce() == "given-nonce-1"


def test_the_image_and_the_launcher_make_no_guessable_nonce():
    """The image's agent role used ``claimant-<host name>`` (a StatefulSet pod's
    name is known to every other pod); the launcher's slot nonces are a
    secrets.token_hex token and the slot."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    entry = open(os.path.join(root, "deploy", "entrypoint.sh")).read()
    assert "claimant-${HOSTNAME" not in entry and "SUBCDM_CLAIM_NONCE_FILE" in entry
    from subcdm.agent.launcher import Launcher

    class Args:
        log_dir = None
    one, two = Launcher(Args(), ["claim"]), Launcher(Args(), ["claim"])
    assert len(one.token) == 32 and one.token != two.token
    assert "SUBCDM_CLAIM_NONCE_FILE" not in one.env
