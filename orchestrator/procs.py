"""Child processes of a run: spawned in their own process group, tied to the
orchestrator's life (PR_SET_PDEATHSIG), stopped by PID, never orphaned."""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time

_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    # Runs in the child between fork and exec: if the orchestrator dies, even
    # by SIGKILL, the kernel sends this child SIGKILL.
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except Exception:
        pass


class ProcessGroup:
    def __init__(self, log_dir=None):
        self.procs = {}        # name -> Popen
        self.log_dir = log_dir
        self._logs = []

    def spawn(self, name: str, module: str, args: list, env=None):
        out = subprocess.DEVNULL
        if self.log_dir:
            os.makedirs(self.log_dir, exist_ok=True)
            out = open(os.path.join(self.log_dir, f"{name.replace('/', '_')}.log"), "wb")
            self._logs.append(out)
        proc = subprocess.Popen([sys.executable, "-m", module, *args], stdin=subprocess.DEVNULL,
                                stdout=out, stderr=subprocess.STDOUT if self.log_dir else out,
                                start_new_session=True, preexec_fn=_die_with_parent,
                                env=env, close_fds=True)
        self.procs[name] = proc
        return proc

    def pid(self, name: str) -> int:
        return self.procs[name].pid

    def exited(self):
        """(name, returncode) of children that have exited."""
        return [(n, p.returncode) for n, p in self.procs.items() if p.poll() is not None]

    def signal(self, name: str, sig):
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            os.kill(p.pid, sig)

    def stop_all(self, grace_s: float = 1.5):
        """SIGCONT (frozen children cannot act on SIGTERM) and SIGTERM every
        child, wait up to ``grace_s``, then SIGKILL what is left; reap all."""
        live = [p for p in self.procs.values() if p.poll() is None]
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
        for fh in self._logs:
            fh.close()
        self._logs = []
