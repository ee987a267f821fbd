"""The simplex mesh of a perfusion domain as plain arrays."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CELL_TYPES = {2: "triangle", 3: "tetra"}


@dataclass(frozen=True)
class Mesh:
    """A linear simplex mesh.

    points: (n, gdim) node coordinates [mm]; gdim = 2 for the disk, 3 otherwise.
    cells: (m, gdim + 1) node indices; this order is *the* cell index of every
    per-cell array in the project (docs/design.md, "File contracts").
    facets: (k, gdim) node indices of the boundary facets.
    """

    points: np.ndarray
    cells: np.ndarray
    facets: np.ndarray

    @property
    def dim(self) -> int:
        return self.points.shape[1]

    @property
    def cell_type(self) -> str:
        return CELL_TYPES[self.dim]

    def cell_volumes(self) -> np.ndarray:
        """Area (2D) or volume (3D) of every cell [mm^2 or mm^3]."""
        x = self.points[self.cells]
        edges = x[:, 1:] - x[:, :1]
        return np.abs(np.linalg.det(edges)) / math.factorial(self.dim)

    def centroids(self) -> np.ndarray:
        return self.points[self.cells].mean(axis=1)

    def volume(self) -> float:
        return float(self.cell_volumes().sum())

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.points.min(axis=0), self.points.max(axis=0)

    def summary(self) -> dict:
        lo, hi = self.bounding_box()
        vols = self.cell_volumes()
        return {
            "dim": self.dim,
            "cell_type": self.cell_type,
            "n_cells": int(len(self.cells)),
            "n_nodes": int(len(self.points)),
            "n_boundary_facets": int(len(self.facets)),
            "measure": float(vols.sum()),
            "measure_units": "mm^2" if self.dim == 2 else "mm^3",
            "bbox_min": lo.tolist(),
            "bbox_max": hi.tolist(),
            "extent": (hi - lo).tolist(),
            "min_cell_measure": float(vols.min()),
            "max_cell_measure": float(vols.max()),
        }
