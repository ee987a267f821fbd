"""The trees step: sample terminals, build, optimise and separate all trees of a case.

Per tree (paper, Algorithmic framework): N terminals sampled uniformly in the mesh ->
hierarchical initial topology -> global geometry -> rounds of simulated-annealing
swaps, each followed by the global geometry -> minimum lengths.
Then, for all trees together: final hydraulics, and check-and-repair of inter-tree
intersections (excursion nodes; for a 2D domain the trees first move apart in z) until
none is left, recomputing the hydraulics after every repair.

In a 3D domain every step keeps the segments inside the organ (:mod:`.containment`): the
initial topology groups terminals by in-organ distance when the organ is not convex, and no
step takes a segment outside; segments outside from the start are routed through the tissue.
A final check with the mesh locator, independent of the grid the steps use, samples every
segment at mesh_size / 4; a forest that fails it is never returned.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.spatial import cKDTree

from ..logs import get_logger
from ..mesh.cell_grid import CellGrid, boundary_faces
from ..mesh.domain import Mesh
from ..mesh.liver import HEPATIC_VEIN_OUTLET, HILUM, ROOT_STEP
from ..mesh.locate import MeshLocator
from ..seeding import rng as seeded_rng, stream_seed
from .annealing import anneal
from .containment import TissueGraph, contained_geometry, outside_segments, route_segments, undo_outside
from .forest import Forest, TreeError, TreeInfo, levels, subtree_terminal_counts
from .geodesic import hull_ratio, organ_coordinates
from .geometry import optimize_geometry, weighted_length
from .hydraulics import Hydraulics, check_hydraulics, forest_hydraulics
from .power import murray_radius, segment_power, weight_coefficient
from .repair import repair_intersections, separate_planar
from .topology import hierarchical_tree

log = get_logger(__name__)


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
        return base + ROOT_STEP[kind] * index * domain["liver_scale"]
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
    d, near = _nearest_boundary_node(locator.mesh, root)
    raise TreeError(f"trees.networks.{name}.root = {root.tolist()} lies outside the domain, {d:.3g} mm from the "
                    f"mesh's nearest boundary node {np.round(near, 1).tolist()} (nearest cell centre {dist:.3g} "
                    f"mm away); a root may lie at most domain.mesh_size = {mesh_size:g} mm outside: put it on "
                    "the organ's surface where the vessel enters")


def _nearest_boundary_node(mesh: Mesh, point: np.ndarray) -> tuple[float, np.ndarray]:
    """Distance [mm] from ``point`` to the nearest node on the mesh's boundary, and that node (3,)."""
    nodes = mesh.points[np.unique(boundary_faces(mesh.cells))][:, : mesh.dim]
    d, j = cKDTree(nodes).query(point[: mesh.dim])
    return float(d), np.pad(nodes[j], (0, 3 - mesh.dim))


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
                  cfg: dict, seed: int, name: str, grid: CellGrid | None = None,
                  split_coords: np.ndarray | None = None, slot=nullcontext) -> TreeBuild:
    """Topology and geometry of one tree (power-optimal at Murray radii), positions in mm.

    With a ``grid`` no step takes a segment outside the domain;
    ``split_coords`` are the terminals' coordinates for the initial grouping; every step (topology,
    each geometry and annealing pass) runs inside ``with slot():`` (see :class:`Slots`).
    """
    t0 = time.perf_counter()
    with slot():
        x, parent, fixed = hierarchical_tree(root, terminals, split_coords,
                                             inside=None if grid is None else grid.contains)
    t_topology = time.perf_counter() - t0
    n_term = len(terminals)
    scale = weight_coefficient(eta, m_b) * (flow / n_term) ** (2.0 / 3.0)
    gcfg, acfg = cfg["geometry"], cfg["annealing"]
    delta = cfg["min_length"]
    lv = levels(parent)
    nt, w = _weights(parent, lv, scale)
    report = {"f_initial": weighted_length(x, parent, w), "geometry_nodes_held": []}
    seconds = {"geometry": 0.0, "annealing": 0.0}

    def geometry(x, parent, w, lv):
        with slot():
            t = time.perf_counter()
            if grid is None:
                g = optimize_geometry(x, parent, w, fixed, gcfg["tol"], gcfg["max_iter"], delta, lv)
            else:
                g, held = contained_geometry(x, parent, w, fixed, grid, gcfg["tol"], gcfg["max_iter"], delta, lv)
                report["geometry_nodes_held"].append(held)
            seconds["geometry"] += time.perf_counter() - t
        return g

    g = geometry(x, parent, w, lv)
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
        with slot():
            t_anneal = time.perf_counter()
            a = anneal(x, parent, nt, ~fixed, scale, int(acfg["swaps_per_node"] * len(parent)),
                       acfg["t_start"] * mean_seg * factor, acfg["t_end"] * mean_seg * factor,
                       acfg["neighbours"], stream_seed(seed, "annealing", name, k), acfg["relocate"],
                       grid=grid)
            seconds["annealing"] += time.perf_counter() - t_anneal
        parent, x = a.parent, a.position
        lv = levels(parent)
        nt, w = _weights(parent, lv, scale)
        f_swapped = weighted_length(x, parent, w)
        g = geometry(x, parent, w, lv)
        x = g.position
        accepted += a.accepted
        report["geometry_iterations"].append(g.iterations)
        log.info("%s: annealing round %d/%d: %d valid swaps, %d accepted, f %.6g -> %.6g uW "
                 "after geometry (%.1f s)", name, k + 1, acfg["rounds"], a.valid, a.accepted,
                 f_swapped, weighted_length(x, parent, w), time.perf_counter() - t1)
    report["f_annealed"] = weighted_length(x, parent, w)
    report["swaps_accepted"] = accepted
    report["time_optimise_s"] = time.perf_counter() - t0
    report.update(time_topology_s=t_topology, time_geometry_s=seconds["geometry"],
                  time_annealing_s=seconds["annealing"])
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


