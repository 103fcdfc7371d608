"""Wire contract of the emulator: key expressions, message types, encode/decode.

Stdlib only, shared by every process. Every message is a UTF-8 JSON object
carrying the protocol version ``v``, its type ``t``, the run id ``run`` and the
``tick`` it belongs to; floats survive JSON exactly (shortest repr), which the
lock-step parity with the in-process engine relies on.

Key expressions (prefix ``subcdm/<run>``):

| key                       | publisher    | subscribers            | type      |
|---------------------------|--------------|------------------------|-----------|
| config (queryable)        | orchestrator | world, gate, agents    | config    |
| claim (queryable)         | orchestrator | agents started with no id (orchestrator/deployment/claims.py) | claim |
| robot/<id>/sense          | world        | agent <id>             | sense     |
| robot/<id>/inbox          | gate         | agent <id>             | inbox     |
| robot/<id>/cmd            | agent <id>   | world                  | cmd       |
| robot/<id>/tx             | agent <id>   | gate                   | tx        |
| robot/<id>/status         | agent <id>   | orchestrator (at stop: messages dropped) | status |
| world/poses               | world        | gate, recorder         | poses     |
| world/state               | world        | orchestrator, recorder | state     |
| world/status, gate/status | world, gate  | orchestrator           | status    |
| ctl                       | orchestrator | world, gate, agents    | ctl       |
| event                     | orchestrator | recorder               | event     |
| alive/<kind>/<id>         | every process (liveliness token)       | -         |
"""
from __future__ import annotations

import json
import math

VERSION = 1
PREFIX = "subcdm"
KINDS = ("orchestrator", "world", "gate", "agent", "recorder")


class ProtocolError(ValueError):
    """A message that does not follow the contract; receivers drop and count it."""


def root(run: str) -> str:
    if not run or any(c in run for c in "/*$#?@ "):
        raise ValueError(f"invalid run id {run!r}: no '/', '*', '$', '#', '?', '@' or spaces")
    return f"{PREFIX}/{run}"


def robot_key(run: str, robot_id, channel: str) -> str:
    return f"{root(run)}/robot/{robot_id}/{channel}"


def key(run: str, name: str) -> str:
    return f"{root(run)}/{name}"


def alive_key(run: str, kind: str, ident="0") -> str:
    return f"{root(run)}/alive/{kind}/{ident}"


def robot_id_of(key_expr: str) -> int:
    """The <id> of ``.../robot/<id>/<channel>``; ProtocolError if absent."""
    parts = str(key_expr).split("/")
    try:
        return int(parts[parts.index("robot") + 1])
    except (ValueError, IndexError):
        raise ProtocolError(f"no robot id in key {key_expr}") from None


def encode(mtype: str, run: str, tick: int, **body) -> bytes:
    body.update(v=VERSION, t=mtype, run=run, tick=tick)
    return json.dumps(body, separators=(",", ":")).encode()


# Required body fields and their types, per message type.
_FIELDS = {
    "sense": {"g": list, "p": list},
    "inbox": {"m": list},
    "cmd": {"id": int, "w": list, "tel": list},
    "tx": {"id": int},
    "poses": {"poses": list, "active": list},
    "state": {"poses": list, "tel": list, "late": list},
    "status": {"kind": str, "status": str},
    "ctl": {"op": str},
    "event": {"text": str},
    "config": {"config": dict},
    "claim": {"id": int},      # query: wanted id or -1; reply: the granted id
}


