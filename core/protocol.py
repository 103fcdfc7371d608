"""Wire contract of the emulator: key expressions, message types, encode/decode.

Shared by every process (stdlib and orjson only). Every message is a UTF-8
JSON object carrying the protocol version ``v``, its type ``t``, the run id
``run`` and the ``tick`` it belongs to; floats survive JSON exactly (orjson
writes the shortest representation that reads back to the same double, as
Python's repr does), which the lock-step parity with the in-process engine
relies on. Strict JSON: NaN and Infinity are not numbers here.

One message in and one out per robot per tick: the range gate sends each
robot its ``in`` (the world's sense of the robot and the radio's inbox of the
same tick) and takes its ``out`` (wheel command, telemetry and broadcast);
the gate and the world exchange one batched message each way per tick. The
range gate alone decides who hears whom; the world alone moves bodies and
senses; a robot publishes only on its own keys.

Key expressions (prefix ``subcdm/<run>``), also as data in ``KEYS``:

| key                       | publisher    | subscribers            | type      |
|---------------------------|--------------|------------------------|-----------|
| config (queryable)        | orchestrator | world, gate, agents, recorder | config |
| claim (queryable)         | orchestrator | agents started with no id (orchestrator/deployment/claims.py) | claim |
| robot/<id>/in             | gate         | agent <id>             | in        |
| robot/<id>/out            | agent <id>   | gate                   | out       |
| robot/<id>/status         | agent <id>   | orchestrator (at stop: messages dropped; at once: its strategy's error) | status |
| world/frame               | world        | gate                   | frame     |
| gate/commands             | gate         | world                  | commands  |
| world/state               | world        | orchestrator, recorder | state     |
| world/status, gate/status | world, gate  | orchestrator           | status    |
| ctl                       | orchestrator | world, gate, agents    | ctl       |
| event                     | orchestrator | recorder               | event     |
| alive/<kind>/<id>         | every process (liveliness token)       | -         |

Broadcast payloads (``b`` of ``out``, the fourth item of an inbox entry) are
the controllers' own dicts, carried unchanged; their one-letter keys are
described in ``BROADCAST_FIELDS`` and their shapes in ``BROADCAST_SHAPES``.

Every subscriber's handler starts with ``receive``: a sample on a key with a
wildcard, or one that ``decode`` or the type's check refuses, is dropped and
counted there.
"""
from __future__ import annotations

import math

import orjson   # JSON in C: 4x faster to parse, 15x to write than the stdlib's (measured)

from subcdm.core.params import S_MAX  # noqa: F401  (the wire's bound on s; protocol.S_MAX)

VERSION = 1
PREFIX = "subcdm"
KINDS = ("orchestrator", "world", "gate", "agent", "recorder")

# key (under subcdm/<run>/; <id> a robot id) -> (publisher, subscribers);
# the access-control rules of orchestrator/deployment/acl.py are built from it
KEYS = {
    "config": ("orchestrator", ("world", "gate", "agent", "recorder")),   # queryable
    "claim": ("orchestrator", ("claim",)),                       # queryable
    "robot/<id>/in": ("gate", ("agent",)),
    "robot/<id>/out": ("agent", ("gate",)),
    "robot/<id>/status": ("agent", ("orchestrator",)),
    "world/frame": ("world", ("gate",)),
    "gate/commands": ("gate", ("world",)),
    "world/state": ("world", ("orchestrator", "recorder")),
    "world/status": ("world", ("orchestrator",)),
    "gate/status": ("gate", ("orchestrator",)),
    "ctl": ("orchestrator", ("world", "gate", "agent")),
    "event": ("orchestrator", ("recorder",)),
}

# The broadcast keys every strategy may use: DMVD's (the building block of
# subcdm.strategy, agent/controllers/dmvd.py). A strategy's own keys are its
# class's BROADCAST_FIELDS (core/strategies.py adds them, the built-ins' too:
# tests/test_wire_contract.py collects the keys of real runs of every
# strategy and checks them against the strategy's table).
BROADCAST_FIELDS = {
    "o": "opinion (0 black, 1 white) of a robot disseminating",
    "d": "the sender is disseminating (DMVD): 1, or the number of its dissemination bout, "
         "so that a listener counts a bout once",
}


def _count(x) -> bool:
    return type(x) is int and x >= 0


