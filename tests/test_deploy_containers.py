"""The container deployment for real (issue 11): deploy/containers.sh builds
the images on this machine from Debian packages and cached wheels (no
registry), and podman-compose starts deploy/compose.yaml itself: a zenohd
router with access control, the orchestrator, the world, the range gate and
robot containers of several robot processes each (subcdm.agent.launcher --claim),
every credential a compose secret.

1. Three robot containers of four robots: the lock-step run is complete and
   its trace equals the in-process engine's for the same config and seed.
2. Two "machines": the robot containers of a second compose project, on a
   podman network of its own that only the router also joins (the router
   bridges the two networks), given nothing but the router's address there.
   That project's container is killed mid-run: its robots are reported lost
   within about the lease, and the run goes on to its end with the others.
After each, ``containers.sh down`` leaves no container, pod, network or
volume of the project. A fresh machine first installs podman & co. (apt),
makes the base image (mmdebstrap) and builds zenohd (cargo); then all of it
comes from ~/.cache/subcdm.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from subcdm.core import protocol as P
from subcdm.core.zenoh_session import open_session
from deploy_support import DEPLOY, free_port, measured, zenohd_path
from subcdm.core.config import build
from subcdm.orchestrator.running.inprocess import InProcessEngine

SCRIPT = os.path.join(DEPLOY, "containers.sh")
CONF = os.path.join(DEPLOY, "podman", "containers.conf")
PER_CONTAINER = 4
LEASE_S = 1.0


def unavailable():
    """None if podman is here or the script can install it, else why not."""
    if shutil.which("podman"):
        return None
    if not shutil.which("apt-get"):
        return "needs podman, or apt-get (Debian) to install it"
    if os.geteuid() != 0:
        return "needs podman, or root to apt-get install it"
    return None


REASON = unavailable()
pytestmark = [pytest.mark.skipif(REASON is not None, reason=f"containers: {REASON}"),
              pytest.mark.slow]


def podman(*args, check=True) -> str:
    r = subprocess.run(["podman", *args], capture_output=True, text=True,
                       env=dict(os.environ, CONTAINERS_CONF=CONF))
    if check and r.returncode != 0:
        raise RuntimeError(f"podman {' '.join(args)}: {r.stderr.strip()[-2000:]}")
    return r.stdout.strip()


class Project:
    """One compose project (deploy/containers.sh up/down with its variables)."""

    def __init__(self, name, env):
        self.name = name
        self.env = dict(env, SUBCDM_PROJECT=name)

    def script(self, *args, timeout=600, check=True):
        r = subprocess.run([SCRIPT, *args], env=self.env, capture_output=True, text=True,
                           timeout=timeout)
        if check and r.returncode != 0:
            raise AssertionError(f"containers.sh {' '.join(args)} ({self.name}) failed "
                                 f"({r.returncode}):\n{r.stderr[-3000:]}")
        return r

    def up(self, *args):
        self.script("up", *args)

    def down(self):
        return self.script("down", check=False)

    def container(self, service, k=1) -> str:
        return f"{self.name}_{service}_{k}"

    def wait(self, service, timeout_s) -> int:
        r = subprocess.run(["podman", "wait", self.container(service)], capture_output=True,
                           text=True, timeout=timeout_s, env=dict(os.environ, CONTAINERS_CONF=CONF))
        return int(r.stdout.strip())

    def exit_codes(self) -> dict:
        out = podman("ps", "-a", "--filter", f"label=io.podman.compose.project={self.name}",
                     "--format", "{{.Names}} {{.ExitCode}}")
        return {n[len(self.name) + 1:]: int(c) for n, c in (l.split() for l in out.splitlines())}

    def logs(self, service, k=1) -> str:
        return podman("logs", self.container(service, k), check=False)[-2000:]

    def leftovers(self) -> list:
        label = f"label=io.podman.compose.project={self.name}"
        left = []
        for what in (["ps", "-a"], ["pod", "ps"], ["network", "ls"], ["volume", "ls"]):
            out = podman(*what, "--filter", label, "--format",
                         "{{.Name}}" if what[0] in ("network", "volume", "pod") else "{{.Names}}")
            left += out.split()
        left += [n for n in podman("network", "ls", "--format", "{{.Name}}").split()
                 if n.startswith(self.name)]
        return left


class Ticks:
    """The run's world/state ticks, watched from this host through the
    router's published port (orchestrator credentials: it may see all)."""

    def __init__(self, endpoint, run_id, password):
        self.tick = -1
        self.session = open_session(mode="client", connect=[endpoint], user="orchestrator",
                                    password=password)
        self.sub = self.session.declare_subscriber(P.key(run_id, "world/state"), self._on)

    def _on(self, sample):
        try:
            self.tick = max(self.tick, int(json.loads(sample.payload.to_bytes())["tick"]))
        except (ValueError, KeyError):
            pass

    def wait(self, tick, timeout_s):
        end = time.monotonic() + timeout_s
        while self.tick < tick:
            assert time.monotonic() < end, f"the run did not reach tick {tick} (at {self.tick})"
            time.sleep(0.02)

    def close(self):
        self.sub.undeclare()
        self.session.close()


