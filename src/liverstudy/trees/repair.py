"""Check-and-repair of inter-tree intersections (docs/design.md, "Non-intersection").

Round after round: fresh hydraulics, an exact check of all segment pairs of different
trees (distance > r_a + r_b + clearance), and one repair per violating segment:

- push the thinner vessel away from the other (a branch node, or an excursion node inserted
  on the segment; on a 2D domain the trees move apart in z, as in the paper);
- a terminal beside a much thicker vessel, or a pair that pushing did not separate twice:
  relocate the terminal to the clearest spot nearby; in 3D a much thicker vessel is never the
  one pushed (a trunk pushed aside for a twig sweeps into the vessels around it);
- a thin vessel that stays in a violation for several rounds (threaded between two vessels of
  the other tree): move its node nearest the contact, step by step, to the clearest spot.

Pushes grow for a pair seen again, and a stuck vessel searches farther the longer it is stuck;
after STALL_ROUNDS rounds without a new least number of violations these escalations restart.
With ENDGAME or fewer violations left (3D), every violation is repaired as a stuck one.
After the first round only the pairs that a repair may have changed are checked again
(radii padded by NEAR_SLACK); the last round is always a full check. In 3D no repair takes a
segment outside the domain (:class:`Room`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from ..logs import get_logger
from ..mesh.cell_grid import CellGrid
from ..mesh.locate import MeshLocator
from .annealing import children_table
from .forest import Forest, TreeError, TreeInfo
from .hydraulics import forest_hydraulics
from .intersect import ChangedPairs, IndexView, OtherTrees, find_violations
from .pushes import (AT_END, ESCALATE_EVERY, PUSHES, PUSHES_BEFORE_RELOCATION, REPAIRS, SPLITS, STUCK_ROUNDS,
                     TERMINALS, THICK_RATIO, push_pass)

log = get_logger(__name__)

NEAR_SLACK = 0.05          # radius padding of the incremental check: radii change with every repair
STEPS_PER_ROUND = 4        # improving steps of a stuck node within one round, until it is clear
MAX_RELOCATIONS = 3        # per terminal, so that a terminal cannot wander off
MARGIN_PLANAR = 0.25       # extra clearance of a push, as a fraction of r_a + r_b + eps (crowded 2D plane)
MARGIN_3D = 0.5
RELOCATION_REACH = 4.0     # candidate spots within this many r_a + r_b + eps of the node ...
REACH_GROWS_EVERY = 10     # ... growing by that much for every this many rounds a segment is stuck
STALL_ROUNDS = 20          # rounds without a new least number of violations before the escalations restart
ENDGAME = 32               # this few violations left (3D): every thin vessel in one moves as a stuck one does
N_CANDIDATES = 48          # random candidate spots per relocation
N_SCORED = 8               # the clearest spots whose segments are scored in full
N_ALONG = 8                # samples along each segment of a scored spot, at least


@dataclass
class RepairResult:
    """The repaired forest arrays and what it took."""

    x: np.ndarray
    parent: np.ndarray
    tree: np.ndarray
    fixed: np.ndarray
    flow: np.ndarray
    radius: np.ndarray
    pressure: np.ndarray
    n_repaired: int
    n_terminals_moved: int
    history: list[int]          # violations found in each round
    timing: dict[str, float]    # seconds in hydraulics, pair search, moves; counts of each kind of move, restarts


class Room:
    """Where a moved node may go: inside the domain and, with a ``grid`` (3D), with all its segments inside."""

    def __init__(self, locator: MeshLocator, grid: CellGrid | None):
        self.locator, self.grid = locator, grid

    def spots(self, x, parent, kids, node, cand: np.ndarray) -> np.ndarray:
        """Which candidate positions (k, 3) of ``node`` keep it and its segments inside."""
        if self.grid is None:
            return self.locator.contains(cand)
        row = kids[node]
        ends = x[np.concatenate([[parent[node]], row[row >= 0]])]
        inside = self.grid.segments_inside(np.repeat(ends, len(cand), axis=0), np.tile(cand, (len(ends), 1)))
        return inside.reshape(len(ends), len(cand)).all(axis=0)

    def between(self, a: np.ndarray, b: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Whether new nodes at ``pos`` (k, 3) on the way from a to b (rows) are inside with both segments."""
        a, b, pos = (np.atleast_2d(v) for v in (a, b, pos))
        if self.grid is None:
            return self.locator.contains(pos)
        return self.grid.segments_inside(np.vstack([a, pos]), np.vstack([pos, b])).reshape(2, -1).all(axis=0)


