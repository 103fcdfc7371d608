"""Per-tick trace: a SHA-256 over every tick's state, and an optional JSONL file.

Both engines feed the same ``TraceRecorder`` with the poses at the start of
the tick and each robot's telemetry of that tick, so equal hashes mean equal
runs, tick by tick.
"""
from __future__ import annotations

import hashlib
import json
import struct

import numpy as np


class TraceRecorder:
    def __init__(self, path=None):
        self.sha = hashlib.sha256()
        self.fh = open(path, "w") if path else None
        self.ticks = 0

    def record(self, tick: int, poses: np.ndarray, telemetry: list) -> None:
        # One transposition of the telemetry tuples (zip in C) instead of a
        # generator pass per field; the hashed bytes are the same as ever:
        # tick int64, poses float64, opinion int8, role int8, s int16, alpha
        # float64 (-1 for none), all little-endian / native.
        n = len(telemetry)
        if n:
            cols = tuple(zip(*telemetry))
            ops, roles, ss, alphas = cols[0], cols[1], cols[2], cols[3]
        else:
            ops = roles = ss = alphas = ()
        opinion = np.array(ops, dtype=np.int8).reshape(n)
        role = np.array(roles, dtype=np.int8).reshape(n)
        s = np.array(ss, dtype=np.int16).reshape(n)
        alpha = np.array([-1.0 if a is None else a for a in alphas], dtype=np.float64).reshape(n)
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        h = self.sha
        h.update(struct.pack("<q", tick))
        h.update(poses.tobytes())
        h.update(opinion.tobytes())
        h.update(role.tobytes())
        h.update(s.tobytes())
        h.update(alpha.tobytes())
        self.ticks += 1
        if self.fh:
            self.fh.write(json.dumps({
                "tick": tick, "x": poses[:, 0].tolist(), "y": poses[:, 1].tolist(),
                "theta": poses[:, 2].tolist(), "opinion": opinion.tolist(),
                "role": role.tolist(), "s": s.tolist(),
                "alpha": list(alphas)}) + "\n")

    def hexdigest(self) -> str:
        return self.sha.hexdigest()

    def close(self):
        if self.fh:
            self.fh.close()
            self.fh = None
