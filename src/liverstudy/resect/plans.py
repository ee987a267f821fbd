"""Cut plans: what `resection.plan` names, turned into the removed region of one cut.

A plan is a plane (point, normal), moved as a family by numbers a sweep can vary (``offset`` mm
along the normal, ``tilt_deg`` and ``azimuth_deg`` turning the normal about ``pivot``), a set
of Couinaud segments (``segments: [2, 3]``, the built-in liver's geometric labels), or a set of
perfusion territories of `resection.territory_tree` (``territories: [2, 3]``, trees/territories.py).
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
from .cut import ResectionError, plane_indicator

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
class Cut:
    """The removed region of one cut: a plane {(x - point) . normal > 0}, a set of segments or of territories."""

    name: str
    point: np.ndarray | None = None       # mm, on the (moved) plane
    normal: np.ndarray | None = None      # unit, into the removed part
    segments: tuple[int, ...] = ()        # Couinaud segments removed
    territories: tuple[int, ...] = ()     # perfusion territories removed

    @property
    def is_plane(self) -> bool:
        return self.normal is not None

    def indicator(self, domain: dict,
                  territories: Territories | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """removed(x) for points (..., 2 | 3) [mm]; a territory plan needs the ``territories`` of the forest."""
        if self.is_plane:
            return plane_indicator(self.point, self.normal)
        if self.territories:
            if territories is None:
                raise ResectionError(f"resection plan {self.name!r} removes territories: they need the trees")
            wanted_territories = np.array(self.territories)
            return lambda x: np.isin(territories.of(x), wanted_territories)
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
        if self.is_plane:
            return {"plan": self.name, "point": self.point.tolist(), "normal": self.normal.tolist()}
        if self.territories:
            return {"plan": self.name, "territories": list(self.territories)}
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
