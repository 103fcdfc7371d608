"""Robot ids handed out by the orchestrator (``subcdm/<run>/claim``).

A robot process started with ``--id claim`` (or ``claim:<wanted id>``) asks
this queryable for an id. A claimant is its nonce (random per process, or
$SUBCDM_CLAIM_NONCE: random per launcher slot, or kept in $SUBCDM_CLAIM_NONCE_FILE by a container, so that a
restarted robot is the same claimant). The rules:
- an id is handed out only if it is unclaimed (never granted to another
  claimant in this run, however long that one takes to join) and no robot of
  that id is alive (a fixed-id robot, liveliness);
- the wanted id if it is free, else the lowest free one;
- at most one id per claimant: the same nonce gets the same id again (a
  retried query, a restart), but only while that robot is not alive, so that
  a claim cannot hand a live robot's password to a second process.

With credentials for the robots (a ``user:password`` file), the reply also
carries ``robot-<id>``'s password, so a claimer needs only the ``claim``
credential, which may do nothing else (see orchestrator/deployment/acl.py).
"""
from __future__ import annotations

import threading

from subcdm.core import protocol as P

NONCE_MIN, NONCE_MAX = 8, 128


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
    def __init__(self, run: str, robots: int, alive_ids, passwords=None):
        self.run, self.robots = run, robots
        self.alive_ids = alive_ids          # () -> set of live robot ids (ints)
        self.passwords = passwords or {}
        self.lock = threading.Lock()
        self.granted = {}                   # id -> nonce, for the whole run
        self.by_nonce = {}                  # nonce -> id
        self.refused = 0

    def grant(self, nonce: str, want: int = -1):
        """The id for claimant ``nonce``, or None (every id claimed or alive,
        or this claimant's robot is alive already)."""
        alive = self.alive_ids()
        with self.lock:
            if nonce in self.by_nonce:
                rid = self.by_nonce[nonce]
                if rid in alive:
                    self.refused += 1
                    return None
                return rid

            def free(rid):
                return rid not in alive and rid not in self.granted

            if 0 <= want < self.robots and free(want):
                rid = want
            else:
                rid = next((r for r in range(self.robots) if free(r)), None)
            if rid is None:
                self.refused += 1
                return None
            self.granted[rid] = nonce
            self.by_nonce[nonce] = rid
            return rid

    def on_query(self, query):
        """The queryable's callback."""
        try:
            payload = query.payload
            msg = P.decode(payload.to_bytes() if payload is not None else b"", "claim", self.run)
            nonce = msg.get("nonce")
            if not isinstance(nonce, str) or not NONCE_MIN <= len(nonce) <= NONCE_MAX:
                raise P.ProtocolError(f"claim: nonce must be a string of {NONCE_MIN}.."
                                      f"{NONCE_MAX} characters")
        except P.ProtocolError as exc:
            with self.lock:
                self.refused += 1
            query.reply_err(str(exc).encode())
            return
        rid = self.grant(nonce, msg["id"])
        if rid is None:
            query.reply_err(f"no unclaimed robot id among {self.robots} for this claim".encode())
            return
        user = f"robot-{rid}"
        query.reply(query.key_expr, P.encode("claim", self.run, 0, id=rid, nonce=nonce, user=user,
                                             password=self.passwords.get(user)))
