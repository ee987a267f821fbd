"""UFL forms of the coupled multi-compartment problem (paper, eqs. reduced_multi_compartment1a-c).

Compartments in the order: supplying (s), micro (m), draining (d); the paper's three (supply,
micro, drain) with ``homogenization.compartments: lumped``, one supplying / draining compartment
per tree with ``per_tree``. With test functions v_i and zero-flux boundaries (paper, eq. bnd
condition):

    a(p, v) = sum_i (K_i grad p_i, grad v_i) + sum_s (beta_s (p_s - p_m), v_s - v_m)
              + sum_d (beta_d (p_m - p_d), v_m - v_d) + sum_d (beta_out,d p_d, v_d)
    L(v)    = sum_s (theta_in,s, v_s) + sum_d (beta_out,d p_out,d, v_d)

which is symmetric, and positive definite as soon as some beta_out > 0 somewhere. In the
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
    """The coefficients as UFL objects, one entry per compartment of a side: K (d x d) for every compartment
    in the order ``names`` (supplying, micro, draining); beta_supply, source_in per supplying compartment;
    beta_drain, beta_out, p_out per draining compartment."""

    K: tuple
    beta_supply: tuple
    beta_drain: tuple
    beta_out: tuple
    p_out: tuple
    source_in: tuple
    names: tuple = COMPARTMENTS

    def __post_init__(self):
        n_s, n_d = len(self.beta_supply), len(self.beta_drain)
        if not (len(self.K) == len(self.names) == n_s + 1 + n_d == len(self.source_in) + 1 + len(self.beta_out)
                and len(self.p_out) == n_d):
            raise ValueError(f"compartments {self.names}: {len(self.K)} K, {n_s} beta_supply, {n_d} beta_drain, "
                             f"{len(self.source_in)} source_in, {len(self.beta_out)} beta_out")

    @property
    def micro(self) -> int:
        """Index of the microcirculation."""
        return len(self.beta_supply)

    @property
    def supplying(self) -> range:
        return range(self.micro)

    @property
    def draining(self) -> range:
        return range(self.micro + 1, len(self.names))


def compartment_names(c: Coefficients) -> tuple[str, ...]:
    """supply, micro, drain (lumped) or the supplying trees, micro, the draining trees (per_tree)."""
    return (*c.supply_names, "micro", *c.drain_names)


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

    def scalars(name):
        return tuple(compat.cell_values_to_function(V0, a) for a in c.stacked(name))

    def tensors(name):
        return tuple(compat.cell_values_to_function(T0, a.reshape(n, d * d)) for a in c.stacked(name))

    K_m = K_micro * ufl.Identity(d)
    if F is not None:
        K_m = pulled_back(K_m, F)
    return UFLCoefficients(K=(*tensors("K_supply"), K_m, *tensors("K_drain")),
                           beta_supply=scalars("beta_supply"), beta_drain=scalars("beta_drain"),
                           beta_out=scalars("beta_out"), p_out=scalars("p_out"), source_in=scalars("source_in"),
                           names=compartment_names(c))


def bilinear_form(P, c: UFLCoefficients, dx):
    p, v = ufl.TrialFunction(P), ufl.TestFunction(P)
    m = c.micro
    a = sum(ufl.inner(K * ufl.grad(p[i]), ufl.grad(v[i])) for i, K in enumerate(c.K))
    for s, beta in zip(c.supplying, c.beta_supply):
        a = a + beta * (p[s] - p[m]) * (v[s] - v[m])
    for d, beta, beta_out in zip(c.draining, c.beta_drain, c.beta_out):
        a = a + beta * (p[m] - p[d]) * (v[m] - v[d]) + beta_out * p[d] * v[d]
    return a * dx


def linear_form(P, c: UFLCoefficients, dx, f=None, g=None, ds=None):
    """L(v); f: extra volume sources and g: boundary fluxes K_i grad p_i . n per compartment (tests)."""
    v = ufl.TestFunction(P)
    n = len(c.names)
    L = sum(q * v[s] for s, q in zip(c.supplying, c.source_in)) * dx
    L = L + sum(b * p * v[d] for d, b, p in zip(c.draining, c.beta_out, c.p_out)) * dx
    if f is not None:
        L = L + sum(f[i] * v[i] for i in range(n)) * dx
    if ds is not None:
        L = L + sum(g[i] * v[i] for i in range(n)) * ds
    return L
