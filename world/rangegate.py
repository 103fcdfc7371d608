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

import numpy as np

from world.params import CommParams
from world.spatial import pairs_within

_TWO_PI = 2.0 * math.pi


def route(send_tick: int, ids, poses: np.ndarray, outboxes: dict, comm: CommParams,
          rng: np.random.Generator, muted=frozenset()) -> dict:
    """``ids[k]`` is the robot whose pose is ``poses[k]`` = (x, y, theta) at the
    tick of sending; ``outboxes`` maps sender id to payload (absent or None:
    silent). Returns receiver id -> list of Received, sorted by sender id, for
    every robot in ``ids`` that is not muted."""
    if muted:
        inboxes = {rid: [] for rid in ids if rid not in muted}
    else:
        inboxes = {rid: [] for rid in ids}
    if comm.period > 1 and send_tick % comm.period:
        return inboxes
    n = len(ids)
    get = outboxes.get
    sending = np.fromiter((get(rid) is not None and rid not in muted for rid in ids), bool, n)
    if not sending.any():
        return inboxes
    a, b, d = pairs_within(poses[:, :2], comm.range)
    # directed deliveries: a -> b and b -> a
    src = np.concatenate((a, b))
    dst = np.concatenate((b, a))
    dist = np.concatenate((d, d))
    ok = sending[src]
    if muted:
        ok &= np.fromiter((rid not in muted for rid in ids), bool, n)[dst]
    src, dst, dist = src[ok], dst[ok], dist[ok]
    if len(src) == 0:
        return inboxes
    id_arr = np.asarray(ids)
    src_id, dst_id = id_arr[src], id_arr[dst]
    if comm.drop > 0.0:
        # one draw per delivery, in (sender, receiver) order
        order = np.lexsort((dst_id, src_id))
        keep = order[rng.random(len(order)) >= comm.drop]
        src, dst, dist, src_id, dst_id = src[keep], dst[keep], dist[keep], src_id[keep], dst_id[keep]
        if len(src) == 0:
            return inboxes
    # Grouped by receiver, each group sorted by sender: every inbox is then
    # one slice of a single list of tuples built by zip, far cheaper than
    # appending delivery by delivery.
    order = np.lexsort((src_id, dst_id))
    src, dst, dist, src_id, dst_id = src[order], dst[order], dist[order], src_id[order], dst_id[order]
    dx = poses[src, 0] - poses[dst, 0]
    dy = poses[src, 1] - poses[dst, 1]
    bearing = np.arctan2(dy, dx) - poses[dst, 2]
    bearing = (bearing + math.pi) % _TWO_PI - math.pi
    senders = src_id.tolist()
    # plain tuples shaped like Received: building NamedTuples is the hot spot
    items = list(zip(senders, dist.tolist(), bearing.tolist(), map(outboxes.__getitem__, senders)))
    cuts = (np.flatnonzero(dst_id[1:] != dst_id[:-1]) + 1).tolist()
    receivers = dst_id[[0] + cuts].tolist()
    for r, lo, hi in zip(receivers, [0] + cuts, cuts + [len(items)]):
        inboxes[r] = items[lo:hi]
    return inboxes
