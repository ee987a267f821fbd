"""Per-cell results of a perfusion solve (docs/design.md, "Perfusion file") and its mass balance."""
from __future__ import annotations

import numpy as np
import ufl

from ..fem import cellwise, compat
from .forms import UFLCoefficients


def flow_densities(p, c: UFLCoefficients) -> dict:
    """q_i of every compartment (paper, eqs. 45a-c) as UFL expressions [s^-1]: q_s = beta_s (p_s - p_m) out of
    each supplying, q_d = beta_d (p_d - p_m) into each draining compartment, q_micro = -sum of both; with
    per-tree compartments also their totals q_supply (the growth stimulus: all supply inflow into the
    microcirculation) and q_drain."""
    m = c.micro
    sup = {c.names[s]: b * (p[s] - p[m]) for s, b in zip(c.supplying, c.beta_supply)}
    drn = {c.names[d]: b * (p[d] - p[m]) for d, b in zip(c.draining, c.beta_drain)}
    out = {f"q_{k}": q for k, q in sup.items()}
    out["q_micro"] = -sum(sup.values()) - sum(drn.values())
    out.update({f"q_{k}": q for k, q in drn.items()})
    out.setdefault("q_supply", sum(sup.values()))
    out.setdefault("q_drain", sum(drn.values()))
    return out


def darcy_velocities(p, c: UFLCoefficients, F=None) -> dict:
    """w_i = -K_i grad p_i [mm/s] (paper, eq. full_multi_compartment1); in the current
    configuration when F is given: w = -J^-1 F K_0 grad_0 p (Piola push-forward of the reference flux)."""
    out = {}
    for i, name in enumerate(c.names):
        w0 = -c.K[i] * ufl.grad(p[i])
        out[f"w_{name}"] = w0 if F is None else ufl.det(F) ** -1 * F * w0
    return out


def cell_results(mesh, p, c: UFLCoefficients, degree: int, F=None) -> dict:
    """Cell means in mesh-file order (rank 0; None elsewhere): pressures, q_i, w_i and |w_i| (``w_i_magnitude``).

    With F (reference configuration) q_i are returned per current volume: q = q_0 / J.
    """
    qd = 2 * degree + (2 if F is not None else 0)
    J = ufl.det(F) if F is not None else 1.0
    exprs = {f"p_{name}": p[i] for i, name in enumerate(c.names)}
    exprs.update({k: q / J for k, q in flow_densities(p, c).items()})
    exprs.update(darcy_velocities(p, c, F))
    out = {}
    for k, e in exprs.items():
        vals = compat.function_to_cell_values(cellwise.cell_means(mesh, e, qd))
        out[k] = vals
    if out["p_micro"] is None:
        return {k: None for k in out}
    for name in c.names:
        out[f"w_{name}_magnitude"] = np.linalg.norm(out[f"w_{name}"], axis=1)
    return out


def mass_balance(mesh, p, c: UFLCoefficients, degree: int) -> dict:
    """Total inflow int sum_s theta_in,s, outflow int sum_d beta_out,d (p_d - p_out,d), relative error [mm^3/s]."""
    inflow = cellwise.integral(mesh, sum(c.source_in), 2 * degree)
    outflow = cellwise.integral(mesh, sum(b * (p[d] - po) for d, b, po in zip(c.draining, c.beta_out, c.p_out)),
                                2 * degree)
    return {"inflow": inflow, "outflow": outflow,
            "mass_balance_relative": (inflow - outflow) / inflow if inflow else outflow}


def boundary_cells(cells: np.ndarray) -> np.ndarray:
    """True for cells with a facet not shared by another cell (cells: (m, d+1) node indices)."""
    m, k = cells.shape
    facets = np.sort(np.stack([np.delete(cells, i, axis=1) for i in range(k)], axis=1), axis=2)
    flat = facets.reshape(m * k, k - 1)
    _, inv, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
    return (counts[inv.ravel()] == 1).reshape(m, k).any(axis=1)
