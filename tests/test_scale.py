"""The emulator above the old ~350-robot ceiling (issue 21).

The ceiling was Zenoh's shared-memory extension: every SHM-capable transport
a router accepts leases 8 counters (one per priority) from the router
process's auth segment of 2810, so one router admitted at most 351 of them
and refused the rest at the handshake, silently (core/zenoh_session.py,
ROBOT_SHM). Robots now run without it; routers built here admit
$SUBCDM_ROUTER_MAX_SESSIONS (4096) sessions instead of Zenoh's 1000, and raise
their open-file limit.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from conftest import cfg_for, measured
from subcdm.core.config import ConfigError
from subcdm.core.zenoh_session import ROBOT_SHM, make_config, raise_open_files

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_robot_sessions_have_no_shared_memory_and_routers_room_for_4096():
    robot = make_config("client", ["tcp/127.0.0.1:1"], shm=ROBOT_SHM)
    assert robot.get_json("transport/shared_memory/enabled") == "false"
    router = make_config("router", listen=["tcp/127.0.0.1:0"])
    assert router.get_json("transport/unicast/max_sessions") == "4096"
    assert router.get_json("transport/unicast/accept_pending") == "8192"
    assert router.get_json("transport/unicast/accept_timeout") == "5000"


def test_the_deploy_router_config_has_the_same_session_limits():
    from subcdm.orchestrator.deployment import acl
    unicast = acl.router_config(100)["transport"]["unicast"]
    assert unicast == {"max_sessions": 4096, "accept_pending": 8192,
                       "accept_timeout": 5000}


def test_a_router_raises_its_open_file_limit_or_names_it():
    code = textwrap.dedent(f"""
        import resource, sys
        sys.path.insert(0, {ROOT!r})
        from subcdm.core.zenoh_session import make_config, raise_open_files
        soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
        resource.setrlimit(resource.RLIMIT_NOFILE, (256, hard))
        make_config("router", listen=["tcp/127.0.0.1:0"])   # a router: to the hard limit
        assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] == hard, resource.getrlimit(resource.RLIMIT_NOFILE)
        try:
            raise_open_files(hard + 1)
        except ValueError as exc:
            print(exc)
        else:
            raise SystemExit("no error above the hard limit")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "RLIMIT_NOFILE" in out.stdout and "hard" in out.stdout
    assert raise_open_files()[0] >= 1024


def test_a_run_above_the_router_session_limit_is_refused_with_the_setting_named(monkeypatch):
    from subcdm.orchestrator.running.processes import check_room_for_robots
    monkeypatch.setenv("SUBCDM_ROUTER_MAX_SESSIONS", "50")
    with pytest.raises(ConfigError, match="SUBCDM_ROUTER_MAX_SESSIONS=104"):
        check_room_for_robots(100)
    monkeypatch.setenv("SUBCDM_ROUTER_MAX_SESSIONS", "many")
    with pytest.raises(ConfigError, match="positive number"):
        check_room_for_robots(100)
    monkeypatch.setenv("SUBCDM_ROUTER_MAX_SESSIONS", "104")
    check_room_for_robots(100)


SESSIONS = textwrap.dedent("""
    import sys
    sys.path.insert(0, ROOT)
    import zenoh
    from subcdm.core.zenoh_session import ROBOT_SHM, make_config, open_router
    router = open_router([EP])
    sessions = []
    for i in range(N):
        # a client opens only once its router took it (connect timeout -1)
        sessions.append(zenoh.open(make_config("client", [EP], shm=ROBOT_SHM)))
        if (i + 1) % 100 == 0:
            print(i + 1, flush=True)
    print("opened", len(sessions), flush=True)
""")


@pytest.mark.slow
def test_one_router_admits_1100_robot_sessions(tmp_path):
    """Above both old caps: 351 (shared memory) and 1000 (max_sessions).
    A count, not a time: the clients run in a child stopped by its PID."""
    from subcdm.orchestrator.running.emulator import free_port
    n = 1100
    code = f"ROOT, EP, N = {ROOT!r}, 'tcp/127.0.0.1:{free_port()}', {n}\n" + SESSIONS
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    lines = out.split()
    assert f"opened {n}" in out, (f"sessions stopped after {lines[-1:] or 0}: "
                                  f"{err[-500:]}")


@pytest.mark.slow
def test_400_robot_processes_in_lock_step(tmp_path):
    """A run above the old ceiling: 400 robot processes (arena scaled to the
    paper's density, 8 m for 100), a few ticks, every robot alive and
    answering, the in-process engine's trace."""
    from subcdm.orchestrator.running.emulator import Emulator
    from subcdm.orchestrator.running.inprocess import InProcessEngine
    from subcdm.orchestrator.running.processes import check_room_for_robots
    cfg = cfg_for("distributed", robots=400, max_time=0.5, arena={"size": 16.0},
                  decision={"hold_s": 1000.0})
    check_room_for_robots(cfg.robots)
    em = Emulator(cfg, log_dir=str(tmp_path))
    result = em.run()
    measured("400 robots: timings", result["timings"])
    assert result["status"] == "complete", result.get("error")
    assert result["ticks"] == cfg.max_ticks == 5
    assert result["lost_robots"] == []
    assert result["late_robot_ticks"] == {"world": 0, "gate": 0}
    d = result["dropped_messages"]
    assert d["agents_reporting"] == 400 and d["agents"] == 0
    assert result["trace_sha256"] == InProcessEngine(cfg).run()["trace_sha256"]
    left = subprocess.run(["pgrep", "-f", f"--run {em.run_id}"], capture_output=True, text=True)
    assert not left.stdout.strip(), f"processes of the run left: {left.stdout}"
