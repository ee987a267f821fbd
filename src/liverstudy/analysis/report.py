"""The report step: study.nc -> report.md and .csv (one row per run) and PNGs comparing the runs."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.atomic import atomic_outputs
from ..io.inputs import InputError
from ..io.layout import ReportOutputs
from ..io.netcdf import read_dataset
from ..logs import get_logger
from .study import (PLAN_TIMES_H, RECOVERED_PERCENT, comparison_rows, markdown, plan_rows, plot_comparison,
                    to_csv)

log = get_logger("report")


def plans_section(rows: list[dict], resection: dict, report: dict) -> list[str]:
    """Markdown lines of the cut-plan table: the plans ranked by report.rank_by, those below
    resection.min_remnant_fraction named."""
    ranked = plan_rows(rows, report["rank_by"], resection["min_remnant_fraction"])
    if not ranked:
        return []
    timed = f"time_to_{RECOVERED_PERCENT:g}_percent_h"
    cols = ["rank", "resection.plan", "remnant_percent", "resected_volume", "orphaned_percent_0",
            "hyperperfusion_mean_0", "hyperperfusion_max_0", *(f"volume_percent_{t:g}h" for t in PLAN_TIMES_H),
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
            f"10 % of q_equi; hyperperfusion: q_supply / q_equi at t = 0 (mean volume-weighted, max over interior "
            f"cells); {timed}: first time the volume reaches {RECOVERED_PERCENT:g} % (linear between time steps); "
            "– : after the run's end.", ""]


def run(study: dict, resection: dict, report: dict, study_file: Path, out: Path) -> ReportOutputs:
    """Markdown/CSV comparison table and PNG plots of the study; with resection.plan swept, the plans ranked."""
    outs = ReportOutputs.at(out)
    keys = list(study["sweep"])
    ds = read_dataset(study_file, "study file")
    missing = [k for k in keys if k not in ds.coords]
    if missing:
        raise InputError(f"--study {study_file}: no coordinate for swept key(s) {', '.join(missing)}")
    rows = comparison_rows(ds, keys)
    with atomic_outputs(*outs.paths()) as (md, csv, vol_png, hist_png):
        plot_comparison(ds, keys, vol_png, hist_png)
        md.write_text("\n".join([
            f"# Study {study['name']}", "", f"{len(rows)} runs; swept: {', '.join(keys) or 'nothing'}.", "",
            "## Comparison", "", markdown(rows),
            *(plans_section(rows, resection, report) if "resection.plan" in keys else []),
            f"![volume]({outs.volume_png.name})", "", f"![histograms]({outs.histograms_png.name})", ""]))
        csv.write_text(to_csv(rows))
    log.info("report of %d runs: %s", len(rows), ", ".join(str(p) for p in outs.paths()))
    return outs
