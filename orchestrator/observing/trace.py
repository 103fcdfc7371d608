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
        self.path = path
        self.fh = open(path, "w") if path else None
        self.ticks = 0
        self._no_alpha = b""
        self.error = None          # one line, if the file could not be written whole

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
            try:
                self.fh.write(json.dumps({
                    "tick": tick, "x": poses[:, 0].tolist(), "y": poses[:, 1].tolist(),
                    "theta": poses[:, 2].tolist(), "opinion": [int(v) for v in ops],
                    "role": [int(v) for v in roles], "s": [int(v) for v in ss],
                    "alpha": list(alphas)}) + "\n")
            except OSError as exc:
                self._give_up(exc)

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

    def _give_up(self, exc: OSError) -> None:
        """The file cannot take more (a full disk): the run goes on (the hash
        is of the data, not the file); the file is cut at its last whole line."""
        fh, self.fh = self.fh, None
        try:
            fh.close()
        except OSError:
            pass
        try:
            _cut_to_last_line(self.path)
            with open(self.path, "rb") as f:
                whole = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b""))
            held = f"holds ticks 0-{whole - 1} only" if whole else "holds no tick"
        except OSError:
            held = "is cut short"
        self.error = f"the trace file {self.path} {held} ({exc.strerror})"

    def close(self):
        if self.fh:
            try:
                self.fh.close()
            except OSError as exc:       # the last buffer did not fit (closed anyway)
                self._give_up(exc)
            self.fh = None


def _cut_to_last_line(path: str) -> None:
    with open(path, "r+b") as fh:
        end = fh.seek(0, 2)
        pos = end
        while pos > 0:
            start = max(0, pos - 65536)
            fh.seek(start)
            chunk = fh.read(pos - start)
            i = chunk.rfind(b"\n")
            if i >= 0:
                fh.truncate(start + i + 1)
                return
            pos = start
        fh.truncate(0)
