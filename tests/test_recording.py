"""Rerun recordings of real runs (issue 5, "What must be shown"): checked
with the ``rerun`` CLI that ships with rerun-sdk (``rrd verify``, ``rrd
print``, ``rrd compare``) and read back with its chunk reader; the recorder
never changes what the robots do."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from subcdm.core.messages import Telemetry
from subcdm.core.params import ROLE_DM, ROLE_DOWN, ROLE_IDLE, ROLE_LEADER, ROLE_RELAY
from subcdm.orchestrator.cli import main as cli_main
from subcdm.orchestrator.running.emulator import Emulator
from subcdm.orchestrator.running.inprocess import InProcessEngine
from subcdm.orchestrator.observing.detectors import RunMonitor
from subcdm.orchestrator.observing.rerun_draw import floor_of, recording_id
from subcdm.orchestrator.observing.rerun_sinks import RerunStream
from subcdm.world.world import World

from conftest import cfg_for

RERUN = os.path.join(os.path.dirname(sys.executable), "rerun")

ARENA = {"/arena/floor", "/arena/walls", "/arena/robots", "/arena/robots/role"}
PLOTS = {"/plots/dm_robots", "/plots/white_share/dm", "/plots/white_share/all",
         "/plots/robots_down"}
PER_STRATEGY = {
    "swarm": set(),
    "leader": {"/plots/s"},
    "distributed": {"/plots/s", "/plots/s_distribution", "/plots/alpha"},
}


def rerun_cli(*args, check=True):
    env = dict(os.environ, RUST_LOG="warn")
    proc = subprocess.run([RERUN, *args], capture_output=True, text=True, timeout=120, env=env)
    if check:
        assert proc.returncode == 0, f"rerun {' '.join(args)}: {proc.stderr[-2000:]}"
    return proc


def record(cfg, path, engine="in-process", **kw):
    """One in-process run saved to ``path``; returns the run's result."""
    rec = RerunStream(cfg, engine, rrd_path=str(path), **kw)
    result = InProcessEngine(cfg, observers=[rec.observer]).run()
    rec.close()
    return result


def read_chunks(path):
    """entity path -> {"ticks": sorted ticks, "static": bool, "rows": [pydict rows]}."""
    from rerun.chunk import RrdReader
    reader = RrdReader(str(path))
    [store] = reader.recordings()
    out = {}
    for chunk in reader.stream(store=store):
        ent = out.setdefault(chunk.entity_path, {"ticks": [], "static": False, "data": []})
        if chunk.is_static:
            ent["static"] = True
            continue
        data = chunk.to_record_batch().to_pydict()
        ent["ticks"].extend(data["tick"])
        ent["data"].append(data)
    for ent in out.values():
        ent["ticks"].sort()
    return store, out


def events_of(chunks):
    rows = []
    for data in chunks.get("/events", {"data": []})["data"]:
        for t, texts in zip(data["tick"], data["TextLog:text"]):
            rows.extend((t, text) for text in texts)
    return sorted(rows, key=lambda r: r[0])


# -- the recorder does not change the run ---------------------------------------
@pytest.mark.parametrize("strategy", ["swarm", "leader", "distributed"])
def test_recording_leaves_the_trace_unchanged(strategy, tmp_path):
    cfg = cfg_for(strategy, max_time=30.0)
    plain = InProcessEngine(cfg).run()
    recorded = record(cfg, tmp_path / "run.rrd", links=True)
    assert recorded["trace_sha256"] == plain["trace_sha256"]
    assert recorded["ticks"] == plain["ticks"]
    assert recorded["events"] == plain["events"]


def test_floor_is_the_worlds_floor():
    cfg = cfg_for("leader", seed=11, max_time=30.0)
    assert np.array_equal(floor_of(cfg).black, World.of_run(cfg).floor.black)


