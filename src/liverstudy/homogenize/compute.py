"""Homogenization: per-cell permeabilities, perfusion coefficients, sources and sinks.

For the averaging volume (AV) of radius R at every cell centroid (a ball in 3D; in 2D a
disk times 1 mm, V_AV = pi R^2 * 1 mm, in-plane components) and each compartment
(supply, drain; or one per tree) of lower-hierarchy segments (paper, Estimation of permeability tensors):

    K = pi / (8 eta V_AV) sum_a r_a^4 dx_a (x) dx_a / l_a     (segments clipped to the AV)
    p_bar = sum_a p_a V_a / sum_a V_a,  p_a = (p_u + p_v) / 2, V_a = pi r_a^2 l_a (clipped)
    q_bar = (1 / V_AV) sum of the flows of the terminal segments whose terminal lies in the AV
    beta = q_bar / |p_bar - p_micro|   (0 where the AV holds no lower segment)

with p_micro the flow-weighted terminal pressure of the compartment's trees: p_root - dp
for supplying trees (paper), p_root + dp for draining trees (the same rule on the
draining side). theta_in spreads the resolved supplying outlets' flows, normalised
exactly (sources.py), times the forest's ``source_factor`` (1; resection.inflow_factor for
resection.vessel_response = source_only); the sink theta_out = -beta_out (p_drain - p_out) spreads the
resolved draining outlets' flows the same way, with p_out their flow-weighted pressure
and beta_out = theta_out_bar / |p_bar_drain - p_out| (p_micro of the drain compartment
where the AV holds no lower draining segment).
"""
from __future__ import annotations

import math

import numpy as np

from ..mesh.domain import Mesh
from ..trees.forest import Forest
from .averaging import point_sums, segment_sums
from .coefficients import Coefficients
from .compartments import Compartment, compartmentalize
from .sources import spread


def av_volume(R: float, dim: int) -> float:
    """V_AV: 4/3 pi R^3 (3D) or pi R^2 x 1 mm (2D)."""
    return 4.0 / 3.0 * math.pi * R**3 if dim == 3 else math.pi * R**2 * 1.0


def _compartment_fields(mesh: Mesh, forest: Forest, comp: Compartment, R: float, eta: float):
    f = forest
    centroids = mesh.centroids()
    d = mesh.dim
    V = av_volume(R, d)
    s = comp.lower
    p0, p1 = f.position[f.parent[s]], f.position[s]
    r = f.radius[s]
    ell = np.linalg.norm(p1 - p0, axis=1)
    vol = math.pi * r**2 * ell
    p_mean = 0.5 * (f.pressure[f.parent[s]] + f.pressure[s])
    T, S = segment_sums(centroids, p0, p1, r**4, np.stack([vol * p_mean, vol], axis=1), R, d)
    K = math.pi / (8.0 * eta * V) * T
    with np.errstate(invalid="ignore", divide="ignore"):
        p_bar = np.where(S[:, 1] > 0, S[:, 0] / S[:, 1], np.nan)
    t = comp.terminals
    q_bar = point_sums(centroids, f.position[t], f.flow[t], R, d)[:, 0] / V
    dp = np.abs(p_bar - comp.micro_pressure)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = np.where(np.isfinite(dp) & (dp > 0), q_bar / dp, 0.0)
    return K, beta, p_bar


def _carries(K: np.ndarray, beta: np.ndarray, name: str, av_radius: float, r_thresh: float) -> np.ndarray:
    """Cells where compartment ``name`` exists (its AV holds lower-hierarchy vessels: K and beta > 0)."""
    ok = (beta > 0) & (np.trace(K, axis1=1, axis2=2) > 0)
    if not ok.any():
        raise ValueError(f"no averaging volume holds lower-hierarchy {name} vessels (radius <= "
                         f"homogenization.r_thresh = {r_thresh:g} mm within homogenization.av_radius = "
                         f"{av_radius:g} mm): raise r_thresh or av_radius, or use more terminals")
    return ok


def _share(displaced: np.ndarray, flow: np.ndarray) -> float:
    """Flow-weighted share of the outlets' Gaussians that had to move to cells where the compartment exists."""
    total = float(np.sum(flow))
    return float(np.sum(displaced * flow)) / total if total else 0.0


