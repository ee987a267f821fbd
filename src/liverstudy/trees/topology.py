"""Initial topology: a flow-weighted hierarchical split of the terminals.

The terminal set is halved recursively across its widest principal direction (equal
terminal flows, so equal halves carry equal flow; an odd group gives the extra terminal to
the upper half); every split is a branch node at the centroid of its terminals. The result
is a binary tree with N terminals, N - 1 branch nodes and the root: 2N - 1 segments, as in
the paper's trees.

In a non-convex organ the split uses ``split_coords``, coordinates in which distance follows
the organ (:mod:`liverstudy.trees.geodesic`), so that a group never spans a gap of the organ,
and a branch node whose centroid falls outside (``inside``) starts at the group's terminal
nearest to that centroid.
"""
from __future__ import annotations

import numpy as np


def hierarchical_tree(root: np.ndarray, terminals: np.ndarray, split_coords: np.ndarray | None = None,
                      inside=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, parent, fixed): node 0 the root, nodes 1..N the terminals, then branch nodes level by level.

    ``split_coords`` (N, k): where the groups are split (default: the terminals' positions);
    ``inside(points) -> bool array``: the domain test for the branch nodes' start positions.
    All groups of one level are split at once (segmented sums, batched eigh, one lexsort).
    """
    terminals = np.asarray(terminals, float)
    coords = terminals if split_coords is None else np.asarray(split_coords, float)
    n = len(terminals)
    if n < 1:
        raise ValueError("a tree needs at least one terminal")
    x = np.empty((2 * n, 3))
    parent = np.full(2 * n, -1, dtype=np.int64)
    x[0] = root
    x[1:n + 1] = terminals
    nearest = np.zeros(2 * n, dtype=np.int64)
    next_node = n + 1
    # the groups of a level: their terminals contiguous in ``members``, sizes and parent nodes
    members, size, par = np.arange(n), np.array([n]), np.array([0])
    while len(size):
        single = size == 1
        first = np.cumsum(size) - size
        parent[members[first[single]] + 1] = par[single]
        keep = np.repeat(~single, size)
        members, size, par = members[keep], size[~single], par[~single]
        if not len(size):
            break
        g = len(size)
        first = np.cumsum(size) - size
        group = np.repeat(np.arange(g), size)
        branch = next_node + np.arange(g)
        next_node += g
        parent[branch] = par
        pts = terminals[members]
        x[branch] = np.add.reduceat(pts, first, axis=0) / size[:, None]
        if inside is not None:
            d2 = np.sum((pts - x[branch][group]) ** 2, axis=1)
            nearest[branch] = members[np.lexsort((d2, group))[first]]
        c = coords[members]
        centred = c - (np.add.reduceat(c, first, axis=0) / size[:, None])[group]
        cov = np.add.reduceat(centred[:, :, None] * centred[:, None, :], first, axis=0)
        # widest principal direction of each group; its lower half by projection goes first
        axis = np.linalg.eigh(cov)[1][:, :, -1]
        proj = np.einsum("ij,ij->i", centred, axis[group])
        members = members[np.lexsort((proj, group))]
        half = size // 2
        size = np.stack([half, size - half], axis=1).ravel()
        par = np.repeat(branch, 2)
    fixed = np.zeros(next_node, dtype=bool)
    fixed[: n + 1] = True
    x = x[:next_node]
    if inside is not None and next_node > n + 1:
        branch = np.arange(n + 1, next_node)
        out = branch[~inside(x[branch])]
        x[out] = terminals[nearest[out]]
    return x, parent[:next_node], fixed