# -- real recordings checked with the rerun CLI ---------------------------------
@pytest.mark.parametrize("strategy", ["leader", "distributed"])
def test_cli_simulate_saves_a_recording_next_to_the_result(strategy, tmp_path):
    out = tmp_path / "results"
    # distributed: alpha per tick and no 50 s hold, so that s_i rises (and is
    # logged) within 40 s of 20 robots; per observation it takes minutes
    extra = ({"distributed": {"alpha_update": "per-tick", "alpha_hold_s": 0.0}}
             if strategy == "distributed" else {})
    conf = tmp_path / "c.toml"
    conf.write_text("".join(f"[{sec}]\n" + "".join(f'{k} = {json.dumps(v)}\n'
                                                    for k, v in kv.items())
                            for sec, kv in extra.items()))
    code = cli_main(["simulate", "--strategy", strategy, "--robots", "20", "--seed", "3",
                     "--max-time", "40", "--out", str(out), "--quiet", "--name", "r",
                     "--config", str(conf)])
    assert code == 0
    result = json.loads((out / "r.json").read_text())
    rrd = out / "r.rrd"
    assert result["recording"] == str(rrd) and rrd.exists()
    rerun_cli("rrd", "verify", str(rrd))
    printed = rerun_cli("rrd", "print", str(rrd)).stdout
    expected = ARENA | PLOTS | PER_STRATEGY[strategy] | {"/events"}
    for entity in expected:
        assert f" - {entity} - " in printed, f"{entity} not in `rerun rrd print`"
    store, chunks = read_chunks(rrd)
    assert store.application_id == "subcdm"
    assert store.recording_id == recording_id(cfg_for(strategy, seed=3, max_time=40.0, **extra),
                                              "in-process")
    ticks = result["ticks"]
    assert ticks == 400
    for entity in ("/arena/robots", "/arena/robots/role", "/plots/dm_robots",
                   "/plots/white_share/all", "/plots/robots_down"):
        assert chunks[entity]["ticks"] == list(range(ticks)), entity
    # the time series agree with the monitor's per-second figures
    dm = sorted((t, v[0]) for data in chunks["/plots/dm_robots"]["data"]
                for t, v in zip(data["tick"], data["Scalars:scalars"]))
    assert [int(v) for t, v in dm if t % 10 == 0] == result["dm_robots_per_s"]
    # one point per robot, of the robot's real radius, in the arena
    data = chunks["/arena/robots"]["data"][0]
    pos = np.array(data["Points2D:positions"][0])
    assert pos.shape == (20, 2) and (pos > 0).all() and (pos < 8.0).all()
    events = events_of(chunks)
    if strategy == "leader":
        assert events and events[0][0] == 0 and events[0][1].startswith("leader elected")
    else:
        assert any(text.startswith("s_i up") for _, text in events)
    assert chunks["/arena/floor"]["static"]


def test_flags_rrd_path_and_no_rrd(tmp_path):
    out = tmp_path / "results"
    where = tmp_path / "elsewhere" / "x.rrd"
    args = ["simulate", "--strategy", "swarm", "--robots", "20", "--max-time", "5",
            "--out", str(out), "--quiet", "--name", "a"]
    # a directory that is not there is an error before the run (issue 26), not made
    assert cli_main(args + ["--rrd", str(where)]) == 2
    assert not (tmp_path / "elsewhere").exists() and not (out / "a.json").exists()
    where.parent.mkdir()
    assert cli_main(args + ["--rrd", str(where)]) == 0
    assert where.exists() and not (out / "a.rrd").exists()
    rerun_cli("rrd", "verify", str(where))
    assert cli_main(args[:-1] + ["b", "--no-rrd"]) == 0
    assert (out / "b.json").exists() and not (out / "b.rrd").exists()
    assert "recording" not in json.loads((out / "b.json").read_text())


def test_same_seed_recordings_compare_equal_different_seeds_do_not(tmp_path):
    a, b, c = tmp_path / "a.rrd", tmp_path / "b.rrd", tmp_path / "c.rrd"
    ra = record(cfg_for("distributed", seed=5, max_time=30.0), a)
    rb = record(cfg_for("distributed", seed=5, max_time=30.0), b)
    rc = record(cfg_for("distributed", seed=6, max_time=30.0), c)
    assert ra["trace_sha256"] == rb["trace_sha256"] != rc["trace_sha256"]
    rerun_cli("rrd", "compare", str(a), str(b))
    assert rerun_cli("rrd", "compare", str(a), str(c), check=False).returncode != 0


