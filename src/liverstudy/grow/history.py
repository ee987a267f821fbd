"""The record of one growth run: per-step series, snapshots at the output times, and its dataset.

The dataset is the growth file of docs/design.md ("Growth file"): theta, q_supply, J per cell at
the output times, volume and the paper's q_supply statistics and histograms (analysis.histograms).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ..analysis.histograms import interior_stats, relative_frequency


@dataclass
class GrowthHistory:
    """Per step (``step_*``) and per output time (``snapshots``) results, arrays in mesh-file order."""

    step_time_h: list = field(default_factory=list)
    volume: list = field(default_factory=list)
    theta_stats: list = field(default_factory=list)     # (min, mean, max, std), volume weighted
    newton_iterations: list = field(default_factory=list)
    krylov_iterations: list = field(default_factory=list)   # mechanics GMRES iterations, all Newton iterations
    load_increments: list = field(default_factory=list)  # pieces the growth increment was applied in
    perfusion_iterations: list = field(default_factory=list)
    step_seconds: list = field(default_factory=list)
    perfusion_seconds: list = field(default_factory=list)   # of step_seconds: the perfusion solve
    perfusion_setup_seconds: list = field(default_factory=list)   # of perfusion_seconds: preconditioner setup
    mechanics_seconds: list = field(default_factory=list)   # of step_seconds: the mechanics Newton solve
    mass_balance: list = field(default_factory=list)
    snapshots: dict = field(default_factory=dict)       # t_h -> {"theta", "q_supply", "J"}


def to_dataset(h: GrowthHistory, cell_volume: np.ndarray, on_boundary: np.ndarray, q_equi: np.ndarray,
               bins: int, q_max: float, attrs: dict, dim: int) -> xr.Dataset:
    t_out = np.array(sorted(h.snapshots))
    snap = [h.snapshots[t] for t in t_out]
    vol_units = "mm2" if dim == 2 else "mm3"
    step_t = np.array(h.step_time_h)
    volume_at = np.interp(t_out, step_t, h.volume)
    centres, _ = relative_frequency(q_equi, cell_volume, on_boundary, bins, q_max)
    hist = np.array([relative_frequency(s["q_supply"], cell_volume, on_boundary, bins, q_max)[1] for s in snap])
    stats = [interior_stats(s["q_supply"], cell_volume, on_boundary) for s in snap]
    th = np.array(h.theta_stats)
    data = {
        "theta": (("time_h", "cell"), np.array([s["theta"] for s in snap]),
                  {"units": "1", "long_name": "growth factor theta"}),
        "q_supply": (("time_h", "cell"), np.array([s["q_supply"] for s in snap]),
                     {"units": "s-1", "long_name": "q_supply in the current configuration"}),
        "J": (("time_h", "cell"), np.array([s["J"] for s in snap]),
              {"units": "1", "long_name": "cell mean of det F"}),
        "volume": ("time_h", volume_at, {"units": vol_units, "long_name": "domain volume (area in 2D)"}),
        "q_supply_max": ("time_h", [s["max"] for s in stats],
                         {"units": "s-1", "long_name": "max q_supply, interior cells"}),
        "q_supply_mean": ("time_h", [s["mean"] for s in stats],
                          {"units": "s-1", "long_name": "volume-weighted mean q_supply, interior cells"}),
        "q_supply_std": ("time_h", [s["std"] for s in stats],
                         {"units": "s-1", "long_name": "volume-weighted std q_supply, interior cells"}),
        "q_supply_histogram": (("time_h", "bin"), hist,
                               {"units": "1", "long_name": "relative frequency of q_supply "
                                "(cell-volume weighted, boundary cells left out)"}),
        "q_bin_centre": ("bin", centres, {"units": "s-1", "long_name": "q_supply histogram bin centre"}),
        "q_equi": ("cell", q_equi, {"units": "s-1", "long_name": "homeostatic q_supply at the material points"}),
        "cell_volume": ("cell", cell_volume, {"units": vol_units, "long_name": "reference cell volume"}),
        "on_boundary": ("cell", on_boundary.astype(np.int8), {"units": "1", "long_name": "1 for boundary cells"}),
        "step_volume": ("step", np.array(h.volume), {"units": vol_units, "long_name": "domain volume every step"}),
        "step_time_h": ("step", step_t, {"units": "h", "long_name": "time of each step"}),
    }
    for k, name in enumerate(("min", "mean", "max", "std")):
        data[f"step_theta_{name}"] = ("step", th[:, k],
                                      {"units": "1", "long_name": f"theta {name} (volume weighted)"})
    for name, vals, ln in (("step_newton_iterations", h.newton_iterations, "mechanics Newton iterations"),
                           ("step_load_increments", h.load_increments,
                            "load increments the step's growth increment was applied in"),
                           ("step_mechanics_krylov_iterations", h.krylov_iterations,
                            "mechanics linear solver iterations, all Newton iterations"),
                           ("step_perfusion_iterations", h.perfusion_iterations, "perfusion solver iterations"),
                           ("step_seconds", h.step_seconds, "wall time of the step [s]"),
                           ("step_perfusion_seconds", h.perfusion_seconds, "wall time of the perfusion solve [s]"),
                           ("step_perfusion_setup_seconds", h.perfusion_setup_seconds,
                            "of it, preconditioner setup (0 where an earlier step's was kept) [s]"),
                           ("step_mechanics_seconds", h.mechanics_seconds, "wall time of the mechanics solve [s]"),
                           ("step_mass_balance", h.mass_balance, "relative perfusion mass-balance error")):
        data[name] = ("step", np.array(vals), {"units": "s" if name.endswith("seconds") else "1", "long_name": ln})
    ds = xr.Dataset(data, coords={"time_h": ("time_h", t_out, {"units": "h"}), "bin": np.arange(bins)})
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in attrs.items()}
    return ds
