"""The wire contract (core/protocol.py): keys, encode/decode round trips that
keep floats exact, and every kind of malformed input raising ProtocolError
(the receivers drop and count exactly what raises here)."""
from __future__ import annotations

import json
import math
import random
import struct

import pytest

from core import protocol as P

RUN = "distributed-s5-0123abcd"


def body(mtype, tick=3, **over):
    """A valid message dict of each type (robot 3 where an id is needed)."""
    base = {
        "sense": dict(g=[0.0, 1.0, 0.5, 0.25], p=[0.0] * 23 + [0.75]),
        "inbox": dict(m=[[4, 0.5, -1.25, {"o": 1, "d": 1}], [7, 0.99, 3.0, {}]]),
        "cmd": dict(id=3, w=[0.1, -0.2], tel=[1, 2, 3, 0.5, None]),
        "tx": dict(id=3, b={"o": 0, "d": 1}),
        "poses": dict(poses=[0.5, 1.5, 0.1] * 2, active=[0, 1]),
        "state": dict(poses=[0.5, 1.5, 0.1] * 2, tel=[[0, 1, 0, None, None]] * 2, late=[]),
        "status": dict(kind="world", status="ready"),
        "ctl": dict(op="start"),
        "event": dict(text="run started"),
        "config": dict(config={"robots": 2}),
        "claim": dict(id=3, nonce="0123456789abcdef"),
    }[mtype]
    msg = dict(base, v=P.VERSION, t=mtype, run=RUN, tick=tick)
    msg.update(over)
    return msg


def raw(msg: dict) -> bytes:
    return json.dumps(msg).encode()


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


# -- keys ------------------------------------------------------------------
def test_keys():
    assert P.root(RUN) == f"subcdm/{RUN}"
    assert P.robot_key(RUN, 12, "cmd") == f"subcdm/{RUN}/robot/12/cmd"
    assert P.key(RUN, "world/poses") == f"subcdm/{RUN}/world/poses"
    assert P.alive_key(RUN, "agent", 5) == f"subcdm/{RUN}/alive/agent/5"
    assert P.robot_id_of(P.robot_key(RUN, 12, "tx")) == 12
    for bad in ("", "a/b", "a*", "a$b", "a#", "a?", "a@b", "a b"):
        with pytest.raises(ValueError):
            P.root(bad)


@pytest.mark.parametrize("key", [f"subcdm/{RUN}/world/poses", f"subcdm/{RUN}/robot",
                                 f"subcdm/{RUN}/robot/x/cmd", f"subcdm/{RUN}/robot//cmd"])
def test_robot_id_of_rejects_keys_without_an_id(key):
    with pytest.raises(P.ProtocolError):
        P.robot_id_of(key)


# -- round trips -------------------------------------------------------------
def awkward_floats():
    rng = random.Random(11)
    fixed = [0.1 + 0.2, 1 / 3, math.pi, -0.0, 5e-324, 2.2250738585072014e-308,
             1.7976931348623157e308, -1e-300, 123456789.12345679, 0.30000000000000004]
    return fixed + [rng.uniform(-10, 10) for _ in range(200)] + \
        [struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0] for _ in range(200)]


def test_round_trip_keeps_floats_bit_exact():
    xs = [x for x in awkward_floats() if math.isfinite(x)]
    assert len(xs) > 350
    data = P.encode("poses", RUN, 17, poses=xs, active=[1, 2])
    msg = P.decode(data, "poses", RUN)
    assert [bits(x) for x in msg["poses"]] == [bits(x) for x in xs]
    assert msg["tick"] == 17 and msg["run"] == RUN and msg["v"] == P.VERSION


@pytest.mark.parametrize("mtype", sorted(P._FIELDS))
def test_round_trip_every_type(mtype):
    msg = body(mtype, tick=42)
    fields = {k: v for k, v in msg.items() if k not in ("v", "t", "run", "tick")}
    data = P.encode(mtype, RUN, 42, **fields)
    assert isinstance(data, bytes)
    assert P.decode(data, mtype, RUN) == msg
    # zenoh hands payloads over as bytes-like objects
    assert P.decode(bytearray(data), mtype, RUN) == msg
    assert P.decode(memoryview(data), mtype, RUN) == msg


def test_checks_accept_valid_messages():
    sense = P.decode(raw(body("sense")), "sense", RUN)
    P.check_sense(sense)
    assert P.check_cmd(P.decode(raw(body("cmd")), "cmd", RUN), 3) == (0.1, -0.2)
    assert P.check_cmd(P.decode(raw(body("cmd", w=[0, 1])), "cmd", RUN), 3) == (0.0, 1.0)
    assert P.check_tx(P.decode(raw(body("tx")), "tx", RUN), 3) == {"o": 0, "d": 1}
    assert P.check_tx(P.decode(raw(body("tx", b=None)), "tx", RUN), 3) is None
    assert P.check_inbox(P.decode(raw(body("inbox")), "inbox", RUN)) == [
        (4, 0.5, -1.25, {"o": 1, "d": 1}), (7, 0.99, 3.0, {})]
    assert P.check_inbox(P.decode(raw(body("inbox", m=[])), "inbox", RUN)) == []
    # the exact floats of a cmd's wheel speeds survive
    w = [0.1 + 0.2, -1 / 3]
    got = P.check_cmd(P.decode(P.encode("cmd", RUN, 0, id=3, w=w, tel=[0, 1, 0, 0.25, 1]),
                               "cmd", RUN), 3)
    assert [bits(x) for x in got] == [bits(x) for x in w]