def _bit(x) -> bool:
    return type(x) is int and x in (0, 1)


# key -> (shape, check of a value as JSON gives it back)
BROADCAST_SHAPES = {
    "o": ("0 or 1", _bit),
    "d": ("an integer >= 0", _count),
}


def broadcast_problems(payload: dict, shapes: dict = None) -> list:
    """What in a broadcast payload (as JSON gives it back) is not in the
    contract: unknown keys, values of the wrong shape. The gate carries
    payloads unchecked (a robot's own business); the tests use this.
    ``shapes``: key -> (shape, check), default the shared table (a
    strategy adds its own keys: core/strategies.py)."""
    shapes = BROADCAST_SHAPES if shapes is None else shapes
    out = []
    for k, v in payload.items():
        if k not in shapes:
            out.append(f"{k!r} is not in BROADCAST_FIELDS")
        elif not shapes[k][1](v):
            out.append(f"{k!r} = {v!r} is not {shapes[k][0]}")
    return out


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


def has_wildcard(key_expr) -> bool:
    """A key with ``*``, ``**`` or ``$*``: Zenoh delivers a put on such a key to
    every matching subscriber, with the wildcard as its key, so one message
    could reach every robot or every run. Receivers drop these (counted as
    "wildcard"); the run's ACL refuses them at the router already."""
    return "*" in str(key_expr)


def robot_id_of(key_expr: str) -> int:
    """The <id> of ``.../robot/<id>/<channel>``; ProtocolError if absent."""
    parts = str(key_expr).split("/")
    try:
        return int(parts[parts.index("robot") + 1])
    except (ValueError, IndexError):
        raise ProtocolError(f"no robot id in key {key_expr}") from None


def receive(sample, mtype: str, run: str, drop, check=None):
    """The start of every handler: a Zenoh sample -> its checked message, or
    None after ``drop(reason)``: "wildcard" (a key with a wildcard, see
    ``has_wildcard``) or "malformed" (``decode`` or ``check`` raised a
    ProtocolError). ``check(msg)``: the type's own check (check_in, ...);
    what it returns is returned instead of the message."""
    if has_wildcard(sample.key_expr):
        drop("wildcard")
        return None
    try:
        msg = decode(sample.payload.to_bytes(), mtype, run)
        return msg if check is None else check(msg)
    except ProtocolError:
        drop("malformed")
        return None


def encode(mtype: str, run: str, tick: int, **body) -> bytes:
    body.update(v=VERSION, t=mtype, run=run, tick=tick)
    return orjson.dumps(body)