class _Lazy:
    """A value built on first use, once, also when several threads ask at the same time."""

    def __init__(self, make):
        self._make, self._value, self._lock = make, None, threading.Lock()

    def __call__(self):
        with self._lock:
            if self._value is None:
                self._value = self._make()
            return self._value


class Slots:
    """At most ``n`` steps at once, granted in the order they were asked for (no thread can overtake
    one that waits); ``with slots(account):`` adds the seconds waited to account["time_waiting_s"]."""

    def __init__(self, n: int):
        self.free, self.queue, self.cond = int(n), deque(), threading.Condition()

    @contextmanager
    def __call__(self, account: dict | None = None):
        t = time.perf_counter()
        me = object()
        with self.cond:
            self.queue.append(me)
            while self.queue[0] is not me or self.free == 0:
                self.cond.wait()
            self.queue.popleft()
            self.free -= 1
            self.cond.notify_all()
        if account is not None:
            account["time_waiting_s"] = account.get("time_waiting_s", 0.0) + time.perf_counter() - t
        try:
            yield
        finally:
            with self.cond:
                self.free += 1
                self.cond.notify_all()


FINAL_CHECKS = 4     # rounds of final containment check, routing and intersection repair


def _geodesic_topology(mesh: Mesh, choice: str) -> bool:
    if choice == "auto":
        return mesh.dim == 3 and hull_ratio(mesh) > 1.01
    return choice == "geodesic"


