"""The container deployment over two "machines" (issue 21): two network
namespaces joined only by their veth link (198.18.0.0/15, created and removed
by the test). Host "core" runs a real zenohd with the deploy/ config (access
control, user/password), the orchestrator, the world and the range gate;
host "hb" runs two robot containers (podman, ``--network ns:`` hb's namespace,
the image of deploy/containers.sh, ``agents`` role: subcdm.agent.launcher) of ten
robot processes each, reaching the router only over the link.

- In lock-step the trace equals the in-process engine's, also with hb's
  uplink shaped by ``tc`` (htb at 4 Mbit/s) and with 5 ms added each way by a
  relay on core (this kernel has no netem, see SHAPE); the cost in speed of
  both is measured.
- hb's link is cut for 3 s mid-run: its robots are reported lost, the
  link comes back and they rejoin, and the result says so per robot.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

import netns
from deploy_support import credentials, exit_codes, measured, router_argv, subset
from deploy_support import zenohd  # noqa: F401  (fixture)
from subcdm.orchestrator.running.inprocess import InProcessEngine
from proctable import processes_with
from test_deploy_containers import images  # noqa: F401  (fixture: containers.sh build)
from test_deploy_multihost import ROBOTS, Orchestrator, cfg_flags, cfg_of

REASON = netns.available()
pytestmark = [pytest.mark.skipif(REASON is not None, reason=f"network namespaces: {REASON}"),
              pytest.mark.slow]

PORT = 7447
CONTAINERS = {"c0": range(0, 10), "c1": range(10, 20)}
assert sum(len(r) for r in CONTAINERS.values()) == ROBOTS
# tc netem (delay, loss) is what the issue asks for; this machine's kernel has no
# sch_netem ("Specified qdisc kind is unknown"), so the link is shaped with what
# it has: htb, hb's uplink capped at RATE (queueing delay; TCP loses nothing)
RATE = "4mbit"
SHAPE = [["tc", "qdisc", "add", "dev", "eth0", "root", "handle", "1:", "htb", "default", "10"],
         ["tc", "class", "add", "dev", "eth0", "parent", "1:", "classid", "1:10", "htb",
          "rate", RATE, "ceil", RATE]]


# Delay on the link: with no netem here, a relay on the core host adds DELAY_MS
# to every byte each way (ordered, per connection); hb's robots connect to it.
DELAY_MS = 5
RELAY = """
import asyncio, sys, time
listen_host, listen_port, to_host, to_port, delay = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), float(sys.argv[5]) / 1000

async def pump(reader, writer):
    q = asyncio.Queue()
    async def send():
        while True:
            due, data = await q.get()
            if data is None:
                break
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
        writer.close()
    task = asyncio.ensure_future(send())
    try:
        while True:
            data = await reader.read(65536)
            if not data:
                break
            q.put_nowait((time.monotonic() + delay, data))
    finally:
        q.put_nowait((0, None))
        await task

async def handle(r1, w1):
    try:
        r2, w2 = await asyncio.open_connection(to_host, to_port)
    except OSError:
        w1.close()
        return
    await asyncio.gather(pump(r1, w2), pump(r2, w1), return_exceptions=True)

async def main():
    server = await asyncio.start_server(handle, listen_host, listen_port)
    print("ready", flush=True)
    async with server:
        await server.serve_forever()