def config(tmp_path, name, **data):
    """A config both engines get: the TOML file the compose run mounts, and
    the same keys for the in-process engine."""
    path = tmp_path / f"{name}.toml"
    lines = []
    for k, v in data.items():
        if isinstance(v, dict):
            continue
        lines.append(f"{k} = {json.dumps(v)}")
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{kk} = {json.dumps(vv)}" for kk, vv in v.items()]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


# run inside a container: its processes (uid, argv) and its credential copies
PROCS = """
import glob, json, os
procs = []
for d in glob.glob("/proc/[0-9]*"):
    try:
        argv = open(d + "/cmdline", "rb").read().decode().split("\\0")[:-1]
        uid = int(open(d + "/status").read().split("Uid:")[1].split()[0])
    except (OSError, IndexError, ValueError):
        continue
    if argv and (argv[0] == "python" or argv[0].endswith("/python")):   # not this python3
        procs.append({"uid": uid, "argv": argv})
creds = [{"uid": os.stat(f).st_uid, "mode": oct(os.stat(f).st_mode & 0o777)}
         for f in glob.glob("/dev/shm/subcdm.*/credentials")]
print(json.dumps({"procs": procs, "credentials": creds}))
"""


def reachable(container, host, port) -> bool:
    """Whether a TCP connection from inside ``container`` gets through."""
    probe = ("import socket, sys\n"
             f"s = socket.socket(); s.settimeout(2)\n"
             f"sys.exit(s.connect_ex(({host!r}, {port})) != 0)")
    r = subprocess.run(["podman", "exec", container, "python3", "-c", probe],
                       capture_output=True, text=True, env=dict(os.environ, CONTAINERS_CONF=CONF))
    return r.returncode == 0


def result_of(results_dir, cfg) -> dict:
    from subcdm.orchestrator.observing.results import run_name
    path = os.path.join(results_dir, f"{run_name(cfg, 'emulator')}.json")
    assert os.path.exists(path), f"no result {path}: {os.listdir(results_dir)}"
    with open(path) as fh:
        return json.load(fh)


@pytest.fixture(scope="module")
def images():
    """deploy/containers.sh build: from nothing on a fresh machine, else from
    the caches. The image keeps its tag: podman's layer cache lives on it
    (removing it drops the cached dependency layer too). The router is the
    zenohd image; on a machine without cargo, the Python router of the subcdm
    image (its entrypoint takes zenohd's arguments)."""
    tag = "localhost/subcdm:test"
    env = dict(os.environ, PYTHON=sys.executable, SUBCDM_IMAGE=tag)
    try:
        zenohd_path()           # built once, shared with the other deploy tests
    except pytest.skip.Exception as why:
        env["SUBCDM_ROUTER_IMAGE"] = tag
        measured("router", f"the Python router of {tag} ({why})")
    t0 = time.monotonic()
    r = subprocess.run([SCRIPT, "build"], env=env, capture_output=True, text=True, timeout=3600)
    assert r.returncode == 0, f"containers.sh build failed:\n{r.stderr[-4000:]}"
    measured("containers.sh build", f"{time.monotonic() - t0:.0f} s\n{r.stderr.strip()}")
    return env


