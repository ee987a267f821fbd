"""The paper's disk growth benchmark, run through the workflow (config/disk-paper.yaml).

Reports the area at 0 h and 300 h (paper: 314.16 -> 627.08 mm^2), the theta distribution, wall time
per step and in total, the step timings of every rule, and what the growth law alone predicts when
q_supply falls as 1/theta (uniform growth of a doubled inflow: gamma = 2/theta - 1).

    .venv/bin/python benchmarks/disk.py [--config config/disk-paper.yaml] -> results/benchmarks/disk.json
"""
import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr
from _common import ROOT, write

from liverstudy import config as lsconfig
from liverstudy.analysis.histograms import weighted_stats
from liverstudy.grow import law


def law_alone(k_plus, m_plus, theta_plus, dt_h, t_end_h, factor):
    """theta(t) if q_supply = factor * q_equi / theta everywhere (gamma = factor/theta - 1)."""
    th = [1.0]
    for _ in range(int(round(t_end_h / dt_h))):
        g = factor / th[-1] - 1.0
        th.append(float(law.euler_step(th[-1], g, dt_h, k_plus, m_plus, theta_plus)))
    return np.array(th)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default=str(ROOT / "config" / "disk-paper.yaml"))
    ap.add_argument("--name", default="disk")
    ap.add_argument("--no-run", action="store_true", help="only analyse the results already there")
    args = ap.parse_args()
    cfg = lsconfig.load(args.config)
    t0 = time.perf_counter()
    if not args.no_run:
        snakemake = str(Path(sys.executable).parent / "snakemake")
        subprocess.run([snakemake, "--cores", "2", "--configfile", args.config, "--rerun-incomplete",
                        "-q", "progress"], cwd=ROOT, check=True)
    wall = time.perf_counter() - t0 if not args.no_run else None
    name = cfg["study"]["name"]
    results = ROOT / cfg["study"]["results_dir"] / name
    growth_file = sorted(results.glob("**/grow-k_plus~0.01/growth.nc"))[0]
    ds = xr.open_dataset(growth_file)
    g = cfg["growth"]
    pred = law_alone(g["k_plus"], g["m_plus"], g["theta_plus"], g["dt_h"], g["t_end_h"],
                     cfg["resection"]["inflow_factor"])
    theta_end = ds["theta"].isel(time_h=-1).values
    w = ds["cell_volume"].values
    rules = {}
    for tsv in (results / "benchmarks").glob("**/*.tsv"):
        with open(tsv) as fh:
            row = next(csv.DictReader(fh, delimiter="\t"))
        rules[str(tsv.relative_to(results / "benchmarks"))] = {
            "s": float(row["s"]),
            "max_rss_mib": float(row["max_rss"]) if row["max_rss"] not in ("-", "NA") else None}
    a0 = float(ds.attrs["volume_initial"])
    res = {
        "config": str(args.config), "growth_file": str(growth_file),
        "cells": int(ds.sizes["cell"]), "area_mesh_mm2": a0,
        "area_t0_mm2": float(ds.volume.sel(time_h=0.0)), "area_t300_mm2": float(ds.volume.isel(time_h=-1)),
        "paper_area_t0_mm2": 314.16, "paper_area_t300_mm2": 627.08,
        "theta_end": {**dict(zip(("min", "mean", "max", "std"), weighted_stats(theta_end, w))),
                      "quantiles_5_50_95": np.quantile(theta_end, [0.05, 0.5, 0.95]).tolist()},
        "q_supply_mean_by_time": dict(zip(map(float, ds.time_h.values), map(float, ds.q_supply_mean.values))),
        "law_alone_theta_300h": float(pred[-1]), "law_alone_area_300h_mm2": a0 * float(pred[-1]),
        "law_with_gamma_1_theta_300h": float(law.integrate([g["t_end_h"]], 1.0, g["k_plus"], g["m_plus"],
                                                           g["theta_plus"], g["dt_h"])[0]),
        "step_seconds_mean": float(ds.step_seconds.mean()), "grow_total_s": float(ds.attrs["total_time_s"]),
        "newton_iterations_mean": float(ds.step_newton_iterations.mean()),
        "perfusion_iterations_mean": float(ds.step_perfusion_iterations.mean()),
        "mass_balance_max": float(np.abs(ds.step_mass_balance).max()),
        "workflow_wall_s": wall, "rules": rules, "growth_file_commit": ds.attrs.get("liverstudy_git_commit"),
    }
    print({k: v for k, v in res.items() if k != "rules"})
    write(args.name, res)


if __name__ == "__main__":
    main()
