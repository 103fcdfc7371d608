"""A run over three "machines" (issue 6): network namespaces joined by veth
pairs and a bridge (198.18.0.0/15), created and removed by the test. Host
"core" runs a real zenohd with the deploy/ config (access control and
user/password authentication), the orchestrator, the world and the range
gate; hosts "ha" and "hb" run ten robot processes each
(``python -m subcdm.agent.launcher --ids``), connected over TCP.

- In lock-step the run's trace equals the in-process engine's for the seed.
- hb's link is cut mid-run: its robots are reported lost within about the
  lease (1 s), the run goes on with ha's robots; the link is restored: they
  rejoin, and the result says so per robot.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import threading
import time

import pytest

import netns
from deploy_support import credentials, exit_codes, measured, router_argv, run_flags, subset
from deploy_support import zenohd  # noqa: F401  (fixture)
from conftest import cfg_for
from subcdm.orchestrator.running.inprocess import InProcessEngine
from proctable import processes_with

REASON = netns.available()
pytestmark = [pytest.mark.skipif(REASON is not None, reason=f"network namespaces: {REASON}"),
              pytest.mark.slow]

PORT = 7447
HOSTS = {"ha": range(0, 10), "hb": range(10, 20)}
ROBOTS = 20
LEASE_S = 1.0


class Orchestrator:
    """``subcdm run`` in the core namespace; its progress lines are followed."""

    def __init__(self, net, endpoint, run_id, out, flags, env):
        self.out = out
        argv = [sys.executable, "-m", "subcdm.orchestrator", "run", "--connect", endpoint,
                "--run-id", run_id, "--external-agents", "--robots", str(ROBOTS),
                "--out", str(out), "--name", run_id, "--start-timeout", "90",
                "--log-dir", str(out / "logs"), *run_flags(), *flags]
        out.mkdir(parents=True, exist_ok=True)
        self.stdout_path = out / "stdout.txt"
        with open(self.stdout_path, "wb") as fh:
            self.proc = net.popen("core", argv, env=env, stdout=fh, stderr=subprocess.PIPE)
        self.sim_t = 0.0
        self.stderr = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        buf = b""
        while True:
            chunk = self.proc.stderr.read1(4096) if hasattr(self.proc.stderr, "read1") else \
                self.proc.stderr.read(4096)
            if not chunk:
                break
            buf += chunk
            *parts, buf = re.split(rb"[\r\n]", buf)
            for line in parts:
                text = line.decode(errors="replace")
                self.stderr.append(text)
                m = re.search(r"t=\s*([\d.]+)s/", text)
                if m:
                    self.sim_t = float(m.group(1))

    def wait_sim_time(self, t, timeout_s):
        end = time.monotonic() + timeout_s
        while self.sim_t < t:
            if self.proc.poll() is not None or time.monotonic() > end:
                raise AssertionError(f"the run did not reach t={t} s: {self.tail()}")
            time.sleep(0.05)

    def result(self, timeout_s) -> dict:
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the orchestrator did not end: {self.tail()}") from None
        self.reader.join(5)
        path = self.out / f"{self.run_id_name()}.json"
        assert path.exists(), f"no result (exit {self.proc.returncode}): {self.tail()}"
        return json.loads(path.read_text())

    def run_id_name(self):
        argv = self.proc.args
        return argv[argv.index("--name") + 1]

    def tail(self):
        return "\n".join(self.stderr[-8:]) + self.stdout_path.read_text()[-500:]


def launch_robots(net, endpoint, run_id, creds, tmp_path):
    procs = {}
    logs = tmp_path / "logs"
    logs.mkdir(exist_ok=True)
    for host, ids in HOSTS.items():
        env = dict(os.environ, SUBCDM_CREDENTIALS=subset(
            creds["router"], tmp_path / f"{host}-{run_id}.txt", [f"robot-{i}" for i in ids]))
        procs[host] = net.popen(host, [sys.executable, "-m", "subcdm.agent.launcher", "--connect",
                                       endpoint, "--run", run_id, "--ids",
                                       f"{ids.start}-{ids.stop - 1}"],
                                env=env, stdout=subprocess.DEVNULL,
                                stderr=open(logs / f"launcher-{host}-{run_id}.log", "wb"))
    return procs


def wait_launchers(procs, timeout_s=20.0):
    return exit_codes(procs, timeout_s)


def cfg_of(max_time):
    return cfg_for("distributed", seed=11, robots=ROBOTS, max_time=max_time)


def cfg_flags(cfg) -> list:
    return ["--strategy", cfg.strategy, "--robots", str(cfg.robots), "--seed", str(cfg.seed),
            "--black", str(cfg.black), "--max-time", str(cfg.max_time)]


@pytest.fixture
def network():
    with netns.Network(["core", *HOSTS]) as net:
        yield net
    left = [ns for ns in netns.leftover_namespaces() if net.tag in ns]
    assert not left, f"namespaces left behind: {left}"


@pytest.mark.timeout(3600)   # a fresh machine first builds zenohd (~8-40 min)
@pytest.mark.parametrize("router_kind", ["zenohd"])
def test_multihost_lockstep_parity_and_a_cut_robot_host(router_kind, network, tmp_path, request):
    net = network
    zenohd_bin = request.getfixturevalue("zenohd") if router_kind == "zenohd" else None
    creds = credentials(tmp_path)
    core = net.addr("core")
    endpoint = f"tcp/{core}:{PORT}"
    router_log = open(tmp_path / "zenohd.log", "wb")
    router = net.popen("core", router_argv(router_kind, endpoint, creds["router"], zenohd_bin),
                       stdout=router_log, stderr=subprocess.STDOUT)
    end = time.monotonic() + 20
    while not net.run("core", ["ss", "-Hltn", f"( sport = :{PORT} )"]).stdout.strip():
        assert router.poll() is None and time.monotonic() < end, "zenohd did not start"
        time.sleep(0.1)
    # the core host's processes: orchestrator, world, gate (each finds its line)
    core_env = dict(os.environ, SUBCDM_CREDENTIALS=subset(
        creds["router"], tmp_path / "core.txt", ["orchestrator", "world", "gate"]))
    run_ids = []

    # -- 1. parity: lock-step over three hosts == the in-process engine --------
    cfg = cfg_of(30.0)
    reference = InProcessEngine(cfg).run()
    run_id = f"mh-parity-{net.tag}"
    run_ids.append(run_id)
    t0 = time.monotonic()
    orch = Orchestrator(net, endpoint, run_id, tmp_path / "out1", cfg_flags(cfg) + ["--quiet"],
                        core_env)
    robots = launch_robots(net, endpoint, run_id, creds, tmp_path)
    result = orch.result(timeout_s=180)
    codes = wait_launchers(robots)
    wall1 = time.monotonic() - t0
    assert result["status"] == "complete", result.get("error")
    assert result["router"] == endpoint and result["external"] == {"world": False, "agents": True}
    assert result["ticks"] == reference["ticks"] == cfg.max_ticks
    assert result["trace_sha256"] == reference["trace_sha256"]
    assert result["lost_robots"] == [] and result["lost_robot_outcomes"] == {}
    assert result["dropped_messages"]["world"] == {} and result["dropped_messages"]["gate"] == {}
    assert codes == {"ha": 0, "hb": 0}, "every robot process ends cleanly with the run"
    run_s = result["wall_time_s"] - result["timings"]["startup_s"]
    rate = result["ticks"] / max(run_s, 1e-3)
    measured("3-host lock-step run (20 robots, 300 ticks, zenohd + ACL)",
             f"{wall1:.1f} s in all, start-up {result['timings']['startup_s']} s, "
             f"{rate:.0f} ticks/s")

    # -- 2. cut hb's link mid-run, restore it ------------------------------------
    # long enough (at the pace just measured) to see the robots come back;
    # no decision ends the run early
    ticks = int(min(3000, max(600, rate * 24)))
    cfg2 = cfg_of(ticks / 10.0)
    toml = tmp_path / "nodecision.toml"
    toml.write_text("[decision]\nhold_s = 1000000.0\n")
    run_id = f"mh-cut-{net.tag}"
    run_ids.append(run_id)
    orch = Orchestrator(net, endpoint, run_id, tmp_path / "out2",
                        cfg_flags(cfg2) + ["--config", str(toml)], core_env)
    robots = launch_robots(net, endpoint, run_id, creds, tmp_path)
    orch.wait_sim_time(10.0, timeout_s=120)
    t_cut = time.time()
    net.cut("hb")
    time.sleep(3 * LEASE_S)
    t_restore = time.time()
    net.restore("hb")
    end = time.monotonic() + 20
    while net.tcp_established("hb", PORT) < len(HOSTS["hb"]) and time.monotonic() < end:
        time.sleep(0.05)
    t_reconnected = time.time()
    sim_at_reconnect = orch.sim_t
    result = orch.result(timeout_s=240)
    codes = wait_launchers(robots)

    assert result["status"] == "complete", result.get("error")
    assert result["ticks"] == cfg2.max_ticks, "the run went on to its end"
    lost = result["lost_robots"]
    assert sorted({x["id"] for x in lost}) == list(HOSTS["hb"]), lost
    latency = sorted(x["seen_at"] - t_cut for x in lost)
    measured("lost after the cut (orchestrator, liveliness)",
             f"min {latency[0]:.2f} s, median {latency[len(latency) // 2]:.2f} s, "
             f"max {latency[-1]:.2f} s (lease {LEASE_S:.0f} s)")
    assert latency[-1] <= LEASE_S + 1.5, "lost robots are reported within about the lease"
    assert latency[0] >= 0.5 * LEASE_S, "not before the lease could expire"
    # the gate supervises the robots (the world does not watch them)
    assert {x["id"] for x in result["lost_seen_by"]["gate"]} == set(HOSTS["hb"])
    # ... and back: every one of them rejoined, and the result says so
    outcomes = result["lost_robot_outcomes"]
    assert outcomes == {str(i): "rejoined" for i in HOSTS["hb"]}, (
        outcomes, f"reconnected at t={sim_at_reconnect} s of {cfg2.max_time}")
    back = sorted(x["seen_at"] - t_restore for x in result["rejoined_robots"])
    assert len(back) == len(HOSTS["hb"]) and back[0] > 0
    measured("rejoined after the link came back",
             f"min {back[0]:.2f} s, max {back[-1]:.2f} s (TCP re-established after "
             f"{t_reconnected - t_restore:.2f} s)")
    # the rejoined robots took part again: they answered till the end and stopped cleanly
    assert codes == {"ha": 0, "hb": 0}
    assert result["dropped_messages"]["agents_reporting"] == ROBOTS

    # nothing of either run is left on the machine
    net.stop_all()
    for rid in run_ids:
        assert not processes_with(rid), f"processes of {rid} left"