def _pressure_range(forest: Forest) -> dict:
    """Lowest and highest node pressure of the active trees [kg mm^-1 s^-2] and the factor on their inflow
    (resection.inflow_factor of a resected forest): the range perfusion must stay in."""
    p = forest.pressure[forest.active & np.isfinite(forest.pressure)]
    return {"tree_pressure_min": float(p.min()), "tree_pressure_max": float(p.max()),
            "tree_inflow_factor": float(forest.attrs.get("inflow_factor", 1.0))}


def _supply_fields(mesh: Mesh, forest: Forest, comp: Compartment, R: float, eta: float, sigma: float,
                   source_factor: float, r_thresh: float) -> dict:
    """K, beta, p_bar of a supplying compartment and its source theta_in (cell means, exact mass)."""
    K, beta, p_bar = _compartment_fields(mesh, forest, comp, R, eta)
    exists = _carries(K, beta, comp.name, R, r_thresh)      # sources only where the compartment exists
    spread_in = spread(mesh, forest.position[comp.outlets], comp.outlet_flow, sigma, allowed=exists)
    return {"K_supply": K, "beta_supply": beta, "p_supply_bar": p_bar,
            "source_in": source_factor * spread_in.per_cell[:, 0] / mesh.cell_volumes(),
            "exists": exists, "displaced": _share(spread_in.displaced, comp.outlet_flow)}


def _drain_fields(mesh: Mesh, forest: Forest, comp: Compartment, R: float, eta: float, sigma: float,
                  r_thresh: float) -> dict:
    """K, beta, p_bar of a draining compartment and its outflow: the distributed drain outlet flows, their
    pressures p_out and the coefficient beta_out that passes them."""
    K, beta, p_bar = _compartment_fields(mesh, forest, comp, R, eta)
    exists = _carries(K, beta, comp.name, R, r_thresh)
    q_out = comp.outlet_flow
    spread_out = spread(mesh, forest.position[comp.outlets],
                        np.stack([q_out, q_out * forest.pressure[comp.outlets]], 1), sigma, allowed=exists)
    sums = spread_out.per_cell
    sink_rate = sums[:, 0] / mesh.cell_volumes()
    with np.errstate(invalid="ignore", divide="ignore"):
        p_out = np.where(sums[:, 0] > 0, sums[:, 1] / sums[:, 0], 0.0)
    dp = np.abs(np.where(np.isfinite(p_bar), p_bar, comp.micro_pressure) - p_out)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta_out = np.where((sink_rate > 0) & (dp > 0), sink_rate / dp, 0.0)
    return {"K_drain": K, "beta_drain": beta, "p_drain_bar": p_bar, "beta_out": beta_out, "p_out": p_out,
            "sink_rate": sink_rate, "exists": exists,
            "displaced": _share(spread_out.displaced, q_out)}


def _check_tree_names(forest: Forest) -> None:
    """Per-tree compartments are named after their trees: not micro, and supply / drain only for the one tree
    of that kind (q_supply and q_drain are the totals of each side)."""
    kinds = [t.kind for t in forest.trees]
    for t in forest.trees:
        if t.name == "micro" or (t.name in ("supply", "drain") and (t.name != t.kind or kinds.count(t.kind) > 1)):
            raise ValueError(f"trees.networks.{t.name}: with homogenization.compartments: per_tree a tree "
                             "names its compartment; 'micro' is the microcirculation's and 'supply' / 'drain' "
                             "the totals' of each side: rename the tree")


