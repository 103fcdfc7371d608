"""Coverage of the arena by decision-making robots: an engine observer.

``CoverageAccumulator(cfg)`` is called as an observer of either engine
(``observers=[acc]``, signature ``(tick, poses, telemetry, monitor)``). Once per
``sample_every_s`` of simulated time, over the first ``window_s`` seconds of the
run (or until the run ends, if that is sooner), it counts the robots in S_DM
(roles decision-making and leader) in each cell of a ``cells`` x ``cells`` grid
over the arena (40 x 40 on the 8 m arena: one cell per 20 cm floor tile).
``counts[row][col]``: row = y cell, col = x cell, (0, 0) the corner at the
origin; a count is DM-robot samples, i.e. DM robot-seconds with 1 s samples.

``result()`` is a compact JSON-able dict stored in the run's result under
``coverage``, with Moran's I of the counts (rook contiguity, row-standardised).
"""
from __future__ import annotations

import numpy as np

from subcdm.core.params import DM_ROLES
from subcdm.orchestrator.observing.moran import moran_i

MORAN_WEIGHTS = "rook contiguity (4 edge neighbours, no wrap-around), row-standardised"


class CoverageAccumulator:
    def __init__(self, cfg, cells: int = 40, window_s: float = 500.0,
                 sample_every_s: float = 1.0):
        if cells < 2:
            raise ValueError(f"coverage cells must be >= 2, got {cells}")
        self.cells = int(cells)
        self.size = float(cfg.arena.size)
        self.tick_rate = cfg.tick_rate
        self.window_s = float(window_s)
        self.until_tick = int(round(window_s * cfg.tick_rate))
        self.every = max(1, int(round(sample_every_s * cfg.tick_rate)))
        self.counts = np.zeros((self.cells, self.cells), dtype=np.int64)
        self.samples = 0
        self._dm = frozenset(DM_ROLES)

    def __call__(self, tick, poses, telemetry, monitor=None):
        if tick >= self.until_tick or tick % self.every:
            return
        self.samples += 1
        dm = [i for i, t in enumerate(telemetry) if t[1] in self._dm]
        if not dm:
            return
        xy = np.asarray(poses, dtype=np.float64)[dm, :2]
        idx = np.clip((xy * (self.cells / self.size)).astype(np.int64), 0, self.cells - 1)
        np.add.at(self.counts, (idx[:, 1], idx[:, 0]), 1)

    def result(self) -> dict:
        return {
            "cells": self.cells,
            "cell_m": round(self.size / self.cells, 6),
            "window_s": self.window_s,
            "sample_every_s": self.every / self.tick_rate,
            "samples": self.samples,
            "sampled_s": self.samples * self.every / self.tick_rate,
            "counts": self.counts.tolist(),
            "moran_i": _finite(moran_i(self.counts, "rook", "r")),
            "moran_weights": MORAN_WEIGHTS,
        }


def _finite(x: float):
    return None if x != x else round(x, 6)
