"""subcdm sweep --cluster against a real Dask cluster (issue 20): a `dask
scheduler` and two `dask worker` processes (each with its nanny, as users
start them) started here, each on a host of its own: network namespaces joined
by a bridge (tests/netns.py, 198.18.0.0/15), the scheduler and the sweep's
client on "head", one worker on "hosta" and one on "hostb". Where namespaces
cannot be made (not root, no iproute2) every "host" is this machine's loopback,
and the tests say so in their output (the `hosts` fixture's note).

Checked: the cluster's rows have the trace hashes of the local sweep's (both
engines); a worker killed with SIGKILL mid-sweep loses no run and no row is
written twice; Ctrl-C cancels the submitted tasks and loses no finished row;
the scheduler gone is a clear error with the store intact, and a rerun against
a new scheduler resumes; no scheduler, no worker with the emulator resource,
and no Dask installed are clear errors. Every process started here is stopped
by its PID (its process group) and every namespace removed."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

import netns
from subcdm.orchestrator.experiments.sweep_runner import run_sweep
from subcdm.orchestrator.experiments.sweep_spec import load_spec
from subcdm.orchestrator.experiments.sweep_store import read_rows

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, "deploy")
PORT = 8786
SUBCDM = [sys.executable, "-m", "subcdm.orchestrator"]
DASK = [sys.executable, "-m", "dask"]
LOOPBACK = "127.0.0.1"

# What the probe (run on "head", where the scheduler is reachable) prints: the
# workers, the tasks the scheduler still holds, how many tasks each worker ran,
# and the tasks that were taken from a worker while running (its death) and
# finished later: in the scheduler's transition log, processing -> released,
# then -> memory.
PROBE = r"""
import json, sys
from distributed import Client

def retried(dask_scheduler):
    taken, out = set(), set()
    for t in dask_scheduler.transition_log:
        k = str(t.key)
        if t.start == "processing" and t.finish == "released":
            taken.add(k)
        elif t.finish == "memory" and k in taken:
            out.add(k)
    return sorted(out)

c = Client(sys.argv[1], timeout=20)
c.wait_for_workers(int(sys.argv[2]), timeout=90)
info = c.scheduler_info(n_workers=-1)["workers"]
out = {"workers": {a: {"name": w.get("name"), "resources": w.get("resources")}
                   for a, w in info.items()},
       "tasks": c.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)),
       "executed": c.run(lambda dask_worker: dask_worker.state.executed_count),
       "retried": c.run_on_scheduler(retried)}