def test_events_from_telemetry_changes(tmp_path):
    """Scripted telemetry: a robot goes down and comes back, the leader's s
    rises, a new leader is elected; the monitor's own events come through."""
    cfg = cfg_for("leader", robots=4, max_time=30.0)
    path = tmp_path / "ev.rrd"
    rec = RerunStream(cfg, "in-process", rrd_path=str(path), batch_ticks=7)
    monitor = RunMonitor(cfg)
    poses = np.array([[1.0, 1.0, 0.0], [2.0, 1.0, 0.0], [3.0, 1.0, 0.0], [4.0, 1.0, 0.0]])

    def tel(tick):
        leader = 0 if tick < 20 else 2
        s = 1 if tick < 10 else 2
        rows = []
        for rid in range(4):
            role = ROLE_LEADER if rid == leader else (ROLE_DM if rid == 1 else ROLE_IDLE)
            if rid == 3 and 5 <= tick < 12:
                role = ROLE_DOWN
            rows.append(Telemetry(rid % 2, role, s if role != ROLE_DOWN else 0, None))
        return rows

    for tick in range(30):
        if tick == 15:
            monitor.events.append((15, "fault: robot 1 malfunctioning"))
        rec.observer(tick, poses, tel(tick), monitor)
    monitor.events.append((29, "decision reached"))   # after the last tick, as the emulator does
    rec.close()
    rerun_cli("rrd", "verify", str(path))
    _, chunks = read_chunks(path)
    events = events_of(chunks)
    assert (0, "leader elected: robot 0 (s = 1)") in events
    assert (5, "robots down: 3") in events
    assert (10, "s 1 -> 2 (leader 0)") in events
    assert (12, "robots back up: 3") in events
    assert (15, "fault: robot 1 malfunctioning") in events
    assert (20, "leader elected: robot 2 (s = 2)") in events
    assert events[-1] == (29, "decision reached")
    down = [v[0] for data in chunks["/plots/robots_down"]["data"]
            for v in data["Scalars:scalars"]]
    assert down == [1.0 if 5 <= t < 12 else 0.0 for t in range(30)]
    roles = [list(r) for data in chunks["/arena/robots/role"]["data"]
             for r in data["Points2D:class_ids"]]
    assert roles[6] == [ROLE_LEADER, ROLE_DM, ROLE_IDLE, ROLE_DOWN]
    assert ROLE_RELAY not in roles[6]


# -- the emulator: fed over Zenoh, recorded by the orchestrator ------------------
@pytest.mark.slow
def test_emulator_run_with_recording(tmp_path):
    cfg = cfg_for("distributed", robots=20, max_time=20.0)
    reference = InProcessEngine(cfg).run()
    path = tmp_path / "em.rrd"
    rec = RerunStream(cfg, "emulator", rrd_path=str(path))
    result = Emulator(cfg, observers=[rec.observer]).run()
    rec.close()
    assert result["status"] == "complete", result.get("error")
    assert result["trace_sha256"] == reference["trace_sha256"]
    rerun_cli("rrd", "verify", str(path))
    store, chunks = read_chunks(path)
    assert store.recording_id == recording_id(cfg, "emulator")
    assert chunks["/arena/robots"]["ticks"] == list(range(result["ticks"]))
    texts = [text for _, text in events_of(chunks)]
    assert "run started" in texts
    # the same poses and opinions as the in-process engine's recording
    ref = tmp_path / "ref.rrd"
    record(cfg, ref)
    _, ref_chunks = read_chunks(ref)
    for entity in ("/arena/robots", "/plots/white_share/all", "/plots/s"):
        assert ([d[k] for d in chunks[entity]["data"] for k in d if ":" in k]
                == [d[k] for d in ref_chunks[entity]["data"] for k in d if ":" in k]), entity