class Mover(NamedTuple):
    """One side of a violating pair, as a candidate to be moved."""

    pinned: bool               # the closest point is a terminal or a root
    radius: float
    segment: int               # distal node of the segment
    s: float                   # closest-point parameter along the segment (0 proximal, 1 distal)
    node: int                  # the node at the closest point, -1 inside the segment
    away: np.ndarray           # from the other vessel's closest point to this one's


def split_segments(x, parent, tree, fixed, segs, s, offsets):
    """Insert one excursion node on each segment segs[k] at parameter s[k], displaced by offsets[k]."""
    segs = np.asarray(segs, dtype=np.int64)
    if len(segs) == 0:
        return x, parent, tree, fixed
    p = parent[segs]
    new = len(parent) + np.arange(len(segs))
    pos = x[p] + np.asarray(s)[:, None] * (x[segs] - x[p]) + np.asarray(offsets)
    parent = np.concatenate([parent, p])
    parent[segs] = new
    return (np.vstack([x, pos]), parent, np.concatenate([tree, tree[segs]]),
            np.concatenate([fixed, np.zeros(len(segs), bool)]))


def relocate_node(x, parent, kids, tree, radius, node, required, epsilon, planar, room: Room, rng,
                  index: Callable[[int], IndexView], reach: float = RELOCATION_REACH,
                  improve_only: bool = False) -> float | None:
    """Move ``node`` (in place) to the nearby spot where all its segments are clearest of other trees.

    The node's segments are its own (from its parent) and those to its children ``kids[node]``;
    each is sampled at N_ALONG points and scored by the clearance (distance to the other trees'
    vessel walls, ``index(tree)``) minus its own radius and epsilon, for the N_SCORED candidate
    spots that are clearest themselves. Candidates lie within ``reach`` x ``required`` of the
    node. Without ``improve_only`` the move needs a positive margin; with it, any gain over the
    current spot is taken (a node that can only get out step by step). Returns the margin at the new
    spot (mm; > 0: clear of the other trees as they were indexed), or None if the node stays.
    """
    rho = required * rng.uniform(0.5 if improve_only else 1.0, reach, N_CANDIDATES)
    if planar:
        ang = rng.uniform(0, 2 * np.pi, N_CANDIDATES)
        step = np.stack([np.cos(ang), np.sin(ang), np.zeros(N_CANDIDATES)], axis=1)
    else:
        step = rng.normal(size=(N_CANDIDATES, 3))
        step /= np.linalg.norm(step, axis=1, keepdims=True)
    cand = x[node] + rho[:, None] * step
    cand = np.vstack([x[node], cand[room.spots(x, parent, kids, node, cand)]])
    if len(cand) == 1:
        return None
    far = [(x[parent[node]], radius[node])] + [(x[c], radius[c]) for c in kids[node] if c >= 0]
    others = index(tree[node])
    r_own = max(r for _, r in far)
    # spots are ranked by their margin up to three of the moved vessel's own r + r + eps: beyond that any
    # spot is clear enough, and the query stays local beside a trunk (required ~ the trunk's radius)
    wall_reach = r_own + epsilon + 3 * min(required, 2 * r_own + epsilon)
    # the spot's own clearance bounds its segments' margin: score the segments of the clearest spots
    spot = others.clearance(cand[1:], wall_reach) - r_own - epsilon
    cand = np.vstack([cand[:1], cand[1:][np.argsort(-spot, kind="stable")[:N_SCORED]]])
    ends, radii = np.array([end for end, _ in far]), np.array([r for _, r in far])
    floor = others.margin(ends, radii, cand[0], N_ALONG, wall_reach, epsilon) if improve_only else 0.0
    best, gain = others.best_spot(ends, radii, cand[1:], N_ALONG, wall_reach, epsilon, floor)
    if best < 0:
        return None
    x[node] = cand[1 + best]
    return gain


