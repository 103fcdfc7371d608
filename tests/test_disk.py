"""Nothing lost on disk (issue 26): a full disk under a recording, a trace or a
sweep store, two runs of one name, two sweeps on one store, corrupt store
lines. The full disk is real: a small tmpfs mounted for the test (root only;
elsewhere those tests say why they cannot run), the recordings are checked
with rerun's own ``rrd verify``."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import pytest

import subcdm
from subcdm.orchestrator.cli import main as cli_main
from subcdm.orchestrator.experiments.sweep_store import StoreError, lock_store, read_rows

BIN = os.path.dirname(sys.executable)
SUBCDM = os.path.join(BIN, "subcdm")
# a run that never decides early: its recording grows for the whole run
SLOW_DECISION = "[decision]\nhold_s = 1000.0\n"


def rrd_verify(path) -> subprocess.CompletedProcess:
    return subprocess.run([os.path.join(BIN, "rerun"), "rrd", "verify", str(path)],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs, unmounted at the end."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root: the full-disk tests run as root")
    d = tmp_path / "disk"
    d.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)],
                       capture_output=True, text=True)
    if p.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    yield d
    subprocess.run(["umount", str(d)], check=True)


def leftovers(d) -> list:
    """Temporary files and lock sidecars: none may stay after a run."""
    return [f for f in os.listdir(d) if ".tmp" in f or f.endswith(".lock")]


def run_cli(*argv, cwd):
    return subprocess.run([SUBCDM, *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow          # ~10 s: real runs
def test_a_recording_that_fills_the_disk_stops_whole_and_the_result_is_written(
        small_disk, tmp_path):
    (tmp_path / "slow.toml").write_text(SLOW_DECISION)
    args = ("simulate", "--strategy", "distributed", "--robots", "50", "--max-time", "300",
            "--seed", "7", "--config", str(tmp_path / "slow.toml"), "--quiet")
    p = run_cli(*args, "--out", str(small_disk), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    err = [l for l in p.stderr.splitlines() if l.startswith("subcdm")]
    assert len(err) == 1 and "disk full" in err[0] and "stops before tick" in err[0], p.stderr
    name = "distributed-b0.44-n50-s7-in-process"
    assert p.stdout.strip().splitlines()[-1] == str(small_disk / f"{name}.json")
    result = json.loads((small_disk / f"{name}.json").read_text())
    assert result["status"] == "complete" and result["ticks"] == 3000
    assert "stops before tick" in result["recording_error"]
    v = rrd_verify(small_disk / f"{name}.rrd")
    assert v.returncode == 0, v.stdout + v.stderr
    assert leftovers(small_disk) == []
    # the recording is only an observer: the run is the run without a full disk
    q = run_cli(*args, "--out", str(tmp_path / "roomy"), "--no-rrd", cwd=tmp_path)
    assert q.returncode == 0, q.stderr
    other = json.loads((tmp_path / "roomy" / f"{name}.json").read_text())
    assert other["trace_sha256"] == result["trace_sha256"]


def test_a_trace_that_fills_the_disk_is_cut_at_a_line_and_the_result_has_its_room(
        small_disk, tmp_path):
    p = run_cli("simulate", "--strategy", "swarm", "--robots", "100", "--max-time", "100",
                "--seed", "3", "--trace", "--no-rrd", "--quiet", "--out", str(small_disk),
                cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and "the trace file" in p.stderr
    name = "swarm-b0.44-n100-s3-in-process"
    result = json.loads((small_disk / f"{name}.json").read_text())   # in the reserved room
    lines = (small_disk / f"{name}.trace.jsonl").read_bytes().split(b"\n")
    assert lines[-1] == b""                                          # ends at a line
    ticks = [json.loads(l)["tick"] for l in lines[:-1]]
    assert ticks == list(range(len(ticks))) and 0 < len(ticks) < result["ticks"]
    assert f"holds ticks 0-{len(ticks) - 1} only" in result["trace_error"]
    assert "No space left on device" in result["trace_error"]     # the disk was full
    assert leftovers(small_disk) == []


def test_a_disk_full_before_the_run_is_refused_and_leaves_nothing(small_disk, tmp_path):
    filler = small_disk / "filler"
    with open(filler, "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass
    p = run_cli("simulate", "--robots", "10", "--max-time", "5", "--quiet",
                "--out", str(small_disk), cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "No space left on device" in p.stderr and len(p.stderr.splitlines()) == 1, p.stderr
    assert os.listdir(small_disk) == ["filler"]


def test_a_sweep_store_on_a_full_disk_keeps_whole_lines_and_says_so(small_disk, tmp_path):
    # leave room for a few rows only
    st = os.statvfs(small_disk)
    (small_disk / "filler").write_bytes(b"\0" * (st.f_bavail * st.f_frsize - 12 * 1024))
    out = small_disk / "s.jsonl"
    p = run_cli("sweep", "--strategy", "swarm", "--robots", "10", "--max-time", "5",
                "--reps", "12", "--jobs", "1", "--quiet", "--out", str(out),
                "--csv", str(tmp_path / "s.csv"), cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    assert f"{out}: cannot append run" in p.stderr and "No space left" in p.stderr
    data = out.read_bytes()
    assert data.endswith(b"\n")
    rows = read_rows(str(out))
    assert 0 < len(rows) < 12 and all(r["status"] == "complete" for r in rows)
    assert leftovers(small_disk) == []


@pytest.mark.slow          # ~10 s: real runs
def test_two_runs_of_one_name_each_get_their_own_files(tmp_path):
    """Two runs at once and a third after, all named ``same`` in one --out:
    three result files and three valid recordings, the renames said."""
    args = [SUBCDM, "simulate", "--strategy", "leader", "--robots", "30", "--max-time",
            "120", "--quiet", "--out", str(tmp_path / "r"), "--name", "same"]
    procs = [subprocess.Popen(args + ["--seed", str(s)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for s in (7, 8)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    third = subprocess.run(args + ["--seed", "9"], capture_output=True, text=True, timeout=600)
    assert third.returncode == 0, third.stderr
    assert "this run is same-3" in third.stderr
    paths = [o[0].strip().splitlines()[-1] for o in outs] + [third.stdout.strip().splitlines()[-1]]
    assert sorted(os.path.basename(p) for p in paths) == ["same-2.json", "same-3.json",
                                                          "same.json"]
    assert sum("this run is same-2" in o[1] for o in outs) == 1
    seeds = {json.loads(open(p).read())["seed"] for p in paths}
    assert seeds == {7, 8, 9}
    for p in paths:
        r = json.loads(open(p).read())
        assert r["run"] == os.path.basename(p)[:-5] and r["recording"].endswith(r["run"] + ".rrd")
        assert rrd_verify(r["recording"]).returncode == 0
    assert leftovers(tmp_path / "r") == []


def test_a_second_sweep_on_a_locked_store_is_refused_naming_the_holder(tmp_path, capsys):
    out = str(tmp_path / "s.jsonl")
    argv = ["sweep", "--strategy", "swarm", "--robots", "10", "--max-time", "3", "--reps", "2",
            "--jobs", "1", "--quiet", "--out", out]
    held = lock_store(out)           # what a sweep running on it holds
    try:
        assert cli_main(argv) == 2
        err = capsys.readouterr().err
        assert f"{out}: another sweep is writing this store (pid {os.getpid()}" in err, err
        assert len(err.strip().splitlines()) == 1
        assert not os.path.exists(out)
        with pytest.raises(StoreError, match="another sweep"):
            subcdm.sweep(strategy="swarm", robots=10, max_time=3, out=out, jobs=1)
    finally:
        held.release()
    assert cli_main(argv) == 0       # released: it runs, and leaves no lock behind
    assert len(read_rows(out)) == 2 and not os.path.exists(out + ".lock")


@pytest.mark.slow          # ~10 s: real runs
def test_two_sweeps_at_once_on_one_store_do_not_double_rows(tmp_path):
    out = str(tmp_path / "s.jsonl")
    args = [SUBCDM, "sweep", "--strategy", "swarm,leader", "--robots", "30", "--max-time",
            "120", "--reps", "3", "--jobs", "1", "--quiet", "--out", out]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import time
        deadline = time.monotonic() + 60
        while not os.path.exists(out + ".lock") and time.monotonic() < deadline:
            time.sleep(0.05)
        second = subprocess.run(args, capture_output=True, text=True, timeout=600)
    finally:
        o = first.communicate(timeout=600)
    assert first.returncode == 0, o
    if second.returncode == 0:       # the first had ended already: then it resumed
        assert "0 run, 6 skipped" in second.stderr or second.stderr == ""
    else:
        assert second.returncode == 2 and "another sweep is writing" in second.stderr
    rows = read_rows(out)
    assert len(rows) == len({r["key"] for r in rows}) == 6


GOOD = {"key": "a", "status": "complete"}


def test_a_garbage_middle_line_is_an_error_naming_it_everywhere(tmp_path, capsys):
    store = tmp_path / "s.jsonl"
    store.write_text(json.dumps(GOOD) + "\n{half a row\n" + json.dumps(dict(GOOD, key="b"))
                     + "\n")
    with pytest.raises(StoreError, match=r"s.jsonl line 2: not a result row"):
        read_rows(str(store))
    with pytest.raises(subcdm.LoadError, match="line 2"):
        subcdm.load(str(store))
    assert cli_main(["report", str(store), "--out", str(tmp_path / "rep")]) == 2
    assert "s.jsonl line 2" in capsys.readouterr().err
    assert cli_main(["sweep", "--strategy", "swarm", "--robots", "10", "--max-time", "2",
                     "--quiet", "--out", str(store)]) == 2
    assert "s.jsonl line 2" in capsys.readouterr().err
    assert store.read_text().count("\n") == 3            # nothing cut, nothing appended
    # a JSON value that is not a row is as bad
    store.write_text(json.dumps(GOOD) + "\n[1, 2]\n")
    with pytest.raises(subcdm.LoadError, match="line 2: not a result row .a JSON list"):
        subcdm.load(str(store))


def test_a_torn_last_line_is_a_warning_with_its_line_and_counted(tmp_path, capsys):
    store = tmp_path / "s.jsonl"
    store.write_text(json.dumps(GOOD) + "\n" + json.dumps(dict(GOOD, key="b")) + "\n{\"key\": \"c")
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        s = subcdm.load(str(store))
    assert len(s) == 2 and len(s.warnings) == 1 and "s.jsonl line 3: a torn last line" in s.warnings[0]
    assert any("line 3" in str(w.message) for w in got)
    assert len(read_rows(str(store))) == 2
    assert "s.jsonl line 3: a torn last line" in capsys.readouterr().err
    # resume: warned and cut, then appended at a line boundary
    assert cli_main(["sweep", "--strategy", "swarm", "--robots", "10", "--max-time", "2",
                     "--quiet", "--out", str(store)]) == 0
    err = capsys.readouterr().err
    assert "line 3: a torn last line" in err and "cut off" in err
    assert len(read_rows(str(store))) == 3


@pytest.mark.parametrize("content,what", [
    (b"", None),                                        # empty: a sweep with no run yet
    (b"garbage\n", "line 1"),
    (b"\xff\xfe\n", "line 1"),
    (b'{\n "strategy": "swarm"\n}\n', "result JSON, not a sweep store"),
])
def test_load_takes_an_empty_store_and_refuses_garbage(tmp_path, content, what):
    store = tmp_path / "s.jsonl"
    store.write_bytes(content)
    if what is None:
        assert len(subcdm.load(str(store))) == 0
    else:
        with pytest.raises(subcdm.LoadError, match=what):
            subcdm.load(str(store))


@pytest.mark.parametrize("make,what", [
    (lambda d: d / "nothing.json", "not found"),
    (lambda d: d, "is a directory"),
    (lambda d: (d / "x.json").write_bytes(b"\xff") and d / "x.json", "not UTF-8"),
    (lambda d: (d / "x.json").write_text("{") and d / "x.json", "not a result JSON"),
    (lambda d: (d / "x.json").write_text("[1]") and d / "x.json", "a JSON list"),
    (lambda d: (d / "x.json").write_text('{"seed": 1}') and d / "x.json", "no strategy"),
    (lambda d: d / "nothing.jsonl", "not found"),
    (lambda d: (d / "x.jsonl.gz").write_bytes(b"not gzip") and d / "x.jsonl.gz", "cannot read"),
])
def test_load_raises_one_exception_type_for_every_bad_input(tmp_path, make, what):
    path = make(tmp_path)
    with pytest.raises(subcdm.LoadError, match=what):
        subcdm.load(str(path))
    assert issubclass(subcdm.LoadError, ValueError)
