"""Remodelling: move the nodes with a displacement field, then radii for the required flows."""
from __future__ import annotations

from typing import Callable

import numpy as np

from .forest import Forest
from .hydraulics import forest_hydraulics


def remodel_forest(forest: Forest, displacement: Callable[[np.ndarray], np.ndarray], eta: float) -> Forest:
    """Nodes moved by u(x) (mm -> mm, shape (n, 3)); flows from the active terminals, radii and
    pressures recomputed with Murray's law and the tree's pressure drop (docs/design.md, "Final hydraulics").
    Orphans move but keep radius, no flow and inactive."""
    x = forest.position + np.asarray(displacement(forest.position), float)
    flow, radius, pressure = forest_hydraulics(x, forest.parent, forest.tree, forest.trees, eta,
                                               active=forest.active)
    orphan = ~forest.active
    radius[orphan] = forest.radius[orphan]
    pressure[orphan] = np.nan
    flow[orphan & (forest.parent >= 0)] = 0.0
    return forest.replace(position=x, flow=flow, radius=radius, pressure=pressure)
