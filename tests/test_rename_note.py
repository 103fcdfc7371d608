"""A run whose name is taken in --out gets ``<name>-2`` and says so on stderr,
once, when it starts; a run refused before it starts (its router unreachable,
its run id in use) says only why: one line (issue 26: bad input is one line).
Before, the refusal came after the rename note: two lines. Real processes."""
from __future__ import annotations

import socket
import subprocess
import sys

import pytest


def free_port() -> int:
    with socket.socket() as s:          # bound and released: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def subcdm(tmp_path, *flags):
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    (out / "taken.json").write_text("{}")         # an earlier run's result: the name is taken
    argv = [sys.executable, "-m", "subcdm.orchestrator", "run", "--robots", "3", "--max-time", "1",
            "--quiet", "--no-rrd", "--out", str(out), "--name", "taken", *flags]
    return subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.timeout(90)
def test_a_refused_run_with_a_taken_name_is_one_line(tmp_path):
    port = free_port()
    r = subcdm(tmp_path, "--connect", f"tcp/127.0.0.1:{port}", "--start-timeout", "2")
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert "nothing accepts connections" in lines[0], lines
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["taken.json"]


@pytest.mark.timeout(90)
def test_a_run_that_starts_with_a_taken_name_says_its_new_name_once(tmp_path):
    r = subcdm(tmp_path)
    assert r.returncode == 0, (r.returncode, r.stderr)
    notes = [line for line in r.stderr.splitlines() if "this run is taken-2" in line]
    assert len(notes) == 1, r.stderr
    assert notes[0].startswith("subcdm run: "), notes
    assert r.stdout.strip().splitlines()[-1] == str(tmp_path / "out" / "taken-2.json")
