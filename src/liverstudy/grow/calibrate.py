"""Calibration of the growth scaling k(theta) to organ-level regeneration data (paper, section calibration).

With gamma = 1 everywhere the organ mass is m(t) = m_0 theta(t) (paper, eq. theta_mass), so a table
of (time_h, remnant mass relative to the preoperative mass) is fitted by

    relative_mass(t) = f_0 * theta(t; k+, m+, theta+),   theta by forward Euler with dt_h,

least squares in k+ and m+ (theta+ given), and f_0 (the remnant fraction right after the
resection) too unless it is known. Human donor data start one week after surgery, so f_0 is
usually fitted; mouse 70 % hepatectomy data (paper: Nishiyama et al.) start from a known
f_0 = 0.3 and are sampled in the first days, which pins k+ to the early slope instead.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from .law import integrate

SHIPPED = "aoki2011-donor-liver-volume.csv"


@dataclass(frozen=True)
class RegenerationData:
    time_h: np.ndarray
    relative_mass: np.ndarray       # fraction of the preoperative mass (0..1)
    group: str
    source: str


@dataclass(frozen=True)
class Fit:
    k_plus: float
    m_plus: float
    theta_plus: float
    f0: float
    f0_fitted: bool
    rms_residual: float             # in relative mass (fraction of preoperative)
    max_residual: float
    dt_h: float
    data: RegenerationData

    def model(self, t_h) -> np.ndarray:
        return self.f0 * integrate(t_h, 1.0, self.k_plus, self.m_plus, self.theta_plus, self.dt_h)

    def as_dict(self) -> dict:
        return {"k_plus_per_h": self.k_plus, "m_plus": self.m_plus, "theta_plus": self.theta_plus,
                "f0": self.f0, "f0_fitted": self.f0_fitted, "rms_residual": self.rms_residual,
                "max_residual": self.max_residual, "dt_h": self.dt_h, "group": self.data.group,
                "source": self.data.source, "n_points": int(len(self.data.time_h))}


def shipped_data_path() -> Path:
    return Path(str(resources.files("liverstudy") / "data" / "regeneration" / SHIPPED))


def read_data(path: str | Path | None = None, group: str | None = None) -> RegenerationData:
    """(time_h, percent_of_preoperative | relative_mass[, group]) table; '#' lines are comments."""
    path = Path(path) if path else shipped_data_path()
    if not path.exists():
        raise FileNotFoundError(f"calibration data not found: {path}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.lstrip().startswith("#")))
    if not rows or "time_h" not in rows[0]:
        raise ValueError(f"{path}: needs a header with time_h and percent_of_preoperative or relative_mass")
    groups = list(dict.fromkeys(r.get("group", "") for r in rows))      # in file order
    if group is None:
        group = groups[0]
    if group not in groups:
        raise ValueError(f"{path}: no group {group!r} (groups: {', '.join(groups)})")
    rows = [r for r in rows if r.get("group", "") == group]
    t = np.array([float(r["time_h"]) for r in rows])
    if "relative_mass" in rows[0]:
        m = np.array([float(r["relative_mass"]) for r in rows])
    elif "percent_of_preoperative" in rows[0]:
        m = np.array([float(r["percent_of_preoperative"]) for r in rows]) / 100.0
    else:
        raise ValueError(f"{path}: needs a column relative_mass or percent_of_preoperative")
    if (t < 0).any() or not np.all(np.isfinite(m)) or (m <= 0).any():
        raise ValueError(f"{path}: times must be >= 0 and masses > 0")
    order = np.argsort(t)
    return RegenerationData(t[order], m[order], group, str(path))


def fit(data: RegenerationData, theta_plus: float, dt_h: float = 2.0, f0: float | None = None,
        k0: float = 0.01, m0: float = 1.0) -> Fit:
    """Least-squares k+ (> 0), m+ (>= 0) and, unless given, f0 (so that f0 theta+ >= the last datum)."""
    t, y = data.time_h, data.relative_mass
    fit_f0 = f0 is None

    def unpack(x):
        k, m = np.exp(x[0]), x[1]
        return k, m, (x[2] if fit_f0 else f0)

    def residual(x):
        k, m, f = unpack(x)
        return f * integrate(t, 1.0, k, m, theta_plus, dt_h) - y

    x0 = [np.log(k0), m0] + ([min(y.min(), y.max() / theta_plus) * 0.95] if fit_f0 else [])
    lo = [np.log(1e-6), 0.0] + ([1e-3] if fit_f0 else [])
    hi = [np.log(10.0), 20.0] + ([1.0] if fit_f0 else [])
    best = None
    for m_start in (m0, 0.5, 2.0, 4.0):               # the problem is not convex in m+
        x0[1] = m_start
        sol = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac")
        if best is None or sol.cost < best.cost:
            best = sol
    k, m, f = unpack(best.x)
    r = residual(best.x)
    return Fit(float(k), float(m), float(theta_plus), float(f), fit_f0, float(np.sqrt(np.mean(r ** 2))),
               float(np.abs(r).max()), float(dt_h), data)
