"""Per-cell results of a perfusion solve (docs/design.md, "Perfusion file") and its mass balance."""
from __future__ import annotations

import numpy as np
import ufl

from ..fem import cellwise, compat
from .forms import COMPARTMENTS, UFLCoefficients


def flow_densities(p, c: UFLCoefficients) -> dict:
    """q_supply, q_micro, q_drain (paper, eqs. 45a-c) as UFL expressions [s^-1]."""
    return {"q_supply": c.beta_supply * (p[0] - p[1]),
            "q_micro": c.beta_supply * (p[1] - p[0]) + c.beta_drain * (p[1] - p[2]),
            "q_drain": c.beta_drain * (p[2] - p[1])}


def darcy_velocities(p, c: UFLCoefficients, F=None) -> dict:
    """w_i = -K_i grad p_i [mm/s] (paper, eq. full_multi_compartment1); in the current
    configuration when F is given: w = -J^-1 F K_0 grad_0 p (Piola push-forward of the reference flux)."""
    out = {}
    for i, name in enumerate(COMPARTMENTS):
        w0 = -c.K[i] * ufl.grad(p[i])
        out[f"w_{name}"] = w0 if F is None else ufl.det(F) ** -1 * F * w0
    return out


def cell_results(mesh, p, c: UFLCoefficients, degree: int, F=None) -> dict:
    """Cell means in mesh-file order (rank 0; None elsewhere): pressures, q_i, w_i and |w_i| (``w_i_magnitude``).

    With F (reference configuration) q_i are returned per current volume: q = q_0 / J.
    """
    qd = 2 * degree + (2 if F is not None else 0)
    J = ufl.det(F) if F is not None else 1.0
    exprs = {f"p_{name}": p[i] for i, name in enumerate(COMPARTMENTS)}
    exprs.update({k: q / J for k, q in flow_densities(p, c).items()})
    exprs.update(darcy_velocities(p, c, F))
    out = {}
    for k, e in exprs.items():
        vals = compat.function_to_cell_values(cellwise.cell_means(mesh, e, qd))
        out[k] = vals
    if out["p_supply"] is None:
        return {k: None for k in out}
    for name in COMPARTMENTS:
        out[f"w_{name}_magnitude"] = np.linalg.norm(out[f"w_{name}"], axis=1)
    return out


def mass_balance(mesh, p, c: UFLCoefficients, degree: int) -> dict:
    """Total inflow int theta_in, outflow int beta_out (p_drain - p_out), relative error [mm^3/s]."""
    inflow = cellwise.integral(mesh, c.source_in, 2 * degree)
    outflow = cellwise.integral(mesh, c.beta_out * (p[2] - c.p_out), 2 * degree)
    return {"inflow": inflow, "outflow": outflow,
            "mass_balance_relative": (inflow - outflow) / inflow if inflow else outflow}


def boundary_cells(cells: np.ndarray) -> np.ndarray:
    """True for cells with a facet not shared by another cell (cells: (m, d+1) node indices)."""
    m, k = cells.shape
    facets = np.sort(np.stack([np.delete(cells, i, axis=1) for i in range(k)], axis=1), axis=2)
    flat = facets.reshape(m * k, k - 1)
    _, inv, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
    return (counts[inv.ravel()] == 1).reshape(m, k).any(axis=1)
