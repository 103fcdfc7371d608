"""Floor of black and white tiles with an exact black fraction."""
from __future__ import annotations

import numpy as np


class Floor:
    """``black`` is True where a tile is black. The number of black tiles is the
    rounded fraction of all tiles, placed by a seeded shuffle."""

    def __init__(self, size: float, tile: float, black_fraction: float, rng: np.random.Generator):
        if not 0.0 <= black_fraction <= 1.0:
            raise ValueError(f"black fraction must be in [0, 1], got {black_fraction}")
        self.size, self.tile = size, tile
        self.cells = int(round(size / tile))
        total = self.cells * self.cells
        n_black = int(round(black_fraction * total))
        flat = np.zeros(total, dtype=bool)
        flat[:n_black] = True
        rng.shuffle(flat)
        self.black = flat.reshape(self.cells, self.cells)   # [ix, iy]
        # 1.0 white / 0.0 black, flat [ix * cells + iy]: the ground sensors read
        # it every tick, and one flat take is cheaper than a 2-D fancy index
        # followed by ``~`` and a float conversion.
        self._white_flat = (~flat).astype(np.float64)
        self._white_bits = (~flat).astype(np.intp)

    @classmethod
    def of_plan(cls, plan) -> "Floor":
        """The floor of a run (``subcdm.core.run_plan.FloorPlan``: the one
        place its seed is derived)."""
        return cls(plan.size, plan.tile, plan.black, np.random.default_rng(plan.seed))

    @property
    def black_fraction(self) -> float:
        return float(self.black.mean())

    def _cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat tile index of points with (x, y) in the last axis (clamped to
        the floor, as points on or beyond the walls read the border tiles)."""
        t = (xy / self.tile).astype(np.int64)
        np.maximum(t, 0, out=t)
        np.minimum(t, self.cells - 1, out=t)
        return t[..., 0] * self.cells + t[..., 1]

    def is_white(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return ~self.black.ravel()[self._cell_index(np.stack((x, y), axis=-1))]

    def white_values(self, xy: np.ndarray) -> np.ndarray:
        """1.0 where the tile under a point (x, y in the last axis) is white,
        0.0 where black: a new float64 array of the points' leading shape."""
        return self._white_flat[self._cell_index(xy)]

    def white_bits(self, xy: np.ndarray) -> np.ndarray:
        """``white_values`` as integers: 1 white, 0 black."""
        return self._white_bits[self._cell_index(xy)]

    def image(self) -> np.ndarray:
        """uint8 image, row 0 at the top (max y), for viewers."""
        return np.where(self.black.T[::-1], 0, 255).astype(np.uint8)
