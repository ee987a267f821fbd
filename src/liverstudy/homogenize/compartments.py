"""Compartmentalization by r_thresh (paper, Compartmentalization strategy).

A_upper = {a: r_a > r_thresh} stays resolved, A_lower = {a: r_a <= r_thresh} is
homogenized; V_conn = V_upper cap V_lower are the nodes where the resolved tree hands its
flow to the lower hierarchy, A_conn the lower segments leaving them. Supplying trees (one
or several) form compartment supply, draining trees compartment drain
(``homogenization.compartments: lumped``); with ``per_tree`` every tree forms its own.

Outlets of the resolved tree: every V_conn node, with the net flow of its A_conn
segments, and every terminal reached by an upper segment (a resolved vessel that feeds
the microcirculation directly), with that segment's flow. Their flows add up to the
tree's perfusion flow.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..trees.forest import Forest


@dataclass(frozen=True)
class Compartment:
    """One homogenized compartment (supplying or draining) of a forest."""

    name: str                  # supply / drain (lumped) or the tree's name (per_tree)
    kind: str
    lower: np.ndarray          # segments (distal node index) of the lower hierarchy
    upper: np.ndarray          # resolved segments
    terminals: np.ndarray      # terminal segments (they exchange with the microcirculation)
    outlets: np.ndarray        # nodes where the resolved tree meets the compartment
    outlet_flow: np.ndarray    # net flow through each outlet, mm^3/s
    micro_pressure: float      # p_micro of the coupling: flow-weighted terminal pressure of its trees
    flow: float                # total perfusion flow of its trees, mm^3/s


def compartment_trees(forest: Forest, per_tree: bool) -> dict[str, tuple[str, np.ndarray]]:
    """name -> (kind, tree indices) of every compartment, supplying ones first, in the forest's tree order."""
    kinds = np.array([t.kind for t in forest.trees])
    out = {}
    for kind in ("supply", "drain"):
        trees = np.flatnonzero(kinds == kind)
        if per_tree:
            out.update({forest.trees[i].name: (kind, np.array([i])) for i in trees})
        else:
            out[kind] = (kind, trees)
    return out


def compartmentalize(forest: Forest, r_thresh: float, per_tree: bool = False) -> dict[str, Compartment]:
    """The compartments of the active part of a forest, by name (see :func:`compartment_trees`)."""
    if not r_thresh > 0:
        raise ValueError(f"homogenization.r_thresh must be > 0, got {r_thresh}")
    f = forest
    n = f.n_nodes
    seg = f.segments(active_only=True)
    seg = seg[np.nan_to_num(f.flow[seg]) > 0]            # sealed ends carry nothing
    lower_mask = np.zeros(n, bool)
    upper_mask = np.zeros(n, bool)
    lower_mask[seg[f.radius[seg] <= r_thresh]] = True
    upper_mask[seg[f.radius[seg] > r_thresh]] = True
    in_upper = np.zeros(n, bool)
    in_lower = np.zeros(n, bool)
    for mask, nodes in ((upper_mask, in_upper), (lower_mask, in_lower)):
        s = np.flatnonzero(mask)
        nodes[s] = True
        nodes[f.parent[s]] = True
    conn = in_upper & in_lower
    nchild = np.bincount(f.parent[seg], minlength=n)
    is_terminal = np.zeros(n, bool)
    is_terminal[seg[nchild[seg] == 0]] = True
    out = {}
    for name, (kind, trees) in compartment_trees(f, per_tree).items():
        mine = np.isin(f.tree, trees)
        a_conn = np.flatnonzero(lower_mask & mine & conn[np.maximum(f.parent, 0)] & (f.parent >= 0))
        q = np.zeros(n)
        np.add.at(q, f.parent[a_conn], f.flow[a_conn])
        upper_term = np.flatnonzero(upper_mask & mine & is_terminal)
        q[upper_term] += f.flow[upper_term]
        outlets = np.flatnonzero(q > 0)
        flows = np.array([t.flow for t in f.trees])[trees]
        p_term = np.array([t.terminal_pressure for t in f.trees])[trees]
        out[name] = Compartment(
            name=name, kind=kind, lower=np.flatnonzero(lower_mask & mine), upper=np.flatnonzero(upper_mask & mine),
            terminals=np.flatnonzero(is_terminal & mine), outlets=outlets, outlet_flow=q[outlets],
            micro_pressure=float(np.sum(flows * p_term) / flows.sum()) if len(trees) else float("nan"),
            flow=float(flows.sum()) if len(trees) else 0.0)
    return out