# Required body fields and their types, per message type.
_FIELDS = {
    "in": {"g": list, "p": list, "m": list},
    "out": {"id": int, "w": list, "tel": list},
    "frame": {"poses": list, "g": list, "p": list, "down": list},
    "commands": {"w": list, "tel": list, "late": list},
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
        msg = orjson.loads(data if isinstance(data, (bytes, bytearray, memoryview))
                           else bytes(data))
    except (ValueError, TypeError) as exc:
        # orjson.JSONDecodeError is a ValueError: not UTF-8, not JSON, NaN or
        # Infinity (not JSON), an integer beyond 64 bits, nesting deeper than 1024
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


# "faults" (tick t): every fault the orchestrator delivers (signals, respawns)
# at observed ticks <= t is delivered; the gate waits for it before a return tick
CTL_OPS = ("start", "stop", "faults")
ROLES = range(5)      # subcdm.core.params.ROLE_IDLE .. ROLE_DOWN


def _number(x) -> bool:
    """A finite int or float, not a bool (NaN and infinities would reach
    pymunk, the controllers or the trace)."""
    return type(x) in (int, float) and math.isfinite(x)


def _int(x) -> bool:
    return type(x) is int


def _ground(g) -> bool:
    return type(g) is list and len(g) == 4 and all(map(_number, g))


def _proximity(p) -> bool:
    """24 readings, or [] for none (nothing within reach: all zero)."""
    return type(p) is list and (not p or (len(p) == 24 and all(map(_number, p))))


def check_in(msg: dict) -> list:
    """A robot's input: ground and proximity readings, and its inbox items
    as (sender, range, bearing, payload) tuples."""
    if not _ground(msg["g"]) or not _proximity(msg["p"]):
        raise ProtocolError("in: expected 4 ground and 24 (or no) proximity numbers")
    return inbox_items(msg["m"])


def check_out(msg: dict, robot_id: int):
    """((left, right), telemetry list, broadcast dict or None) of an output
    on robot ``robot_id``'s key."""
    if msg["id"] != robot_id:
        raise ProtocolError(f"out on robot {robot_id}'s key claims id {msg['id']}")
    w, tel = msg["w"], msg["tel"]
    if len(w) != 2 or not all(map(_number, w)):
        raise ProtocolError("out: w must be two finite numbers")
    if not _telemetry(tel):
        raise ProtocolError("out: tel must be [opinion 0/1, role, s >= 0, alpha or null, "
                            "final 0/1 or null]")
    b = msg.get("b")
    if b is not None and not isinstance(b, dict):
        raise ProtocolError("out: b must be an object or null")
    return (float(w[0]), float(w[1])), tel, b


def check_out_on(msg: dict, key_expr):
    """``check_out`` of an output that came on ``key_expr``: (the robot id
    of the key, the output)."""
    rid = robot_id_of(key_expr)
    return rid, check_out(msg, rid)


def _telemetry(tel) -> bool:
    """[opinion, role, s, alpha, final] with values the trace and monitor take."""
    return (type(tel) is list and len(tel) == 5 and _int(tel[0]) and tel[0] in (0, 1)
            and _int(tel[1]) and tel[1] in ROLES and _int(tel[2]) and 0 <= tel[2] <= S_MAX
            and (tel[3] is None or _number(tel[3]))
            and (tel[4] is None or (_int(tel[4]) and tel[4] in (0, 1))))


def _ids(ids, n: int) -> bool:
    return all(_int(r) and 0 <= r < n for r in ids)


def _poses(poses, n: int) -> bool:
    return len(poses) == 3 * n and all(map(_number, poses))


def check_frame(msg: dict, n: int) -> dict:
    """A world frame of n robots: poses, every robot's ground readings, the
    proximity rows that see something as [robot, row], the robots down."""
    if not _poses(msg["poses"], n):
        raise ProtocolError(f"frame: expected {3 * n} pose numbers")
    if len(msg["g"]) != n or not all(map(_ground, msg["g"])):
        raise ProtocolError(f"frame: expected {n} ground readings")
    for item in msg["p"]:
        if (type(item) is not list or len(item) != 2 or not _ids((item[0],), n)
                or not _proximity(item[1]) or not item[1]):
            raise ProtocolError("frame: p items must be [robot, 24 readings]")
    if not _ids(msg["down"], n):
        raise ProtocolError("frame: down must be robot ids")
    return msg


def check_commands(msg: dict, n: int) -> dict:
    """The gate's batch of one tick: per robot a wheel command and its
    telemetry, or null for a robot that sent none (down, late, gone)."""
    w, tel = msg["w"], msg["tel"]
    if len(w) != n or len(tel) != n:
        raise ProtocolError(f"commands: expected {n} wheel commands and telemetries")
    for wk, tk in zip(w, tel):
        if (wk is None) != (tk is None):
            raise ProtocolError("commands: a robot has wheels and telemetry, or neither")
        if wk is not None and (type(wk) is not list or len(wk) != 2 or not all(map(_number, wk))
                               or not _telemetry(tk)):
            raise ProtocolError("commands: bad wheel command or telemetry")
    if not _ids(msg["late"], n):
        raise ProtocolError("commands: late must be robot ids")
    return msg


def check_state(msg: dict, n: int) -> dict:
    """A world state of n robots: poses, one telemetry per robot, late robot ids."""
    if not _poses(msg["poses"], n):
        raise ProtocolError(f"state: expected {3 * n} pose numbers")
    if len(msg["tel"]) != n or not all(map(_telemetry, msg["tel"])):
        raise ProtocolError(f"state: expected {n} telemetry lists")
    if not _ids(msg["late"], n):
        raise ProtocolError("state: late must be robot ids")
    return msg


def inbox_items(items) -> list:
    out = []
    for m in items:
        if (not isinstance(m, list) or len(m) != 4 or not _int(m[0]) or not _number(m[1])
                or not _number(m[2]) or not isinstance(m[3], dict)):
            raise ProtocolError("inbox: items must be [sender, range, bearing, payload]")
        out.append(tuple(m))
    return out