@pytest.mark.timeout(3600)   # a fresh machine first builds the images and zenohd
def test_compose_run_in_containers(images, tmp_path):
    port = free_port()
    tag = f"scdm{os.getpid()}"
    secrets_dir = tmp_path / "secrets"
    base = dict(images, SUBCDM_SECRETS=str(secrets_dir), SUBCDM_ROUTER_PUBLISH=f"127.0.0.1:{port}",
                SUBCDM_STRATEGY="distributed", SUBCDM_BLACK="0.44", SUBCDM_SEED="11",
                SUBCDM_ROBOTS_PER_CONTAINER=str(PER_CONTAINER))
    endpoint = f"tcp/127.0.0.1:{port}"
    projects = []
    volumes_before = set(podman("volume", "ls", "-q").split())
    try:
        # -- 1. three robot containers; the trace equals the in-process engine's --
        robots = 3 * PER_CONTAINER
        data = {"strategy": "distributed", "robots": robots, "seed": 11, "black": 0.44,
                "max_time": 30.0}
        cfg = build(data)
        reference = InProcessEngine(cfg).run()
        results = tmp_path / "results1"
        a = Project(f"{tag}a", dict(base, SUBCDM_RUN=f"{tag}-parity", SUBCDM_ROBOTS=str(robots),
                                    SUBCDM_AGENT_CONTAINERS="3", SUBCDM_RESULTS=str(results),
                                    SUBCDM_RUN_CONFIG=config(tmp_path, "parity", max_time=30.0)))
        projects.append(a)
        t0 = time.monotonic()
        a.up()
        assert a.wait("orchestrator", timeout_s=300) == 0, a.logs("orchestrator")
        wall1 = time.monotonic() - t0
        result = result_of(results, cfg)
        for service in ("world", "gate", "agent"):
            a.wait(service, timeout_s=30)
        codes = a.exit_codes()
        assert result["status"] == "complete", result.get("error")
        assert result["router"] == "tcp/router:7447"
        assert result["ticks"] == reference["ticks"] == cfg.max_ticks
        assert result["trace_sha256"] == reference["trace_sha256"]
        assert result["claims"] == {"granted": robots, "refused": 0}
        assert result["lost_robots"] == [] and result["dropped_messages"]["agents_reporting"] == robots
        assert result["dropped_messages"]["world"] == {} and result["dropped_messages"]["gate"] == {}
        assert {k: v for k, v in codes.items() if k != "router_1"} == {
            "orchestrator_1": 0, "world_1": 0, "gate_1": 0,
            "agent_1": 0, "agent_2": 0, "agent_3": 0}, codes
        rate = result["ticks"] / max(result["wall_time_s"] - result["timings"]["startup_s"], 1e-3)
        router = "Python router" if "SUBCDM_ROUTER_IMAGE" in images else "zenohd"
        measured(f"compose run, 3 robot containers x 4 robots, 300 ticks ({router} + ACL)",
                 f"{wall1:.1f} s from up to the result, start-up {result['timings']['startup_s']} s, "
                 f"{rate:.0f} ticks/s")
        t0 = time.monotonic()
        r = a.down()
        assert r.returncode == 0 and a.leftovers() == [], (r.stderr[-2000:], a.leftovers())
        measured("containers.sh down", f"{time.monotonic() - t0:.1f} s")

        # -- 2. a second "machine" behind the router; its container killed mid-run --
        robots = 3 * PER_CONTAINER
        ticks = int(min(3000, max(600, rate * 20)))
        cfg2 = build({**data, "max_time": ticks / 10.0, "decision": {"hold_s": 1.0e6}})
        results = tmp_path / "results2"
        run2 = f"{tag}-kill"
        a = Project(f"{tag}c", dict(base, SUBCDM_RUN=run2, SUBCDM_ROBOTS=str(robots),
                                    SUBCDM_AGENT_CONTAINERS="2", SUBCDM_RESULTS=str(results),
                                    SUBCDM_RUN_CONFIG=config(tmp_path, "kill", max_time=cfg2.max_time,
                                                             decision={"hold_s": 1.0e6})))
        # machine 2 holds only the claim credential (copied, still 0600)
        secrets_b = tmp_path / "secrets-b"
        secrets_b.mkdir()
        shutil.copy2(secrets_dir / "claim.txt", secrets_b / "claim.txt")
        assert os.stat(secrets_b / "claim.txt").st_mode & 0o077 == 0
        b = Project(f"{tag}d", dict(a.env, SUBCDM_AGENT_CONTAINERS="1",
                                    SUBCDM_SECRETS=str(secrets_b)))
        projects += [a, b]
        # two bridges isolated from each other (netavark drops traffic between
        # isolated networks), each owned by its project as if compose made it;
        # the router joins machine 2's too, and is all that machine 2 knows
        for p in (a, b):
            podman("network", "create", "--opt", "isolate=true",
                   "--label", f"io.podman.compose.project={p.name}", f"{p.name}_default")
        a.up()
        net_b = f"{b.name}_default"
        podman("network", "connect", net_b, a.container("router"))
        info = json.loads(podman("inspect", a.container("router")))[0]
        router_b = info["NetworkSettings"]["Networks"][net_b]["IPAddress"]
        b.env["SUBCDM_ROUTER"] = f"tcp/{router_b}:7447"
        b.up("--no-deps", "agent")
        # machine 2 reaches the router on its own network only, not machine 1's
        router_a = info["NetworkSettings"]["Networks"][f"{a.name}_default"]["IPAddress"]
        assert reachable(b.container("agent"), router_b, 7447)
        assert not reachable(b.container("agent"), router_a, 7447)
        # inside a robot container: the robots run as uid 10001, and read their
        # credential from a private 0600 copy that the entrypoint made as root
        inside = json.loads(podman("exec", a.container("agent"), "python3", "-c", PROCS))
        robots_inside = [p for p in inside["procs"] if p["argv"][2:3] == ["subcdm.agent"]]
        assert len(robots_inside) == PER_CONTAINER, inside
        assert {p["uid"] for p in inside["procs"] if p["argv"][1:2] == ["-m"]} == {10001}, inside
        assert inside["credentials"] and all(
            c == {"uid": 10001, "mode": "0o600"} for c in inside["credentials"]), inside
        passwords = dict(line.rstrip("\n").split(":", 1)
                         for line in open(secrets_dir / "router.txt"))
        watch = Ticks(endpoint, run2, passwords["orchestrator"])
        try:
            watch.wait(100, timeout_s=240)
            t_kill = time.time()
            podman("kill", b.container("agent"))
            assert a.wait("orchestrator", timeout_s=300) == 0, a.logs("orchestrator")
        finally:
            watch.close()
        result = result_of(results, cfg2)
        assert result["status"] == "complete", result.get("error")
        assert result["ticks"] == cfg2.max_ticks, "the run went on to its end"
        lost = result["lost_robots"]
        assert len({x["id"] for x in lost}) == len(lost) == PER_CONTAINER, lost
        assert result["lost_robot_outcomes"] == {str(x["id"]): "lost" for x in lost}
        assert all(x["tick"] >= 100 for x in lost), "lost after the kill, not before"
        latency = sorted(x["seen_at"] - t_kill for x in lost)
        measured("robots of the killed container reported lost",
                 f"{latency[0]:.2f} to {latency[-1]:.2f} s after podman kill (lease {LEASE_S:.0f} s)")
        assert latency[-1] <= LEASE_S + 1.5
        # the gate supervises the robots, and saw them go too
        assert {x["id"] for x in result["lost_seen_by"]["gate"]} == {x["id"] for x in lost}
        # the others ran to the end and ended cleanly
        assert result["dropped_messages"]["agents_reporting"] == robots - PER_CONTAINER
        assert result["claims"]["granted"] == robots
        for service in ("world", "gate", "agent"):
            a.wait(service, timeout_s=30)
        codes = {**a.exit_codes(), **{f"b-{k}": v for k, v in b.exit_codes().items()}}
        codes.pop("router_1")
        assert codes == {"orchestrator_1": 0, "world_1": 0, "gate_1": 0, "agent_1": 0,
                         "agent_2": 0, "b-agent_1": 137}, codes
    finally:
        # machine 1 first: its router is on machine 2's network too
        downs = {p.name: p.down() for p in projects}
        left = {p.name: p.leftovers() for p in projects}
        new_volumes = set(podman("volume", "ls", "-q").split()) - volumes_before
        for p in projects:       # only if down failed: remove what is ours anyway
            for n in left[p.name]:
                podman("rm", "-f", n, check=False)
                podman("network", "rm", "-f", n, check=False)
    for name, r in downs.items():
        assert r.returncode == 0, (name, r.stderr[-2000:])
    assert not any(left.values()), f"left behind: {left}"
    assert not new_volumes, f"volumes left behind: {new_volumes}"


