"""Gathering the growth runs of a study into one dataset, and comparing them.

study.nc has one dimension per swept key (coordinates named by the dotted key) when the runs
form a full grid, else a ``run`` dimension with the keys as coordinates; plus time_h, step
and bin from the growth files (docs/design.md, "Study file").
"""
from __future__ import annotations

import numpy as np
import xarray as xr

KEEP_TIME = ("volume", "q_supply_max", "q_supply_mean", "q_supply_std", "q_supply_histogram", "orphaned_volume")
KEEP_STEP = ("step_time_h", "step_volume", "step_theta_min", "step_theta_mean", "step_theta_max",
             "step_theta_std", "step_seconds")


#: the volume fraction below the reported peak hyperperfusion: a peak that no single cell decides
HYPERPERFUSION_QUANTILE = 0.99


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    """The smallest value v with weight(values <= v) >= q total weight, NaN values left out."""
    ok = ~np.isnan(values)
    v, wt = values[ok], weights[ok]
    if len(v) == 0:
        return float("nan")
    order = np.argsort(v)
    cum = np.cumsum(wt[order])
    return float(v[order][np.searchsorted(cum, q * cum[-1], side="left")])


def run_summary(ds: xr.Dataset) -> xr.Dataset:
    """The per-run variables kept in the study (no per-cell fields: meshes may differ)."""
    keep = {k: ds[k] for k in (*KEEP_TIME, *KEEP_STEP, "q_bin_centre") if k in ds}
    w = ds["cell_volume"]
    keep["theta_mean"] = (ds["theta"] * w).sum("cell") / w.sum()
    keep["theta_mean"].attrs = {"units": "1", "long_name": "volume-weighted mean theta (reference volume)"}
    keep["volume_ratio"] = ds["volume"] / float(ds.attrs.get("volume_initial", ds["volume"][0]))
    keep["volume_ratio"].attrs = {"units": "1", "long_name": "volume / initial mesh volume"}
    if "full_volume" in ds.attrs:
        keep["volume_percent_of_full"] = 100.0 * ds["volume"] / float(ds.attrs["full_volume"])
        keep["volume_percent_of_full"].attrs = {"units": "%", "long_name": "volume / healthy organ volume"}
    if "q_equi" in ds:                  # hyperperfusion q_supply / q_equi (cells with a healthy supply)
        fed = ds["q_equi"] > 0
        ratio = (ds["q_supply"] / ds["q_equi"]).where(fed)
        keep["hyperperfusion_mean"] = (ds["q_supply"] * w).where(fed).sum("cell") / (ds["q_equi"] * w).where(
            fed).sum("cell")
        keep["hyperperfusion_mean"].attrs = {"units": "1", "long_name": "remnant supply over the healthy supply "
                                             "at the same material points: sum q_supply V / sum q_equi V"}
        interior = ratio.where(ds["on_boundary"] == 0)
        keep["hyperperfusion_p99"] = xr.apply_ufunc(
            lambda r: weighted_quantile(r, w.values, HYPERPERFUSION_QUANTILE), interior,
            input_core_dims=[["cell"]], vectorize=True)
        keep["hyperperfusion_p99"].attrs = {"units": "1", "long_name": "99th volume percentile of q_supply / "
                                            "q_equi, interior cells"}
        keep["hyperperfusion_max"] = interior.max("cell")
        keep["hyperperfusion_max"].attrs = {"units": "1", "long_name": "max q_supply / q_equi, interior cells"}
    keep["total_time_s"] = xr.DataArray(float(ds.attrs.get("total_time_s", np.nan)),
                                        attrs={"units": "s", "long_name": "wall time of the grow step"})
    out = xr.Dataset(keep)
    if "step" in out.dims:      # numbered, so that runs with fewer time steps (a larger dt_h) align, NaN after
        out = out.assign_coords(step=np.arange(out.sizes["step"]))
    return out


def unpadded(run: xr.Dataset) -> xr.Dataset:
    """One run's own time steps and output times, without the NaN padding that runs with other ones (another
    dt_h or output_times_h) give it in the study."""
    if "step_time_h" in run:
        run = run.dropna("step", subset=["step_time_h"])
    return run.dropna("time_h", subset=["volume"]) if "volume" in run else run


def at_end(study: xr.Dataset, name: str, dim: str) -> xr.DataArray:
    """``name`` at each run's own last entry along ``dim`` (step or time_h) that is not padding."""
    valid = study[name].notnull()
    last = (valid * xr.DataArray(np.arange(study.sizes[dim]), dims=dim)).max(dim)
    return study[name].isel({dim: last}).drop_vars(dim, errors="ignore")


