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
        opinion = np.fromiter((t.opinion for t in telemetry), np.int8, len(telemetry))
        role = np.fromiter((t.role for t in telemetry), np.int8, len(telemetry))
        s = np.fromiter((t.s for t in telemetry), np.int16, len(telemetry))
        alpha = np.fromiter((-1.0 if t.alpha is None else t.alpha for t in telemetry),
                            np.float64, len(telemetry))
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
                "alpha": [t.alpha for t in telemetry]}) + "\n")

    def hexdigest(self) -> str:
        return self.sha.hexdigest()

    def close(self):
        if self.fh:
            self.fh.close()
            self.fh = None
