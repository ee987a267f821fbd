"""The paper's summary of a regrowth run (section "Towards simulation based assessment of liver regrowth"):
q_supply max / mean / std of the full organ and of the resected one at each output time, the volume as a
share of the full organ, theta, and the orphaned (hypoperfused) volume; beside the paper's values for
its full-liver example where the domain is the built-in liver.

Statistics follow the paper's histogram recipe: cell-volume weighted, boundary cells left out.
"""
from __future__ import annotations

import numpy as np
import xarray as xr

from .histograms import interior_stats

#: a cell is orphaned (hypoperfused) where q_supply < ORPHANED_FRACTION x q_equi at its material point
ORPHANED_FRACTION = 0.1

#: the paper's full-liver example: Table tab_flow1 (q_supply [1e-3 / s]), the volumes of section
#: "Towards simulation based assessment of liver regrowth" (full 2,403,749 mm^3, 79.8 % -> 98.6 %) and
#: the growth-factor histogram at 300 h (theta 1.0 .. 1.48, mean about 1.24)
PAPER_LIVER = {
    "full": {"q_max": 14.6e-3, "q_mean": 7.8e-3, "q_std": 2.0e-3, "volume_percent": 100.0},
    0.0: {"q_max": 21.5e-3, "q_mean": 10.0e-3, "q_std": 2.8e-3, "volume_percent": 79.8},
    45.0: {"q_max": 18.9e-3, "q_mean": 8.9e-3, "q_std": 2.5e-3},
    150.0: {"q_max": 16.5e-3, "q_mean": 8.3e-3, "q_std": 2.3e-3},
    300.0: {"q_max": 15.1e-3, "q_mean": 8.0e-3, "q_std": 2.2e-3, "volume_percent": 98.6,
            "theta_min": 1.0, "theta_max": 1.48, "theta_mean": 1.24},
}

COLUMNS = ("state", "t_h", "volume_mm3", "volume_percent", "q_max", "q_mean", "q_std", "theta_min",
           "theta_mean", "theta_max", "orphaned_volume_mm3", "orphaned_percent")


def orphaned(growth: xr.Dataset, i: int = 0) -> np.ndarray:
    """Cells orphaned (hypoperfused) at output ``i``: q_supply < ORPHANED_FRACTION x q_equi."""
    return growth.q_supply.values[i] < ORPHANED_FRACTION * growth.q_equi.values


def plot_orphaned(mesh, growth: xr.Dataset, path) -> None:
    """The remnant at t = 0 (a mid-height section in 3D): its orphaned cells and q_supply / q_equi."""
    from .maps import plot_cell_fields
    cut = orphaned(growth).astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(growth.q_equi.values > 0, growth.q_supply.values[0] / growth.q_equi.values, np.nan)
    label = f"orphaned: q_supply < {ORPHANED_FRACTION:g} q_equi"
    share = float((growth.cell_volume.values * cut).sum() / growth.cell_volume.values.sum())
    title = f"t = {float(growth.time_h.values[0]):g} h: {100 * share:.1f} % of the remnant orphaned"
    plot_cell_fields(mesh, [(label, cut), ("q_supply / q_equi", ratio)], path, ncols=2, categorical=(label,),
                     title=title)


def summary_rows(growth: xr.Dataset, reference: xr.Dataset) -> list[dict]:
    """One row for the full organ (the healthy perfusion ``reference`` over its own mesh) and one per output
    time of ``growth``; volumes in mm^3 (mm^2 in 2D), q in 1/s. q and theta are weighted by the cells'
    volumes in the ungrown remnant (as growth.nc's q_supply statistics); the orphaned volume is current."""
    full_volume = float(reference.cell_volume.sum())
    full = interior_stats(reference.q_supply.values, reference.cell_volume.values, reference.on_boundary.values)
    rows = [{"state": "full", "t_h": None, "volume_mm3": full_volume, "volume_percent": 100.0,
             "q_max": full["max"], "q_mean": full["mean"], "q_std": full["std"]}]
    v0 = growth.cell_volume.values
    boundary = growth.on_boundary.values
    for i, t in enumerate(growth.time_h.values):
        q = growth.q_supply.values[i]
        theta = growth.theta.values[i]
        s = interior_stats(q, v0, boundary)
        orphaned_volume = float((v0 * growth.J.values[i])[orphaned(growth, i)].sum())
        volume = float(growth.volume.values[i])
        rows.append({"state": "resected", "t_h": float(t), "volume_mm3": volume,
                     "volume_percent": 100.0 * volume / full_volume, "q_max": s["max"], "q_mean": s["mean"],
                     "q_std": s["std"], "theta_min": float(theta.min()),
                     "theta_mean": float(np.average(theta, weights=v0)), "theta_max": float(theta.max()),
                     "orphaned_volume_mm3": orphaned_volume, "orphaned_percent": 100.0 * orphaned_volume / volume})
    return rows


def paper_row(row: dict) -> dict:
    """The paper's values for the state and time of ``row`` (empty where it reports none)."""
    return PAPER_LIVER.get("full" if row["state"] == "full" else row["t_h"], {})


def to_markdown(rows: list[dict], with_paper: bool) -> str:
    """The summary as a Markdown table, q in 1e-3 / s; with ``with_paper`` each value is followed by the
    paper's in brackets where the paper reports it."""
    def cell(row, key, scale=1.0, fmt="{:.3g}"):
        v = row.get(key)
        text = "" if v is None else fmt.format(v * scale)
        p = paper_row(row).get(key) if with_paper else None
        return text if p is None else f"{text} ({fmt.format(p * scale)})"

    head = ["state", "t [h]", "volume [mm^3]", "volume [% of full]", "q max [1e-3/s]", "q mean [1e-3/s]",
            "q std [1e-3/s]", "theta min", "theta mean", "theta max", "orphaned [mm^3]", "orphaned [%]"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for r in rows:
        t = "" if r["t_h"] is None else f"{r['t_h']:g}"
        lines.append("| " + " | ".join([
            r["state"], t, cell(r, "volume_mm3", fmt="{:.6g}"), cell(r, "volume_percent", fmt="{:.1f}"),
            cell(r, "q_max", 1e3), cell(r, "q_mean", 1e3), cell(r, "q_std", 1e3),
            cell(r, "theta_min", fmt="{:.3f}"), cell(r, "theta_mean", fmt="{:.3f}"),
            cell(r, "theta_max", fmt="{:.3f}"), cell(r, "orphaned_volume_mm3", fmt="{:.4g}"),
            cell(r, "orphaned_percent", fmt="{:.2f}")]) + " |")
    note = ("\nIn brackets: the paper's full-liver example (Table tab_flow1, the volumes and the growth-factor "
            "histogram of its section on liver regrowth).\n" if with_paper else "")
    return "\n".join(lines) + "\n" + note + (f"\nOrphaned: cells with q_supply below {ORPHANED_FRACTION:g} x "
                                             "q_equi at the same material point (current volume). Statistics over "
                                             "interior cells, weighted by the ungrown cell volumes.\n")


def to_csv(rows: list[dict]) -> str:
    """The summary as CSV (SI-like units of the columns' names, q in 1/s)."""
    lines = [",".join(COLUMNS)]
    for r in rows:
        lines.append(",".join("" if r.get(c) is None else (r[c] if isinstance(r[c], str) else f"{r[c]:.10g}")
                              for c in COLUMNS))
    return "\n".join(lines) + "\n"