# -- malformed input: decode -----------------------------------------------------
NOT_A_MESSAGE = [
    b"", b" ", b"\x00\x01\x02", b"\xff\xfe\xfd", bytes(range(256)), b"{", b'{"v":1',
    b"[" * 100_000, b'{"a":' * 100_000,            # deeper than the parser's recursion limit
    b"null", b"42", b"3.5", b'"cmd"', b"[1, 2, 3]", b"true", b"NaN",
    "not bytes at all", None, 12345, 4.5,
]


@pytest.mark.parametrize("data", NOT_A_MESSAGE, ids=lambda d: repr(d)[:24])
def test_decode_rejects_what_is_not_a_json_object(data):
    with pytest.raises(P.ProtocolError):
        P.decode(data, "cmd", RUN)


def test_decode_rejects_random_bytes():
    rng = random.Random(3)
    for size in list(range(0, 64)) + [1000, 65536]:
        with pytest.raises(P.ProtocolError):
            P.decode(rng.randbytes(size), "sense", RUN)


HEADER_FAULTS = {
    "version 2": dict(v=2), "version 0": dict(v=0), "version '1'": dict(v="1"),
    "version 1.0": dict(v=1.0), "version true": dict(v=True), "version null": dict(v=None),
    "wrong type": dict(t="sense"), "type null": dict(t=None),
    "other run": dict(run="other-run"), "run prefix": dict(run=RUN[:-1]), "run null": dict(run=None),
    "run int": dict(run=5),
    "tick -1": dict(tick=-1), "tick '3'": dict(tick="3"), "tick 3.0": dict(tick=3.0),
    "tick 3.5": dict(tick=3.5), "tick true": dict(tick=True), "tick null": dict(tick=None),
    "tick list": dict(tick=[3]),
}


@pytest.mark.parametrize("fault", sorted(HEADER_FAULTS))
def test_decode_rejects_bad_headers(fault):
    with pytest.raises(P.ProtocolError):
        P.decode(raw(body("cmd", **HEADER_FAULTS[fault])), "cmd", RUN)


@pytest.mark.parametrize("field", ["v", "t", "run", "tick"])
def test_decode_rejects_missing_headers(field):
    msg = body("cmd")
    del msg[field]
    with pytest.raises(P.ProtocolError):
        P.decode(raw(msg), "cmd", RUN)


WRONG_VALUES = [None, True, "x", 7, 1.5, [], {}]


@pytest.mark.parametrize("mtype", sorted(P._FIELDS))
def test_decode_rejects_missing_or_mistyped_fields(mtype):
    for name, typ in P._FIELDS[mtype].items():
        msg = body(mtype)
        del msg[name]
        with pytest.raises(P.ProtocolError):
            P.decode(raw(msg), mtype, RUN)
        for value in WRONG_VALUES:
            if isinstance(value, typ) and not isinstance(value, bool):
                continue
            with pytest.raises(P.ProtocolError, match=name):
                P.decode(raw(body(mtype, **{name: value})), mtype, RUN)


def test_decode_rejects_unknown_ctl_ops():
    for op in ("explode", "", "STOP", "stop "):
        with pytest.raises(P.ProtocolError):
            P.decode(raw(body("ctl", op=op)), "ctl", RUN)
    for op in ("start", "stop"):
        assert P.decode(raw(body("ctl", op=op)), "ctl", RUN)["op"] == op


# -- malformed input: the per-type checks ----------------------------------------
def decoded(mtype, **over):
    return P.decode(raw(body(mtype, **over)), mtype, RUN)


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize("over", [
    dict(g=[0.0] * 3), dict(g=[0.0] * 5), dict(p=[0.0] * 23), dict(p=[0.0] * 25),
    dict(g=["0", 0.0, 0.0, 0.0]), dict(g=[None, 0.0, 0.0, 0.0]), dict(g=[[0.0], 0.0, 0.0, 0.0]),
    dict(g=[True, 0.0, 0.0, 0.0]), dict(p=[0.0] * 23 + [False]),
    dict(g=[NAN, 0.0, 0.0, 0.0]), dict(p=[0.0] * 23 + [INF]), dict(g=[-INF, 0.0, 0.0, 0.0]),
], ids=repr)
def test_check_sense_rejects(over):
    msg = decoded("sense", **over)
    with pytest.raises(P.ProtocolError):
        P.check_sense(msg)


