"""Growth files: growth.nc (DESIGN.md contract), PNG plots and the q_supply table."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from ..analysis.figures import finish, pyplot
from ..analysis.histograms import interior_stats, relative_frequency
from ..grow.loop import GrowthHistory
from .netcdf import read_dataset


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
        "theta": (("time_h", "cell"), np.array([s["theta"] for s in snap]), {"units": "1", "long_name": "growth factor theta"}),
        "q_supply": (("time_h", "cell"), np.array([s["q_supply"] for s in snap]),
                     {"units": "s-1", "long_name": "q_supply in the current configuration"}),
        "J": (("time_h", "cell"), np.array([s["J"] for s in snap]), {"units": "1", "long_name": "cell mean of det F"}),
        "volume": ("time_h", volume_at, {"units": vol_units, "long_name": "domain volume (area in 2D)"}),
        "q_supply_max": ("time_h", [s["max"] for s in stats], {"units": "s-1", "long_name": "max q_supply, interior cells"}),
        "q_supply_mean": ("time_h", [s["mean"] for s in stats], {"units": "s-1", "long_name": "volume-weighted mean q_supply, interior cells"}),
        "q_supply_std": ("time_h", [s["std"] for s in stats], {"units": "s-1", "long_name": "volume-weighted std q_supply, interior cells"}),
        "q_supply_histogram": (("time_h", "bin"), hist, {"units": "1", "long_name": "relative frequency of q_supply (cell-volume weighted, boundary cells left out)"}),
        "q_bin_centre": ("bin", centres, {"units": "s-1", "long_name": "q_supply histogram bin centre"}),
        "q_equi": ("cell", q_equi, {"units": "s-1", "long_name": "homeostatic q_supply at the material points"}),
        "cell_volume": ("cell", cell_volume, {"units": vol_units, "long_name": "reference cell volume"}),
        "on_boundary": ("cell", on_boundary.astype(np.int8), {"units": "1", "long_name": "1 for boundary cells"}),
        "step_volume": ("step", np.array(h.volume), {"units": vol_units, "long_name": "domain volume every step"}),
        "step_time_h": ("step", step_t, {"units": "h", "long_name": "time of each step"}),
    }
    for k, name in enumerate(("min", "mean", "max", "std")):
        data[f"step_theta_{name}"] = ("step", th[:, k], {"units": "1", "long_name": f"theta {name} (volume weighted)"})
    for name, vals, ln in (("step_newton_iterations", h.newton_iterations, "mechanics Newton iterations"),
                           ("step_perfusion_iterations", h.perfusion_iterations, "perfusion solver iterations"),
                           ("step_seconds", h.step_seconds, "wall time of the step [s]"),
                           ("step_mass_balance", h.mass_balance, "relative perfusion mass-balance error")):
        data[name] = ("step", np.array(vals), {"units": "s" if name == "step_seconds" else "1", "long_name": ln})
    ds = xr.Dataset(data, coords={"time_h": ("time_h", t_out, {"units": "h"}), "bin": np.arange(bins)})
    ds.attrs = {k: (int(v) if isinstance(v, bool) else v) for k, v in attrs.items()}
    return ds


def q_table(ds: xr.Dataset) -> str:
    lines = ["| t [h] | volume | max q_supply [1/s] | mean q_supply [1/s] | std q_supply [1/s] |",
             "|---:|---:|---:|---:|---:|"]
    for i, t in enumerate(ds.time_h.values):
        lines.append(f"| {t:g} | {float(ds.volume[i]):.6g} | {float(ds.q_supply_max[i]):.4g} | "
                     f"{float(ds.q_supply_mean[i]):.4g} | {float(ds.q_supply_std[i]):.4g} |")
    return "\n".join(lines) + "\n"


def plot_growth(ds: xr.Dataset, volume_png: Path, theta_png: Path, hist_png: Path) -> None:
    plt = pyplot()
    t = ds.step_time_h.values
    units = ds.step_volume.attrs["units"]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(t, ds.step_volume.values)
    finish(fig, ax, volume_png, "t [h]", f"{'area' if units == 'mm2' else 'volume'} [{units}]", legend=False)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name in ("min", "mean", "max"):
        ax.plot(t, ds[f"step_theta_{name}"].values, label=name)
    m, s = ds.step_theta_mean.values, ds.step_theta_std.values
    ax.fill_between(t, m - s, m + s, alpha=0.25, label="mean ± std")
    finish(fig, ax, theta_png, "t [h]", r"$\theta$")
    fig, ax = plt.subplots(figsize=(6.5, 4))
    c = ds.q_bin_centre.values
    for i, tt in enumerate(ds.time_h.values):
        ax.step(c, ds.q_supply_histogram.values[i], where="mid", label=f"t = {tt:g} h")
    finish(fig, ax, hist_png, r"$q_{supply}$ [1/s]", f"relative frequency (bin {c[1] - c[0]:.3g} 1/s)")


def read_growth(path: str | Path) -> xr.Dataset:
    return read_dataset(path, "growth file")
