"""Who a robot process is: its robot id and its Zenoh credentials.

A robot process started anywhere needs only a router endpoint, the run id and
one of these ids (flag ``--id`` or $SUBCDM_ROBOT_ID):

- a number, e.g. ``17``;
- ``hostname``: the ordinal at the end of the host name (a Kubernetes
  StatefulSet pod ``subcdm-agent-17`` is robot 17), plus $SUBCDM_ROBOT_ID_OFFSET;
- ``claim``: the next free id, handed out by the orchestrator's claim
  queryable (``subcdm/<run>/claim``, see orchestrator/deployment/claims.py);
  ``claim:hostname`` or ``claim:17`` asks for that id first.

Credentials (Zenoh user/password authentication, see core/zenoh_session.py):
a robot with a fixed id is the user ``robot-<id>`` and finds its password in
$SUBCDM_CREDENTIALS (or $SUBCDM_PASSWORD). A claiming robot connects as the
user ``claim``, which may do nothing but claim; the orchestrator's reply
carries the password of ``robot-<id>`` when it has one, and the process
reconnects as that user.
"""
from __future__ import annotations

import os
import re
import secrets
import socket
import time

from subcdm.core import protocol as P
from subcdm.core.zenoh_session import robot_user  # noqa: F401  (re-exported)

CLAIM_USER = "claim"


def hostname_ordinal(hostname=None) -> int:
    """The trailing number of a host name: ``subcdm-agent-17`` -> 17."""
    name = hostname or os.environ.get("HOSTNAME") or socket.gethostname()
    m = re.search(r"-(\d+)$", name.split(".")[0])
    if not m:
        raise ValueError(f"host name {name!r} does not end in -<ordinal>")
    return int(m.group(1)) + int(os.environ.get("SUBCDM_ROBOT_ID_OFFSET") or 0)


def parse_id_spec(spec):
    """(fixed id or None, claim?, wanted id for a claim or -1)."""
    spec = (spec if spec is not None else os.environ.get("SUBCDM_ROBOT_ID", "")).strip()
    if not spec:
        raise ValueError("no robot id: give --id or SUBCDM_ROBOT_ID "
                         "(a number, 'hostname' or 'claim')")
    claim = spec == "claim" or spec.startswith("claim:")
    want = spec.split(":", 1)[1] if spec.startswith("claim:") else ("" if claim else spec)
    if want == "hostname":
        rid = hostname_ordinal()
    elif want:
        try:
            rid = int(want)
        except ValueError:
            raise ValueError(f"bad robot id {spec!r}: a number, 'hostname' or 'claim'") from None
        if rid < 0:
            raise ValueError(f"bad robot id {spec!r}")
    else:
        rid = -1
    return (None if claim else rid), claim, rid


def parse_ids(spec: str) -> list:
    """``"0-49,60,70-72"`` -> [0..49, 60, 70, 71, 72] (sorted, unique)."""
    ids = set()
    for part in str(spec).split(","):
        part = part.strip()
        if not part:
            continue
        a, sep, b = part.partition("-")
        lo, hi = int(a), int(b) if sep else int(a)
        if lo < 0 or hi < lo:
            raise ValueError(f"bad id range {part!r}")
        ids.update(range(lo, hi + 1))
    if not ids:
        raise ValueError(f"no robot ids in {spec!r}")
    return sorted(ids)


def claimant_nonce() -> str:
    """This claimant's name: $SUBCDM_CLAIM_NONCE if set; else the one kept in
    $SUBCDM_CLAIM_NONCE_FILE (made once, 0600, so a restarted container is the
    same claimant); else a new one. A made nonce is ``secrets.token_hex(16)``:
    128 random bits that another holder of the claim credential cannot guess
    (with a guessable one, e.g. the host name, it could claim this robot's id
    and password while the robot is not alive)."""
    nonce = os.environ.get("SUBCDM_CLAIM_NONCE")
    if nonce:
        return nonce
    path = os.environ.get("SUBCDM_CLAIM_NONCE_FILE")
    if not path:
        return secrets.token_hex(16)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        with open(path, encoding="ascii") as fh:
            return fh.read().strip()
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        nonce = secrets.token_hex(16)
        fh.write(nonce + "\n")
    return nonce


def claim_id(session, run: str, want: int = -1, timeout_s: float = 60.0,
             nonce: str | None = None) -> dict:
    """Ask the orchestrator for a robot id; retries until it answers or the
    timeout. The reply: {"id": k, "user": "robot-k", "password": str or None}.
    The nonce names the claimant (``claimant_nonce()``: stable across a
    restart when set or kept in a file, so the robot gets its id back)."""
    nonce = nonce or claimant_nonce()
    if not 8 <= len(nonce) <= 128:
        raise ValueError(f"SUBCDM_CLAIM_NONCE must have 8..128 characters, got {len(nonce)}")
    payload = P.encode("claim", run, 0, id=int(want), nonce=nonce)
    deadline = time.monotonic() + timeout_s
    last = "no reply"
    while time.monotonic() < deadline:
        for reply in session.get(P.key(run, "claim"), payload=payload, timeout=2.0):
            if reply.ok is not None:
                try:
                    msg = P.decode(reply.ok.payload.to_bytes(), "claim", run)
                except P.ProtocolError as exc:
                    last = str(exc)
                    continue
                if msg.get("nonce") == nonce and msg["id"] >= 0:
                    return msg
                last = "reply for another claim"
            elif reply.err is not None:
                last = reply.err.payload.to_string()
        time.sleep(0.5)
    raise TimeoutError(f"no robot id from {P.key(run, 'claim')} after {timeout_s} s ({last})")


def open_robot_session(conf):
    """(session, robot id) of a robot process, following its ``--id``
    (``conf.extra["robot_id"]``, or $SUBCDM_ROBOT_ID); ``conf`` is a
    subcdm.core.node_main.NodeConf."""
    from subcdm.core.zenoh_session import ROBOT_SHM, open_session

    def connect(user, password=None):
        # no shared memory: a router admits only ~351 SHM clients (core/zenoh_session.py)
        return open_session(mode=conf.mode, connect=conf.connect, listen=conf.listen,
                            config_file=conf.zenoh_config, lease_ms=conf.lease_ms, user=user,
                            password=password, shm=ROBOT_SHM)
    rid, claim, want = parse_id_spec(conf.extra.get("robot_id"))
    if not claim:
        return connect(robot_user(rid)), rid
    session = connect(CLAIM_USER)
    try:
        timeout = float(os.environ.get("SUBCDM_CONFIG_TIMEOUT_S") or 60.0)
        granted = claim_id(session, conf.run, want, timeout_s=timeout)
    except BaseException:
        session.close()
        raise
    rid = granted["id"]
    if granted.get("password"):
        # the claim user may only claim: come back as the robot itself
        session.close()
        session = connect(robot_user(rid), granted["password"])
    return session, rid
