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


def plot_regrowth_histograms(ds: xr.Dataset, reference: xr.Dataset, path: Path, bins: int) -> None:
    """The paper's histogram figures of a regrowth run: q_supply of the full organ against the resected one
    at t = 0 (and a zoom on the left-hand tail), the resected organ at every output time, and the growth
    factor at the last output; all cell-volume weighted over interior cells, relative frequency."""
    import numpy as np

    from .histograms import relative_frequency
    plt = pyplot()
    q_max = float(ds.attrs["q_histogram_max"])
    full_c, full_f = relative_frequency(reference.q_supply.values, reference.cell_volume.values,
                                        reference.on_boundary.values, bins, q_max)
    c = ds.q_bin_centre.values
    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    for ax, zoom in zip(axes[:2], (False, True)):
        ax.step(full_c, full_f, where="mid", label="full")
        ax.step(c, ds.q_supply_histogram.values[0], where="mid", label=f"resected, t = {ds.time_h.values[0]:g} h")
        if zoom:
            ax.set_xlim(0, 0.25 * q_max)
            tail = max(full_f[: bins // 4].max(), ds.q_supply_histogram.values[0][: bins // 4].max())
            ax.set_ylim(0, 1.1 * tail)
            ax.set_title("left-hand tail")
        ax.set_xlabel(r"$q_{supply}$ [1/s]")
        ax.set_ylabel("relative frequency")
        ax.legend(fontsize=8)
    ax = axes[2]
    ax.step(full_c, full_f, where="mid", color="k", lw=0.8, label="full")
    for i, t in enumerate(ds.time_h.values):
        ax.step(c, ds.q_supply_histogram.values[i], where="mid", label=f"resected, t = {t:g} h")
    ax.set_xlabel(r"$q_{supply}$ [1/s]")
    ax.legend(fontsize=8)
    ax = axes[3]
    theta = ds.theta.values[-1]
    keep = ~ds.on_boundary.values.astype(bool)
    weights = ds.cell_volume.values[keep]
    hist, edges = np.histogram(theta[keep], bins=bins, range=(1.0, max(float(theta.max()), 1.0 + 1e-6)),
                               weights=weights)
    ax.step(0.5 * (edges[1:] + edges[:-1]), hist / weights.sum(), where="mid")
    ax.set_title(f"t = {ds.time_h.values[-1]:g} h")
    finish(fig, ax, path, r"growth factor $\theta$", "relative frequency", legend=False)
