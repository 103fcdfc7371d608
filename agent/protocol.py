"""Wire contract of the emulator: key expressions, message types, encode/decode.

Stdlib only, shared by every process. Every message is a UTF-8 JSON object
carrying the protocol version ``v``, its type ``t``, the run id ``run`` and the
``tick`` it belongs to; floats survive JSON exactly (shortest repr), which the
lock-step parity with the in-process engine relies on.

Key expressions (prefix ``subcdm/<run>``):

| key                       | publisher    | subscribers            | type      |
|---------------------------|--------------|------------------------|-----------|
| config (queryable)        | orchestrator | world, gate, agents    | config    |
| robot/<id>/sense          | world        | agent <id>             | sense     |
| robot/<id>/inbox          | gate         | agent <id>             | inbox     |
| robot/<id>/cmd            | agent <id>   | world                  | cmd       |
| robot/<id>/tx             | agent <id>   | gate                   | tx        |
| world/poses               | world        | gate, recorder         | poses     |
| world/state               | world        | orchestrator, recorder | state     |
| world/status, gate/status | world, gate  | orchestrator           | status    |
| ctl                       | orchestrator | world, gate, agents    | ctl       |
| event                     | orchestrator | recorder               | event     |
| alive/<kind>/<id>         | every process (liveliness token)       | -         |
"""
from __future__ import annotations

import json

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
}


def decode(data, mtype: str, run: str) -> dict:
    """Parse and check one message: version, type, run id, field types."""
    try:
        msg = json.loads(bytes(data))
    except (ValueError, UnicodeDecodeError, TypeError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("not a JSON object")
    if msg.get("v") != VERSION:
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
    return msg


def check_sense(msg: dict) -> None:
    g, p = msg["g"], msg["p"]
    if len(g) != 4 or len(p) != 24 or not all(isinstance(x, (int, float)) for x in g + p):
        raise ProtocolError("sense: expected 4 ground and 24 proximity numbers")


def check_cmd(msg: dict, robot_id: int) -> tuple:
    """(left, right) of a cmd that claims to come from ``robot_id``."""
    if msg["id"] != robot_id:
        raise ProtocolError(f"cmd on robot {robot_id}'s key claims id {msg['id']}")
    w, tel = msg["w"], msg["tel"]
    if len(w) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                              and x == x for x in w):
        raise ProtocolError("cmd: w must be two numbers")
    if len(tel) != 5 or not all(isinstance(x, int) for x in tel[:3]):
        raise ProtocolError("cmd: tel must be [opinion, role, s, alpha, final]")
    return float(w[0]), float(w[1])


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
        if (not isinstance(m, list) or len(m) != 4 or not isinstance(m[0], int)
                or not isinstance(m[3], dict)):
            raise ProtocolError("inbox: items must be [sender, range, bearing, payload]")
        items.append(tuple(m))
    return items
