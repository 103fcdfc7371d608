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

    @property
    def black_fraction(self) -> float:
        return float(self.black.mean())

    def is_white(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ix = np.clip((x / self.tile).astype(np.int64), 0, self.cells - 1)
        iy = np.clip((y / self.tile).astype(np.int64), 0, self.cells - 1)
        return ~self.black[ix, iy]

    def image(self) -> np.ndarray:
        """uint8 image, row 0 at the top (max y), for viewers."""
        return np.where(self.black.T[::-1], 0, 255).astype(np.uint8)