def homogenize(mesh: Mesh, forest: Forest, av_radius: float, r_thresh: float,
               source_sigma: float | None, eta: float, compartments: str = "lumped") -> Coefficients:
    """All per-cell coefficients of the multi-compartment model for one AV radius;
    ``compartments`` (homogenization.compartments): lumped (supply, micro, drain) or per_tree."""
    if not av_radius > 0:
        raise ValueError(f"homogenization.av_radius must be > 0, got {av_radius}")
    if compartments not in ("lumped", "per_tree"):
        raise ValueError(f"homogenization.compartments must be lumped or per_tree, got {compartments!r}")
    per_tree = compartments == "per_tree"
    if per_tree:
        _check_tree_names(forest)
    sigma = av_radius / 3.0 if source_sigma is None else float(source_sigma)
    comps = compartmentalize(forest, r_thresh, per_tree)
    supplies = [c for c in comps.values() if c.kind == "supply"]
    drains = [c for c in comps.values() if c.kind == "drain"]
    if not supplies or not drains:
        raise ValueError("homogenization needs at least one supplying and one draining tree "
                         f"(trees.networks has {len(supplies)} / {len(drains)})")
    vol = mesh.cell_volumes()
    source_factor = float(forest.attrs.get("source_factor", 1.0))       # resection.vessel_response: source_only
    sup = [_supply_fields(mesh, forest, c, av_radius, eta, sigma, source_factor, r_thresh) for c in supplies]
    drn = [_drain_fields(mesh, forest, c, av_radius, eta, sigma, r_thresh) for c in drains]

    def side(fields: list[dict], name: str) -> np.ndarray:
        return np.stack([f[name] for f in fields]) if per_tree else fields[0][name]

    arrays = {k: side(sup, k) for k in ("K_supply", "beta_supply", "p_supply_bar", "source_in")}
    arrays.update({k: side(drn, k) for k in ("K_drain", "beta_drain", "p_drain_bar", "beta_out", "p_out",
                                             "sink_rate")})
    flow_in = sum(c.flow for c in supplies)
    flow_out = sum(c.flow for c in drains)
    inflow = float(sum(np.sum(f["source_in"] * vol) for f in sup))
    outflow = float(sum(np.sum(f["sink_rate"] * vol) for f in drn))
    attrs = {
        "av_radius": float(av_radius), "r_thresh": float(r_thresh), "sigma": sigma,
        "av_volume": av_volume(av_radius, mesh.dim),
        "av_shape": "ball" if mesh.dim == 3 else
                    "disk of radius av_radius times 1 mm thickness, in-plane components",
        "eta": float(eta), "compartments": compartments,
        "supply_compartments": " ".join(c.name for c in supplies),
        "drain_compartments": " ".join(c.name for c in drains),
    }
    for c, f in [*zip(supplies, sup), *zip(drains, drn)]:
        attrs.update({f"p_micro_ref_{c.name}": c.micro_pressure, f"Q_perf_{c.name}": c.flow,
                      f"n_outlets_{c.name}": int(len(c.outlets)), f"n_lower_{c.name}": int(len(c.lower)),
                      f"n_upper_{c.name}": int(len(c.upper))})
        if per_tree:
            flow = "inflow" if c.kind == "supply" else "outflow"
            attrs.update({f"cells_without_{c.name}": int(np.sum(~f["exists"])),
                          f"{flow}_displaced_fraction_{c.name}": f["displaced"]})
    attrs.update({
        "inflow": inflow, "outflow_distributed": outflow,
        "cells_without_supply": int(np.sum(~np.any([f["exists"] for f in sup], axis=0))),
        "cells_without_drain": int(np.sum(~np.any([f["exists"] for f in drn], axis=0))),
        "inflow_displaced_fraction": _share(np.array([f["displaced"] for f in sup]),
                                            np.array([c.flow for c in supplies])),
        "outflow_displaced_fraction": _share(np.array([f["displaced"] for f in drn]),
                                             np.array([c.flow for c in drains])),
        **_pressure_range(forest),
        "source_factor": source_factor,
        "mass_balance_in": inflow - source_factor * float(sum(c.outlet_flow.sum() for c in supplies)),
        "mass_balance_in_relative": (inflow - source_factor * flow_in) / (source_factor * flow_in)
        if flow_in else 0.0,
        "mass_balance_out_relative": (outflow - flow_out) / flow_out if flow_out else 0.0,
    })
    return Coefficients(**arrays, cell_volume=vol, centroid=np.pad(mesh.centroids(), ((0, 0), (0, 3 - mesh.dim))),
                        attrs=attrs, supply_trees=tuple(c.name for c in supplies) if per_tree else None,
                        drain_trees=tuple(c.name for c in drains) if per_tree else None)
