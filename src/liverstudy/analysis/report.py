"""The report step: study.nc -> report.md and .csv (one row per run) and PNGs comparing the runs."""
from __future__ import annotations

from pathlib import Path

from ..io.atomic import atomic_outputs
from ..io.inputs import InputError
from ..io.layout import ReportOutputs
from ..io.netcdf import read_dataset
from ..logs import get_logger
from .study import comparison_rows, markdown, plot_comparison, to_csv

log = get_logger("report")


def run(study: dict, study_file: Path, out: Path) -> ReportOutputs:
    """Markdown/CSV comparison table and PNG plots of the study."""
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
            f"![volume]({outs.volume_png.name})", "", f"![histograms]({outs.histograms_png.name})", ""]))
        csv.write_text(to_csv(rows))
    log.info("report of %d runs: %s", len(rows), ", ".join(str(p) for p in outs.paths()))
    return outs