def collect(runs: list[tuple[dict, xr.Dataset]], keys: list[str]) -> xr.Dataset:
    """Combine (sweep values, growth dataset) pairs into the study dataset."""
    parts = [run_summary(ds).expand_dims({k: [v[k]] for k in keys}) for v, ds in runs]
    if not keys:
        return parts[0]
    combos = [tuple(v[k] for k in keys) for v, _ in runs]
    if len(set(combos)) != len(combos):
        raise ValueError("two growth files have the same swept values")
    full = int(np.prod([len({c[i] for c in combos}) for i in range(len(keys))])) == len(combos)
    # runs with other time steps or output times padded with NaN (left to combine_by_coords, it would
    # concatenate along step and broadcast the rest)
    parts = list(xr.align(*parts, join="outer", exclude=keys))
    if full:
        return xr.combine_by_coords(parts, join="outer", compat="no_conflicts", combine_attrs="drop_conflicts")
    flat = [p.stack(run=keys).reset_index("run") for p in parts]
    return xr.concat(flat, dim="run", join="outer")


#: output times [h] at which a cut plan's volume is reported (the paper's 45, 150 and 300 h) and the share of
#: the healthy organ whose first reaching is timed (issue: cut plans)
PLAN_TIMES_H = (45.0, 150.0, 300.0)
RECOVERED_PERCENT = 90.0


def percent_at(t_h: np.ndarray, percent: np.ndarray, at_h: float) -> float:
    """Volume [% of the healthy organ] at ``at_h`` [h], linear between time steps; NaN outside the run."""
    if not t_h[0] <= at_h <= t_h[-1] + 1e-9:
        return float("nan")
    return float(np.interp(at_h, t_h, percent))


def time_to_percent(t_h: np.ndarray, percent: np.ndarray, target: float) -> float:
    """First time [h] the volume reaches ``target`` % of the healthy organ, linear between time steps; NaN if
    the run never does."""
    above = np.flatnonzero(percent >= target)
    if not len(above):
        return float("nan")
    i = above[0]
    if i == 0:
        return float(t_h[0])
    frac = (target - percent[i - 1]) / (percent[i] - percent[i - 1])
    return float(t_h[i - 1] + frac * (t_h[i] - t_h[i - 1]))


def by_run(study: xr.Dataset, keys: list[str]) -> xr.Dataset:
    """The study with one ``run`` dimension (grid dimensions stacked; a single run gets one)."""
    if "run" in study.dims:
        return study
    return study.stack(run=keys) if keys else study.expand_dims(run=[0])


def comparison_rows(study: xr.Dataset, keys: list[str]) -> list[dict]:
    """One row per run: swept values, final volume ratio, mean theta and q_supply statistics."""
    flat = by_run(study, keys)
    rows = []
    for i in range(flat.sizes["run"]):
        r = unpadded(flat.isel(run=i))
        row = {k: (r[k].item() if k in r.coords else None) for k in keys}
        t = r.time_h.values
        row.update({"t_end_h": float(t[-1]), "volume_0": float(r.volume[0]), "volume_end": float(r.volume[-1]),
                    "volume_ratio_end": float(r.volume_ratio[-1]), "theta_mean_end": float(r.theta_mean[-1]),
                    "q_supply_mean_0": float(r.q_supply_mean[0]), "q_supply_mean_end": float(r.q_supply_mean[-1]),
                    "q_supply_std_end": float(r.q_supply_std[-1]), "grow_time_s": float(r.total_time_s)})
        if "volume_percent_of_full" in r:       # what a cut plan yields (grow steps after the plans issue)
            percent = r.volume_percent_of_full.values
            full = float(r.volume[0]) / (percent[0] / 100.0)
            row.update({"remnant_percent": float(percent[0]), "resected_volume": full - float(r.volume[0]),
                        "volume_percent_end": float(percent[-1]),
                        "orphaned_percent_0": float(100 * r.orphaned_volume[0] / r.volume[0]),
                        "theta_max_end": float(r.step_theta_max[-1])})
            if "hyperperfusion_mean" in r:
                row.update({"hyperperfusion_mean_0": float(r.hyperperfusion_mean[0]),
                            "hyperperfusion_max_0": float(r.hyperperfusion_max[0])})
            if "hyperperfusion_p99" in r:
                row["hyperperfusion_p99_0"] = float(r.hyperperfusion_p99[0])
            t_step, p_step = r.step_time_h.values, 100.0 * r.step_volume.values / full
            row.update({f"volume_percent_{t:g}h": percent_at(t_step, p_step, t) for t in PLAN_TIMES_H})
            row[f"time_to_{RECOVERED_PERCENT:g}_percent_h"] = time_to_percent(t_step, p_step, RECOVERED_PERCENT)
        rows.append(row)
    return rows