def separate_planar(x, parent, fixed, tree, radius, infos: tuple[TreeInfo, ...], epsilon):
    """2D domains: lift branch nodes of supplying trees to z = +1.1 (r + eps/2), draining ones to -1.1 (r + eps/2).

    r is the radius of the segment ending in the node; by Murray's law every segment of
    a supplying tree then lies above z = r_a + eps/2 except near its terminals, and every
    draining one below, so only terminal segments can still come too close.
    """
    x = x.copy()
    free = ~fixed & (parent >= 0)
    sign = np.array([1.0 if t.kind == "supply" else -1.0 for t in infos])[tree]
    x[free, 2] = sign[free] * 1.1 * (radius[free] + 0.5 * epsilon)
    return x


def stalled(history: list[int], restarted: int = 0) -> bool:
    """Whether the repair has found no fewer violations than ever before for STALL_ROUNDS rounds, and as many
    rounds have passed since the last restart (at len(history) == ``restarted``).

    Then the escalations restart: a pair seen again and again is pushed ever farther, a vessel stuck long
    searches ever farther for a clear spot (REACH_GROWS_EVERY), and in a knot of three trees' vessels
    those moves overshoot into the third tree round after round.
    """
    n = len(history)
    if n <= STALL_ROUNDS or n - restarted < STALL_ROUNDS:
        return False
    return min(history[-STALL_ROUNDS:]) > min(history[:-STALL_ROUNDS])


def _movers(viol, i, x, parent, fixed, radius, ca, cb) -> list[Mover]:
    """Both sides of violation i, the one to move first first: unpinned before pinned, thinner first."""
    out = []
    for m, sm, away in ((int(viol.a[i]), viol.s[i], ca[i] - cb[i]), (int(viol.b[i]), viol.t[i], cb[i] - ca[i])):
        node = parent[m] if sm <= AT_END else (m if sm >= 1 - AT_END else -1)
        pinned = bool(node >= 0 and (fixed[node] or parent[node] < 0))
        out.append(Mover(pinned, float(radius[m]), m, float(sm), int(node), away))
    return sorted(out, key=lambda c: (c.pinned, c.radius))


def _refuse_touching_roots(viol, x, parent, radius, tree, infos, epsilon):
    """Two roots closer than their root vessels' r_a + r_b + eps: no repair can separate them."""
    at_root_a = (viol.s <= AT_END) & (parent[parent[viol.a]] < 0)
    at_root_b = (viol.t <= AT_END) & (parent[parent[viol.b]] < 0)
    for i in np.flatnonzero(at_root_a & at_root_b)[:1]:
        a, b = sorted((int(viol.a[i]), int(viol.b[i])), key=lambda seg: tree[seg])     # in config order
        na, nb = infos[tree[a]].name, infos[tree[b]].name
        apart = np.linalg.norm(x[parent[a]] - x[parent[b]])
        raise TreeError(f"the roots of trees {na} and {nb} are {apart:.2f} mm apart, but their root vessels "
                        f"(radii {radius[a]:.2f} and {radius[b]:.2f} mm with epsilon {epsilon:g} mm) "
                        f"need {viol.required[i]:.2f} mm: move trees.networks.{nb}.root "
                        f"or trees.networks.{na}.root farther apart")


