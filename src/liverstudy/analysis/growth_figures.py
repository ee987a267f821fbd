"""The pictures and the table of one growth run: volume, theta and q_supply histograms, q_supply statistics."""
from __future__ import annotations

from pathlib import Path

import xarray as xr

from .figures import finish, pyplot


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


def q_table(ds: xr.Dataset) -> str:
    lines = ["| t [h] | volume | max q_supply [1/s] | mean q_supply [1/s] | std q_supply [1/s] |",
             "|---:|---:|---:|---:|---:|"]
    for i, t in enumerate(ds.time_h.values):
        lines.append(f"| {t:g} | {float(ds.volume[i]):.6g} | {float(ds.q_supply_max[i]):.4g} | "
                     f"{float(ds.q_supply_mean[i]):.4g} | {float(ds.q_supply_std[i]):.4g} |")
    return "\n".join(lines) + "\n"
