"""Standard normal draws addressed by sample index, so the output does not depend on chunking:
rows of internal block b come from a generator seeded by (scene seed, stream, b)."""
from __future__ import annotations

import numpy as np

BLOCK_ROWS = 4096

STREAM_DISC_NOISE = 1
STREAM_FIXED_NOISE = 2
STREAM_DISC_WALK = 3
STREAM_FIXED_WALK = 4
STREAM_JITTER = 5


class IndexedNormals:
    """(n, 3) standard normals for sample indices first..first+n-1 of one stream."""

    def __init__(self, seed: int, stream: int):
        self._seed, self._stream = seed, stream
        self._cache: dict[int, np.ndarray] = {}

    def _block(self, b: int) -> np.ndarray:
        blk = self._cache.get(b)
        if blk is None:
            rng = np.random.default_rng([self._seed, self._stream, b])
            blk = rng.standard_normal((BLOCK_ROWS, 3))
            if len(self._cache) >= 2:
                self._cache.pop(min(self._cache))
            self._cache[b] = blk
        return blk

    def take(self, first: int, n: int) -> np.ndarray:
        out = np.empty((n, 3))
        pos, i = 0, first
        while pos < n:
            b, off = divmod(i, BLOCK_ROWS)
            k = min(BLOCK_ROWS - off, n - pos)
            out[pos:pos + k] = self._block(b)[off:off + k]
            pos += k
            i += k
        return out
