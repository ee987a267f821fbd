"""Initial topology: a flow-weighted hierarchical split of the terminals.

The terminal set is halved recursively across its widest principal direction (equal
terminal flows, so equal halves carry equal flow); every split is a branch node at the
centroid of its terminals. The result is a binary tree with N terminals, N - 1 branch
nodes and the root: 2N - 1 segments, as in the paper's trees.

In a non-convex organ the split uses ``split_coords``, coordinates in which distance follows
the organ (:mod:`liverstudy.trees.geodesic`), so that a group never spans a gap of the organ,
and a branch node whose centroid falls outside (``inside``) starts at the group's terminal
nearest to that centroid.
"""
from __future__ import annotations

import numpy as np


def hierarchical_tree(root: np.ndarray, terminals: np.ndarray, split_coords: np.ndarray | None = None,
                      inside=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, parent, fixed): node 0 the root, nodes 1..N the terminals, then branch nodes.

    ``split_coords`` (N, k): where the groups are split (default: the terminals' positions);
    ``inside(points) -> bool array``: the domain test for the branch nodes' start positions.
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
    next_node = n + 1
    nearest = np.zeros(2 * n, dtype=np.int64)
    stack = [(np.arange(n), 0)]
    while stack:
        idx, par = stack.pop()
        if len(idx) == 1:
            parent[idx[0] + 1] = par
            continue
        b = next_node
        next_node += 1
        pts = terminals[idx]
        x[b] = pts.mean(axis=0)
        parent[b] = par
        if inside is not None:
            nearest[b] = idx[np.argmin(np.sum((pts - x[b]) ** 2, axis=1))]
        centred = coords[idx] - coords[idx].mean(axis=0)
        # widest principal direction of the group
        _, vecs = np.linalg.eigh(centred.T @ centred)
        proj = centred @ vecs[:, -1]
        half = len(idx) // 2
        part = np.argpartition(proj, half - 1)
        stack.append((idx[part[:half]], b))
        stack.append((idx[part[half:]], b))
    fixed = np.zeros(next_node, dtype=bool)
    fixed[: n + 1] = True
    x = x[:next_node]
    if inside is not None and next_node > n + 1:
        branch = np.arange(n + 1, next_node)
        out = branch[~inside(x[branch])]
        x[out] = terminals[nearest[out]]
    return x, parent[:next_node], fixed