def decode(data, mtype: str, run: str) -> dict:
    """Parse and check one message: version, type, run id, field types."""
    try:
        msg = json.loads(bytes(data))
    except (ValueError, UnicodeDecodeError, TypeError, RecursionError) as exc:
        # RecursionError: nesting deeper than the parser's limit, e.g. b"[" * 10**5
        raise ProtocolError(f"not JSON: {type(exc).__name__}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("not a JSON object")
    if type(msg.get("v")) is not int or msg["v"] != VERSION:   # not 1.0, not true
        raise ProtocolError(f"wrong protocol version {msg.get('v')!r}")
    if msg.get("t") != mtype:
        raise ProtocolError(f"expected a {mtype} message, got {msg.get('t')!r}")
    if msg.get("run") != run:
        raise ProtocolError(f"wrong run id {msg.get('run')!r}")
    tick = msg.get("tick")
    if not isinstance(tick, int) or isinstance(tick, bool) or tick < 0:
        raise ProtocolError(f"bad tick {tick!r}")
    for name, typ in _FIELDS[mtype].items():
        value = msg.get(name)
        if not isinstance(value, typ) or isinstance(value, bool):
            raise ProtocolError(f"{mtype}: field {name!r} missing or not {typ.__name__}")
    if mtype == "ctl" and msg["op"] not in CTL_OPS:
        raise ProtocolError(f"ctl: unknown op {msg['op']!r}")
    return msg


CTL_OPS = ("start", "stop")
ROLES = range(5)      # core.params.ROLE_IDLE .. ROLE_DOWN
S_MAX = 32767         # the trace stores s as int16


def _number(x) -> bool:
    """A finite int or float, not a bool (NaN and infinities would reach
    pymunk, the controllers or the trace)."""
    return type(x) in (int, float) and math.isfinite(x)


def _int(x) -> bool:
    return type(x) is int


def check_sense(msg: dict) -> None:
    g, p = msg["g"], msg["p"]
    if len(g) != 4 or len(p) != 24 or not all(map(_number, g)) or not all(map(_number, p)):
        raise ProtocolError("sense: expected 4 ground and 24 proximity numbers")


def check_cmd(msg: dict, robot_id: int) -> tuple:
    """(left, right) of a cmd that claims to come from ``robot_id``."""
    if msg["id"] != robot_id:
        raise ProtocolError(f"cmd on robot {robot_id}'s key claims id {msg['id']}")
    w, tel = msg["w"], msg["tel"]
    if len(w) != 2 or not all(map(_number, w)):
        raise ProtocolError("cmd: w must be two finite numbers")
    if not _telemetry(tel):
        raise ProtocolError("cmd: tel must be [opinion 0/1, role, s >= 0, alpha or null, "
                            "final 0/1 or null]")
    return float(w[0]), float(w[1])


def _telemetry(tel) -> bool:
    """[opinion, role, s, alpha, final] with values the trace and monitor take."""
    return (type(tel) is list and len(tel) == 5 and _int(tel[0]) and tel[0] in (0, 1)
            and _int(tel[1]) and tel[1] in ROLES and _int(tel[2]) and 0 <= tel[2] <= S_MAX
            and (tel[3] is None or _number(tel[3]))
            and (tel[4] is None or (_int(tel[4]) and tel[4] in (0, 1))))


def _ids(ids, n: int) -> bool:
    return all(_int(r) and 0 <= r < n for r in ids)


def check_poses(msg: dict, n: int) -> None:
    """poses: 3n finite numbers (x, y, theta of robots 0..n-1); active: robot ids."""
    if len(msg["poses"]) != 3 * n or not all(map(_number, msg["poses"])):
        raise ProtocolError(f"poses: expected {3 * n} numbers")
    if not _ids(msg["active"], n):
        raise ProtocolError("poses: active must be robot ids")


def check_state(msg: dict, n: int) -> None:
    """A world state of n robots: poses, one telemetry per robot, late robot ids."""
    if len(msg["poses"]) != 3 * n or not all(map(_number, msg["poses"])):
        raise ProtocolError(f"state: expected {3 * n} pose numbers")
    if len(msg["tel"]) != n or not all(map(_telemetry, msg["tel"])):
        raise ProtocolError(f"state: expected {n} telemetry lists")
    if not _ids(msg["late"], n):
        raise ProtocolError("state: late must be robot ids")


def check_tx(msg: dict, robot_id: int):
    """The broadcast payload (dict) or None of a tx claiming ``robot_id``."""
    if msg["id"] != robot_id:
        raise ProtocolError(f"tx on robot {robot_id}'s key claims id {msg['id']}")
    b = msg.get("b")
    if b is not None and not isinstance(b, dict):
        raise ProtocolError("tx: b must be an object or null")
    return b


def check_inbox(msg: dict) -> list:
    items = []
    for m in msg["m"]:
        if (not isinstance(m, list) or len(m) != 4 or not _int(m[0]) or not _number(m[1])
                or not _number(m[2]) or not isinstance(m[3], dict)):
            raise ProtocolError("inbox: items must be [sender, range, bearing, payload]")
        items.append(tuple(m))
    return items