print(json.dumps(out))
c.close()
"""


class Hosts:
    """Named hosts: network namespaces (tests/netns.py) or, where they cannot
    be made, this machine's loopback for all of them (``note`` says so)."""

    def __init__(self, names):
        self.names = list(names)
        self.note = netns.available()
        self.net = None
        self.procs = []
        self.ports = {}
        if self.note is None:
            self.net = netns.Network(self.names).__enter__()
        else:
            self.note = f"no network namespaces here ({self.note}): every host is the loopback"

    def addr(self, host: str) -> str:
        return self.net.addr(host) if self.net else LOOPBACK

    def popen(self, host, argv, **kw):
        kw.setdefault("cwd", ROOT)
        if self.net:
            return self.net.popen(host, argv, **kw)
        kw.setdefault("stdin", subprocess.DEVNULL)
        kw.setdefault("start_new_session", True)
        p = subprocess.Popen(argv, **kw)
        self.procs.append(p)
        return p

    def run(self, host, argv, timeout=180, **kw):
        p = self.popen(host, argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
        try:
            out, err = p.communicate(timeout=timeout)
        finally:
            if p.poll() is None:
                kill_group(p)
        return subprocess.CompletedProcess(argv, p.returncode, out, err)

    def close(self):
        for p in self.procs:
            kill_group(p)
        self.procs = []
        if self.net:
            self.net.close()         # its processes' groups, then the namespaces
            self.net = None


def kill_group(p, sig=signal.SIGKILL):
    """Signal the process group of a process started here (its pid: the group's id)."""
    try:
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        p.wait(10)
    except subprocess.TimeoutExpired:
        pass


def group_members(pgid: int) -> list:
    """Live processes of a process group (zombies are dead)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    rest = fh.read().rsplit(")", 1)[1].split()
            except (FileNotFoundError, ProcessLookupError):
                continue
            if rest[0] != "Z" and int(rest[2]) == pgid:
                out.append(int(d))
    return out


def wait_gone(pgid: int, timeout=15.0) -> list:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        left = group_members(pgid)
        if not left:
            return []
        time.sleep(0.1)
    return group_members(pgid)


class DaskCluster:
    """A scheduler on ``head`` and workers on other hosts, as a user starts them."""

    def __init__(self, hosts: Hosts, logdir, port=PORT, head="head"):
        self.hosts, self.logdir, self.port, self.head = hosts, str(logdir), port, head
        self.address = f"tcp://{hosts.addr(head)}:{port}"
        self.scheduler = None
        self.workers = {}

    def _log(self, name):
        return open(os.path.join(self.logdir, f"{name}.log"), "ab")

    def start_scheduler(self):
        self.scheduler = self.hosts.popen(
            self.head, DASK + ["scheduler", "--host", self.hosts.addr(self.head), "--port",
                               str(self.port), "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=self._log(f"scheduler-{self.port}"))
        return self

    def start_worker(self, host, name=None, resources="emulator=1"):
        name = name or host
        argv = DASK + ["worker", self.address, "--host", self.hosts.addr(host), "--name", name,
                       "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                       "--local-directory", os.path.join(self.logdir, f"scratch-{name}"),
                       "--death-timeout", "15"]
        if resources:
            argv += ["--resources", resources]
        self.workers[name] = self.hosts.popen(host, argv, stdout=subprocess.DEVNULL,
                                              stderr=self._log(f"worker-{name}"))
        return self.workers[name]

    def probe(self, n_workers) -> dict:
        r = self.hosts.run(self.head, [sys.executable, "-c", PROBE, self.address, str(n_workers)],
                           timeout=120)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    def logs(self) -> str:
        text = []
        for f in sorted(os.listdir(self.logdir)):
            if f.endswith(".log"):
                with open(os.path.join(self.logdir, f), errors="replace") as fh:
                    text.append(f"--- {f}\n{fh.read()[-2000:]}")
        return "\n".join(text)

    def stop(self):
        for p in list(self.workers.values()) + [self.scheduler]:
            if p is not None:
                kill_group(p, signal.SIGTERM)
                kill_group(p)
                assert not wait_gone(p.pid), f"processes of group {p.pid} left running"


# ------------------------------------------------------------------ fixtures

@pytest.fixture(scope="module")
def hosts():
    h = Hosts(["head", "hosta", "hostb"])
    if h.note:
        print(f"\ntest_cluster: {h.note}")
    tag = h.net.tag if h.net else None
    try:
        yield h
    finally:
        h.close()
        if tag:
            assert not [n for n in netns.leftover_namespaces() if tag in n], "namespaces left"


@pytest.fixture(scope="module")
def cluster(hosts, tmp_path_factory):
    c = DaskCluster(hosts, tmp_path_factory.mktemp("dask")).start_scheduler()
    c.start_worker("hosta")
    c.start_worker("hostb")
    try:
        c.probe(2)
        yield c
    finally:
        c.stop()


def sweep_argv(args, out, address):
    return SUBCDM + ["sweep", *args, "--out", str(out), "--cluster", address]


def local_rows(args_spec: dict, options: dict, out) -> dict:
    spec = load_spec(None, args_spec, options)
    s = run_sweep(spec, str(out), jobs=1, quiet=True)
    assert s["failed"] == 0
    return {r["key"]: r for r in read_rows(str(out))}


def keyed(path) -> dict:
    rows = read_rows(str(path))
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)), "a row written twice"
    return {r["key"]: r for r in rows}


def lines(path) -> int:
    try:
        with open(path) as fh:
            return fh.read().count("\n")
    except FileNotFoundError:
        return 0


def wait_lines(path, n, proc, timeout=120):
    end = time.monotonic() + timeout
    while lines(path) < n:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else proc.returncode
        assert time.monotonic() < end, f"no {n} rows in {timeout} s"
        time.sleep(0.05)


# ------------------------------------------------------------------ the checks

SMALL = ["--strategy", "leader,distributed", "--robots", "20", "--max-time", "60",
         "--reps", "2", "--seed0", "5"]


@pytest.mark.slow     # network namespaces (the fast tier leaves them out: tests/conftest.py)
def test_cluster_sweep_rows_equal_the_local_sweep(hosts, cluster, tmp_path):
    out = tmp_path / "cluster.jsonl"
    r = hosts.run("head", sweep_argv(SMALL, out, cluster.address))
    assert r.returncode == 0, r.stderr + cluster.logs()
    assert "to run on the Dask cluster" in r.stderr and "(2 workers, 2 threads" in r.stderr
    remote = keyed(out)
    local = local_rows({"strategy": "leader,distributed", "robots": "20", "max_time": "60"},
                       {"reps": 2, "seed0": 5}, tmp_path / "local.jsonl")
    assert set(remote) == set(local) and len(local) == 4
    for k, row in local.items():
        assert remote[k]["status"] == "complete"
        for field in ("trace_sha256", "seed", "rep", "decision", "decision_time_s", "sim_time_s",
                      "dm_robots_steady", "point", "axes"):
            assert remote[k][field] == row[field], (k, field)
    # the CSV too, and a rerun has nothing to do (it does not even need the cluster)
    assert (tmp_path / "cluster.csv").exists()
    again = subprocess.run(SUBCDM + ["sweep", *SMALL, "--out", str(out), "--cluster",
                                     "tcp://127.0.0.1:1"], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
    assert again.returncode == 0 and "4 already in" in again.stderr, again.stderr
    # both hosts ran runs
    executed = cluster.probe(2)["executed"]
    assert len(executed) == 2 and all(n >= 1 for n in executed.values()), executed


@pytest.mark.slow     # network namespaces (the fast tier leaves them out: tests/conftest.py)
def test_emulator_engine_on_the_cluster_matches_the_local_emulator(hosts, cluster, tmp_path):
    args = ["--engine", "emulator", "--strategy", "distributed", "--robots", "10",
            "--max-time", "30", "--reps", "2", "--seed0", "3"]
    out = tmp_path / "emu.jsonl"
    r = hosts.run("head", sweep_argv(args, out, cluster.address))
    assert r.returncode == 0, r.stderr + cluster.logs()
    assert "2 with emulator=1" in r.stderr, r.stderr
    remote = keyed(out)
    assert len(remote) == 2 and {r["engine"] for r in remote.values()} == {"emulator"}
    local = local_rows({"strategy": "distributed", "robots": "10", "max_time": "30"},
                       {"reps": 2, "seed0": 3, "engine": "emulator"}, tmp_path / "local.jsonl")
    assert {k: v["trace_sha256"] for k, v in remote.items()} == \
        {k: v["trace_sha256"] for k, v in local.items()}


EXAMPLE = os.path.join(ROOT, "examples", "subcdm-random-subset")
PLUGIN = "subcdm_random_subset:RandomSubset"


@pytest.mark.slow
def test_a_plugin_not_installed_on_the_workers_is_shipped_to_them(hosts, cluster, tmp_path):
    """The example plugin, on the client's PYTHONPATH only (the workers, on
    their own hosts, have never seen it): its code goes to the workers and
    the rows are those of a local sweep."""
    args = ["--strategy", PLUGIN, "--robots", "20", "--max-time", "40", "--reps", "2",
            "--seed0", "4"]
    out = tmp_path / "plugin.jsonl"
    env = dict(os.environ, PYTHONPATH=EXAMPLE)
    r = hosts.run("head", sweep_argv(args, out, cluster.address), env=env)
    assert r.returncode == 0, r.stderr + cluster.logs()
    assert f"strategy {PLUGIN}: its code shipped to the workers" in r.stderr, r.stderr
    remote = keyed(out)
    sys.path.insert(0, EXAMPLE)
    try:
        local = local_rows({"strategy": PLUGIN, "robots": "20", "max_time": "40"},
                           {"reps": 2, "seed0": 4}, tmp_path / "local.jsonl")
    finally:
        sys.path.remove(EXAMPLE)
    assert len(local) == 2 and {k: v["trace_sha256"] for k, v in remote.items()} == \
        {k: v["trace_sha256"] for k, v in local.items()}


PLUGIN_SOURCE = """\
from subcdm.strategy import Output, RandomWalk, Telemetry, ROLE_IDLE
VERSION = {v}
class Walker:
    def __init__(self, setup):
        self.walk = RandomWalk(setup.params.walk, setup.rng, setup.params.tick_rate)
    def step(self, sense, inbox):
        return Output(self.walk.step(sense.proximity), None,
                      Telemetry(VERSION % 2, ROLE_IDLE, 0, None, None))
