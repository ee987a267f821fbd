"""Cut plans: what `resection.plan` names, turned into the removed region of one cut.

A plan is a plane (point, normal), moved as a family by numbers a sweep can vary (``offset`` mm
along the normal, ``tilt_deg`` and ``azimuth_deg`` turning the normal about ``pivot``), a set
of Couinaud segments (``segments: [2, 3]``, the built-in liver's geometric labels), or a set of
perfusion territories of `resection.territory_tree` (``territories: [2, 3]``, trees/territories.py), or
a tumour (``tumour: {center, radius, margin}``) resected anatomically (the territories that hold
tumour + margin) or by the plane that removes tumour + margin and the least tissue (``method: plane``).
The built-in organ brings the resections surgeons
name (:data:`LIVER_PLANS`); `resection.plans` adds or replaces plans by name. Without
`resection.plan` the cut is `resection.plane` moved by the same numbers.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..mesh import liver
from ..trees.territories import Territories
from .cut import ResectionError, plane_indicator, territory_indicator

#: resections of the built-in organ (domain.kind = liver) by the Couinaud segments they remove
LIVER_PLANS = {
    "left-lateral-sectionectomy": [2, 3],
    "left-hepatectomy": [2, 3, 4],
    "right-hepatectomy": [5, 6, 7, 8],
    "extended-right-hepatectomy": [4, 5, 6, 7, 8],
}
#: the numbers that move a plane (family parameters), in a plan or in `resection`
FAMILY = ("offset", "tilt_deg", "azimuth_deg")


@dataclass(frozen=True)
class Tumour:
    """A ball to resect with a margin: centre [mm], radius [mm], margin [mm], method anatomical | plane."""

    center: np.ndarray
    radius: float
    margin: float
    method: str

    @property
    def reach(self) -> float:
        """Radius of tumour + margin [mm]."""
        return self.radius + self.margin

    def describe(self) -> dict:
        return {"center": self.center.tolist(), "radius": self.radius, "margin": self.margin,
                "method": self.method}


def ball_points(center: np.ndarray, radius: float, spacing: float, dim: int) -> np.ndarray:
    """The centre and the points of a grid of ``spacing`` [mm] inside the ball (disk in 2D) [mm]."""
    n = int(np.ceil(radius / spacing))
    axis = np.arange(-n, n + 1) * spacing
    grid = np.stack(np.meshgrid(*[axis] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    grid = grid[np.linalg.norm(grid, axis=1) <= radius]
    return center[:dim] + np.vstack([np.zeros((1, dim)), grid])


def directions(dim: int, n: int) -> np.ndarray:
    """n unit vectors spread evenly over the sphere (Fibonacci lattice) or the circle (z = 0), (n, 3)."""
    i = np.arange(n) + 0.5
    if dim == 2:
        a = 2 * np.pi * i / n
        return np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    z = 1 - 2 * i / n
    a = np.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def least_tissue_plane(tumour: Tumour, centroids: np.ndarray, volumes: np.ndarray, keep: np.ndarray,
                       n_directions: int = 2000) -> tuple[np.ndarray, np.ndarray, float]:
    """(point, unit normal, removed volume [mm^3]) of the plane tangent to tumour + margin, on the far side of
    the ball from the removed part, that removes the least cell volume and none of the ``keep`` points (the
    trees' roots): the best of ``n_directions`` normals spread over the sphere and the coordinate axes, then a
    pattern search around it with halving steps down to 0.01 degrees."""
    dim = centroids.shape[1]
    c = tumour.center[:dim]

    def cost(n: np.ndarray) -> np.ndarray:
        """Removed volume per normal (k, dim); inf where a keep point would go."""
        level = n @ c - tumour.reach                 # removed: x . n > level
        vol = np.concatenate([volumes @ ((centroids @ n[i:i + 16].T) > level[i:i + 16])
                              for i in range(0, len(n), 16)])
        return np.where(((keep[:, :dim] @ n.T) > level).any(axis=0), np.inf, vol)

    candidates = np.vstack([directions(dim, n_directions)[:, :dim], np.eye(dim), -np.eye(dim)])
    costs = cost(candidates)
    if not np.isfinite(costs).any():
        raise ResectionError(f"no plane removes the tumour at {c.tolist()} with its margin ({tumour.reach:g} mm) "
                             "without removing a tree's root")
    best, best_cost = candidates[np.argmin(costs)], float(costs.min())
    step = np.sqrt(4 * np.pi / n_directions) if dim == 3 else np.pi / n_directions
    while step > np.radians(0.01):
        tangent = _tangents(best)
        trial = np.cos(step) * best + np.sin(step) * tangent
        trial /= np.linalg.norm(trial, axis=1, keepdims=True)
        trial_cost = cost(trial)
        if trial_cost.min() < best_cost:
            best, best_cost = trial[np.argmin(trial_cost)], float(trial_cost.min())
        else:
            step /= 2
    normal = np.zeros(3)
    normal[:dim] = best
    point = np.zeros(3)
    point[:dim] = c - tumour.reach * best
    return point, normal, best_cost


def _tangents(n: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to the unit vector n: 2 in 2D, 8 (every 45 degrees) in 3D."""
    if len(n) == 2:
        return np.array([[-n[1], n[0]], [n[1], -n[0]]])
    e1 = np.cross(n, np.eye(3)[np.argmin(np.abs(n))])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a = np.radians(np.arange(0, 360, 45))
    return np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2


@dataclass(frozen=True)
class Cut:
    """The removed region of one cut: a plane {(x - point) . normal > 0}, a set of segments or of territories."""

    name: str
    point: np.ndarray | None = None       # mm, on the (moved) plane
    normal: np.ndarray | None = None      # unit, into the removed part
    segments: tuple[int, ...] = ()        # Couinaud segments removed
    territories: tuple[int, ...] = ()     # perfusion territories removed
    tumour: Tumour | None = None          # what the cut removes with its margin (then a plane or territories)

    @property
    def is_plane(self) -> bool:
        return self.normal is not None

    def for_tumour(self, territories: Territories | None, centroids: np.ndarray, volumes: np.ndarray,
                   roots: np.ndarray, spacing: float) -> "Cut":
        """The cut of a tumour plan: the territories holding tumour + margin (points of a grid of ``spacing``
        mm in the ball), or the least-tissue plane; raises where the ball misses the organ's cells."""
        t = self.tumour
        dim = centroids.shape[1]
        if not (np.linalg.norm(centroids - t.center[:dim], axis=1) <= t.reach + spacing).any():
            raise ResectionError(f"resection plan {self.name!r}: the tumour at {t.center.tolist()} with its "
                                 f"margin ({t.reach:g} mm) lies outside the organ")
        if t.method == "plane":
            point, normal, _ = least_tissue_plane(t, centroids, volumes, roots)
            return Cut(self.name, point=point, normal=normal, tumour=t)
        if territories is None:
            raise ResectionError(f"resection plan {self.name!r} resects its tumour anatomically: that needs the "
                                 "territories of 'resection.territory_tree' (or method: plane)")
        held = np.unique(territories.of(ball_points(t.center, t.reach, spacing, dim)))
        return Cut(self.name, territories=tuple(int(k) for k in held), tumour=t)

    def indicator(self, domain: dict, territories: Territories | None = None,
                  centroids: np.ndarray | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """removed(x) for points (..., 2 | 3) [mm]; a territory plan needs the ``territories`` of the forest on
        the cells of ``centroids`` (it removes whole cells)."""
        if self.is_plane:
            return plane_indicator(self.point, self.normal)
        if self.territories:
            if territories is None:
                raise ResectionError(f"resection plan {self.name!r} removes territories: they need the trees")
            return territory_indicator(territories, self.territories, centroids)
        if domain["kind"] != "liver":
            raise ResectionError(f"resection plan {self.name!r} removes segments {list(self.segments)}: segment "
                                 f"labels exist on the built-in liver only (domain.kind = liver), not on "
                                 f"domain.kind = {domain['kind']}; use a plane plan")
        wanted = np.array(self.segments)

        def removed(x):
            x = np.asarray(x, float)
            flat = x.reshape(-1, x.shape[-1])
            inside = np.isin(liver.couinaud_segments(flat, domain["liver_scale"]), wanted)
            return inside.reshape(x.shape[:-1])
        return removed

    def describe(self) -> dict:
        """JSON-able record for provenance."""
        tumour = {} if self.tumour is None else {"tumour": self.tumour.describe()}
        if self.is_plane:
            return {"plan": self.name, "point": self.point.tolist(), "normal": self.normal.tolist(), **tumour}
        if self.territories:
            return {"plan": self.name, "territories": list(self.territories), **tumour}
        return {"plan": self.name, "segments": list(self.segments)}

    def what(self) -> str:
        """The removed region in words, for messages."""
        if self.is_plane:
            return f"point {np.round(self.point, 6).tolist()}, normal {np.round(self.normal, 6).tolist()}"
        if self.territories:
            return f"territories {list(self.territories)}"
        return f"segments {list(self.segments)}"


def moved_plane(point, normal, offset: float = 0.0, tilt_deg: float = 0.0, azimuth_deg: float = 0.0,
                pivot=None) -> tuple[np.ndarray, np.ndarray]:
    """(point, unit normal) of a plane tilted by ``tilt_deg`` about ``pivot`` (default: ``point``), then shifted
    by ``offset`` mm along its new normal.

    The normal n turns towards cos(azimuth) e1 + sin(azimuth) e2, where e1 = n x a / |n x a| with a the
    coordinate axis least aligned with n, and e2 = n x e1.
    """
    n = np.asarray(normal, float)
    if not np.linalg.norm(n) > 0:
        raise ResectionError("a cut plane's normal must not be zero")
    n = n / np.linalg.norm(n)
    a = np.eye(3)[np.argmin(np.abs(n))]
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    t, az = np.radians(tilt_deg), np.radians(azimuth_deg)
    n_new = np.cos(t) * n + np.sin(t) * (np.cos(az) * e1 + np.sin(az) * e2)
    p = np.asarray(point if pivot is None else pivot, float)
    if pivot is not None:             # the pivot's offset from the given plane is kept
        p = p + ((np.asarray(point, float) - p) @ n) * n_new
    return p + offset * n_new, n_new


def known_plans(resection: dict, domain: dict) -> dict:
    """Plan name -> plan dict: the built-in organ's resections, then `resection.plans` (which win)."""
    plans = {k: {"segments": v} for k, v in LIVER_PLANS.items()} if domain["kind"] == "liver" else {}
    return {**plans, **(resection.get("plans") or {})}


def selected_plan(resection: dict, domain: dict) -> tuple[str, dict | None]:
    """(name, plan dict) of the cut `resection` asks for; ``("plane", None)`` without `resection.plan`."""
    name = resection.get("plan")
    if name is None:
        return "plane", None
    plans = known_plans(resection, domain)
    if name not in plans:
        raise ResectionError(f"'resection.plan' = {name!r} is not a known plan; known: {', '.join(sorted(plans))} "
                             "(add it under resection.plans)")
    return name, plans[name]


def resolve_cut(resection: dict, domain: dict) -> Cut | None:
    """The cut `resection` describes (None: no cut). The section's offset, tilt_deg and azimuth_deg add to a
    plane plan's own, so a sweep over them moves the named plane."""
    name, plan = selected_plan(resection, domain)
    source = plan if plan is not None else {"plane": resection["plane"], "pivot": resection.get("pivot")}
    if plan is not None and "tumour" in plan:
        if any(resection.get(k) for k in FAMILY):
            raise ResectionError(f"resection plan {name!r} removes a tumour: 'resection.offset', 'tilt_deg' "
                                 "and 'azimuth_deg' move planes only")
        t = plan["tumour"]
        return Cut(name, tumour=Tumour(np.asarray(t["center"], float), float(t["radius"]), float(t["margin"]),
                                       t["method"]))
    for labels in ("segments", "territories"):
        if plan is not None and labels in plan:
            if any(resection.get(k) for k in FAMILY):
                raise ResectionError(f"resection plan {name!r} removes {labels}: 'resection.offset', 'tilt_deg' "
                                     "and 'azimuth_deg' move planes only")
            return Cut(name, **{labels: tuple(int(s) for s in plan[labels])})
    plane = source.get("plane")
    if plane is None:
        return None
    moves = {k: float(source.get(k, 0.0) or 0.0) + float(resection.get(k, 0.0) or 0.0) for k in FAMILY}
    point, normal = moved_plane(plane["point"], plane["normal"], pivot=source.get("pivot"), **moves)
    return Cut(name, point=point, normal=normal)


def resection_of_run(resection: dict, domain: dict) -> dict:
    """`resection` with only the plan it selects: what a resect job's result depends on (so adding a plan to
    `resection.plans` reruns nothing that exists)."""
    out = {k: v for k, v in resection.items() if k != "plans"}
    name = resection.get("plan")
    if name is not None:
        out["plans"] = {name: known_plans(resection, domain).get(name)}
    return out
