"""The report step: study.nc -> report.md and .csv (one row per run) and PNGs comparing the runs."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_outputs
from ..io.inputs import InputError
from ..io.layout import ReportOutputs
from ..io.netcdf import read_dataset
from ..logs import get_logger
from .sensitivity import SEED, histogram_effects, main_effects, outcomes, variance_shares, zero_d_volume
from .study import (PLAN_TIMES_H, RECOVERED_PERCENT, by_run, comparison_rows, legend_text, markdown, plan_rows,
                    plot_comparison, unpadded, to_csv)

log = get_logger("report")


def plans_section(rows: list[dict], resection: dict, report: dict) -> list[str]:
    """Markdown lines of the cut-plan table: the plans ranked by report.rank_by, those below
    resection.min_remnant_fraction named."""
    ranked = plan_rows(rows, report["rank_by"], resection["min_remnant_fraction"])
    if not ranked:
        return []
    timed = f"time_to_{RECOVERED_PERCENT:g}_percent_h"
    cols = ["rank", "resection.plan", "remnant_percent", "resected_volume", "orphaned_percent_0",
            "hyperperfusion_mean_0", "hyperperfusion_p99_0", *(f"volume_percent_{t:g}h" for t in PLAN_TIMES_H),
            "volume_percent_end", timed, "theta_max_end", "remnant_below_min"]
    cols = [c for c in cols if c in ranked[0]]
    shown = []
    for r in ranked:
        row = {c: r[c] for c in cols}
        row[timed] = "not reached" if np.isnan(row[timed]) else row[timed]
        shown.append({c: ("–" if isinstance(v, float) and np.isnan(v) else v) for c, v in row.items()})
    low = [r["resection.plan"] for r in ranked if r["remnant_below_min"]]
    note = (f"Below the minimum remnant ({100 * resection['min_remnant_fraction']:g} % of the healthy organ, "
            f"resection.min_remnant_fraction): {', '.join(low)}." if low else
            f"Every plan keeps at least {100 * resection['min_remnant_fraction']:g} % of the healthy organ.")
    return ["## Cut plans", "", f"Ranked by {report['rank_by']} (report.rank_by).", "",
            markdown(shown), note,
            "Volumes in % of the healthy organ (resected_volume in mm^3); orphaned: cells with q_supply below "
            f"10 % of q_equi; hyperperfusion at t = 0: mean = the remnant's supply over the healthy supply at the "
            "same material points (sum q_supply V / sum q_equi V), p99 = the 99th volume percentile of q_supply / "
            f"q_equi over interior cells (report.csv also has the maximum); {timed}: first time the volume "
            f"reaches {RECOVERED_PERCENT:g} % (linear between time steps); "
            "– : after the run's end.", ""]


def sensitivity_section(ds, keys: list[str]) -> list[str]:
    """Markdown lines of the sensitivity analysis of a full-grid study (analysis/sensitivity.py): main effects
    with the spread over seeds, the variance shares and the q_supply histogram distances."""
    if not keys:
        return ["## Sensitivity", "", "Not computed: nothing is swept.", ""]
    if "run" in ds.dims:
        return ["## Sensitivity", "", "Not computed: the runs do not form a full grid of the swept keys.", ""]
    found = outcomes(ds)
    effects = []
    for key in keys:
        per = {name: main_effects(v, key) for name, v in found.items()}
        for i, value in enumerate(ds[key].values):
            row = {"key": key, "value": value.item() if hasattr(value, "item") else value}
            for name, e in per.items():
                row[name] = f"{e[i].mean:.4g} ± {e[i].seed_spread:.2g}" if SEED in keys else f"{e[i].mean:.4g}"
            effects.append(row)
    shares = [{"outcome": name, **{k: round(v, 4) for k, v in variance_shares(v).items()}}
              for name, v in found.items()]
    distances = histogram_effects(ds, keys)
    spread = " ± the standard deviation over tree seeds of the per-seed means" if SEED in keys else ""
    return ["## Sensitivity", "",
            f"Main effects: each outcome's mean over the other swept keys{spread}.", "", markdown(effects),
            "Share of the variance explained by each swept key's main effect (balanced-grid ANOVA: the sum over "
            "all runs of (mean at the key's level - grand mean)^2 over the total sum of squares); interactions: "
            "the rest.", "", markdown(shares),
            "1-Wasserstein distance [1/s] between q_supply histograms at t = 0: of each value against the key's "
            "first value (the other keys and the seed equal), between seeds of the same parameters, and their "
            "ratio (effect / seed spread).", "", markdown(distances) if distances else "No key but the seed.\n",
            "![main effects]({main_effects})", ""]


def zero_d_rows(ds, keys: list[str], rows: list[dict], growth: dict, resection: dict) -> list[np.ndarray]:
    """The 0D baseline of each run (analysis/sensitivity.zero_d_volume at its growth parameters, undeformed
    remnant fraction and inflow factor) at its step times, in the units of the volume figure; adds
    ``volume_0d_end`` and ``volume_minus_0d_end`` to the rows."""
    flat = by_run(ds, keys)
    curves = []
    for i, row in enumerate(rows):
        r = unpadded(flat.isel(run=i))
        g = {k: (row[f"growth.{k}"] if f"growth.{k}" in row else growth[k]) for k in ("k_plus", "m_plus",
                                                                                       "theta_plus")}
        inflow = row.get("resection.inflow_factor", resection["inflow_factor"])
        cut = "volume_percent_of_full" in r
        # the remnant's undeformed volume over the healthy organ's (the volume at t = 0 is already deformed)
        f = float(r.volume_percent_of_full[0]) / 100.0 / float(r.volume_ratio[0]) if cut else 1.0
        v = zero_d_volume(r.step_time_h.values, f, g["k_plus"], g["m_plus"], g["theta_plus"], inflow)
        curve = 100.0 * v if cut else v / f
        row["volume_0d_end"] = float(curve[-1])
        measured = row["volume_percent_end"] if cut else row["volume_ratio_end"]
        row["volume_minus_0d_end"] = float(measured - curve[-1])
        curves.append(curve)
    return curves


def missing_runs(study: dict, ds, keys: list[str]) -> list[dict]:
    """The runs of study.sweep (every combination of its values) that the study file does not hold."""
    if not keys:
        return []
    flat = by_run(ds, keys)
    present = {tuple(legend_text(flat.isel(run=i)[k].item()) for k in keys) for i in range(flat.sizes["run"])}
    grid = itertools.product(*[study["sweep"][k] for k in keys])
    return [dict(zip(keys, combo)) for combo in grid if tuple(legend_text(v) for v in combo) not in present]


def run(study: dict, resection: dict, report: dict, growth: dict, study_file: Path, out: Path) -> ReportOutputs:
    """Markdown/CSV comparison table, the sensitivity analysis, the 0D baseline and PNG plots of the study; with
    resection.plan swept, the plans ranked."""
    outs = ReportOutputs.at(out)
    keys = list(study["sweep"])
    ds = read_dataset(study_file, "study file")
    missing = [k for k in keys if k not in ds.coords]
    if missing:
        raise InputError(f"--study {study_file}: no coordinate for swept key(s) {', '.join(missing)}")
    rows = comparison_rows(ds, keys)
    missing = missing_runs(study, ds, keys)
    if missing:
        log.warning("the study file holds %d of %d runs: missing %s", len(rows), len(rows) + len(missing),
                    "; ".join(", ".join(f"{k}={v}" for k, v in m.items()) for m in missing))
    baseline = zero_d_rows(ds, keys, rows, growth, resection)
    sensitivity = [line.replace("{main_effects}", outs.effects_png.name) for line in sensitivity_section(ds, keys)]
    with atomic_outputs(*outs.paths()) as (md, csv, vol_png, hist_png, effects_png, by_value_png):
        plot_comparison(ds, keys, vol_png, hist_png, baseline)
        plot_main_effects(ds, keys, effects_png)
        plot_histograms_by_value(ds, keys, by_value_png)
        md.write_text("\n".join([
            f"# Study {study['name']}", "", f"{len(rows)} runs; swept: {', '.join(keys) or 'nothing'}.", "",
            *(["## Missing runs", "", f"A partial study: {len(missing)} of the {len(rows) + len(missing)} runs of "
               "study.sweep have no growth file (failed or not run yet); everything below is over the others.",
               "", markdown(missing)] if missing else []),
            "## Comparison", "", markdown(rows),
            "volume_0d_end: the 0D baseline (the growth law with the spatially averaged stimulus "
            "q_supply / q_equi = inflow factor / (remnant fraction x theta)) at the last step, in the units of "
            "volume_percent_end or volume_ratio_end; volume_minus_0d_end: the simulation minus the baseline "
            "(dashed in the volume figure).", "",
            *(plans_section(rows, resection, report) if "resection.plan" in keys else []),
            *sensitivity,
            f"![volume]({outs.volume_png.name})", "", f"![histograms]({outs.histograms_png.name})", "",
            f"![histograms per value]({outs.by_value_png.name})", ""]))
        csv.write_text(to_csv(rows))
    log.info("report of %d runs: %s", len(rows), ", ".join(str(p) for p in outs.paths()))
    return outs


def plot_histograms_by_value(ds, keys: list[str], path: Path) -> None:
    """Small multiples: one row per swept key (the seed left out), one panel per value, each with the q_supply
    histogram at t = 0 and at the last output time averaged over the runs at that value."""
    from .figures import pyplot
    plt = pyplot()
    shown = [k for k in keys if k != SEED] if keys and "run" not in ds.dims else []
    ncols = max([ds.sizes[k] for k in shown], default=1)
    fig, axes = plt.subplots(max(len(shown), 1), ncols, figsize=(3.2 * ncols, 2.6 * max(len(shown), 1)),
                             squeeze=False, sharex=True)
    for ax in axes.flat:
        ax.set_axis_off()
    for row, key in enumerate(shown):
        others = [d for d in ds.q_supply_histogram.dims if d in keys and d != key]
        hist = ds.q_supply_histogram.mean(others) if others else ds.q_supply_histogram
        centres = ds.q_bin_centre.mean(others) if others and set(others) & set(ds.q_bin_centre.dims) \
            else ds.q_bin_centre
        for col, value in enumerate(ds[key].values):
            ax = axes[row, col]
            ax.set_axis_on()
            c = centres.sel({key: value}).values if key in centres.dims else centres.values
            h = hist.sel({key: value})
            ax.step(c, h.isel(time_h=0).values, where="mid", label="t = 0")
            ax.step(c, h.isel(time_h=-1).values, where="mid", label=f"t = {float(ds.time_h[-1]):g} h")
            ax.set_title(f"{key.split('.')[-1]} = {value.item() if hasattr(value, 'item') else value}", fontsize=9)
            ax.grid(alpha=0.3)
        axes[row, 0].set_ylabel("relative frequency")
    if shown:
        axes[0, 0].legend(fontsize=7)
        for ax in axes[-1]:
            ax.set_xlabel(r"$q_{supply}$ [1/s]")
    else:
        axes[0, 0].text(0.5, 0.5, "no full grid of swept keys", ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def plot_main_effects(ds, keys: list[str], path: Path) -> None:
    """One panel per outcome: its main effect against each swept key's values (by index), with the spread over
    seeds as error bars."""
    from .figures import pyplot
    plt = pyplot()
    found = outcomes(ds) if keys and "run" not in ds.dims else {}
    ncols = min(4, max(len(found), 1))
    nrows = -(-max(len(found), 1) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 3.2 * nrows), squeeze=False)
    for ax in list(axes.flat)[len(found):]:
        ax.set_axis_off()
    for ax, (name, values) in zip(axes.flat, found.items()):
        for key in keys:
            e = main_effects(values, key)
            ax.errorbar(range(len(e)), [x.mean for x in e], yerr=[x.seed_spread for x in e], marker="o",
                        capsize=3, label=key.split(".")[-1])
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("value index")
        ax.grid(alpha=0.3)
    if found:
        axes.flat[0].legend(fontsize=8)
    else:
        axes.flat[0].text(0.5, 0.5, "no full grid of swept keys", ha="center", va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
