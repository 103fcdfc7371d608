"""The wire contract (core/protocol.py): keys, encode/decode round trips that
keep floats exact, and every kind of malformed input raising ProtocolError
(the receivers drop and count exactly what raises here)."""
from __future__ import annotations

import json
import math
import random
import struct

import pytest

from subcdm.core import protocol as P

RUN = "distributed-s5-0123abcd"


def body(mtype, tick=3, **over):
    """A valid message dict of each type (robot 3 where an id is needed)."""
    base = {
        "in": dict(g=[0.0, 1.0, 0.5, 0.25], p=[0.0] * 23 + [0.75],
                   m=[[4, 0.5, -1.25, {"o": 1, "d": 1}], [7, 0.99, 3.0, {}]]),
        "out": dict(id=3, w=[0.1, -0.2], tel=[1, 2, 3, 0.5, None], b={"o": 0, "d": 1}),
        "frame": dict(poses=[0.5, 1.5, 0.1] * 2, g=[[0.0, 1.0, 1.0, 1.0]] * 2,
                      p=[[1, [0.0] * 23 + [0.5]]], down=[0]),
        "commands": dict(w=[[0.1, 0.2], None], tel=[[0, 1, 1, 0.5, None], None], late=[1]),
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
    assert P.robot_key(RUN, 12, "in") == f"subcdm/{RUN}/robot/12/in"
    assert P.key(RUN, "world/frame") == f"subcdm/{RUN}/world/frame"
    assert P.alive_key(RUN, "agent", 5) == f"subcdm/{RUN}/alive/agent/5"
    assert P.robot_id_of(P.robot_key(RUN, 12, "out")) == 12
    # the key table: one input and one output per robot, nothing else of its own
    robot = {k for k in P.KEYS if k.startswith("robot/")}
    assert robot == {"robot/<id>/in", "robot/<id>/out", "robot/<id>/status"}
    assert {P.KEYS[k][0] for k in robot} == {"gate", "agent"}
    assert P.KEYS["robot/<id>/in"] == ("gate", ("agent",))
    for bad in ("", "a/b", "a*", "a$b", "a#", "a?", "a@b", "a b"):
        with pytest.raises(ValueError):
            P.root(bad)


@pytest.mark.parametrize("key", [f"subcdm/{RUN}/world/frame", f"subcdm/{RUN}/robot",
                                 f"subcdm/{RUN}/robot/x/out", f"subcdm/{RUN}/robot//out"])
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
    data = P.encode("state", RUN, 17, poses=xs, tel=[], late=[1, 2])
    msg = P.decode(data, "state", RUN)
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
    inbox = P.check_in(P.decode(raw(body("in")), "in", RUN))
    assert inbox == [(4, 0.5, -1.25, {"o": 1, "d": 1}), (7, 0.99, 3.0, {})]
    assert P.check_in(decoded("in", m=[], p=[])) == []        # no proximity: nothing seen
    assert P.check_out(decoded("out"), 3) == ((0.1, -0.2), [1, 2, 3, 0.5, None],
                                              {"o": 0, "d": 1})
    assert P.check_out(decoded("out", w=[0, 1], b=None), 3)[0::2] == ((0.0, 1.0), None)
    # the exact floats of an output's wheel speeds survive
    w = [0.1 + 0.2, -1 / 3]
    got = P.check_out(P.decode(P.encode("out", RUN, 0, id=3, w=w, tel=[0, 1, 0, 0.25, 1], b=None),
                               "out", RUN), 3)[0]
    assert [bits(x) for x in got] == [bits(x) for x in w]
    P.check_frame(decoded("frame"), 2)
    P.check_frame(decoded("frame", p=[], down=[]), 2)
    P.check_commands(decoded("commands"), 2)
    P.check_commands(decoded("commands", w=[None, None], tel=[None, None], late=[]), 2)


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
        P.decode(data, "out", RUN)


def test_decode_rejects_random_bytes():
    rng = random.Random(3)
    for size in list(range(0, 64)) + [1000, 65536]:
        with pytest.raises(P.ProtocolError):
            P.decode(rng.randbytes(size), "in", RUN)


HEADER_FAULTS = {
    "version 2": dict(v=2), "version 0": dict(v=0), "version '1'": dict(v="1"),
    "version 1.0": dict(v=1.0), "version true": dict(v=True), "version null": dict(v=None),
    "wrong type": dict(t="in"), "type null": dict(t=None),
    "other run": dict(run="other-run"), "run prefix": dict(run=RUN[:-1]), "run null": dict(run=None),
    "run int": dict(run=5),
    "tick -1": dict(tick=-1), "tick '3'": dict(tick="3"), "tick 3.0": dict(tick=3.0),
    "tick 3.5": dict(tick=3.5), "tick true": dict(tick=True), "tick null": dict(tick=None),
    "tick list": dict(tick=[3]),
}


@pytest.mark.parametrize("fault", sorted(HEADER_FAULTS))
def test_decode_rejects_bad_headers(fault):
    with pytest.raises(P.ProtocolError):
        P.decode(raw(body("out", **HEADER_FAULTS[fault])), "out", RUN)


@pytest.mark.parametrize("field", ["v", "t", "run", "tick"])
def test_decode_rejects_missing_headers(field):
    msg = body("out")
    del msg[field]
    with pytest.raises(P.ProtocolError):
        P.decode(raw(msg), "out", RUN)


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
    # the inbox
    dict(m=[[4, 0.5, 0.1]]), dict(m=[[4, 0.5, 0.1, {}, 9]]), dict(m=[4]), dict(m=[None]),
    dict(m=["x"]), dict(m=[{"s": 4}]), dict(m=[["4", 0.5, 0.1, {}]]), dict(m=[[4.0, 0.5, 0.1, {}]]),
    dict(m=[[True, 0.5, 0.1, {}]]), dict(m=[[4, "0.5", 0.1, {}]]), dict(m=[[4, 0.5, None, {}]]),
    dict(m=[[4, NAN, 0.1, {}]]), dict(m=[[4, 0.5, INF, {}]]), dict(m=[[4, 0.5, 0.1, None]]),
    dict(m=[[4, 0.5, 0.1, [1]]]), dict(m=[[4, 0.5, 0.1, "o"]]),
    dict(m=[[4, 0.5, 0.1, {}], [5, 0.5, 0.1]]),            # one bad item spoils the inbox
], ids=repr)
def test_check_in_rejects(over):
    # NaN / Infinity are not JSON: refused by decode already, the rest by the check
    with pytest.raises(P.ProtocolError):
        P.check_in(decoded("in", **over))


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
    # the broadcast
    dict(b=[1, 2]), dict(b="hello"), dict(b=5), dict(b=True),
], ids=repr)
def test_check_out_rejects(over):
    # NaN / Infinity are not JSON: refused by decode already, the rest by the check
    with pytest.raises(P.ProtocolError):
        P.check_out(decoded("out", **over), 3)


