"""`subcdm simulate` honours SIGTERM and a second Ctrl-C as `subcdm run` does
(issue 26: every signal honoured, nothing lost on disk). Found by the probe of
issue 26's merge: SIGTERM killed simulate outright (rc -15, no result, its
``<name>.json.tmpPID`` and ``.<name>.lock`` left in --out), and a second Ctrl-C
20 ms after the first landed while the result was being written ("subcdm:
interrupted", rc 130, no result, the same two files left). Real processes."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

NAME = "sig"


def start(tmp_path):
    # long enough that the signal always comes mid-run (about 100 s of wall time)
    argv = [sys.executable, "-m", "subcdm.orchestrator", "simulate", "--robots", "20",
            "--max-time", "20000", "--trace", "--quiet", "--out", str(tmp_path),
            "--name", NAME]
    proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    trace = tmp_path / f"{NAME}.trace.jsonl"
    end = time.monotonic() + 60
    while time.monotonic() < end and proc.poll() is None:
        if trace.exists() and trace.stat().st_size > 100_000:    # the run is going
            return proc
        time.sleep(0.05)
    proc.kill()
    out, err = proc.communicate()
    pytest.fail(f"the run never got going: {err}")


def assert_interrupted_and_whole(proc, tmp_path, t0):
    try:
        out, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"still running 20 s after the signal: {err}")
    elapsed = time.monotonic() - t0
    left = sorted(os.listdir(tmp_path))
    assert proc.returncode == 130, (proc.returncode, err, left)
    assert elapsed < 3.0, elapsed
    assert "Traceback" not in err, err
    assert out.strip().splitlines()[-1] == str(tmp_path / f"{NAME}.json"), out
    assert left == [f"{NAME}.json", f"{NAME}.rrd", f"{NAME}.trace.jsonl"], left
    result = json.loads((tmp_path / f"{NAME}.json").read_text())
    assert result["status"] == "interrupted"
    with open(tmp_path / f"{NAME}.trace.jsonl") as fh:
        assert sum(1 for _ in fh) == result["ticks"] > 0     # complete up to that point


@pytest.mark.timeout(90)
def test_sigterm_ends_simulate_interrupted_with_its_result(tmp_path):
    proc = start(tmp_path)
    t0 = time.monotonic()
    os.kill(proc.pid, signal.SIGTERM)
    assert_interrupted_and_whole(proc, tmp_path, t0)


@pytest.mark.timeout(90)
def test_a_second_ctrl_c_does_not_lose_the_result(tmp_path):
    proc = start(tmp_path)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)         # Ctrl-C: the whole foreground group
    time.sleep(0.02)                          # the user presses it again
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    assert_interrupted_and_whole(proc, tmp_path, t0)


@pytest.mark.timeout(120)
def test_a_killed_runs_reserved_result_file_is_cleared_by_the_next_claim(tmp_path):
    """kill -9 leaves the killed run's reserved ``<name>.json.tmpPID`` (100 KB
    or more each, found by the probe of issue 26: never removed). The next
    run that claims the name (and so holds its lock: only a holder writes
    that file) removes it, whether it takes the name or moves on to -2."""
    proc = start(tmp_path)
    [tmp] = [n for n in os.listdir(tmp_path) if ".json.tmp" in n]
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    assert os.path.exists(tmp_path / tmp)               # what kill -9 leaves
    p = subprocess.run([sys.executable, "-m", "subcdm.orchestrator", "simulate", "--robots", "10",
                        "--max-time", "5", "--quiet", "--out", str(tmp_path), "--name", NAME],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == str(tmp_path / f"{NAME}-2.json")
    left = sorted(os.listdir(tmp_path))
    assert not [n for n in left if ".tmp" in n], left
    # the killed run's recording and trace are kept (complete up to its end)
    assert {f"{NAME}.rrd", f"{NAME}.trace.jsonl"} <= set(left), left
