"""Morton (Z-order) numbering of points: points near in space get near indices, so that kernels which
walk from a node to its spatial neighbours and their parents read memory that is already in cache."""
from __future__ import annotations

import numpy as np

BITS = 21           # per axis: 3 x 21 bits in one uint64


def _spread(q: np.ndarray) -> np.ndarray:
    """The 21 low bits of q at every third bit position."""
    v = q.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def morton_codes(points: np.ndarray) -> np.ndarray:
    """(n,) uint64 Z-order codes of (n, 3) points on a cubic 2^21 grid over their bounding box."""
    points = np.asarray(points, float)
    lo = points.min(axis=0)
    span = max(float(np.max(points.max(axis=0) - lo)), 1e-300)
    q = np.minimum((points - lo) / span * (1 << BITS), (1 << BITS) - 1).astype(np.int64)
    return _spread(q[:, 0]) | (_spread(q[:, 1]) << np.uint64(1)) | (_spread(q[:, 2]) << np.uint64(2))


def morton_order(points: np.ndarray) -> np.ndarray:
    """Indices that sort ``points`` along the Z-order curve (ties in input order)."""
    return np.argsort(morton_codes(points), kind="stable")
