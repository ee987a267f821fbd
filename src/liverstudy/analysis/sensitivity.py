"""Sensitivity of a study's outcomes to its swept parameters (paper, outlook: "a detailed sensitivity
analysis"): main effects with the spread over tree seeds, the share of variance each parameter explains,
distances between q_supply distributions, and a 0D baseline of the growth law.

Inputs are arrays: an outcome as an xarray DataArray with one dimension per swept key (a full grid),
histograms as (bin centres, relative frequencies).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr
from scipy.integrate import solve_ivp

from ..grow.law import k_theta
from .study import at_end

SEED = "trees.seed"


@dataclass(frozen=True)
class MainEffect:
    """One parameter value's effect on an outcome: the mean over every other swept key, and the standard
    deviation over seeds of the per-seed means (0 without a seed dimension)."""

    value: object
    mean: float
    seed_spread: float


def main_effects(outcome: xr.DataArray, key: str, seed: str = SEED) -> list[MainEffect]:
    """Main effect of ``key`` on ``outcome`` (dims: the swept keys), one per value of ``key``."""
    others = [d for d in outcome.dims if d not in (key, seed)]
    per_seed = outcome.mean(others) if others else outcome
    out = []
    for v in outcome[key].values:
        at = per_seed.sel({key: v})
        spread = float(at.std(seed, ddof=1)) if seed in at.dims and at.sizes[seed] > 1 else 0.0
        out.append(MainEffect(v.item() if hasattr(v, "item") else v, float(outcome.sel({key: v}).mean()), spread))
    return out


def variance_shares(outcome: xr.DataArray) -> dict[str, float]:
    """Share of the total sum of squares of a full-grid ``outcome`` explained by each dimension's main effect
    (SS_k = sum over all cells of (mean at that level of k - grand mean)^2, a balanced ANOVA), and the rest
    (interactions) under ``"interactions"``; the shares add up to 1."""
    y = outcome - outcome.mean()
    total = float((y ** 2).sum())
    if total <= 1e-20 * float((outcome ** 2).sum()):         # constant up to round-off: nothing to explain
        return {**{d: 0.0 for d in outcome.dims}, "interactions": 0.0}
    shares = {}
    for d in outcome.dims:
        others = [o for o in outcome.dims if o != d]
        level = y.mean(others) if others else y
        shares[d] = float((level ** 2).sum()) * (outcome.size // outcome.sizes[d]) / total
    shares["interactions"] = 1.0 - sum(shares.values())
    return shares


def wasserstein_1(u_values, u_weights, v_values, v_weights) -> float:
    """1-Wasserstein distance between two weighted samples on the line: the integral of |F_u - F_v|."""
    u_values, v_values = np.asarray(u_values, float), np.asarray(v_values, float)
    u_w = np.asarray(u_weights, float) / np.sum(u_weights)
    v_w = np.asarray(v_weights, float) / np.sum(v_weights)
    x = np.union1d(u_values, v_values)
    return float(np.sum(np.abs(_cdf(u_values, u_w, x[:-1]) - _cdf(v_values, v_w, x[:-1])) * np.diff(x)))


def _cdf(values: np.ndarray, weights: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Weighted empirical CDF of ``values`` at the points ``at``."""
    order = np.argsort(values)
    cum = np.concatenate([[0.0], np.cumsum(weights[order])])
    return cum[np.searchsorted(values[order], at, side="right")]