@pytest.mark.parametrize("over", [
    dict(id=4),                                     # spoofed: robot 3's key, claims 4
    dict(w=[0.1]), dict(w=[0.1, 0.2, 0.3]), dict(w=[]),
    dict(w=["0.1", 0.2]), dict(w=[None, 0.2]), dict(w=[True, False]), dict(w=[{}, 0.2]),
    dict(w=[NAN, 0.0]), dict(w=[0.0, INF]), dict(w=[-INF, 0.0]),
    dict(tel=[0, 1, 0, None]), dict(tel=[0, 1, 0, None, None, 9]), dict(tel=[]),
    dict(tel=["0", 1, 0, None, None]), dict(tel=[0, 1.5, 0, None, None]),
    dict(tel=[0, 1, None, None, None]), dict(tel=[True, 1, 0, None, None]),
    # values the trace (int8 / int16 / float64) or the monitor cannot take
    dict(tel=[2, 1, 0, None, None]), dict(tel=[0, 5, 0, None, None]),
    dict(tel=[0, -1, 0, None, None]), dict(tel=[0, 1, -1, None, None]),
    dict(tel=[0, 1, 40000, None, None]), dict(tel=[0, 1, 0, "0.5", None]),
    dict(tel=[0, 1, 0, NAN, None]), dict(tel=[0, 1, 0, [0.5], None]),
    dict(tel=[0, 1, 0, None, 2]), dict(tel=[0, 1, 0, None, "1"]), dict(tel=[0, 1, 0, None, 1.0]),
], ids=repr)
def test_check_cmd_rejects(over):
    msg = decoded("cmd", **over)
    with pytest.raises(P.ProtocolError):
        P.check_cmd(msg, 3)


@pytest.mark.parametrize("over", [dict(id=4), dict(b=[1, 2]), dict(b="hello"), dict(b=5),
                                  dict(b=True)], ids=repr)
def test_check_tx_rejects(over):
    msg = decoded("tx", **over)
    with pytest.raises(P.ProtocolError):
        P.check_tx(msg, 3)


@pytest.mark.parametrize("m", [
    [[4, 0.5, 0.1]], [[4, 0.5, 0.1, {}, 9]], [4], [None], ["x"], [{"s": 4}],
    [["4", 0.5, 0.1, {}]], [[4.0, 0.5, 0.1, {}]], [[True, 0.5, 0.1, {}]],
    [[4, "0.5", 0.1, {}]], [[4, 0.5, None, {}]], [[4, NAN, 0.1, {}]], [[4, 0.5, INF, {}]],
    [[4, 0.5, 0.1, None]], [[4, 0.5, 0.1, [1]]], [[4, 0.5, 0.1, "o"]],
    [[4, 0.5, 0.1, {}], [5, 0.5, 0.1]],            # one bad item spoils the inbox
], ids=repr)
def test_check_inbox_rejects(m):
    msg = decoded("inbox", m=m)
    with pytest.raises(P.ProtocolError):
        P.check_inbox(msg)


@pytest.mark.parametrize("over", [
    dict(poses=[0.5] * 5), dict(poses=[0.5] * 7), dict(poses=[]), dict(poses=["0.5"] * 6),
    dict(poses=[True] * 6), dict(poses=[NAN] * 6), dict(poses=[0.5] * 5 + [INF]),
    dict(poses=[[0.5, 0.5, 0.5]] * 2), dict(active=["0"]), dict(active=[1.0]),
    dict(active=[2]), dict(active=[-1]), dict(active=[True]), dict(active=[[0]]),
], ids=repr)
def test_check_poses_rejects(over):
    msg = decoded("poses", **over)
    with pytest.raises(P.ProtocolError):
        P.check_poses(msg, 2)


@pytest.mark.parametrize("over", [
    dict(poses=[0.5] * 5), dict(poses=["0.5"] * 6), dict(poses=[NAN] * 6),
    dict(tel=[[0, 1, 0, None, None]]), dict(tel=[[0, 1, 0, None, None]] * 3),
    dict(tel=[[0, 1, 0, None]] * 2), dict(tel=[None, [0, 1, 0, None, None]]),
    dict(tel=[[0, 1, 0, "x", None]] * 2), dict(tel=[[5, 1, 0, None, None]] * 2),
    dict(late=["1"]), dict(late=[2]), dict(late=[None]),
], ids=repr)
def test_check_state_rejects(over):
    msg = decoded("state", **over)
    with pytest.raises(P.ProtocolError):
        P.check_state(msg, 2)


def test_check_poses_and_state_accept_valid_messages():
    P.check_poses(decoded("poses"), 2)
    P.check_poses(decoded("poses", active=[]), 2)
    P.check_state(decoded("state"), 2)
    P.check_state(decoded("state", late=[0, 1], tel=[[1, 4, 0, None, None],
                                                     [0, 3, 7, 0.25, 1]]), 2)
