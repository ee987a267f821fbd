"""Tree power with Murray radii: f = sum_a w_a l_a, w_a = kappa Q_a^(2/3) (eqs. tree-power, radius-murray)."""
from __future__ import annotations

import math

import numpy as np


def murray_constant(eta: float, m_b: float) -> float:
    """c in r = c Q^(1/3): (16 eta / (m_b pi^2))^(1/6)  [mm (s/mm^3)^(1/3)]."""
    return (16.0 * eta / (m_b * math.pi**2)) ** (1.0 / 6.0)


def murray_radius(Q: np.ndarray, eta: float, m_b: float) -> np.ndarray:
    """Power-optimal radius of a segment carrying flow Q [mm^3/s] -> mm."""
    return murray_constant(eta, m_b) * np.cbrt(Q)


def weight_coefficient(eta: float, m_b: float) -> float:
    """kappa with w = m_b pi r^2 + 8 eta Q^2 / (pi r^4) = kappa Q^(2/3) at the Murray radius."""
    c = murray_constant(eta, m_b)
    return m_b * math.pi * c**2 + 8.0 * eta / (math.pi * c**4)


def segment_power(length: np.ndarray, radius: np.ndarray, Q: np.ndarray, eta: float, m_b: float) -> np.ndarray:
    """Power of each segment: m_b pi l r^2 + 8 eta l Q^2 / (pi r^4)  [kg mm^2 s^-3 = uW]."""
    return m_b * math.pi * length * radius**2 + 8.0 * eta * length * Q**2 / (math.pi * radius**4)
