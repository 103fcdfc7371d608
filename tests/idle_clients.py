"""A helper process for the tests: holds N idle TCP connections open to a
router (no Zenoh handshake, no credentials), as any client on the network
could, and opens a new one whenever the router closes one (a persistent
client, so the N are held for the whole run, past the router's handshake
timeout).

    python tests/idle_clients.py HOST PORT N

prints ``held K`` once K connections are open (K < N if the router or this
process's file limit refused the rest), then holds them until its stdin
closes, and prints ``reopened R`` (how many the router closed and were
opened again)."""
from __future__ import annotations

import resource
import selectors
import socket
import sys
import threading


def raise_files(n: int):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft != resource.RLIM_INFINITY and soft < n + 64:
        want = n + 64 if hard == resource.RLIM_INFINITY else min(hard, n + 64)
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))


def connect(addr):
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.settimeout(5.0)
    try:
        s.connect(addr)
    except OSError:
        s.close()
        return None
    s.setblocking(False)
    return s


def main() -> int:
    addr, n = (sys.argv[1], int(sys.argv[2])), int(sys.argv[3])
    raise_files(n)
    sel = selectors.DefaultSelector()
    for _ in range(n):
        s = connect(addr)
        if s is not None:
            sel.register(s, selectors.EVENT_READ)
    print(f"held {len(sel.get_map())}", flush=True)
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    reopened = 0
    while not done.is_set():
        for key, _ in sel.select(0.2):
            s = key.fileobj
            try:
                data = s.recv(4096)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if data:
                continue           # the router said something: keep listening
            sel.unregister(s)
            s.close()
            new = connect(addr)
            if new is not None:
                sel.register(new, selectors.EVENT_READ)
                reopened += 1
    print(f"reopened {reopened} held {len(sel.get_map())}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
