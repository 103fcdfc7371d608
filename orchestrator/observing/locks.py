"""Advisory locks on output files (a sweep's store, a run's output names).

A lock is ``fcntl.flock`` on a small sidecar file that holds who took it
(pid, host, start time, command), so a refused writer can name the holder.
The holder removes the sidecar while it still holds the lock; a waiter that
locked a sidecar some holder removed meanwhile sees that its file is no
longer the one at the path and tries again (the usual unlink race). A
holder killed with SIGKILL leaves its sidecar behind, unlocked: the next
writer takes it over (the kernel dropped the lock with the process)."""
from __future__ import annotations

import fcntl
import os
import socket
import sys
import time


class LockHeld(Exception):
    """Another live process holds the lock; ``holder`` is what it wrote."""

    def __init__(self, path: str, holder: str):
        super().__init__(f"{path} is locked by {holder}")
        self.path = path
        self.holder = holder


class FileLock:
    """An exclusive, non-blocking advisory lock on ``path`` (the sidecar)."""

    def __init__(self, path: str):
        self.path = path
        self.fd = None

    def acquire(self) -> "FileLock":
        for _ in range(20):      # a few rounds of the unlink race at most
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read(fd) or "another process"
                os.close(fd)
                raise LockHeld(self.path, holder) from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:         # the holder before us removed it: take the new one
                os.close(fd)
                continue
            try:
                os.ftruncate(fd, 0)
                os.write(fd, _who().encode())
            except OSError:          # a full disk: no lock, and no sidecar left
                os.unlink(self.path)
                os.close(fd)
                raise
            self.fd = fd
            return self
        raise LockHeld(self.path, "a process that keeps replacing it")

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)      # while still held: see the module's docstring
        except FileNotFoundError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _who() -> str:
    cmd = " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:200]
    return (f"pid {os.getpid()} on {socket.gethostname()} since "
            f"{time.strftime('%Y-%m-%d %H:%M:%S')} ({cmd})")


def _read(fd: int) -> str:
    try:
        return os.pread(fd, 1000, 0).decode(errors="replace").strip()
    except OSError:
        return ""
