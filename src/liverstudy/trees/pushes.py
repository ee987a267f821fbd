"""The pushes of one repair round in 3D, compiled (the loop of :func:`.repair.repair_intersections`).

Violations are taken in the given order, one repair per segment and round, exactly as the Python
loop does; a violation that may need a relocation (a stuck vessel, a pair seen too often, a terminal
beside a much thicker vessel) is handed back to Python, which repairs it and resumes here. A push
moves a node (or a terminal) away from the other vessel; a push inside a segment records an
excursion node, inserted after the round. No push takes a segment outside the organ (voxel grid).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..mesh.cell_grid import segment_inside

THICK_RATIO = 3.0          # a vessel this much thicker than its partner: relocate the terminal at once (3D)
STUCK_ROUNDS = 4           # rounds in a violation before the thin vessel's node is relocated (3D)
PUSHES_BEFORE_RELOCATION = 2   # a pair seen more often than this gets its terminal relocated
ESCALATE_EVERY = 3         # the push margin grows by one step every this many repeats of a pair
AT_END = 1e-6              # a closest point within this segment parameter of an end is at the node

PUSHES, SPLITS, REPAIRS, TERMINALS = range(4)      # the entries of ``tally``


@njit(cache=True, nogil=True)
def _inside(g, a, b, pair):
    """Whether the segment from point a to point b (3,) lies inside the organ."""
    for c in range(3):
        pair[0, c] = a[c]
        pair[1, c] = b[c]
    return segment_inside(g, pair, 0, 1)


@njit(cache=True, nogil=True)
def _node_fits(g, x, parent, kids, node, target, pair):
    """Whether ``node`` moved to ``target`` keeps its segments (from its parent, to its children) inside."""
    if not _inside(g, x[parent[node]], target, pair):
        return False
    for j in range(kids.shape[1]):
        c = kids[node, j]
        if c >= 0 and not _inside(g, x[c], target, pair):
            return False
    return True


@njit(cache=True, nogil=True)
def _touch(dirty, kids, node):
    dirty[node] = True
    for j in range(kids.shape[1]):
        if kids[node, j] >= 0:
            dirty[kids[node, j]] = True


@njit(cache=True, nogil=True)
def push_pass(start, order, va, vb, vs, vt, required, deficit, ca, cb, seen_next, stuck_max, x, parent, fixed,
              radius, kids, dirty, margin, lo, h, shape, vstart, cells, origin, inv, fstart, faces, tri, state,
              split_seg, split_s, split_off, n_split, attempted, tally):
    """Repair violations order[start:] by pushes until one needs Python; returns its position (or len(order)).

    Violation i: segments va[i], vb[i] (distal nodes) at closest parameters vs[i], vt[i], closest points
    ca[i], cb[i]; ``seen_next[i]`` counts this round's sighting of the pair, ``stuck_max[i]`` the rounds
    its segments have been in a violation. Moves x, dirty, attempted (pairs tried here) and tally
    in place; excursion nodes go to split_seg / split_s / split_off from n_split[0] on.
    """
    g = (lo, h, shape, vstart, cells, origin, inv, fstart, faces, tri, state)
    pair = np.empty((2, 3))
    target = np.empty(3)
    direction = np.empty(3)
    side_seg = np.empty(2, np.int64)
    side_node = np.empty(2, np.int64)
    side_s = np.empty(2)
    side_pinned = np.empty(2, np.bool_)
    for k in range(start, len(order)):
        i = order[k]
        a, b = va[i], vb[i]
        if dirty[a] or dirty[b]:
            continue
        thick = max(radius[a], radius[b]) > THICK_RATIO * min(radius[a], radius[b])
        if stuck_max[i] > STUCK_ROUNDS:
            return k
        for side in range(2):
            m, sm = (a, vs[i]) if side == 0 else (b, vt[i])
            node = parent[m] if sm <= AT_END else (m if sm >= 1 - AT_END else -1)
            side_seg[side], side_s[side], side_node[side] = m, sm, node
            side_pinned[side] = node >= 0 and (fixed[node] or parent[node] < 0)
            if (seen_next[i] > PUSHES_BEFORE_RELOCATION or thick) and side_pinned[side] and parent[node] >= 0:
                return k          # a terminal that may be relocated
        attempted[i] = True
        # unpinned before pinned, thinner first (a first on a tie)
        pinned_a, pinned_b = side_pinned[0], side_pinned[1]
        first = 1 if (pinned_b < pinned_a) or (pinned_b == pinned_a and radius[b] < radius[a]) else 0
        extra = margin * (1 + seen_next[i] // ESCALATE_EVERY)
        amount = deficit[i] + extra * required[i]
        thin = min(radius[a], radius[b])
        for step in range(2):
            side = first if step == 0 else 1 - first
            m, sm, node = side_seg[side], side_s[side], side_node[side]
            if thick and radius[m] > THICK_RATIO * thin:
                break             # a trunk pushed aside for a twig sweeps into the vessels around it
            sign = 1.0 if side == 0 else -1.0
            away0, away1, away2 = (sign * (ca[i, 0] - cb[i, 0]), sign * (ca[i, 1] - cb[i, 1]),
                                   sign * (ca[i, 2] - cb[i, 2]))
            norm = np.sqrt(away0 * away0 + away1 * away1 + away2 * away2)
            if side_pinned[side] and parent[node] >= 0 and norm > 1e-12:
                # a terminal too close to the other vessel: move the terminal itself
                push = amount / norm
                target[0], target[1], target[2] = (x[node, 0] + push * away0, x[node, 1] + push * away1,
                                                   x[node, 2] + push * away2)
                if _node_fits(g, x, parent, kids, node, target, pair):
                    x[node, 0], x[node, 1], x[node, 2] = target[0], target[1], target[2]
                    _touch(dirty, kids, node)
                    tally[PUSHES] += 1
                    tally[REPAIRS] += 1
                    tally[TERMINALS] += 1
                    break
                continue
            if side_pinned[side]:                  # a root: step off it
                sm = min(max(sm, 0.1), 0.9)
                node = -1
            if norm > 1e-12:
                direction[0], direction[1], direction[2] = away0 / norm, away1 / norm, away2 / norm
            else:
                other = b if m == a else a
                p, q = parent[m], parent[other]
                d0, d1, d2 = x[m, 0] - x[p, 0], x[m, 1] - x[p, 1], x[m, 2] - x[p, 2]
                e0, e1, e2 = x[other, 0] - x[q, 0], x[other, 1] - x[q, 1], x[other, 2] - x[q, 2]
                c0, c1, c2 = d1 * e2 - d2 * e1, d2 * e0 - d0 * e2, d0 * e1 - d1 * e0
                length = max(np.sqrt(c0 * c0 + c1 * c1 + c2 * c2), 1e-300)
                direction[0], direction[1], direction[2] = c0 / length, c1 / length, c2 / length
            p = parent[m]
            for c in range(3):
                base = x[node, c] if node >= 0 else x[p, c] + sm * (x[m, c] - x[p, c])
                target[c] = base + amount * direction[c]
            if node >= 0:
                if not _node_fits(g, x, parent, kids, node, target, pair):
                    continue
                x[node, 0], x[node, 1], x[node, 2] = target[0], target[1], target[2]
                _touch(dirty, kids, node)
                tally[PUSHES] += 1
            else:
                if not (_inside(g, x[p], target, pair) and _inside(g, target, x[m], pair)):
                    continue
                n = n_split[0]
                split_seg[n], split_s[n] = m, sm
                for c in range(3):
                    split_off[n, c] = amount * direction[c]
                n_split[0] = n + 1
                dirty[m] = True
                tally[SPLITS] += 1
            tally[REPAIRS] += 1
            break
    return len(order)