#: rank_by -> True where larger is better
RANK_LARGEST_FIRST = {"volume_percent_end": True, "remnant_percent": True, "orphaned_percent_0": False,
                      "theta_max_end": False}


def plan_rows(rows: list[dict], rank_by: str, min_remnant_fraction: float) -> list[dict]:
    """The runs ranked by ``rank_by`` (RANK_LARGEST_FIRST says which way), numbered from 1, each flagged where
    its remnant is below ``min_remnant_fraction`` of the healthy organ; rows without cut columns are left out."""
    cut = [dict(r) for r in rows if "remnant_percent" in r]
    cut.sort(key=lambda r: r[rank_by], reverse=RANK_LARGEST_FIRST[rank_by])
    for i, r in enumerate(cut, 1):
        r["rank"] = i
        r["remnant_below_min"] = r["remnant_percent"] < 100.0 * min_remnant_fraction
    return cut


def to_csv(rows: list[dict]) -> str:
    cols = list(rows[0]) if rows else []
    return ",".join(cols) + "\n" + "".join(",".join(str(r[c]) for c in cols) + "\n" for r in rows)


def markdown(rows: list[dict]) -> str:
    if not rows:
        return ""
    cols = list(rows[0])

    def fmt(v):
        return f"{v:.5g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---:|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def legend_text(value) -> str:
    """A swept value in a legend: numbers as %g, names as they are."""
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def plot_comparison(study: xr.Dataset, keys: list[str], volume_png, hist_png, baseline=None) -> None:
    """Volume curves of all runs in one figure (% of the healthy organ where runs are cuts, with the 90 % line;
    else relative to t = 0), runs that differ only in trees.seed as their mean with a band from the lowest to
    the highest seed, each with its ``baseline`` curve dashed where given; and the (seed-mean) q_supply
    histograms at t = 0 and at the last output time side by side."""
    from .figures import finish, pyplot
    plt = pyplot()
    flat = by_run(study, keys)
    of_full = "volume_percent_of_full" in flat
    groups: dict[str, list[int]] = {}
    for i in range(flat.sizes["run"]):
        r = flat.isel(run=i)
        label = ", ".join(f"{k.split('.')[-1]}={legend_text(r[k].item())}" for k in keys
                          if k in r.coords and k != "trees.seed") or "run"
        groups.setdefault(label, []).append(i)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    fig2, (ax0, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for n, (label, members) in enumerate(groups.items()):
        runs = [unpadded(flat.isel(run=i)) for i in members]
        t = runs[0].step_time_h.values
        curves = np.array([r.step_volume.values * (float(r.volume_percent_of_full[0] / r.volume[0]) if of_full
                                                   else 1.0 / r.step_volume.values[0]) for r in runs])
        seeds = f" ({len(members)} seeds)" if len(members) > 1 else ""
        line, = ax.plot(t, curves.mean(axis=0), label=label + seeds)
        if len(members) > 1:
            ax.fill_between(t, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.2, lw=0)
        if baseline is not None:
            ax.plot(t, baseline[members[0]], ls="--", lw=0.9, color=line.get_color(),
                    label="0D baseline" if n == 0 else None)
        hist = np.mean([r.q_supply_histogram.values for r in runs], axis=0)
        ax0.step(runs[0].q_bin_centre.values, hist[0], where="mid", label=label + seeds)
        ax2.step(runs[0].q_bin_centre.values, hist[-1], where="mid", label=label + seeds)
    if of_full:
        ax.axhline(RECOVERED_PERCENT, color="0.4", lw=0.8, ls="--", label=f"{RECOVERED_PERCENT:g} %")
    ylabel = "volume [% of the healthy organ]" if of_full else "volume / volume at t = 0"
    finish(fig, ax, volume_png, "t [h]", ylabel)
    ax0.set_title("t = 0", fontsize=10)
    ax2.set_title(f"t = {float(flat.time_h[-1]):g} h", fontsize=10)
    ax0.set_xlabel(r"$q_{supply}$ [1/s]")
    ax0.set_ylabel("relative frequency")
    ax0.grid(alpha=0.3)
    finish(fig2, ax2, hist_png, r"$q_{supply}$ [1/s]", "")