# -- live: --rerun-connect to a running viewer ------------------------------------
def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_rerun_connect_streams_the_run_to_a_viewer(tmp_path):
    """A real Rerun endpoint (``rerun --serve-grpc``, the server that ships with
    rerun-sdk, the one a viewer connects to; it needs no graphics adapter)
    receives the run through ``--rerun-connect``: what it saved of the stream
    equals the run's own .rrd (``rerun rrd compare``), with the recording's id,
    every tick and the default blueprint's views."""
    import signal
    import socket
    import time
    from rerun.chunk import RrdReader
    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    received = tmp_path / "received.rrd"
    # its own process group: the `rerun` entry point runs the binary as a
    # child, which must go too when the test ends
    server = subprocess.Popen([RERUN, "--serve-grpc", "--port", str(port), "--save", str(received)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              env=dict(os.environ, RUST_LOG="warn"), start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert server.poll() is None, f"rerun --serve-grpc exited: {server.stderr.read()!r}"
            with socket.socket() as sock:
                if sock.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert time.monotonic() < deadline, "rerun --serve-grpc does not listen"
            time.sleep(0.2)
        out = tmp_path / "results"
        assert cli_main(["simulate", "--strategy", "leader", "--robots", "20", "--seed", "3",
                         "--max-time", "20", "--out", str(out), "--quiet", "--name", "live",
                         "--rerun-connect", url]) == 0
        assert (out / "live.rrd").exists()      # the file is written as well
        deadline = time.monotonic() + 30        # the server may still be writing
        while rerun_cli("rrd", "compare", str(received), str(out / "live.rrd"),
                        check=False).returncode != 0:
            assert time.monotonic() < deadline, \
                rerun_cli("rrd", "compare", str(received), str(out / "live.rrd"), check=False).stderr
            time.sleep(0.5)
    finally:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(server.pid, sig)
            except ProcessLookupError:
                break
            try:
                server.wait(5)
                time.sleep(0.2)         # the group's other members get the signal too
            except subprocess.TimeoutExpired:
                continue
    expected = recording_id(cfg_for("leader", seed=3, max_time=20.0), "in-process")
    reader = RrdReader(str(received))   # (a stream saved as received: no footer)
    [store] = reader.recordings()
    assert store.recording_id == expected
    ticks = sorted(t for c in reader.stream(store=store) if c.entity_path == "/arena/robots"
                   and not c.is_static for t in c.to_record_batch().to_pydict()["tick"])
    assert ticks == list(range(200))
    [blueprint] = reader.blueprints()
    origins = {"/" + o[0] for c in reader.stream(store=blueprint)
               for o in c.to_record_batch().to_pydict().get("ViewBlueprint:space_origin", [])}
    assert {"/arena", "/plots/dm_robots", "/plots/s", "/events"} <= origins


# -- --serve-web: loopback unless told otherwise ------------------------------------
def _listening(port: int) -> set:
    """Local addresses (hex, as /proc/net/tcp{,6} gives them) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                fields = line.split()
                addr, hexport = fields[1].rsplit(":", 1)
                if fields[3] == "0A" and int(hexport, 16) == port:   # 0A: LISTEN
                    found.add(addr)
    return found


LOOPBACK, ANY = "0100007F", "00000000"


@pytest.mark.parametrize("bind", [None, "0.0.0.0"])
def test_serve_web_listens_on_loopback_unless_told_otherwise(bind):
    import urllib.request
    web, grpc = _free_port(), _free_port()
    kw = {} if bind is None else {"web_bind": bind}
    rec = RerunStream(cfg_for("leader", max_time=30.0), "in-process", serve_web=True,
                      web_port=web, grpc_port=grpc, **kw)
    try:
        want = {ANY} if bind == "0.0.0.0" else {LOOPBACK}
        assert _listening(grpc) == want, "the run's gRPC server"
        assert _listening(web) == want, "the web viewer's page"
        with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=10) as page:
            assert page.status == 200
        assert f":{web}/?url=rerun+http://" in rec.web_url and f":{grpc}/proxy" in rec.web_url
        if bind is None:
            assert rec.web_url.startswith(f"http://127.0.0.1:{web}/")
        proc = rec.web_proc
    finally:
        rec.stop_serving()
    assert proc.returncode is not None and rec.web_proc is None
    import time
    deadline = time.monotonic() + 5            # the binary, the wrapper's child, too
    while _listening(web) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _listening(web), "the web viewer's page is still served"


def test_web_bind_flag_defaults_to_loopback():
    from subcdm.orchestrator.cli import build_parser
    for command in ("simulate", "run"):
        assert build_parser().parse_args([command]).web_bind == "127.0.0.1"
        assert build_parser().parse_args([command, "--web-bind", "0.0.0.0"]).web_bind == "0.0.0.0"


def test_serve_web_on_a_taken_port_is_bad_input(tmp_path):
    import socket
    from subcdm.core.config import ConfigError
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}"):
            RerunStream(cfg_for("leader", max_time=30.0), "in-process", serve_web=True,
                        web_port=port, grpc_port=_free_port(), rrd_path=str(tmp_path / "x.rrd"))
    assert not (tmp_path / "x.rrd").exists(), "nothing written before the check"
