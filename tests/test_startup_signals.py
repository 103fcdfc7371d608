"""A signal in the program's first second or two (the interpreter's start-up,
the CLI's imports and its parsing, before a command puts up its own handlers)
ends `subcdm` with exit 130 and "subcdm: interrupted", nothing started and
nothing on disk (issue 26: every signal honoured). Before orchestrator/entry.py
a SIGTERM there was the default action (exit -15) and a Ctrl-C a
KeyboardInterrupt traceback. Real processes: each is stopped (SIGSTOP) the
moment /proc shows it catching SIGTERM, so the signal lands at the first
instant a handler is up, wherever the process is in its imports then."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = Path(sys.executable).parent / "subcdm"
COMMANDS = {"run": ["run", "--robots", "3", "--max-time", "2"],
            "simulate": ["simulate", "--robots", "3", "--max-time", "2"],
            "sweep": ["sweep", "--robots", "3", "--max-time", "2", "--reps", "1"]}


def catches(pid: int, sig: int) -> bool:
    """Whether the process has a handler for ``sig`` (its SigCgt mask)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except FileNotFoundError:
        pass
    return False


def argv_of(entry, command, out):
    tail = COMMANDS[command] + ["--out", str(out / ("s.jsonl" if command == "sweep" else "r"))]
    if entry == "script":
        return [str(SCRIPT)] + tail
    return [sys.executable, "-m", "subcdm"] + tail     # the documented entry (docs/reliability.md)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("entry", ["script", "python -m subcdm"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_at_the_first_instant_a_handler_is_up_is_exit_130(tmp_path, entry, command,
                                                                    sig):
    assert SCRIPT.exists(), SCRIPT
    out = tmp_path / "out"
    t0 = time.monotonic()
    proc = subprocess.Popen(argv_of(entry, command, out), cwd=tmp_path,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        # the SIGTERM bit: the interpreter itself catches SIGINT from its own
        # start (before the program's first line), SIGTERM only a handler of ours
        while not catches(proc.pid, signal.SIGTERM):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() - t0 < 60, "no SIGTERM handler within 60 s"
            time.sleep(0.001)
        os.kill(proc.pid, signal.SIGSTOP)
        up = time.monotonic() - t0
        os.kill(proc.pid, sig)
        os.kill(proc.pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    print(f"{entry} {command}: SIGTERM handler up {up:.3f} s after Popen")
    assert proc.returncode == 130, (proc.returncode, err)
    assert err.strip() == "subcdm: interrupted", err
    assert not out.exists() or not any(out.iterdir()), sorted(os.listdir(out))
    with pytest.raises(ProcessLookupError):      # nothing of it left running
        os.killpg(proc.pid, 0)
