"""Z-order numbering of points (trees/morton.py) against a bit-by-bit interleaving."""
import numpy as np

from liverstudy.trees.morton import BITS, morton_codes, morton_order


def _interleaved(q: np.ndarray) -> int:
    """Bit b of axis a at position 3 b + a, one bit at a time."""
    return sum(((int(q[a]) >> b) & 1) << (3 * b + a) for b in range(BITS) for a in range(3))


def test_codes_interleave_the_bits_of_the_grid_coordinates():
    rng = np.random.default_rng(2)
    p = rng.uniform([-3.0, 10.0, 0.5], [41.0, 17.0, 2.0], (500, 3))
    lo, span = p.min(axis=0), np.max(p.max(axis=0) - p.min(axis=0))
    q = np.minimum(np.floor((p - lo) / span * 2 ** BITS), 2 ** BITS - 1).astype(np.int64)
    assert [int(c) for c in morton_codes(p)] == [_interleaved(r) for r in q]


def test_order_sorts_by_code_and_keeps_near_points_near():
    rng = np.random.default_rng(5)
    p = rng.uniform(0.0, 1.0, (20000, 3))
    order = morton_order(p)
    assert np.array_equal(np.sort(order), np.arange(len(p)))
    assert np.all(np.diff(morton_codes(p)[order].astype(np.float64)) >= 0)
    step = np.linalg.norm(np.diff(p[order], axis=0), axis=1)
    assert np.median(step) < 0.1 * np.median(np.linalg.norm(np.diff(p, axis=0), axis=1))
