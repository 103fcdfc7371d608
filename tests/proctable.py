"""The process table, read from /proc: which processes belong to a run."""
from __future__ import annotations

import os
import time


def _argv(pid: str):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            raw = fh.read()
    except OSError:
        return None
    return raw.decode(errors="replace").split("\0")[:-1] if raw else None


def _ppid(pid: str):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return int(fh.read().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None


def processes_with(token: str) -> dict:
    """pid -> argv of every process whose command line contains ``token``
    as a whole argument (a run id is passed as ``--run <id>``)."""
    out = {}
    me = str(os.getpid())
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or pid == me:
            continue
        argv = _argv(pid)
        if argv and token in argv:
            out[int(pid)] = argv
    return out


def children_of(ppid: int) -> dict:
    """pid -> argv of the live children of ``ppid``."""
    out = {}
    for pid in os.listdir("/proc"):
        if pid.isdigit() and _ppid(pid) == ppid:
            argv = _argv(pid)
            if argv:
                out[int(pid)] = argv
    return out


def descendants_of(ppid: int) -> dict:
    """pid -> argv of every live process below ``ppid`` (robots are forked by
    a zygote, so they are grandchildren of the orchestrator)."""
    out, frontier = {}, [ppid]
    while frontier:
        kids = {}
        for p in frontier:
            kids.update(children_of(p))
        out.update(kids)
        frontier = list(kids)
    return out


def role_of(argv) -> str:
    """'world', 'gate', 'agent' from ``python -m <module> ...``."""
    module = argv[argv.index("-m") + 1] if "-m" in argv else ""
    return {"subcdm.world": "world", "subcdm.world.gate_node": "gate", "subcdm.agent": "agent"}.get(module, module)


def run_id_of(argv):
    return argv[argv.index("--run") + 1] if "--run" in argv else None


def wait_until(predicate, timeout: float, step: float = 0.02):
    """Poll ``predicate`` until it is truthy or ``timeout`` passes; its last value."""
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value or time.monotonic() >= end:
            return value
        time.sleep(step)


def wait_gone(token: str, timeout: float) -> dict:
    """Wait for every process of ``token`` to end; what is left (empty = none)."""
    left = {}

    def gone():
        nonlocal left
        left = processes_with(token)
        return not left
    wait_until(gone, timeout)
    return left