def build_forest(mesh: Mesh, domain: dict, cfg: dict, workers: int = 1) -> Forest:
    """All trees of ``trees`` config ``cfg`` in ``mesh`` (domain config ``domain``).

    Up to ``workers`` tree optimisation steps run at once (one thread per tree); the forest is the same
    for any number.
    """
    t_start = time.perf_counter()
    locator = MeshLocator(mesh)
    eta, m_b, eps = cfg["eta"], cfg["m_b"], cfg["clearance"]
    names = list(cfg["networks"])
    kinds = [cfg["networks"][n]["kind"] for n in names]
    if mesh.dim == 2 and max(kinds.count("supply"), kinds.count("drain")) > 1:
        twice = next(k for k in ("supply", "drain") if kinds.count(k) > 1)
        raise TreeError(f"trees.networks: {', '.join(n for n, k in zip(names, kinds) if k == twice)} are all "
                        f"{twice} trees, but on a 2D domain the supplying trees lie above and the draining ones "
                        "below the plane (separate_planar), so there is room for one tree of each kind; use a 3D "
                        "domain for several")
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
    t_sampling = time.perf_counter() - t_start

    grid = CellGrid.from_mesh(mesh) if mesh.dim == 3 else None
    spacing = 0.25 * domain["mesh_size"]       # of the final, sampled check
    geodesic = _geodesic_topology(mesh, cfg["initial_topology"])
    tissue = _Lazy(lambda: TissueGraph.from_mesh(mesh))

    workers = max(1, min(int(workers), len(infos)))
    slot = Slots(workers)

    def build(i: int) -> TreeBuild:
        info, root, term = infos[i], roots[i], terminals[i]
        waited = {"time_waiting_s": 0.0}
        step = partial(slot, waited)
        with step():
            coords = organ_coordinates(mesh, grid, term) if geodesic else None
        b = optimise_tree(root, term, info.flow, eta, m_b, cfg, seed=cfg["seed"], name=info.name,
                          grid=grid, split_coords=coords, slot=step)
        with step():
            before = b.x.copy()
            b.report["short_segments_left"] = enforce_min_length(b.x, b.parent, b.fixed, cfg["min_length"])
            if grid is not None:
                undo_outside(b.x, before, b.parent, grid)
                out = outside_segments(b.x, b.parent, grid)
                if len(out):
                    b.x, b.parent, src = route_segments(b.x, b.parent, out, tissue(), grid)
                    b.fixed = np.concatenate([b.fixed, np.zeros(len(src), bool)])
                b.report["segments_routed"] = int(len(out))
                log.info("%s: topology %s, %d segments routed through the tissue, %s nodes held by the "
                         "organ wall in the geometry passes", info.name, "geodesic" if geodesic else "euclidean",
                         len(out), b.report["geometry_nodes_held"])
        b.report.update(waited)
        return b

    t_optimise = time.perf_counter()
    if workers == 1:
        builds = [build(i) for i in range(len(infos))]
    else:
        # every tree has its own thread, and up to ``workers`` of their steps run at once, granted in
        # turn, so that all workers stay busy until the end (3 trees on 2 workers: no tree runs alone);
        # the trees are independent and their kernels release the GIL; each tree's result does not
        # depend on the thread it ran in (numba keeps one random state per thread, seeded per call)
        with ThreadPoolExecutor(max_workers=len(infos), thread_name_prefix="tree") as pool:
            builds = list(pool.map(build, range(len(infos))))
    t_optimise = time.perf_counter() - t_optimise
    x, parent, tree, fixed = _assemble(builds)
    planar = mesh.dim == 2
    if planar and len(infos) > 1:
        _, radius, _ = forest_hydraulics(x, parent, tree, infos, eta)
        x = separate_planar(x, parent, fixed, tree, radius, infos, eps)
    t_repair = time.perf_counter()
    repair_rng = seeded_rng(cfg["seed"], "repair")
    repair_costs: dict[str, float] = {}
    for attempt in range(FINAL_CHECKS):
        rep = repair_intersections(x, parent, tree, fixed, infos, eta, eps, planar, locator, cfg["repair_rounds"],
                                   repair_rng, grid=grid)
        x, parent, tree, fixed = rep.x, rep.parent, rep.tree, rep.fixed
        for key, value in rep.timing.items():
            repair_costs[key] = repair_costs.get(key, 0) + value
        if grid is None:
            break
        seg = np.flatnonzero(parent >= 0)
        out = seg[~(grid.segments_inside(x[parent[seg]], x[seg])
                    & locator.segments_inside(x[parent[seg]], x[seg], spacing))]
        if len(out) == 0:
            break
        if attempt == FINAL_CHECKS - 1:
            raise TreeError(f"{len(out)} segments leave the domain (trees "
                            f"{sorted({infos[t].name for t in tree[out]})}) after {FINAL_CHECKS} rounds of "
                            "routing and intersection repair; the forest is not written")
        log.info("final check: %d segments outside, routed through the tissue", len(out))
        x, parent, src = route_segments(x, parent, out, tissue(), grid)
        tree = np.concatenate([tree, tree[src]])
        fixed = np.concatenate([fixed, np.zeros(len(src), bool)])
    flow, radius, pressure = rep.flow, rep.radius, rep.pressure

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
    forest_attrs = dict(checks, intersections_repaired=int(rep.n_repaired),
                        terminals_moved=int(rep.n_terminals_moved),
                        repair_rounds=len(rep.history) - 1, violation_history=rep.history,
                        clearance=eps, planar=int(planar),
                        time_sampling_s=t_sampling, time_optimise_s=t_optimise,
                        optimise_workers=workers, time_repair_s=time.perf_counter() - t_repair,
                        **{f"repair_{key}": value for key, value in repair_costs.items()},
                        time_total_s=time.perf_counter() - t_start)
    return Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow,
                  pressure=pressure, active=np.ones(len(parent), bool), trees=tuple(new_infos),
                  attrs=forest_attrs)
