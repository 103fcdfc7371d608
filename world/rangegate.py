"""The 1 m range-and-bearing medium as a pure function.

Every broadcast sent at tick ``send_tick`` reaches each robot within
``comm.range`` (inclusive) of the sender, never the sender itself, with range
and bearing in the receiver's frame. Deliveries are lost with probability
``comm.drop`` (one draw per delivery, in (sender, receiver) order); only
broadcasts sent at ticks ``send_tick % comm.period == 0`` go out; muted robots
neither send nor receive.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from subcdm.core.params import CommParams
from subcdm.world import fast
from subcdm.world.spatial import pairs_within

_TWO_PI = 2.0 * math.pi


@lru_cache(maxsize=8)
def _indices(n: int) -> list:
    """[0, 1, ..., n - 1], to recognise ids that are plain indices."""
    return list(range(n))


def _order_by(first: np.ndarray, second: np.ndarray, lo: int, span: int) -> np.ndarray:
    """Indices that sort by (first, second), both ids in [lo, lo + span). One
    argsort of first * span + second: np.lexsort is several times slower."""
    if span * span >= 1 << 62:      # absurdly spread ids would overflow the key
        return np.lexsort((second, first))
    if lo:
        first, second = first - lo, second - lo
    return (first * span + second).argsort()


def route(send_tick: int, ids, poses: np.ndarray, outboxes: dict, comm: CommParams,
          rng: np.random.Generator, muted=frozenset(), pairs=None,
          pairs_range: float = 0.0, by_index=None) -> dict:
    """``ids[k]`` is the robot whose pose is ``poses[k]`` = (x, y, theta) at the
    tick of sending; ``outboxes`` maps sender id to payload (absent or None:
    silent). Returns receiver id -> list of Received, sorted by sender id, for
    every robot in ``ids`` that is not muted.

    Optionally with the neighbour pairs of ``poses`` already known: ``pairs``
    = (a, b, d) as ``pairs_within(poses[:, :2], pairs_range)`` gives them (in
    any order), with pairs_range >= comm.range (the in-process engine reuses
    the World's, computed for the proximity sensors); the result is the same
    without: deliveries are put in order here. ``by_index``: whether ``ids``
    is 0..n-1, if the caller knows (else it is checked)."""
    nat = fast.native()
    if nat is not None and not (comm.period > 1 and send_tick % comm.period):
        # all of the below in C (world/csrc/sense.c); NotImplemented: ids or
        # arrays of a kind only the numpy code takes
        inboxes = nat.route(ids, by_index, poses, outboxes, muted, comm.range, comm.drop, rng,
                            pairs, pairs_range)
        if inboxes is not NotImplemented:
            return inboxes
    if muted:
        inboxes = {rid: [] for rid in ids if rid not in muted}
    else:
        inboxes = {rid: [] for rid in ids}
    if comm.period > 1 and send_tick % comm.period:
        return inboxes
    n = len(ids)
    if None in outboxes.values():
        get = outboxes.get
        sending = np.fromiter((get(rid) is not None for rid in ids), bool, n)
    else:   # the engine's outboxes hold only real broadcasts: a C-level map suffices
        sending = np.fromiter(map(outboxes.__contains__, ids), bool, n)
    listening = np.fromiter((rid not in muted for rid in ids), bool, n) if muted else None
    if muted:
        sending &= listening
    if not np.logical_or.reduce(sending):
        return inboxes
    if pairs is None:
        a, b, d = pairs_within(poses[:, :2], comm.range)
    elif pairs_range > comm.range:
        a, b, d = pairs
        keep = (d <= comm.range).nonzero()[0]
        a, b, d = a[keep], b[keep], d[keep]
    elif pairs_range == comm.range:
        a, b, d = pairs
    else:
        raise ValueError(f"pairs within {pairs_range} m cannot serve a {comm.range} m radio")
    # directed deliveries: a -> b and b -> a
    src = np.concatenate((a, b))
    dst = np.concatenate((b, a))
    dist = np.concatenate((d, d))
    if muted or not np.logical_and.reduce(sending):
        ok = sending[src]
        if muted:
            ok &= listening[dst]
        ok = ok.nonzero()[0]
        src, dst, dist = src[ok], dst[ok], dist[ok]
    if len(src) == 0:
        return inboxes
    # Ids are usually the indices themselves (0..n-1): then the id lookups are
    # skipped. Otherwise sort keys and senders come from the ids.
    if by_index is None:
        by_index = list(ids) == _indices(n)
    if by_index:
        src_id, dst_id, lo, span = src, dst, 0, n
    else:
        id_arr = np.asarray(ids)
        src_id, dst_id = id_arr[src], id_arr[dst]
        lo, span = min(ids), max(ids) - min(ids) + 1
    if comm.drop > 0.0:
        # one draw per delivery, in (sender, receiver) order
        order = _order_by(src_id, dst_id, lo, span)
        keep = order[rng.random(len(order)) >= comm.drop]
        if len(keep) == 0:
            return inboxes
        src, dst, dist, src_id, dst_id = src[keep], dst[keep], dist[keep], src_id[keep], dst_id[keep]
    # Grouped by receiver, each group sorted by sender: every inbox is then
    # one slice of a single list of tuples built by zip, far cheaper than
    # appending delivery by delivery.
    order = _order_by(dst_id, src_id, lo, span)
    src, dst, dist = src[order], dst[order], dist[order]
    src_id, dst_id = (src, dst) if by_index else (src_id[order], dst_id[order])
    x, y = poses[:, 0], poses[:, 1]
    bearing = np.arctan2(y[src] - y[dst], x[src] - x[dst]) - poses[:, 2][dst]
    bearing = (bearing + math.pi) % _TWO_PI - math.pi
    senders = src_id.tolist()
    # plain tuples shaped like Received: building NamedTuples is the hot spot
    items = list(zip(senders, dist.tolist(), bearing.tolist(), map(outboxes.__getitem__, senders)))
    cuts = ((dst_id[1:] != dst_id[:-1]).nonzero()[0] + 1).tolist()
    starts = [0] + cuts
    receivers = dst_id[starts].tolist()
    for r, first, last in zip(receivers, starts, cuts + [len(items)]):
        inboxes[r] = items[first:last]
    return inboxes


class RangeGate:
    """The radio medium between ticks: what was sent at tick t is delivered at
    t + 1. Both engines drive one of these with the same calls in the same
    order (the in-process engine directly, the range-gate process behind
    Zenoh), so the radio's random stream is drawn identically.

    ``send(t, ...)`` takes tick t's broadcasts, the poses they were sent from
    and the robots that could neither send nor listen at t (muted: down or
    absent); ``deliver(t + 1)`` routes them. Deliveries never skip a tick: a
    ``deliver`` for any other tick gets nothing.
    """

    def __init__(self, ids, comm: CommParams, rng: np.random.Generator):
        self.ids, self.comm, self.rng = list(ids), comm, rng
        self._by_index = self.ids == _indices(len(self.ids))
        self._sent = None

    @classmethod
    def of_plan(cls, plan) -> "RangeGate":
        """The run's range gate (core/run_plan.py), with its random stream: the
        same in both engines."""
        return cls(range(plan.robots), plan.cfg.comm, np.random.default_rng(plan.radio_seed))

    def send(self, tick: int, poses: np.ndarray, outboxes: dict, muted=frozenset(),
             pairs=None, pairs_range: float = 0.0) -> None:
        """``pairs``/``pairs_range``: the neighbour pairs of ``poses`` if known
        (as ``route`` takes them); the result is the same without."""
        self._sent = (tick, poses, outboxes, muted, pairs, pairs_range)

    def deliver(self, tick: int) -> dict:
        """Receiver id -> inbox (list of Received-shaped tuples) for ``tick``."""
        sent, self._sent = self._sent, None
        if sent is None or sent[0] != tick - 1:
            return {}
        t, poses, outboxes, muted, pairs, pairs_range = sent
        return route(t, self.ids, poses, outboxes, self.comm, self.rng, muted,
                     pairs, pairs_range, self._by_index)