asyncio.run(main())
"""


def podman(*args, **kw):
    return subprocess.run(["podman", *args], capture_output=True, text=True, **kw)


class RobotContainers:
    """The robot containers of one run on host hb (podman inside its namespace)."""

    def __init__(self, net, image, endpoint, run_id, creds, tmp_path):
        self.net, self.names, self.procs = net, [], {}
        for cname, ids in CONTAINERS.items():
            path = subset(creds["router"], tmp_path / f"{cname}-{run_id}.txt",
                          [f"robot-{i}" for i in ids])
            os.chown(path, 10001, 10001)        # the image's user reads it, 0600
            name = f"{run_id}-{cname}"
            self.names.append(name)
            log = open(tmp_path / f"{name}.log", "wb")
            # podman on this host, the container in hb's network namespace (inside
            # ``ip netns exec`` runc finds no cgroup mount: it remounts /sys)
            self.procs[cname] = subprocess.Popen([
                "podman", "--runtime", "runc", "run", "--rm", "--name", name,
                "--network", f"ns:/run/netns/{net.ns['hb']}", "--ulimit", "nofile=4096:4096",
                "--ulimit", "nproc=4096:4096",
                "-v", f"{path}:/etc/subcdm/credentials.txt:ro",
                "-e", "SUBCDM_CREDENTIALS=/etc/subcdm/credentials.txt",
                "-e", f"SUBCDM_CONNECT={endpoint}", "-e", f"SUBCDM_RUN={run_id}",
                image, "agents", "--ids", f"{ids.start}-{ids.stop - 1}"],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)

    def wait(self, timeout_s=60.0) -> dict:
        return exit_codes(self.procs, timeout_s)

    def remove(self):
        for name in self.names:
            podman("rm", "-f", "-t", "2", name, timeout=60)
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
            p.wait(10)


@pytest.fixture
def network():
    with netns.Network(["core", "hb"]) as net:
        yield net
    left = [ns for ns in netns.leftover_namespaces() if net.tag in ns]
    assert not left, f"namespaces left behind: {left}"


def lockstep_run(net, image, endpoint, creds, core_env, tmp_path, name, max_time,
                 robot_endpoint=None):
    cfg = cfg_of(max_time)
    run_id = f"th-{name}-{net.tag}"
    orch = Orchestrator(net, endpoint, run_id, tmp_path / name, cfg_flags(cfg) + ["--quiet"],
                        core_env)
    robots = RobotContainers(net, image, robot_endpoint or endpoint, run_id, creds, tmp_path)
    try:
        result = orch.result(timeout_s=300)
        codes = robots.wait()
    finally:
        robots.remove()
    return cfg, run_id, result, codes


@pytest.mark.timeout(3600)   # a fresh machine first builds the images and zenohd
def test_robot_containers_on_a_second_host(network, images, zenohd, tmp_path):  # noqa: F811
    net = network
    image = images["SUBCDM_IMAGE"]
    creds = credentials(tmp_path)
    endpoint = f"tcp/{net.addr('core')}:{PORT}"
    router = net.popen("core", router_argv("zenohd", endpoint, creds["router"], zenohd),
                       stdout=open(tmp_path / "zenohd.log", "wb"), stderr=subprocess.STDOUT)
    end = time.monotonic() + 20
    while not net.run("core", ["ss", "-Hltn", f"( sport = :{PORT} )"]).stdout.strip():
        assert router.poll() is None and time.monotonic() < end, "zenohd did not start"
        time.sleep(0.1)
    # hb reaches core only over its link: no route to the host's own addresses
    assert "default" not in net.run("hb", ["ip", "route"]).stdout
    core_env = dict(os.environ, SUBCDM_CREDENTIALS=subset(
        creds["router"], tmp_path / "core.txt", ["orchestrator", "world", "gate"]))
    run_ids, rates = [], {}

    # -- 1. lock-step, plain link, then with delay and loss: the engine's trace --
    relay_port = PORT + 1
    relay = net.popen("core", [sys.executable, "-c", RELAY, net.addr("core"), str(relay_port),
                               net.addr("core"), str(PORT), str(DELAY_MS)],
                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    assert relay.stdout.readline().strip() == b"ready"
    delayed = f"tcp/{net.addr('core')}:{relay_port}"
    for case, qdisc, robot_endpoint in (("plain", None, endpoint), ("shaped", SHAPE, endpoint),
                                        ("delayed", None, delayed)):
        for cmd in qdisc or ():
            r = net.run("hb", cmd)
            assert r.returncode == 0, r.stderr
        cfg, run_id, result, codes = lockstep_run(net, image, endpoint, creds, core_env,
                                                  tmp_path, case, 30.0, robot_endpoint)
        run_ids.append(run_id)
        if qdisc:
            stats = net.run("hb", ["tc", "-s", "class", "show", "dev", "eth0"]).stdout
            net.run("hb", ["tc", "qdisc", "del", "dev", "eth0", "root"])
        assert result["status"] == "complete", result.get("error")
        assert result["trace_sha256"] == InProcessEngine(cfg).run()["trace_sha256"], case
        assert result["ticks"] == cfg.max_ticks
        assert result["lost_robots"] == [], case
        assert result["dropped_messages"]["agents_reporting"] == ROBOTS
        assert codes == {c: 0 for c in CONTAINERS}, codes
        run_s = result["wall_time_s"] - result["timings"]["startup_s"]
        rates[case] = result["ticks"] / max(run_s, 1e-3)
        measured(f"2-host run, {case} link (20 robots in 2 containers, 300 ticks, zenohd)",
                 f"{rates[case]:.1f} ticks/s, start-up {result['timings']['startup_s']} s, "
                 f"load average {os.getloadavg()[0]:.1f}"
                 + (f"; hb uplink htb {RATE}: {' '.join(stats.split())[:300]}"
                    if qdisc else ""))
    measured(f"2-host run: cost of the {RATE} uplink", f"{rates['shaped'] / rates['plain']:.2f}x "
             f"the plain link's ticks/s")
    measured(f"2-host run: cost of {DELAY_MS} ms each way (relay)",
             f"{rates['delayed'] / rates['plain']:.2f}x the plain link's ticks/s "
             f"(lock-step: at least {2 * DELAY_MS} ms per tick, at most "
             f"{1000 / (2 * DELAY_MS):.0f} ticks/s)")
    relay.kill()
    relay.wait(10)

    # -- 2. cut hb's link for 3 s mid-run: lost, then rejoined --------------------
    # on the real-time clock: every robot is on hb, so once they are lost a
    # lock-step gate has nobody to wait for and races to the run's end before
    # they can rejoin (it did on an idle machine); at 10 ticks/s the 30 s run
    # goes on ~17 s after the link is back
    cfg2 = cfg_of(30.0)
    toml = tmp_path / "nodecision.toml"
    toml.write_text("[decision]\nhold_s = 1000000.0\n")
    run_id = f"th-cut-{net.tag}"
    run_ids.append(run_id)
    orch = Orchestrator(net, endpoint, run_id, tmp_path / "cut",
                        cfg_flags(cfg2) + ["--config", str(toml), "--clock", "realtime"],
                        core_env)
    robots = RobotContainers(net, image, endpoint, run_id, creds, tmp_path)
    try:
        orch.wait_sim_time(10.0, timeout_s=180)
        net.cut("hb")
        time.sleep(3.0)
        t_restore = time.time()
        net.restore("hb")
        result = orch.result(timeout_s=300)
        codes = robots.wait()
    finally:
        robots.remove()
    assert result["status"] == "complete", result.get("error")
    assert result["ticks"] == cfg2.max_ticks, "the run went on to its end"
    lost = {x["id"] for x in result["lost_robots"]}
    assert lost == set(range(ROBOTS)), lost
    assert result["lost_robot_outcomes"] == {str(i): "rejoined" for i in range(ROBOTS)}
    back = sorted(x["seen_at"] - t_restore for x in result["rejoined_robots"])
    measured("2-host run: rejoined after the 3 s cut",
             f"{len(back)} robots, {back[0]:.2f}-{back[-1]:.2f} s after the link came back")
    assert codes == {c: 0 for c in CONTAINERS}, codes
    net.stop_all()
    for rid in run_ids:
        assert not processes_with(rid), f"processes of {rid} left"
        assert not podman("ps", "-aq", "--filter", f"name={rid}").stdout.strip()