def repair_intersections(x, parent, tree, fixed, infos: tuple[TreeInfo, ...], eta: float, epsilon: float,
                         planar: bool, locator: MeshLocator, max_rounds: int,
                         rng: np.random.Generator, grid: CellGrid | None = None,
                         compiled: bool = True) -> RepairResult:
    """Check-and-repair until no two segments of different trees are closer than r_a + r_b + eps.

    With a ``grid`` (3D) no repair takes a segment outside the domain, and the pushes run compiled
    (:mod:`.pushes`; ``compiled=False``: the same moves in Python).
    """
    room = Room(locator, grid)
    n_repaired = n_terminals_moved = 0
    history = []
    seen: dict[tuple[int, int], int] = {}   # how often a pair was found
    relocated: dict[int, int] = {}          # relocations per terminal
    stuck: dict[int, int] = {}              # rounds a segment has been in a violation
    dirty = pad = near = None               # nodes whose segment moved in the last round; padded radii
    margin = MARGIN_PLANAR if planar else MARGIN_3D
    others, pairs = OtherTrees(NEAR_SLACK), ChangedPairs()
    timing = dict.fromkeys(("hydraulics_s", "search_s", "moves_s"), 0.0)
    counts = dict.fromkeys(("pushes", "splits", "relocations", "stuck_steps", "restarts"), 0)
    restarted = 0
    clock = time.perf_counter()

    def lap(key):
        nonlocal clock
        now = time.perf_counter()
        timing[key] += now - clock
        clock = now

    for rnd in range(max_rounds):
        flow, radius, pressure = forest_hydraulics(x, parent, tree, infos, eta)
        lap("hydraulics_s")
        # Pairs are found with radii padded by NEAR_SLACK. A pair farther apart than
        # pad_a + pad_b + eps when last checked stays clear while neither segment moves or
        # outgrows its pad; every other pair is checked again (radii follow every repair,
        # the equal pressure drop spreads a change to the siblings).
        if pad is not None:
            pad = np.concatenate([pad, np.full(len(parent) - len(pad), np.nan)])
            changed = dirty | ~(radius <= pad)
            pad[changed] = (1 + NEAR_SLACK) * radius[changed]
            keep = ~changed[near.a] & ~changed[near.b]
            near = find_violations(x, parent, radius, tree, epsilon, changed=changed,
                                   also=(near.a[keep], near.b[keep]), pad=pad, cache=pairs)
        if pad is None or len(near.violated()) == 0:     # first round, or confirm the last
            pad = (1 + NEAR_SLACK) * radius
            near = find_violations(x, parent, radius, tree, epsilon, pad=pad)
        viol = near.violated()
        history.append(len(viol))
        if stalled(history, restarted):
            seen, relocated, stuck = {}, {}, {}
            restarted = len(history)
            counts["restarts"] += 1
            log.info("intersection repair round %d: %d violations, no fewer than %d rounds ago; escalations "
                     "restart", rnd + 1, len(viol), STALL_ROUNDS)
        lap("search_s")
        _refuse_touching_roots(viol, x, parent, radius, tree, infos, epsilon)
        if len(viol) == 0:
            log.info("intersections: %d repairs (%d terminals moved) in %d rounds, none left",
                     n_repaired, n_terminals_moved, rnd)
            return RepairResult(x, parent, tree, fixed, flow, radius, pressure, n_repaired, n_terminals_moved,
                                history, {**timing, **counts})
        repaired_before = n_repaired
        views: dict[int, IndexView] = {}
        kids = children_table(parent)          # the topology is fixed within a round
        dirty = np.zeros(len(parent), bool)

        def touch(node):
            """Mark the segments that end or start at ``node`` as moved."""
            dirty[node] = True
            dirty[kids[node][kids[node] >= 0]] = True

        def other_trees(i, x=x, parent=parent, radius=radius, tree=tree):
            """Segments of all trees but i where they were when first asked for in this round."""
            if i not in views:
                views[i] = others.view(i, x, parent, radius, tree)
            return views[i]

        for seg in np.unique(np.concatenate([viol.a, viol.b])).tolist():
            stuck[seg] = stuck.get(seg, 0) + 1
        endgame = not planar and len(viol) <= ENDGAME
        deficit = viol.required - viol.distance
        pa, pb = x[parent[viol.a]], x[parent[viol.b]]
        ca = pa + viol.s[:, None] * (x[viol.a] - pa)
        cb = pb + viol.t[:, None] * (x[viol.b] - pb)
        # one repair per segment and round: the pair with the worse deficit first
        n_split = np.zeros(1, np.int64)
        split_seg, split_s = np.zeros(len(viol), np.int64), np.zeros(len(viol))
        split_off = np.zeros((len(viol), 3))

        def handle(i):
            """Repair violation i (or leave it to the next round); Python's part of the round."""
            nonlocal n_repaired, n_terminals_moved
            a, b = int(viol.a[i]), int(viol.b[i])
            if dirty[a] or dirty[b]:
                return
            movers = _movers(viol, i, x, parent, fixed, radius, ca, cb)
            key = (min(a, b), max(a, b))
            seen[key] = seen.get(key, 0) + 1
            # (3D only: in a crowded plane a moved terminal's own segment finds new neighbours)
            thick = not planar and max(radius[a], radius[b]) > THICK_RATIO * min(radius[a], radius[b])
            if not planar and (endgame or max(stuck[a], stuck[b]) > STUCK_ROUNDS):
                m, sm = (a, viol.s[i]) if radius[a] <= radius[b] else (b, viol.t[i])
                ends = [int(parent[m]), m] if sm < 0.5 else [m, int(parent[m])]
                ends = [e for e in ends if parent[e] >= 0]         # the end nearer the contact; a terminal too
                at_terminal = bool(ends) and bool(fixed[ends[0]])
                reach = RELOCATION_REACH * (1 + max(stuck[a], stuck[b]) // REACH_GROWS_EVERY)
                steps = 0
                while ends and steps < STEPS_PER_ROUND:
                    gain = relocate_node(x, parent, kids, tree, radius, ends[0], viol.required[i], epsilon,
                                         planar, room, rng, other_trees, reach=reach, improve_only=True)
                    if gain is None:
                        break
                    steps += 1
                    if gain > 0:
                        break
                if steps:
                    counts["stuck_steps"] += steps
                    touch(ends[0])
                    n_repaired += 1
                    n_terminals_moved += int(at_terminal)
                    return
            if seen[key] > PUSHES_BEFORE_RELOCATION or thick:
                terms = [c for c in movers if c.pinned and c.node >= 0 and parent[c.node] >= 0]
                # beside a much thicker vessel a terminal may always move: it sits in that vessel's wall
                if terms and (thick or relocated.get(terms[0].node, 0) < MAX_RELOCATIONS) and relocate_node(
                        x, parent, kids, tree, radius, terms[0].node, viol.required[i], epsilon,
                        planar, room, rng, other_trees) is not None:
                    relocated[terms[0].node] = relocated.get(terms[0].node, 0) + 1
                    counts["relocations"] += 1
                    touch(terms[0].node)
                    n_repaired += 1
                    n_terminals_moved += 1
                    return
            extra = margin * (1 + seen[key] // ESCALATE_EVERY)
            for c in movers:
                if thick and c.radius > THICK_RATIO * min(radius[a], radius[b]):
                    break      # a trunk pushed aside for a twig sweeps into the vessels around it
                at_node, sm, m = c.node, c.s, c.segment
                lateral = c.away * np.array([1.0, 1.0, 0.0]) if planar else c.away   # terminals stay in the plane
                if c.pinned and parent[at_node] >= 0 and np.linalg.norm(lateral) > 1e-12:
                    # a terminal too close to the other vessel: move the terminal itself
                    push = (deficit[i] + extra * viol.required[i]) / np.linalg.norm(lateral)
                    target = x[at_node] + push * lateral
                    if room.spots(x, parent, kids, at_node, target[None])[0]:
                        x[at_node] = target
                        counts["pushes"] += 1
                        touch(at_node)
                        n_repaired += 1
                        n_terminals_moved += 1
                        break
                    continue
                if c.pinned:                         # a root: step off it
                    sm = float(np.clip(sm, 0.1, 0.9))
                    at_node = -1
                if planar:
                    sign = 1.0 if infos[tree[m]].kind == "supply" else -1.0
                    if abs(c.away[2]) > 1e-12:
                        sign = float(np.sign(c.away[2]))
                    direction = np.array([0.0, 0.0, sign])
                else:
                    norm = np.linalg.norm(c.away)
                    other = b if m == a else a
                    if norm > 1e-12:
                        direction = c.away / norm
                    else:
                        direction = np.cross(x[m] - x[parent[m]], x[other] - x[parent[other]])
                        direction /= max(np.linalg.norm(direction), 1e-300)
                amount = (deficit[i] + extra * viol.required[i]) * direction
                base = x[at_node] if at_node >= 0 else x[parent[m]] + sm * (x[m] - x[parent[m]])
                if at_node >= 0:
                    if not planar and not room.spots(x, parent, kids, at_node, (base + amount)[None])[0]:
                        continue
                    x[at_node] = base + amount
                    counts["pushes"] += 1
                    touch(at_node)
                else:
                    if not planar and not room.between(x[parent[m]], x[m], base + amount)[0]:
                        continue
                    n = n_split[0]
                    split_seg[n], split_s[n], split_off[n] = m, sm, amount
                    n_split[0] = n + 1
                    dirty[m] = True
                    counts["splits"] += 1
                n_repaired += 1
                break

        order = np.argsort(-deficit)
        if compiled and grid is not None:
            keys = [(min(a, b), max(a, b)) for a, b in zip(viol.a.tolist(), viol.b.tolist())]
            seen_next = np.array([seen.get(key, 0) + 1 for key in keys], np.int64)
            stuck_max = np.array([max(stuck[a], stuck[b]) for a, b in zip(viol.a.tolist(), viol.b.tolist())],
                                 np.int64)
            if endgame:
                stuck_max[:] = np.maximum(stuck_max, STUCK_ROUNDS + 1)      # all to Python
            attempted = np.zeros(len(viol), bool)
            tally = np.zeros(4, np.int64)
            k = 0
            while k < len(order):
                k = push_pass(k, order, viol.a, viol.b, viol.s, viol.t, viol.required, deficit, ca, cb, seen_next,
                              stuck_max, x, parent, fixed, radius, kids, dirty, margin, *grid.arrays, split_seg,
                              split_s, split_off, n_split, attempted, tally)
                if k < len(order):
                    handle(order[k])
                    k += 1
            for i in np.flatnonzero(attempted).tolist():
                seen[keys[i]] = seen_next[i]
            counts["pushes"] += int(tally[PUSHES])
            counts["splits"] += int(tally[SPLITS])
            n_repaired += int(tally[REPAIRS])
            n_terminals_moved += int(tally[TERMINALS])
        else:
            for i in order.tolist():
                handle(i)
        split_seg, split_s, split_off = split_seg[:n_split[0]], split_s[:n_split[0]], split_off[:n_split[0]]
        if len(split_seg) and not planar:
            # an end of a split segment may have moved later in the round: check where the node lands
            p_ = x[parent[split_seg]]
            pos = p_ + split_s[:, None] * (x[split_seg] - p_) + split_off
            fits = room.between(p_, x[split_seg], pos)
            split_seg, split_s, split_off = split_seg[fits], split_s[fits], split_off[fits]
            counts["splits"] -= int(np.sum(~fits))
        x, parent, tree, fixed = split_segments(x, parent, tree, fixed, split_seg, split_s, split_off)
        dirty = np.concatenate([dirty, np.ones(len(split_seg), bool)])     # the new segments
        lap("moves_s")
        if rnd % 5 == 0 or len(viol) < 20:
            log.info("intersection repair round %d: %d violations, %d repairs", rnd + 1, len(viol),
                     n_repaired - repaired_before)
    flow, radius, pressure = forest_hydraulics(x, parent, tree, infos, eta)
    raise TreeError(f"intersections remain after trees.repair_rounds = {max_rounds} rounds "
                    f"({history[-1]} left; history {history[-10:]})",
                    Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
                           active=np.ones(len(parent), bool), trees=tuple(infos)))