@pytest.mark.parametrize("over", [
    dict(poses=[0.5] * 5), dict(poses=[0.5] * 7), dict(poses=[]), dict(poses=["0.5"] * 6),
    dict(poses=[True] * 6), dict(poses=[NAN] * 6), dict(poses=[0.5] * 5 + [INF]),
    dict(poses=[[0.5, 0.5, 0.5]] * 2), dict(g=[[0.0] * 4]), dict(g=[[0.0] * 4] * 3),
    dict(g=[[0.0] * 3] * 2), dict(g=[[NAN] * 4] * 2), dict(g=[None, None]),
    dict(p=[[2, [0.5] * 24]]), dict(p=[[0, [0.5] * 23]]), dict(p=[[0, []]]), dict(p=[[0]]),
    dict(p=[["0", [0.5] * 24]]), dict(p=[[0, [INF] * 24]]), dict(p=[0]),
    dict(down=["0"]), dict(down=[1.0]), dict(down=[2]), dict(down=[-1]), dict(down=[True]),
    dict(down=[[0]]),
], ids=repr)
def test_check_frame_rejects(over):
    # NaN / Infinity are not JSON: refused by decode already, the rest by the check
    with pytest.raises(P.ProtocolError):
        P.check_frame(decoded("frame", **over), 2)


@pytest.mark.parametrize("over", [
    dict(w=[[0.1, 0.2]]), dict(tel=[None]), dict(w=[[0.1, 0.2], [0.1, 0.2]]),
    dict(w=[None, None]), dict(w=[[0.1], None]), dict(w=[[NAN, 0.1], None]),
    dict(w=[["0.1", 0.1], None]), dict(tel=[[0, 1, 1, "x", None], None]),
    dict(tel=[[5, 1, 1, 0.5, None], None]), dict(late=["1"]), dict(late=[2]),
], ids=repr)
def test_check_commands_rejects(over):
    # NaN / Infinity are not JSON: refused by decode already, the rest by the check
    with pytest.raises(P.ProtocolError):
        P.check_commands(decoded("commands", **over), 2)


@pytest.mark.parametrize("over", [
    dict(poses=[0.5] * 5), dict(poses=["0.5"] * 6), dict(poses=[NAN] * 6),
    dict(tel=[[0, 1, 0, None, None]]), dict(tel=[[0, 1, 0, None, None]] * 3),
    dict(tel=[[0, 1, 0, None]] * 2), dict(tel=[None, [0, 1, 0, None, None]]),
    dict(tel=[[0, 1, 0, "x", None]] * 2), dict(tel=[[5, 1, 0, None, None]] * 2),
    dict(late=["1"]), dict(late=[2]), dict(late=[None]),
], ids=repr)
def test_check_state_rejects(over):
    # NaN / Infinity are not JSON: refused by decode already, the rest by the check
    with pytest.raises(P.ProtocolError):
        P.check_state(decoded("state", **over), 2)


def test_check_state_accepts_valid_messages():
    P.check_state(decoded("state"), 2)
    P.check_state(decoded("state", late=[0, 1], tel=[[1, 4, 0, None, None],
                                                     [0, 3, 7, 0.25, 1]]), 2)
