"""Per-tree statistics: counts, Strahler orders, depth, radius ratios, Murray exponent, angles, volume, power."""
from __future__ import annotations

import math

import numpy as np

from .forest import Forest, levels
from .power import segment_power


def strahler(parent: np.ndarray, lv: list[np.ndarray] | None = None) -> np.ndarray:
    """Strahler order of every segment (leaves 1; a parent takes the maximum of its
    children's orders, plus one if that maximum occurs more than once); 0 on roots."""
    lv = levels(parent) if lv is None else lv
    n = len(parent)
    order = np.zeros(n, dtype=np.int64)
    best = np.zeros(n, dtype=np.int64)      # highest order among a node's children
    count = np.zeros(n, dtype=np.int64)     # how many children reach it
    has_child = np.bincount(parent[parent >= 0], minlength=n) > 0
    for nodes in lv[:0:-1]:                  # all children of a node share one level
        own = np.where(has_child[nodes], best[nodes] + (count[nodes] > 1), 1)
        order[nodes] = own
        p = parent[nodes]
        np.maximum.at(best, p, own)
        np.add.at(count, p, own == best[p])
    return order


def murray_exponent(rp: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """gamma with rp^gamma = r1^gamma + r2^gamma per bifurcation, by bisection on [1, 20] (NaN where no root)."""
    a, b = r1 / rp, r2 / rp
    f = lambda g: a**g + b**g - 1.0
    lo, hi = np.ones_like(a), np.full_like(a, 20.0)
    ok = f(lo) * f(hi) <= 0
    for _ in range(60):                      # 19 x 2^-60: below the rounding of gamma
        mid = 0.5 * (lo + hi)
        down = f(mid) * f(lo) > 0
        lo, hi = np.where(down, mid, lo), np.where(down, hi, mid)
    return np.where(ok, 0.5 * (lo + hi), np.nan)


def tree_statistics(forest: Forest, tree: int) -> dict:
    """Statistics of one tree (active segments), as plain numbers."""
    info = forest.trees[tree]
    eta, m_b = info.attrs.get("eta", np.nan), info.attrs.get("m_b", np.nan)
    seg = forest.segments(tree, active_only=True)
    parent = forest.parent
    x = forest.position
    n = forest.n_nodes
    ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    r, Q = forest.radius[seg], forest.flow[seg]
    nchild = np.zeros(n, dtype=np.int64)
    np.add.at(nchild, parent[seg], 1)
    bif = seg[nchild[seg] == 2]
    # the two children of every bifurcation, in segment order
    by_parent = seg[np.argsort(parent[seg], kind="stable")]
    first = np.searchsorted(parent[by_parent], bif)
    c1, c2 = by_parent[first], by_parent[first + 1]
    rp, r1, r2 = forest.radius[bif], forest.radius[c1], forest.radius[c2]
    ratios = np.concatenate([r1 / rp, r2 / rp])
    gammas = murray_exponent(rp, r1, r2)
    d1, d2 = x[c1] - x[bif], x[c2] - x[bif]
    norms = np.maximum(np.linalg.norm(d1, axis=1) * np.linalg.norm(d2, axis=1), 1e-300)
    angles = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", d1, d2) / norms, -1, 1)))
    sub = np.where(forest.tree == tree, parent, -1)
    lv = levels(sub)
    order = strahler(sub, lv)
    depth = len(lv) - 1
    terminals = np.intersect1d(forest.terminals(), seg)
    return {
        "tree": info.name,
        "kind": info.kind,
        "n_segments": int(len(seg)),
        "n_terminals": int(len(terminals)),
        "n_bifurcations": int(len(bif)),
        "n_excursion_nodes": int(np.sum(nchild[seg] == 1)),
        "max_depth": int(depth),
        "strahler_max": int(order[seg].max(initial=0)),
        "radius_root_mm": float(np.nanmax(r)) if len(r) else float("nan"),
        "radius_min_mm": float(np.nanmin(r)) if len(r) else float("nan"),
        "radius_ratio_mean": float(np.mean(ratios)) if len(ratios) else float("nan"),
        "murray_exponent_median": float(np.nanmedian(gammas)) if len(gammas) else float("nan"),
        "bifurcation_angle_mean_deg": float(np.mean(angles)) if len(angles) else float("nan"),
        "bifurcation_angle_std_deg": float(np.std(angles)) if len(angles) else float("nan"),
        "total_length_mm": float(ell.sum()),
        "blood_volume_mm3": float(np.sum(math.pi * r**2 * ell)),
        "power_uW": float(segment_power(ell, r, Q, eta, m_b).sum()),
    }


def statistics_table(forest: Forest) -> list[dict]:
    return [tree_statistics(forest, i) for i in range(len(forest.trees))]


def to_markdown(rows: list[dict]) -> str:
    keys = list(rows[0])
    fmt = lambda v: f"{v:.6g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def to_csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()
