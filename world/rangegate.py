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
    inboxes = {rid: [] for rid in ids if rid not in muted}
    if comm.period > 1 and send_tick % comm.period:
        return inboxes
    sending = np.fromiter(
        (outboxes.get(rid) is not None and rid not in muted for rid in ids), bool, len(ids))
    if not sending.any():
        return inboxes
    listening = np.fromiter((rid not in muted for rid in ids), bool, len(ids))
    a, b, d = pairs_within(poses[:, :2], comm.range)
    # directed deliveries: a -> b and b -> a
    src = np.concatenate((a, b))
    dst = np.concatenate((b, a))
    dist = np.concatenate((d, d))
    ok = sending[src] & listening[dst]
    src, dst, dist = src[ok], dst[ok], dist[ok]
    if len(src) == 0:
        return inboxes
    id_arr = np.asarray(ids)
    order = np.lexsort((id_arr[dst], id_arr[src]))
    src, dst, dist = src[order], dst[order], dist[order]
    if comm.drop > 0.0:
        keep = rng.random(len(src)) >= comm.drop
        src, dst, dist = src[keep], dst[keep], dist[keep]
    dx = poses[src, 0] - poses[dst, 0]
    dy = poses[src, 1] - poses[dst, 1]
    bearing = np.arctan2(dy, dx) - poses[dst, 2]
    bearing = (bearing + math.pi) % _TWO_PI - math.pi
    senders = id_arr[src].tolist()
    # plain tuples shaped like Received: building NamedTuples is the hot spot
    for item, r in zip(zip(senders, dist.tolist(), bearing.tolist(),
                           [outboxes[s] for s in senders]), id_arr[dst].tolist()):
        inboxes[r].append(item)
    return inboxes
