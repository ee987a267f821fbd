"""UFL forms of the coupled three-compartment problem (paper, eqs. reduced_multi_compartment1a-c).

With test functions (v_s, v_m, v_d) and zero-flux boundaries (paper, eq. bnd condition):

    a(p, v) = sum_i (K_i grad p_i, grad v_i) + (beta_supply (p_s - p_m), v_s - v_m)
              + (beta_drain (p_m - p_d), v_m - v_d) + (beta_out p_d, v_d)
    L(v)    = (theta_in, v_s) + (beta_out p_out, v_d)

which is symmetric, and positive definite as soon as beta_out > 0 somewhere. In the
reference configuration of the growth step K_micro is replaced by its pull-back
J F^-1 K_micro F^-T (paper, eq. pullbackpermeability); supply and drain coefficients
stay constant there (eqs. updatepermeability, updateperfusioncoeff).
"""
from __future__ import annotations

from dataclasses import dataclass

import ufl

from ..fem import compat
from ..homogenize.coefficients import Coefficients

COMPARTMENTS = ("supply", "micro", "drain")


@dataclass
class UFLCoefficients:
    """The coefficients as UFL objects: K = (K_supply, K_micro, K_drain) (d x d), the rest scalars."""

    K: tuple
    beta_supply: object
    beta_drain: object
    beta_out: object
    p_out: object
    source_in: object


def pulled_back(K, F):
    """K_0 = J F^-1 K F^-T (paper, eq. pullbackpermeability)."""
    Finv = ufl.inv(F)
    return ufl.det(F) * Finv * K * Finv.T


def coefficient_functions(mesh, c: Coefficients, K_micro: float, F=None) -> UFLCoefficients:
    """DG0 Functions of the per-cell coefficients; K_micro [mm^3 s kg^-1] isotropic, pulled back by F if given."""
    d = mesh.geometry.dim
    V0 = compat.function_space(mesh, "DG", 0)
    T0 = compat.dg0_tensor_space(mesh)
    n = c.n_cells
    scal = {k: compat.cell_values_to_function(V0, getattr(c, k))
            for k in ("beta_supply", "beta_drain", "beta_out", "p_out", "source_in")}
    K_s = compat.cell_values_to_function(T0, c.K_supply.reshape(n, d * d))
    K_d = compat.cell_values_to_function(T0, c.K_drain.reshape(n, d * d))
    K_m = K_micro * ufl.Identity(d)
    if F is not None:
        K_m = pulled_back(K_m, F)
    return UFLCoefficients(K=(K_s, K_m, K_d), **scal)


def bilinear_form(P, c: UFLCoefficients, dx):
    p, v = ufl.TrialFunction(P), ufl.TestFunction(P)
    a = sum(ufl.inner(K * ufl.grad(p[i]), ufl.grad(v[i])) for i, K in enumerate(c.K))
    a = a + c.beta_supply * (p[0] - p[1]) * (v[0] - v[1]) + c.beta_drain * (p[1] - p[2]) * (v[1] - v[2]) \
        + c.beta_out * p[2] * v[2]
    return a * dx


def linear_form(P, c: UFLCoefficients, dx, f=(0, 0, 0), g=(0, 0, 0), ds=None):
    """L(v); f: extra volume sources and g: boundary fluxes K_i grad p_i . n per compartment (tests)."""
    v = ufl.TestFunction(P)
    L = (c.source_in + f[0]) * v[0] * dx + f[1] * v[1] * dx + (c.beta_out * c.p_out + f[2]) * v[2] * dx
    if ds is not None:
        L = L + sum(g[i] * v[i] for i in range(3)) * ds
    return L
