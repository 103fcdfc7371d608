"""Child processes of the run's programs (the orchestrator's, the launcher's):
tied to their parent's life, and stopped the one way.
"""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time


def die_with_parent():
    """In a child between fork and exec (or right after a fork): if the parent
    dies, even by SIGKILL, the kernel sends this process SIGKILL."""
    import ctypes
    import signal
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)   # PR_SET_PDEATHSIG
    except Exception:
        pass   # a frozen or unplugged peer is seen gone after ~1 s


def stop_all(procs, grace_s: float) -> None:
    """SIGCONT (a frozen child cannot act on SIGTERM) and SIGTERM every live
    child of ``procs`` (Popen-like: pid, poll, wait, kill), wait up to
    ``grace_s`` in all, then SIGKILL what is left; reap all."""
    live = [p for p in procs if p.poll() is None]
    for p in live:
        for sig in (signal.SIGCONT, signal.SIGTERM):
            try:
                os.kill(p.pid, sig)
            except ProcessLookupError:
                pass
    end = time.monotonic() + grace_s
    for p in live:
        try:
            p.wait(max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in live:
        if p.poll() is None:
            p.kill()
    for p in live:
        try:
            p.wait(2.0)
        except subprocess.TimeoutExpired:
            pass


def stop_group(proc, grace_s: float = 3.0) -> None:
    """SIGTERM the process group ``proc`` leads (started with
    start_new_session: a viewer and its helpers), SIGKILL after ``grace_s``;
    reap it."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(grace_s)
            break
        except subprocess.TimeoutExpired:
            continue
    proc.wait()


def set_on_signal(event: threading.Event):
    """A signal handler that sets ``event``. Not ``event.set()`` itself: a
    handler runs on the main thread between bytecodes, and if the main thread
    is inside that event's ``wait()`` holding its lock (re-acquiring it), the
    handler's ``set()`` waits for that lock forever (measured: `subcdm run`
    hung on a Ctrl-C while connecting, 2 of 10 tries). A short thread sets it."""
    def handler(*_):
        if not event.is_set():
            threading.Thread(target=event.set, name="signal-set", daemon=True).start()
    return handler