"""


def test_a_worker_without_the_clients_plugin_code_is_refused(tmp_path, monkeypatch):
    """A real local Dask worker holding version 1 of a plugin, the client
    version 2: shipped, the worker runs version 2; not shipped (as for a
    plugin installed on the client, which every worker must install itself),
    the sweep is refused before any run, naming the worker and the plugin,
    and so is a worker that cannot import it at all."""
    distributed = pytest.importorskip("distributed")
    import importlib
    import logging
    import uuid
    from subcdm.core import strategies
    from subcdm.orchestrator.experiments import sweep_cluster
    from subcdm.orchestrator.experiments.sweep_cluster import ClusterError
    module = f"walker_{uuid.uuid4().hex[:8]}"
    old, new, none = tmp_path / "v1", tmp_path / "v2", tmp_path / "none"
    for d, v in ((old, 1), (new, 2)):
        d.mkdir()
        (d / f"{module}.py").write_text(PLUGIN_SOURCE.format(v=v))
    name = f"{module}:Walker"
    spec = load_spec(None, {"strategy": name, "robots": "6", "max_time": "5"}, {"reps": 1})

    def sweep(cluster, out):
        return run_sweep(spec, str(tmp_path / out), quiet=True, cluster=cluster.scheduler_address)

    def fresh_client_code(path):
        sys.modules.pop(module, None)
        strategies._resolved.pop(name, None)
        monkeypatch.syspath_prepend(str(path))
        importlib.invalidate_caches()

    # the worker process starts with version 1 on its path (spawn hands it sys.path)
    monkeypatch.syspath_prepend(str(old))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        sys.path.remove(str(old))
        fresh_client_code(new)
        assert importlib.import_module(module).VERSION == 2
        with monkeypatch.context() as m:
            m.setattr(strategies, "plugin_archive", lambda n, d: None)
            with pytest.raises(ClusterError) as err:
                sweep(cluster, "refused.jsonl")
            assert f"has other code for strategy {name!r}" in str(err.value)
            assert "deploy/containers.sh build --with PATH" in str(err.value)
            assert lines(tmp_path / "refused.jsonl") == 0
        s = sweep(cluster, "shipped.jsonl")               # shipped: version 2 everywhere
        assert s["failed"] == 0 and lines(tmp_path / "shipped.jsonl") == 1
        # the worker ran version 2 (it had resolved version 1 for the refused
        # check): its trace is this process's version-2 run's, not version 1's
        here = run_sweep(spec, str(tmp_path / "here.jsonl"), jobs=1, quiet=True)
        assert here["failed"] == 0
        (old / f"{module}_v1.py").write_text(PLUGIN_SOURCE.format(v=1))
        monkeypatch.syspath_prepend(str(old))
        v1 = run_sweep(load_spec(None, {"strategy": f"{module}_v1:Walker", "robots": "6",
                                        "max_time": "5"}, {"reps": 1}),
                       str(tmp_path / "v1.jsonl"), jobs=1, quiet=True)
        assert v1["failed"] == 0
        trace = {n: read_rows(str(tmp_path / f"{n}.jsonl"))[0]["trace_sha256"]
                 for n in ("shipped", "here", "v1")}
        assert trace["shipped"] == trace["here"] != trace["v1"], trace
        with distributed.Client(cluster.scheduler_address, set_as_default=False) as c:
            codes = c.run(sweep_cluster.plugin_codes, [name])
            assert [v[name] for v in codes.values()] == [strategies.plugin_code(name)]
    # a worker that cannot import it at all (another module: a LocalCluster's
    # scheduler runs in this process, and the upload above reached it too)
    other = f"{module}_b"
    none.mkdir()
    (none / f"{other}.py").write_text(PLUGIN_SOURCE.format(v=3))
    spec = load_spec(None, {"strategy": f"{other}:Walker", "robots": "6", "max_time": "5"},
                     {"reps": 1})
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        monkeypatch.syspath_prepend(str(none))           # after the worker started
        with monkeypatch.context() as m:
            m.setattr(strategies, "plugin_archive", lambda n, d: None)
            with pytest.raises(ClusterError) as err:
                sweep(cluster, "unknown.jsonl")
        assert f"cannot load strategy '{other}:Walker'" in str(err.value), str(err.value)
        assert "cannot import module" in str(err.value)


KILL = ["--strategy", "leader,distributed", "--robots", "40", "--max-time", "150",
        "--black", "0.48", "--reps", "3", "--seed0", "9"]


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_no_run(hosts, cluster, tmp_path):
    out = tmp_path / "kill.jsonl"
    proc = hosts.popen("head", sweep_argv(KILL, out, cluster.address),
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_lines(out, 1, proc)
        victim = cluster.workers["hostb"]
        kill_group(victim)                            # the host's worker and its nanny
        assert not wait_gone(victim.pid), "the killed worker's processes live on"
        rc = proc.wait(timeout=180)
        err = proc.stderr.read()
    finally:
        kill_group(proc)
        cluster.start_worker("hostb")                 # for the tests after this one
    assert rc == 0, err + cluster.logs()
    rows = keyed(out)                                 # every row exactly once
    assert len(rows) == 6 and all(r["status"] == "complete" for r in rows.values())
    # the killed worker was running a run, which Dask gave to the other worker
    retried = [k for k in cluster.probe(2)["retried"] if any(r in k for r in rows)]
    assert retried, "no run was taken from the killed worker and run elsewhere"
    with open(out) as fh:
        assert all(line.endswith("\n") and json.loads(line) for line in fh)
    # the retried runs are the same runs: the local sweep's hashes
    local = local_rows({"strategy": "leader,distributed", "robots": "40", "max_time": "150",
                        "black": "0.48"}, {"reps": 3, "seed0": 9}, tmp_path / "local.jsonl")
    assert {k: v["trace_sha256"] for k, v in rows.items()} == \
        {k: v["trace_sha256"] for k, v in local.items()}


@pytest.mark.slow     # network namespaces (the fast tier leaves them out: tests/conftest.py)
def test_ctrl_c_cancels_the_submitted_tasks_and_keeps_the_finished_rows(hosts, cluster, tmp_path):
    out = tmp_path / "int.jsonl"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = hosts.popen("head", sweep_argv(KILL, out, cluster.address), env=env,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        wait_lines(out, 1, proc)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
        err = proc.stderr.read()
    finally:
        kill_group(proc)
    assert rc == 130 and "interrupted" in err, err
    first = read_rows(str(out))
    assert 1 <= len(first) < 6
    # the scheduler holds none of the sweep's tasks any more
    end = time.monotonic() + 20
    while (left := cluster.probe(2)["tasks"]) and time.monotonic() < end:
        time.sleep(0.5)
    assert left == 0, f"{left} tasks left on the scheduler after Ctrl-C"
    r = hosts.run("head", sweep_argv(KILL, out, cluster.address))
    assert r.returncode == 0 and f"{len(first)} already in" in r.stderr, r.stderr
    rows = read_rows(str(out))
    assert rows[:len(first)] == first and len(keyed(out)) == 6


@pytest.mark.slow
def test_scheduler_gone_is_a_clear_error_and_a_new_scheduler_resumes(hosts, tmp_path):
    # not 8787: the first scheduler's HTTP server (health, metrics) listens there
    c = DaskCluster(hosts, tmp_path, port=PORT + 10).start_scheduler()
    out = tmp_path / "gone.jsonl"
    try:
        c.start_worker("hosta", name="plain", resources=None)
        c.probe(1)
        # the emulator engine with no worker that has the resource: said at once, not a hang
        t0 = time.monotonic()
        r = hosts.run("head", sweep_argv(["--engine", "emulator", "--robots", "10", "--max-time",
                                          "30"], tmp_path / "emu.jsonl", c.address))
        assert r.returncode == 2 and "resource 'emulator'" in r.stderr, r.stderr
        assert "--resources emulator=1" in r.stderr and time.monotonic() - t0 < 60
        assert lines(tmp_path / "emu.jsonl") == 0
        # the scheduler killed mid-sweep
        proc = hosts.popen("head", sweep_argv(KILL, out, c.address),
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            wait_lines(out, 1, proc)
            kill_group(c.scheduler)
            rc = proc.wait(timeout=90)
            err = proc.stderr.read()
        finally:
            kill_group(proc)
        assert rc == 1 and "lost the Dask scheduler" in err and "rerun" in err, err
        assert "Traceback" not in err, err
        first = read_rows(str(out))
        assert 1 <= len(first) < 6 and all(r["status"] == "complete" for r in first)
        with open(out) as fh:
            assert all(line.endswith("\n") and json.loads(line) for line in fh)
        # no scheduler at all: a clear error, quickly (the connect timeout set low)
        env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="3s")
        r = hosts.run("head", sweep_argv(KILL, out, c.address), env=env)
        assert r.returncode == 2 and f"no Dask scheduler at {c.address}" in r.stderr, r.stderr
        assert read_rows(str(out)) == first
        # a new scheduler (same address) and worker: the rerun resumes
        for p in c.workers.values():
            kill_group(p)
        c.start_scheduler()
        c.start_worker("hostb", name="fresh", resources=None)
        c.probe(1)
        r = hosts.run("head", sweep_argv(KILL, out, c.address))
        assert r.returncode == 0 and f"{len(first)} already in" in r.stderr, r.stderr
        rows = read_rows(str(out))
        assert rows[:len(first)] == first and len(keyed(out)) == 6
    finally:
        c.stop()


# ------------------------------------------------------------- without a cluster

def test_without_dask_the_error_names_the_extra(tmp_path):
    code = ("import sys; sys.modules['distributed'] = None\n"
            "import subcdm.orchestrator.cli.sweep\n"
            "assert not [m for m in sys.modules if m.startswith('dask')], 'dask imported eagerly'\n"
            "from subcdm.orchestrator.cli import main\n"
            f"sys.exit(main(['sweep', '--robots', '6', '--max-time', '2', '--cluster', 'local:1', "
            f"'--out', {str(tmp_path / 's.jsonl')!r}]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 2 and "subcdm[cluster]" in r.stderr, r.stderr
    assert not (tmp_path / "s.jsonl").exists() or lines(tmp_path / "s.jsonl") == 0


def test_cluster_flag_values_and_the_environment_variable(tmp_path):
    from subcdm.core.config import ConfigError
    from subcdm.orchestrator.experiments.sweep_cluster import parse_target, resolve_target
    assert parse_target("local") == ("local", None)
    assert parse_target("local:3") == ("local", 3)
    assert parse_target("tcp://10.0.0.1:8786") == ("address", "tcp://10.0.0.1:8786")
    assert parse_target("head:8786") == ("address", "tcp://head:8786")
    for bad in ("local:0", "local:x", "nowhere", ""):
        with pytest.raises(ConfigError):
            parse_target(bad)
    old = os.environ.get("SUBCDM_CLUSTER")
    try:
        os.environ["SUBCDM_CLUSTER"] = "local:2"
        assert resolve_target(None) == "local:2" and resolve_target("tcp://h:1") == "tcp://h:1"
        os.environ["SUBCDM_CLUSTER"] = ""
        assert resolve_target(None) is None
    finally:
        if old is None:
            os.environ.pop("SUBCDM_CLUSTER", None)
        else:
            os.environ["SUBCDM_CLUSTER"] = old
    r = subprocess.run(SUBCDM + ["sweep", "--robots", "6", "--cluster", "local:1", "--jobs", "2",
                                 "--out", str(tmp_path / "s.jsonl")],
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2 and "--jobs" in r.stderr, r.stderr


def test_kubernetes_manifest_validates_and_its_dask_commands_parse():
    """deploy/k8s/dask.yaml: every object against the Kubernetes schemas (strictly,
    offline, as tests/test_deploy_config.py checks the other manifests), and every
    container's `dask ...` command through Dask's own command-line parsers."""
    import kubernetes_validate as kv
    import yaml
    from distributed.cli import dask_scheduler, dask_worker

    with open(os.path.join(DEPLOY, "k8s", "dask.yaml")) as fh:
        docs = [d for d in yaml.safe_load_all(fh) if d]
    version = kv.latest_version()
    for o in docs:
        kv.validate(o, version, strict=True)
    objs = {(o["kind"], o["metadata"]["name"]): o for o in docs}
    with open(os.path.join(DEPLOY, "k8s", "namespace.yaml")) as fh:
        ns = yaml.safe_load(fh)["metadata"]["name"]
    with open(os.path.join(DEPLOY, "kustomization.yaml")) as fh:
        image = yaml.safe_load(fh)["images"][0]["name"]
    assert all(o["metadata"]["namespace"] == ns for o in docs)
    svc = objs[("Service", "subcdm-dask-scheduler")]
    (dask_port,) = [p for p in svc["spec"]["ports"] if p["name"] == "dask"]
    address = f"tcp://{svc['metadata']['name']}:{dask_port['port']}"
    deployments = [o for o in docs if o["kind"] == "Deployment"]
    assert len(deployments) == 3
    resources = {}
    for d in deployments:
        pod = d["spec"]["template"]
        assert d["spec"]["selector"]["matchLabels"].items() <= pod["metadata"]["labels"].items()
        assert pod["spec"]["securityContext"]["runAsUser"] == 10001
        (c,) = pod["spec"]["containers"]
        assert c["image"].split(":")[0] == image
        args = c["args"]
        assert args[0] == "dask", "the entrypoint runs any other first argument as a command"
        if args[1] == "scheduler":
            params = dask_scheduler.main.make_context("dask scheduler", list(args[2:])).params
            assert int(params["port"]) == dask_port["targetPort"] == dask_port["port"]
            assert svc["spec"]["selector"].items() <= pod["metadata"]["labels"].items()
        else:
            assert args[1] == "worker"
            params = dask_worker.main.make_context("dask worker", list(args[2:])).params
            assert params["scheduler"] == address
            assert params["nthreads"] == 1 and params["n_workers"] == "1"
            resources[d["metadata"]["name"]] = params["resources"]
    assert resources == {"subcdm-dask-worker": None, "subcdm-dask-emulator": "emulator=1"}


def test_a_failing_run_is_a_failed_row_once_not_retried(tmp_path):
    """A run that fails for its own reasons (here a setting that only the run
    itself gets to see: validation is skipped) comes back as a failed row with
    its error, run once; the other runs are unaffected. On a local cluster
    (local:1, a real scheduler and worker process started by the runner)."""
    from subcdm.orchestrator.experiments.sweep_cluster import ClusterRunner
    from subcdm.orchestrator.experiments.sweep_spec import expand
    tasks = expand(load_spec(None, {"robots": "6", "max_time": "2"}, {"reps": 2}))
    tasks[1] = dict(tasks[1], point=dict(tasks[1]["point"], robots=-3))
    rows = []
    with ClusterRunner("local:1", "in-process") as runner:
        runner.run(tasks, rows.append)
        started = runner.client.run(lambda dask_worker: dask_worker.state.executed_count)
    by_key = {r["key"]: r for r in rows}
    assert len(rows) == 2 and set(by_key) == {t["key"] for t in tasks}
    assert by_key[tasks[0]["key"]]["status"] == "complete"
    bad = by_key[tasks[1]["key"]]
    assert bad["status"] == "failed" and "robots" in bad["error"] and bad["traceback"]
    assert sum(started.values()) == 2, f"a run was retried: {started}"
