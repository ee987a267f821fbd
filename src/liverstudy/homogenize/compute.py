"""Homogenization: per-cell permeabilities, perfusion coefficients, sources and sinks.

For the averaging volume (AV) of radius R at every cell centroid (a ball in 3D; in 2D a
disk times 1 mm, V_AV = pi R^2 * 1 mm, in-plane components) and each compartment
(supply, drain) of lower-hierarchy segments (paper, Estimation of permeability tensors):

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


def homogenize(mesh: Mesh, forest: Forest, av_radius: float, r_thresh: float,
               source_sigma: float | None, eta: float) -> Coefficients:
    """All per-cell coefficients of the three-compartment model for one AV radius."""
    if not av_radius > 0:
        raise ValueError(f"homogenization.av_radius must be > 0, got {av_radius}")
    sigma = av_radius / 3.0 if source_sigma is None else float(source_sigma)
    comps = compartmentalize(forest, r_thresh)
    vol = mesh.cell_volumes()
    K_s, beta_s, p_s = _compartment_fields(mesh, forest, comps["supply"], av_radius, eta)
    K_d, beta_d, p_d = _compartment_fields(mesh, forest, comps["drain"], av_radius, eta)
    sup, drn = comps["supply"], comps["drain"]
    # sources and sinks only where their compartment exists: elsewhere nothing could carry them
    has_supply = _carries(K_s, beta_s, "supply", av_radius, r_thresh)
    has_drain = _carries(K_d, beta_d, "drain", av_radius, r_thresh)
    source_factor = float(forest.attrs.get("source_factor", 1.0))       # resection.vessel_response: source_only
    inflow_spread = spread(mesh, forest.position[sup.outlets], sup.outlet_flow, sigma, allowed=has_supply)
    source_in = source_factor * inflow_spread.per_cell[:, 0] / vol
    # outflow: distributed drain outlet flows, their pressures, and the coefficient that passes them
    q_out = drn.outlet_flow
    outflow_spread = spread(mesh, forest.position[drn.outlets],
                            np.stack([q_out, q_out * forest.pressure[drn.outlets]], 1), sigma, allowed=has_drain)
    sums = outflow_spread.per_cell
    sink_rate = sums[:, 0] / vol
    with np.errstate(invalid="ignore", divide="ignore"):
        p_out = np.where(sums[:, 0] > 0, sums[:, 1] / sums[:, 0], 0.0)
    p_ref = np.where(np.isfinite(p_d), p_d, drn.micro_pressure)
    dp = np.abs(p_ref - p_out)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta_out = np.where((sink_rate > 0) & (dp > 0), sink_rate / dp, 0.0)
    inflow = float(np.sum(source_in * vol))
    outflow = float(np.sum(sink_rate * vol))
    attrs = {
        "av_radius": float(av_radius), "r_thresh": float(r_thresh), "sigma": sigma,
        "av_volume": av_volume(av_radius, mesh.dim),
        "av_shape": "ball" if mesh.dim == 3 else
                    "disk of radius av_radius times 1 mm thickness, in-plane components",
        "eta": float(eta),
        "p_micro_ref_supply": sup.micro_pressure, "p_micro_ref_drain": drn.micro_pressure,
        "Q_perf_supply": sup.flow, "Q_perf_drain": drn.flow,
        "n_outlets_supply": int(len(sup.outlets)), "n_outlets_drain": int(len(drn.outlets)),
        "n_lower_supply": int(len(sup.lower)), "n_lower_drain": int(len(drn.lower)),
        "n_upper_supply": int(len(sup.upper)), "n_upper_drain": int(len(drn.upper)),
        "inflow": inflow, "outflow_distributed": outflow,
        "cells_without_supply": int(np.sum(~has_supply)), "cells_without_drain": int(np.sum(~has_drain)),
        "inflow_displaced_fraction": _share(inflow_spread.displaced, sup.outlet_flow),
        "outflow_displaced_fraction": _share(outflow_spread.displaced, q_out),
        **_pressure_range(forest),
        "source_factor": source_factor,
        "mass_balance_in": inflow - source_factor * float(sup.outlet_flow.sum()),
        "mass_balance_in_relative": (inflow - source_factor * sup.flow) / (source_factor * sup.flow)
        if sup.flow else 0.0,
        "mass_balance_out_relative": (outflow - drn.flow) / drn.flow if drn.flow else 0.0,
    }
    return Coefficients(K_supply=K_s, K_drain=K_d, beta_supply=beta_s, beta_drain=beta_d,
                        beta_out=beta_out, p_out=p_out, source_in=source_in, sink_rate=sink_rate,
                        p_supply_bar=p_s, p_drain_bar=p_d, cell_volume=vol,
                        centroid=np.pad(mesh.centroids(), ((0, 0), (0, 3 - mesh.dim))), attrs=attrs)
