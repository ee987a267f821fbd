"""The trees step: sample terminals, build, optimise and separate all trees of a case.

Per tree (paper, Algorithmic framework): N terminals sampled uniformly in the mesh ->
hierarchical initial topology -> global geometry -> rounds of simulated-annealing
swaps, each followed by the global geometry -> minimum lengths and domain containment.
Then, for all trees together: final hydraulics, and check-and-repair of inter-tree
intersections (excursion nodes; for a 2D domain the trees first move apart in z) until
none is left, recomputing the hydraulics after every repair.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..io.logs import get_logger
from ..mesh.domain import Mesh
from ..mesh.liver import HEPATIC_VEIN_OUTLET, HILUM
from ..mesh.locate import MeshLocator
from ..seeding import rng as seeded_rng
from .annealing import anneal, children_table
from .forest import Forest, TreeInfo, levels, subtree_terminal_counts
from .geometry import optimize_geometry, weighted_length
from .hydraulics import Hydraulics, check_hydraulics, forest_hydraulics
from .intersect import SegmentIndex, find_violations
from .power import murray_radius, segment_power, weight_coefficient
from .topology import hierarchical_tree

log = get_logger(__name__)


class TreeError(ValueError):
    """A tree configuration that cannot be built (root outside the domain, ...)."""


# ----------------------------------------------------------------------------- roots

def default_root(domain: dict, kind: str, index: int) -> np.ndarray:
    """Default root of the ``index``-th tree of ``kind`` (0-based) for the domain kind."""
    k = domain["kind"]
    if k == "disk":
        base = np.array([0.0, domain["radius"], 0.0])
    elif k == "ellipsoid":
        base = np.array([0.0, domain["semi_axes"][1], 0.0])
    elif k == "liver":
        base = (HILUM if kind == "supply" else HEPATIC_VEIN_OUTLET) * domain["liver_scale"]
        return base + np.array([6.0, 0.0, 0.0]) * index * domain["liver_scale"]
    else:
        raise TreeError(f"trees.networks.*.root is required for domain.kind = {k}")
    if kind == "drain":
        base = -base
    # further trees of the same kind: rotated along the boundary by 10 degrees each
    angle = np.deg2rad(10.0) * index
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * base[0] - s * base[1], s * base[0] + c * base[1], base[2]])


def _place_root(name: str, root: np.ndarray, locator: MeshLocator, mesh_size: float) -> np.ndarray:
    """The root inside the meshed domain: as given, or moved in by less than mesh_size.

    A root on the true boundary (the paper's disk roots) may lie just outside the
    inscribed mesh; it is moved towards the nearest cell centroid until inside.
    Anything farther out is an error naming the key.
    """
    root = np.asarray(root, float)
    if locator.dim == 2 and abs(root[2]) > 1e-9:
        raise TreeError(f"trees.networks.{name}.root = {root.tolist()} must have z = 0 on a 2D domain")
    if locator.contains(root[None])[0]:
        return root
    dist, cell = locator.tree.query(root[: locator.dim])
    centroid = np.pad(locator.mesh.centroids()[cell], (0, 3 - locator.dim))
    for t in np.linspace(0.02, 1.0, 50):
        moved = root + t * (centroid - root)
        if locator.contains(moved[None])[0] and np.linalg.norm(moved - root) <= mesh_size:
            return moved
    raise TreeError(f"trees.networks.{name}.root = {root.tolist()} lies outside the domain "
                    f"(nearest cell centre {dist:.3g} mm away)")


# ----------------------------------------------------------------------------- terminals

def sample_terminals(locator: MeshLocator, counts: list[int], min_sep: np.ndarray,
                     rng: np.random.Generator, roots: list[np.ndarray] | None = None,
                     root_clearance: np.ndarray | None = None,
                     max_rounds: int = 100) -> list[np.ndarray]:
    """Uniform terminals per tree, resampled where too close to other trees.

    Terminals of trees i and j stay at least min_sep[i, j] apart, and terminals of
    tree i at least root_clearance[i, j] from the root of tree j != i (the root
    segment is the thickest vessel; another tree's terminal under it cannot be avoided).
    """
    out: list[np.ndarray] = []
    kds: list[cKDTree] = []
    for i, n in enumerate(counts):
        pts = locator.sample(n, rng)
        todo = np.arange(n)                    # only resampled points need a new check
        for _ in range(max_rounds):
            bad = np.zeros(len(todo), bool)
            for j, kd in enumerate(kds):
                bad |= kd.query(pts[todo])[0] < min_sep[i, j]
            for j, root in enumerate(roots or []):
                if j != i:
                    bad |= np.linalg.norm(pts[todo] - root, axis=1) < root_clearance[i, j]
            todo = todo[bad]
            if len(todo) == 0:
                break
            pts[todo] = locator.sample(len(todo), rng)
        else:
            raise TreeError(f"could not place {n} terminals clear of the other trees: "
                            "too many terminals for the domain")
        out.append(pts)
        kds.append(cKDTree(pts))
    return out


# ----------------------------------------------------------------------------- one tree

@dataclass
class TreeBuild:
    x: np.ndarray
    parent: np.ndarray
    fixed: np.ndarray
    report: dict


def _weights(parent, lv, scale):
    nt = subtree_terminal_counts(parent, lv)
    return nt, scale * nt.astype(float) ** (2.0 / 3.0)


def optimise_tree(root: np.ndarray, terminals: np.ndarray, flow: float, eta: float, m_b: float,
                  cfg: dict, seed: int, name: str) -> TreeBuild:
    """Topology and geometry of one tree (power-optimal at Murray radii), positions in mm."""
    t0 = time.perf_counter()
    x, parent, fixed = hierarchical_tree(root, terminals)
    n_term = len(terminals)
    scale = weight_coefficient(eta, m_b) * (flow / n_term) ** (2.0 / 3.0)
    gcfg, acfg = cfg["geometry"], cfg["annealing"]
    delta = cfg["min_length"]
    lv = levels(parent)
    nt, w = _weights(parent, lv, scale)
    report = {"f_initial": weighted_length(x, parent, w)}
    g = optimize_geometry(x, parent, w, fixed, gcfg["tol"], gcfg["max_iter"], delta, lv)
    x = g.position
    report["f_initial_topology_optimal_geometry"] = weighted_length(x, parent, w)
    report["geometry_iterations"] = [g.iterations]
    log.info("%s: %d terminals, f initial %.6g, after geometry %.6g uW (%d iterations, %.1f s)",
             name, n_term, report["f_initial"], report["f_initial_topology_optimal_geometry"],
             g.iterations, time.perf_counter() - t0)
    mean_seg = report["f_initial_topology_optimal_geometry"] / max(len(parent) - 1, 1)
    accepted = 0
    for k in range(acfg["rounds"]):
        t1 = time.perf_counter()
        factor = acfg["cooling"] ** k
        a = anneal(x, parent, nt, ~fixed, scale, int(acfg["swaps_per_node"] * len(parent)),
                   acfg["t_start"] * mean_seg * factor, acfg["t_end"] * mean_seg * factor,
                   acfg["neighbours"], seed + 7919 * k, acfg["relocate"])
        parent, x = a.parent, a.position
        lv = levels(parent)
        nt, w = _weights(parent, lv, scale)
        f_swapped = weighted_length(x, parent, w)
        g = optimize_geometry(x, parent, w, fixed, gcfg["tol"], gcfg["max_iter"], delta, lv)
        x = g.position
        accepted += a.accepted
        report["geometry_iterations"].append(g.iterations)
        log.info("%s: annealing round %d/%d: %d valid swaps, %d accepted, f %.6g -> %.6g uW "
                 "after geometry (%.1f s)", name, k + 1, acfg["rounds"], a.valid, a.accepted,
                 f_swapped, weighted_length(x, parent, w), time.perf_counter() - t1)
    report["f_annealed"] = weighted_length(x, parent, w)
    report["swaps_accepted"] = accepted
    report["time_optimise_s"] = time.perf_counter() - t0
    return TreeBuild(x, parent, fixed, report)


def enforce_min_length(x, parent, fixed, min_length, passes: int = 10) -> int:
    """Lengthen segments shorter than l- by moving a free endpoint (in place); returns how many remain.

    A short segment's proximal branch node slides back towards its own parent; if that
    node is fixed (a root), the distal branch node moves towards its children.
    """
    seg = np.flatnonzero(parent >= 0)
    n = len(parent)
    for _ in range(passes):
        ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
        short = seg[ell < min_length]
        if len(short) == 0:
            return 0
        p = parent[short]
        back = ~fixed[p] & (parent[p] >= 0)
        node = np.where(back, p, short)
        ok = back | ~fixed[short]
        node = np.unique(node[ok])
        via_parent = ~fixed[node] & (parent[node] >= 0) & np.isin(node, p[back])
        target = np.empty((len(node), 3))
        target[via_parent] = x[parent[node[via_parent]]]
        kids_sum = np.zeros((n, 3))
        kids_n = np.zeros(n)
        np.add.at(kids_sum, parent[seg], x[seg])
        np.add.at(kids_n, parent[seg], 1)
        rest = node[~via_parent]
        target[~via_parent] = kids_sum[rest] / np.maximum(kids_n[rest], 1)[:, None]
        d = target - x[node]
        dist = np.linalg.norm(d, axis=1)
        step = np.minimum(min_length, 0.5 * dist)
        move = dist > 0
        x[node[move]] += d[move] / dist[move, None] * step[move, None]
    ell = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    return int(np.sum(ell < min_length))


def pull_inside(x, parent, fixed, locator: MeshLocator, spacing: float, rounds: int = 30) -> int:
    """Move free nodes of segments that leave the domain towards their subtree's terminals (in place)."""
    seg = np.flatnonzero(parent >= 0)
    anchor = np.arange(len(parent))          # a terminal below every node
    for nodes in levels(parent)[:0:-1]:
        up = parent[nodes]
        anchor[up] = np.where(fixed[up], up, anchor[nodes])
    for _ in range(rounds):
        ok = locator.segments_inside(x[parent[seg]], x[seg], spacing)
        bad = seg[~ok]
        if len(bad) == 0:
            return 0
        nodes = np.unique(np.concatenate([bad, parent[bad]]))
        nodes = nodes[~fixed[nodes] & (parent[nodes] >= 0)]
        if len(nodes) == 0:
            break
        x[nodes] += 0.5 * (x[anchor[nodes]] - x[nodes])
    return int(np.sum(~locator.segments_inside(x[parent[seg]], x[seg], spacing)))


# ----------------------------------------------------------------------------- forest

def _assemble(builds: list[TreeBuild]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    xs, parents, trees, fixed = [], [], [], []
    offset = 0
    for i, b in enumerate(builds):
        xs.append(b.x)
        parents.append(np.where(b.parent >= 0, b.parent + offset, -1))
        trees.append(np.full(len(b.parent), i, dtype=np.int64))
        fixed.append(b.fixed)
        offset += len(b.parent)
    return np.concatenate(xs), np.concatenate(parents), np.concatenate(trees), np.concatenate(fixed)


def _split_many(x, parent, tree, fixed, segs, s, offsets):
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


def _relocate_node(x, parent, kids, tree, radius, node, required, epsilon, planar, locator, rng,
                   index, reach: float = 4.0, n_candidates: int = 48, improve_only: bool = False) -> bool:
    """Move ``node`` (in place) to the nearby spot where all its segments are clearest of other trees.

    The node's segments are its own (from its parent) and those to its children ``kids[node]``;
    each is sampled at 8 points and scored by the clearance (distance to the other trees'
    vessel walls, ``index(tree)``: a SegmentIndex) minus its own radius and epsilon, for
    the 8 candidate spots that are clearest themselves.
    Candidates lie within ``reach`` x ``required`` of the node. Without ``improve_only`` the
    move needs a positive margin; with it, any gain over the current spot is taken (a node
    that can only get out step by step, e.g. a vessel threaded between two thicker ones).
    """
    rho = required * rng.uniform(0.5 if improve_only else 1.0, reach, n_candidates)
    if planar:
        ang = rng.uniform(0, 2 * np.pi, n_candidates)
        step = np.stack([np.cos(ang), np.sin(ang), np.zeros(n_candidates)], axis=1)
    else:
        step = rng.normal(size=(n_candidates, 3))
        step /= np.linalg.norm(step, axis=1, keepdims=True)
    cand = x[node] + rho[:, None] * step
    cand = np.vstack([x[node], cand[locator.contains(cand)]])
    if len(cand) == 1:
        return False
    far = [(x[parent[node]], radius[node])] + [(x[c], radius[c]) for c in kids[node] if c >= 0]
    along = np.linspace(0.125, 1.0, 8)
    others = index(tree[node])
    r_own = max(r for _, r in far)
    wall_reach = r_own + epsilon + 3 * required        # ranks up to 3 more r_a + r_b + eps
    # the spot's own clearance bounds its segments' margin: score the segments of the 8 best
    spot = others.clearance(cand[1:], wall_reach) - r_own - epsilon
    cand = np.vstack([cand[:1], cand[1:][np.argsort(-spot, kind="stable")[:8]]])
    margin = np.full(len(cand), np.inf)
    for end, r in far:
        samples = end + along[None, :, None] * (cand - end)[:, None, :]
        clear = others.clearance(samples.reshape(-1, 3), wall_reach)
        margin = np.minimum(margin, clear.reshape(len(cand), len(along)).min(axis=1) - r - epsilon)
    best = 1 + int(np.argmax(margin[1:]))
    if margin[best] <= (margin[0] if improve_only else 0.0):
        return False
    x[node] = cand[best]
    return True


NEAR_SLACK = 0.05        # radius padding of the incremental intersection check


def repair_intersections(x, parent, tree, fixed, infos, eta, epsilon, planar: bool,
                         locator: MeshLocator, max_rounds: int):
    """Check-and-repair until no two segments of different trees are closer than r_a + r_b + eps."""
    n_repaired = n_terminals_moved = 0
    history = []
    seen: dict[tuple[int, int], int] = {}
    relocated: dict[int, int] = {}          # a terminal is relocated at most 3 times
    stuck: dict[int, int] = {}              # rounds a segment has been in a violation
    dirty = pad = None                      # nodes whose segment moved in the last round; padded radii
    rng = np.random.default_rng(12345)
    margin = 0.25 if planar else 0.5      # extra clearance of a repair, as a fraction of r_a + r_b + eps
    for rnd in range(max_rounds):
        flow, radius, pressure = forest_hydraulics(x, parent, tree, infos, eta)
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
                                   also=(near.a[keep], near.b[keep]), pad=pad)
        if pad is None or len(near.violated()) == 0:     # first round, or confirm the last
            pad = (1 + NEAR_SLACK) * radius
            near = find_violations(x, parent, radius, tree, epsilon, pad=pad)
        viol = near.violated()
        history.append(len(viol))
        if len(viol) == 0:
            log.info("intersections: %d repairs (%d terminals moved) in %d rounds, none left",
                     n_repaired, n_terminals_moved, rnd)
            return x, parent, tree, fixed, flow, radius, pressure, n_repaired, n_terminals_moved, history
        indices: dict[int, SegmentIndex] = {}
        kids = children_table(parent)          # the topology is fixed within a round
        dirty = np.zeros(len(parent), bool)

        def touch(node):
            """Mark the segments that end or start at ``node`` as moved."""
            dirty[node] = True
            dirty[kids[node][kids[node] >= 0]] = True

        def other_trees(i, x=x, parent=parent, radius=radius):
            """Segments of all trees but i at the start of this round (built once per round)."""
            if i not in indices:
                segs = np.flatnonzero((parent >= 0) & (tree != i))
                indices[i] = SegmentIndex(x[parent[segs]].copy(), x[segs].copy(), radius[segs])
            return indices[i]

        # one repair per segment and round: the segment with the worse deficit moves
        for seg in np.unique(np.concatenate([viol.a, viol.b])).tolist():
            stuck[seg] = stuck.get(seg, 0) + 1
        deficit = viol.required - viol.distance
        order = np.argsort(-deficit)
        pa, pb = x[parent[viol.a]], x[parent[viol.b]]
        ca = pa + viol.s[:, None] * (x[viol.a] - pa)
        cb = pb + viol.t[:, None] * (x[viol.b] - pb)
        split_seg, split_s, split_off = [], [], []
        for i in order:
            a, b, s, t = int(viol.a[i]), int(viol.b[i]), viol.s[i], viol.t[i]
            if dirty[a] or dirty[b]:          # moved already in this round
                continue
            # move the thinner vessel, but never at a fixed node (terminal or root) if avoidable
            cand = []
            for m, sm, away in ((a, s, ca[i] - cb[i]), (b, t, cb[i] - ca[i])):
                node = parent[m] if sm <= 1e-6 else (m if sm >= 1 - 1e-6 else -1)
                pinned = node >= 0 and (fixed[node] or parent[node] < 0)
                cand.append((pinned, radius[m], m, sm, node, away))
            cand.sort(key=lambda c: (c[0], c[1]))
            key = (min(a, b), max(a, b))
            seen[key] = seen.get(key, 0) + 1
            # (3D only: in a crowded plane a moved terminal's own segment finds new neighbours)
            thick = not planar and max(radius[a], radius[b]) > 3.0 * min(radius[a], radius[b])
            if not planar and max(stuck[a], stuck[b]) > 4:
                # a thin vessel that pushing does not free (typically threaded between two
                # vessels of the other tree): move its node nearest the contact to the
                # clearest spot around, step by step
                m, sm = (a, s) if radius[a] <= radius[b] else (b, t)
                ends = [int(parent[m]), m] if sm < 0.5 else [m, int(parent[m])]
                ends = [e for e in ends if not fixed[e] and parent[e] >= 0]
                if ends and _relocate_node(x, parent, kids, tree, radius, ends[0], viol.required[i],
                                           epsilon, planar, locator, rng, other_trees,
                                           reach=4.0 * (1 + max(stuck[a], stuck[b]) // 10),
                                           improve_only=True):
                    touch(ends[0])
                    n_repaired += 1
                    continue
            if seen[key] > 2 or thick:
                # a terminal by a much thicker vessel, or moving the vessels did not help
                # twice: relocate the terminal to a clear spot nearby
                terms = [c for c in cand if c[0] and c[4] >= 0 and parent[c[4]] >= 0]
                if terms and relocated.get(terms[0][4], 0) < 3 and _relocate_node(
                        x, parent, kids, tree, radius, terms[0][4], viol.required[i], epsilon,
                        planar, locator, rng, other_trees):
                    relocated[terms[0][4]] = relocated.get(terms[0][4], 0) + 1
                    touch(terms[0][4])
                    n_repaired += 1
                    n_terminals_moved += 1
                    continue
            extra = margin * (1 + seen[key] // 3)      # escalate for pairs that keep coming back
            for pinned, _, m, sm, at_node, away in cand:
                lateral = away * np.array([1.0, 1.0, 0.0]) if planar else away   # terminals stay in the plane
                if pinned and parent[at_node] >= 0 and np.linalg.norm(lateral) > 1e-12:
                    # a terminal too close to the other vessel: move the terminal itself
                    target = x[at_node] + (deficit[i] + extra * viol.required[i]) * lateral / np.linalg.norm(lateral)
                    if locator.contains(target[None])[0]:
                        x[at_node] = target
                        touch(at_node)
                        n_repaired += 1
                        n_terminals_moved += 1
                        break
                    continue
                if pinned:                         # a root: step off it
                    sm = float(np.clip(sm, 0.1, 0.9))
                    at_node = -1
                if planar:
                    sign = 1.0 if infos[tree[m]].kind == "supply" else -1.0
                    if abs(away[2]) > 1e-12:
                        sign = float(np.sign(away[2]))
                    direction = np.array([0.0, 0.0, sign])
                else:
                    norm = np.linalg.norm(away)
                    other = b if m == a else a
                    if norm > 1e-12:
                        direction = away / norm
                    else:
                        direction = np.cross(x[m] - x[parent[m]], x[other] - x[parent[other]])
                        direction /= max(np.linalg.norm(direction), 1e-300)
                amount = (deficit[i] + extra * viol.required[i]) * direction
                base = x[at_node] if at_node >= 0 else x[parent[m]] + sm * (x[m] - x[parent[m]])
                if not planar and not locator.contains((base + amount)[None])[0]:
                    continue
                if at_node >= 0:
                    x[at_node] = base + amount
                    touch(at_node)
                else:
                    split_seg.append(m)
                    split_s.append(sm)
                    split_off.append(amount)
                    dirty[m] = True
                n_repaired += 1
                break
        x, parent, tree, fixed = _split_many(x, parent, tree, fixed, split_seg, split_s,
                                             np.reshape(split_off, (-1, 3)))
        dirty = np.concatenate([dirty, np.ones(len(split_seg), bool)])     # the new segments
        if rnd % 5 == 0 or len(viol) < 20:
            log.info("intersection repair round %d: %d violations", rnd + 1, len(viol))
    raise TreeError(f"intersections remain after trees.repair_rounds = {max_rounds} rounds "
                    f"({history[-1]} left; history {history[-10:]})")


def separate_planar(x, parent, tree, fixed, radius, infos, epsilon):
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


def build_forest(mesh: Mesh, domain: dict, cfg: dict) -> Forest:
    """All trees of ``trees`` config ``cfg`` in ``mesh`` (domain config ``domain``)."""
    t_start = time.perf_counter()
    locator = MeshLocator(mesh)
    eta, m_b, eps = cfg["eta"], cfg["m_b"], cfg["clearance"]
    names = list(cfg["networks"])
    infos, roots, per_kind = [], [], {"supply": 0, "drain": 0}
    for name in names:
        net = cfg["networks"][name]
        root = np.asarray(net["root"], float) if net["root"] is not None else \
            default_root(domain, net["kind"], per_kind[net["kind"]])
        per_kind[net["kind"]] += 1
        roots.append(_place_root(name, root, locator, domain["mesh_size"]))
        infos.append(TreeInfo(name=name, kind=net["kind"], root_pressure=float(net["root_pressure"]),
                              pressure_drop=float(net["pressure_drop"]), flow=float(net["flow"]),
                              n_terminals=int(net["terminals"])))
    r_term = np.array([murray_radius(t.flow / t.n_terminals, eta, m_b) for t in infos])
    r_root = np.array([murray_radius(t.flow, eta, m_b) for t in infos])
    # Murray-radius estimates; final terminal radii come out up to ~2x larger. A 2D domain
    # is too crowded at paper scale for more than 1.1x, a 3D one has room for 2.5x.
    k = 1.1 if mesh.dim == 2 else 2.5
    min_sep = k * (r_term[:, None] + r_term[None, :]) + eps
    root_clear = k * (r_term[:, None] + r_root[None, :]) + eps
    rng = seeded_rng(cfg["seed"], "terminals")
    terminals = sample_terminals(locator, [t.n_terminals for t in infos], min_sep, rng,
                                 roots, root_clear)

    builds = []
    for i, (info, root, term) in enumerate(zip(infos, roots, terminals)):
        b = optimise_tree(root, term, info.flow, eta, m_b, cfg, seed=cfg["seed"] * 1000 + i,
                          name=info.name)
        b.report["short_segments_left"] = enforce_min_length(b.x, b.parent, b.fixed, cfg["min_length"])
        if mesh.dim == 3:
            b.report["outside_segments_left"] = pull_inside(b.x, b.parent, b.fixed, locator,
                                                            spacing=0.5 * domain["mesh_size"])
            if b.report["outside_segments_left"]:
                raise TreeError(f"tree {info.name}: {b.report['outside_segments_left']} segments "
                                "leave the domain after repair")
        builds.append(b)
    x, parent, tree, fixed = _assemble(builds)
    planar = mesh.dim == 2
    if planar and len(infos) > 1:
        _, radius, _ = forest_hydraulics(x, parent, tree, infos, eta)
        x = separate_planar(x, parent, tree, fixed, radius, infos, eps)
    t_repair = time.perf_counter()
    x, parent, tree, fixed, flow, radius, pressure, repaired, moved_terminals, history = \
        repair_intersections(x, parent, tree, fixed, infos, eta, eps, planar, locator,
                             cfg["repair_rounds"])

    checks = check_hydraulics(x, parent, Hydraulics(flow, radius, pressure), eta)
    seg = parent >= 0
    ell = np.zeros(len(parent))
    ell[seg] = np.linalg.norm(x[seg] - x[parent[seg]], axis=1)
    new_infos = []
    for i, (info, b) in enumerate(zip(infos, builds)):
        mine = (tree == i) & seg
        power = segment_power(ell[mine], radius[mine], flow[mine], eta, m_b)
        attrs = dict(b.report, eta=eta, m_b=m_b, seed=int(cfg["seed"]),
                     power_final=float(power.sum()), n_nodes=int(np.sum(tree == i)),
                     n_segments=int(mine.sum()))
        new_infos.append(TreeInfo(**{**info.__dict__, "attrs": attrs}))
    forest_attrs = dict(checks, intersections_repaired=int(repaired),
                        terminals_moved=int(moved_terminals),
                        repair_rounds=len(history) - 1, violation_history=history,
                        clearance=eps, planar=int(planar),
                        time_repair_s=time.perf_counter() - t_repair,
                        time_total_s=time.perf_counter() - t_start)
    return Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow,
                  pressure=pressure, active=np.ones(len(parent), bool), trees=tuple(new_infos),
                  attrs=forest_attrs)
