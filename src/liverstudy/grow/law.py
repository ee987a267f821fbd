"""Growth evolution law (paper, eqs. theta_dot, growth_criterion, scaling_coefficient).

    theta_dot = k(theta) gamma   if gamma > 0, else 0
    k(theta)  = k+ ((theta+ - theta) / (theta+ - 1))^m+          [h^-1]
    gamma     = (|q_supply| - |q_equi|) / |q_equi|               [-]
"""
from __future__ import annotations

import numpy as np


def k_theta(theta, k_plus: float, m_plus: float, theta_plus: float):
    """Growth scaling k(theta) [h^-1]; zero at theta = theta+."""
    frac = np.clip((theta_plus - np.asarray(theta, float)) / (theta_plus - 1.0), 0.0, None)
    return k_plus * frac ** m_plus


def gamma(q_supply, q_equi):
    """Relative hyperperfusion (|q| - |q_equi|) / |q_equi|; -1 where q_equi = 0 (no growth stimulus)."""
    q, qe = np.abs(np.asarray(q_supply, float)), np.abs(np.asarray(q_equi, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(qe > 0, (q - qe) / qe, -1.0)


def rate(theta, g, k_plus: float, m_plus: float, theta_plus: float):
    """theta_dot [h^-1]: k(theta) gamma where gamma > 0, else 0."""
    g = np.asarray(g, float)
    return np.where(g > 0, k_theta(theta, k_plus, m_plus, theta_plus) * g, 0.0)


def euler_step(theta, g, dt_h: float, k_plus: float, m_plus: float, theta_plus: float):
    """Forward Euler theta_{n+1} = theta_n + dt theta_dot, kept in [1, theta+]."""
    new = np.asarray(theta, float) + dt_h * rate(theta, g, k_plus, m_plus, theta_plus)
    return np.clip(new, 1.0, theta_plus)


def integrate(times_h, g, k_plus: float, m_plus: float, theta_plus: float, dt_h: float, theta0: float = 1.0):
    """theta at ``times_h`` by forward Euler with step dt_h and constant gamma g (calibration)."""
    times_h = np.asarray(times_h, float)
    n_end = int(np.ceil(times_h.max() / dt_h - 1e-9)) if len(times_h) else 0
    th = np.empty(n_end + 1)
    th[0] = theta0
    for n in range(n_end):
        th[n + 1] = euler_step(th[n], g, dt_h, k_plus, m_plus, theta_plus)
    t = np.arange(n_end + 1) * dt_h
    return np.interp(times_h, t, th)