def zero_d_volume(times_h, remnant_fraction: float, k_plus: float, m_plus: float, theta_plus: float,
                  inflow_factor: float = 1.0):
    """Volume [fraction of the healthy organ] of the 0D baseline at ``times_h``: the growth law with one
    spatially averaged stimulus. The remnant (fraction f) takes the whole inflow (times ``inflow_factor``), so
    q_supply / q_equi = a / (f theta) and theta_dot = k(theta) (a / (f theta) - 1) while that is positive;
    V = f theta. Solved with scipy's RK45 to rtol 1e-10."""
    f, a = float(remnant_fraction), float(inflow_factor)

    def rhs(_t, th):
        g = a / (f * th[0]) - 1.0
        return [k_theta(th[0], k_plus, m_plus, theta_plus) * g if g > 0 else 0.0]

    times_h = np.asarray(times_h, float)
    sol = solve_ivp(rhs, (0.0, float(times_h.max())), [1.0], t_eval=times_h, rtol=1e-10, atol=1e-12,
                    method="RK45")
    return f * sol.y[0]


def outcomes(study: xr.Dataset) -> dict[str, xr.DataArray]:
    """The outcomes the sensitivity analysis looks at, each over the study's swept dimensions: q_supply mean and
    std at t = 0 and at the last output time [1/s], the volume at the end [% of the healthy organ where the runs
    are cuts, else / volume at t = 0], theta max at the end and the orphaned volume at t = 0 [mm^3]."""
    out = {"q_supply_mean_0": study.q_supply_mean.isel(time_h=0),
           "q_supply_mean_end": at_end(study, "q_supply_mean", "time_h"),
           "q_supply_std_0": study.q_supply_std.isel(time_h=0),
           "q_supply_std_end": at_end(study, "q_supply_std", "time_h")}
    if "volume_percent_of_full" in study:
        out["volume_percent_end"] = at_end(study, "volume_percent_of_full", "time_h")
    else:
        out["volume_ratio_end"] = at_end(study, "volume_ratio", "time_h")
    out["theta_max_end"] = at_end(study, "step_theta_max", "step")
    if "orphaned_volume" in study:
        out["orphaned_volume_0"] = study.orphaned_volume.isel(time_h=0)
    return {k: v.drop_vars([c for c in v.coords if c not in v.dims]) for k, v in out.items()}


def histogram_effects(study: xr.Dataset, keys: list[str], time_index: int = 0, seed: str = SEED) -> list[dict]:
    """Per swept key (the seed left out) and value: the mean 1-Wasserstein distance of the runs' q_supply
    histograms at ``time_index`` to the run at the key's first value (the others and the seed the same), the
    mean distance between seeds of the same parameters, and their ratio ("effect / seed spread")."""
    hist = study.q_supply_histogram.isel(time_h=time_index)
    centres = study.q_bin_centre

    def distance(sel_a: dict, sel_b: dict) -> float:
        return wasserstein_1(_at(centres, sel_a), _at(hist, sel_a), _at(centres, sel_b), _at(hist, sel_b))

    grid = [dict(zip(keys, combo)) for combo in _combos(study, keys)]
    seeds = list(study[seed].values) if seed in keys else []
    seed_d = [distance(g, dict(g, **{seed: s}))
              for g in grid if seeds and g[seed] == seeds[0] for s in seeds[1:]]
    seed_spread = float(np.mean(seed_d)) if seed_d else float("nan")
    rows = []
    for key in (k for k in keys if k != seed):
        first = study[key].values[0]
        for v in study[key].values:
            d = [distance(g, dict(g, **{key: first})) for g in grid if g[key] == v]
            mean = float(np.mean(d))
            ratio = mean / seed_spread if seed_d and seed_spread > 0 else float("nan")
            rows.append({"key": key, "value": v.item() if hasattr(v, "item") else v, "w1_to_first": mean,
                         "w1_between_seeds": seed_spread, "effect_over_seed_spread": ratio})
    return rows


def _at(da: xr.DataArray, sel: dict) -> np.ndarray:
    """Values of ``da`` at the swept values ``sel`` (keys that are not its dimensions ignored)."""
    return da.sel({k: v for k, v in sel.items() if k in da.dims}).values


def _combos(study: xr.Dataset, keys: list[str]):
    import itertools
    return itertools.product(*[[v.item() if hasattr(v, "item") else v for v in study[k].values] for k in keys])
