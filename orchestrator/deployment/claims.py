"""Robot ids handed out by the orchestrator (``subcdm/<run>/claim``).

A robot process started with ``--id claim`` (or ``claim:<wanted id>``) asks
this queryable for an id. The orchestrator grants the wanted id if it is free,
else the lowest free one; an id is free when no robot of that id is alive
(liveliness) and it was not granted in the last ``hold_s`` seconds (the time
for the claimer to connect and declare its token). The same claim (nonce)
gets the same answer, so a retried query does not take a second id.

With credentials for the robots (a ``user:password`` file), the reply also
carries ``robot-<id>``'s password, so a claimer needs only the ``claim``
credential, which may do nothing else (see orchestrator/deployment/acl.py).
"""
from __future__ import annotations

import threading
import time

from core import protocol as P


def read_passwords(path) -> dict:
    """user -> password of a Zenoh usrpwd dictionary file."""
    out = {}
    if not path:
        return out
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            user, sep, password = line.rstrip("\r\n").partition(":")
            if sep and user:
                out[user] = password
    return out


class IdClaims:
    def __init__(self, run: str, robots: int, alive_ids, passwords=None, hold_s: float = 30.0,
                 clock=time.monotonic):
        self.run, self.robots = run, robots
        self.alive_ids = alive_ids          # () -> set of live robot ids (ints)
        self.passwords = passwords or {}
        self.hold_s = hold_s
        self.clock = clock
        self.lock = threading.Lock()
        self.granted = {}                   # id -> (time, nonce)
        self.by_nonce = {}                  # nonce -> id
        self.refused = 0

    def grant(self, nonce: str, want: int = -1):
        """The id for claim ``nonce`` (None if every id is taken)."""
        now = self.clock()
        alive = self.alive_ids()
        with self.lock:
            if nonce in self.by_nonce:
                return self.by_nonce[nonce]

            def free(rid):
                if rid in alive:
                    return False
                held = self.granted.get(rid)
                return held is None or now - held[0] > self.hold_s

            if 0 <= want < self.robots and free(want):
                rid = want
            else:
                rid = next((r for r in range(self.robots) if free(r)), None)
            if rid is None:
                self.refused += 1
                return None
            old = self.granted.get(rid)
            if old is not None:
                self.by_nonce.pop(old[1], None)
            self.granted[rid] = (now, nonce)
            self.by_nonce[nonce] = rid
            return rid

    def on_query(self, query):
        """The queryable's callback."""
        try:
            payload = query.payload
            msg = P.decode(payload.to_bytes() if payload is not None else b"", "claim", self.run)
            nonce = msg.get("nonce")
            if not isinstance(nonce, str) or not 8 <= len(nonce) <= 64:
                raise P.ProtocolError("claim: nonce must be a string of 8..64 characters")
        except P.ProtocolError as exc:
            with self.lock:
                self.refused += 1
            query.reply_err(str(exc).encode())
            return
        rid = self.grant(nonce, msg["id"])
        if rid is None:
            query.reply_err(f"no free robot id among {self.robots}".encode())
            return
        user = f"robot-{rid}"
        query.reply(query.key_expr, P.encode("claim", self.run, 0, id=rid, nonce=nonce, user=user,
                                             password=self.passwords.get(user)))