EXAMPLE = os.path.join(os.path.dirname(DEPLOY), "examples", "subcdm-random-subset")
BROKEN_PLUGIN = """\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"
[project]
name = "subcdm-broken-plugin"
version = "0.1.0"
dependencies = ["subcdm"]
[project.entry-points."subcdm.strategies"]
broken = "subcdm_broken_plugin_missing:Broken"
[tool.setuptools]
py-modules = []
"""


def test_build_with_a_plugin_runs_it_in_the_container(images, tmp_path):
    """containers.sh build --with PATH: the example plugin installed in the
    image under its entry-point name; a run of it in a container has the
    host's trace (the plugin from its source directory). A plugin that cannot
    be imported fails the build naming it; a PATH that is no project is a
    clear error."""
    tag = "localhost/subcdm:test-plugins"
    env = dict(images, SUBCDM_IMAGE=tag)
    try:
        t0 = time.monotonic()
        r = subprocess.run([SCRIPT, "build", "--with", EXAMPLE], env=env, capture_output=True,
                           text=True, timeout=1800)
        assert r.returncode == 0, r.stderr[-4000:]
        measured("containers.sh build --with examples/subcdm-random-subset",
                 f"{time.monotonic() - t0:.0f} s")
        assert podman("image", "inspect", tag, "--format",
                      '{{index .Labels "io.subcdm.plugins"}}') == EXAMPLE
        code = ("import subcdm; r = subcdm.simulate(strategy={!r}, robots=20, max_time=30, "
                "seed=3, black=0.44); print(r.trace_sha256, r.dm_robots_steady)")
        inside = podman("run", "--rm", tag, "python", "-c", code.format("random-subset"))
        sys.path.insert(0, EXAMPLE)
        try:
            import subcdm
            here = subcdm.simulate(strategy="subcdm_random_subset:RandomSubset", robots=20,
                                   max_time=30, seed=3, black=0.44)
        finally:
            sys.path.remove(EXAMPLE)
        assert inside.split()[0] == here.trace_sha256, (inside, here.trace_sha256)
        # a plugin whose entry point names a module that is not there
        broken = tmp_path / "broken-plugin"
        broken.mkdir()
        (broken / "pyproject.toml").write_text(BROKEN_PLUGIN)
        r = subprocess.run([SCRIPT, "build", "--with", str(broken)], env=env, capture_output=True,
                           text=True, timeout=1800)
        assert r.returncode != 0 and "strategy 'broken'" in r.stderr, r.stderr[-3000:]
        assert "cannot import module 'subcdm_broken_plugin_missing'" in r.stderr
        assert "the plugin layer failed" in r.stderr
        # ... and the tag still holds the image with the example plugin
        assert podman("image", "inspect", tag, "--format",
                      '{{index .Labels "io.subcdm.plugins"}}') == EXAMPLE
        r = subprocess.run([SCRIPT, "build", "--with", str(tmp_path / "nothing")], env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 2 and "not a Python project" in r.stderr, r.stderr[-2000:]
    finally:
        podman("rmi", "--force", tag, check=False)
