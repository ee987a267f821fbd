"""Remodelling: move the nodes with a displacement field, then radii for the required flows."""
from __future__ import annotations

from typing import Callable

import numpy as np

from .forest import Forest
from .hydraulics import forest_hydraulics


def remodel_forest(forest: Forest, displacement: Callable[[np.ndarray], np.ndarray], eta: float) -> Forest:
    """Nodes moved by u(x) (mm -> mm, shape (n, 3)); flows from the active terminals, radii and
    pressures recomputed with Murray's law and the tree's pressure drop (docs/design.md, "Final hydraulics").
    Orphans move but keep radius, no flow and inactive; sealed ends (leaves without flow) stay without
    flow, and vessels without flow keep their radius."""
    x = forest.position + np.asarray(displacement(forest.position), float)
    seg = forest.parent >= 0
    feeding = seg & (forest.n_children() == 0) & forest.active & (np.nan_to_num(forest.flow) > 0)
    flow, radius, pressure = forest_hydraulics(x, forest.parent, forest.tree, forest.trees, eta,
                                               active=forest.active, terminals=feeding)
    orphan = ~forest.active
    still = orphan | (seg & (np.nan_to_num(flow) == 0))
    radius[still] = forest.radius[still]
    pressure[orphan] = np.nan
    flow[orphan & seg] = 0.0
    return forest.replace(position=x, flow=flow, radius=radius, pressure=pressure)
