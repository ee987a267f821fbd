"""The paper's histogram recipe: cell-volume weighted, boundary cells left out, relative frequency."""
from __future__ import annotations

import numpy as np


def relative_frequency(values: np.ndarray, cell_volume: np.ndarray, on_boundary: np.ndarray,
                       bins: int, vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres, frequency) over [0, vmax]; values outside are put in the end bins; sums to 1."""
    keep = ~np.asarray(on_boundary, bool)
    v = np.clip(np.asarray(values, float)[keep], 0.0, vmax)
    w = np.asarray(cell_volume, float)[keep]
    hist, edges = np.histogram(v, bins=bins, range=(0.0, vmax), weights=w)
    return 0.5 * (edges[1:] + edges[:-1]), hist / w.sum()


def weighted_stats(values: np.ndarray, weights: np.ndarray) -> tuple[float, float, float, float]:
    """(min, weighted mean, max, weighted std)."""
    values = np.asarray(values, float)
    mean = float(np.average(values, weights=weights))
    std = float(np.sqrt(np.average((values - mean) ** 2, weights=weights)))
    return float(values.min()), mean, float(values.max()), std


def interior_stats(values: np.ndarray, cell_volume: np.ndarray, on_boundary: np.ndarray) -> dict:
    """max, volume-weighted mean and std over the interior cells."""
    keep = ~np.asarray(on_boundary, bool)
    _, mean, vmax, std = weighted_stats(np.asarray(values, float)[keep], np.asarray(cell_volume, float)[keep])
    return {"max": vmax, "mean": mean, "std": std}
