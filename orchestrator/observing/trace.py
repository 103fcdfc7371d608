"""Per-tick trace: a SHA-256 over every tick's state, and an optional JSONL file.

Both engines feed the same ``TraceLog`` with the poses at the start of
the tick and each robot's telemetry of that tick, so equal hashes mean equal
runs, tick by tick.
"""
from __future__ import annotations

import hashlib
import json
import struct
from array import array

import numpy as np


class TraceLog:
    """The trace of one run: its SHA-256 and, with a path, its JSONL file."""

    def __init__(self, path=None):
        self.sha = hashlib.sha256()
        self.fh = open(path, "w") if path else None
        self.ticks = 0
        self._no_alpha = b""

    def record(self, tick: int, poses: np.ndarray, telemetry: list, columns=None) -> None:
        """``columns``: ``tuple(zip(*telemetry))`` if the caller has it."""
        # The hashed bytes, per tick: tick int64 little-endian, poses float64,
        # opinion int8, role int8, s int16, alpha float64 (-1 for none), all in
        # native order. They are built from one C-level transposition of the
        # telemetry with bytes()/array(), which give the same bytes as numpy
        # arrays of those dtypes at a fraction of numpy's per-element
        # conversion cost (this runs every tick).
        n = len(telemetry)
        if columns is None:
            columns = zip(*telemetry) if n else ((),) * 5
        ops, roles, ss, alphas, _ = columns
        try:
            # opinions and roles are small non-negative ints: bytes() == int8
            tel = (bytes(ops), bytes(roles), array("h", ss).tobytes(), self._alpha_bytes(alphas))
        except (TypeError, ValueError, OverflowError):   # unusual values: numpy converts them
            alpha = [-1.0 if a is None else a for a in alphas]
            tel = (np.array(ops, dtype=np.int8).tobytes(), np.array(roles, dtype=np.int8).tobytes(),
                   np.array(ss, dtype=np.int16).tobytes(), np.array(alpha, dtype=np.float64).tobytes())
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        self.sha.update(b"".join((struct.pack("<q", tick), poses.tobytes()) + tel))
        self.ticks += 1
        if self.fh:
            self.fh.write(json.dumps({
                "tick": tick, "x": poses[:, 0].tolist(), "y": poses[:, 1].tolist(),
                "theta": poses[:, 2].tolist(), "opinion": [int(v) for v in ops],
                "role": [int(v) for v in roles], "s": [int(v) for v in ss],
                "alpha": list(alphas)}) + "\n")

    def _alpha_bytes(self, alphas) -> bytes:
        """The alpha column as float64 bytes, -1.0 for None: all None (every
        strategy but the distributed one) is the same bytes every tick."""
        n = len(alphas)
        if n and alphas[0] is None and alphas.count(None) == n:
            cached = self._no_alpha
            if len(cached) != 8 * n:
                cached = self._no_alpha = array("d", [-1.0]).tobytes() * n
            return cached
        try:
            return array("d", alphas).tobytes()
        except TypeError:                 # some None
            return array("d", [-1.0 if a is None else a for a in alphas]).tobytes()

    def hexdigest(self) -> str:
        return self.sha.hexdigest()

    def close(self):
        if self.fh:
            self.fh.close()
            self.fh = None
