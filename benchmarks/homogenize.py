"""Homogenization timings: the paper's disk (about 46,000 triangles, full-size trees) at AV 1 and 5 mm,
3D liver cases, and the grid kernel against a brute-force reference.

    .venv/bin/python benchmarks/homogenize.py [--liver-terminals 16000 --liver-mesh-size 3.5]
        -> results/benchmarks/homogenize.json, results/benchmarks/homogenize-av*.png

With ``--liver-matrix`` the liver cases run through the command line, one process per
step (so each peak memory is the step's own): a mesh per ``--liver-mesh-size``, trees
per ``--liver-terminals`` on the finest mesh, and `liverstudy homogenize` (AV 5 mm) for
every pair, which shows how the time scales with cells and with segments.

With ``--files MESH TREES`` (a study's mesh.msh and trees.nc) it times `homogenize` on those, at every
``--av`` radius and ``--r-thresh`` (lumped compartments), and nothing else:

    .venv/bin/python benchmarks/homogenize.py --files results/S/mesh-base/mesh.msh \
        results/S/mesh-base/trees-base/trees.nc --av 2.5 5 10 --r-thresh 0.1515 --name homogenize-256k
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr
from _common import OUT_DIR, peak_rss_mib, timer, write

from liverstudy import config as lsconfig
from liverstudy.homogenize.averaging import clip_interval, segment_sums
from liverstudy.homogenize.compute import homogenize
from liverstudy.io.inputs import mesh_and_forest
from liverstudy.analysis.maps import plot_coefficients
from liverstudy.mesh.build import build_mesh
from liverstudy.trees.generate import build_forest


def case(sets):
    cfg = lsconfig.load(None, sets)
    mesh = build_mesh(cfg["domain"])
    t0 = time.perf_counter()
    forest = build_forest(mesh, cfg["domain"], cfg["trees"])
    return cfg, mesh, forest, time.perf_counter() - t0


def run(mesh, forest, R, label, png=None, r_thresh=0.1, eta=3.6e-6):
    rec = {"case": label, "av_radius": R, "r_thresh": r_thresh, "cells": len(mesh.cells),
           "segments": int(np.sum(forest.parent >= 0))}
    with timer(rec):
        c = homogenize(mesh, forest, R, r_thresh, None, eta)
    rec.update(peak_rss_mib=round(peak_rss_mib(), 1), mass_balance_in_relative=c.attrs["mass_balance_in_relative"],
               n_lower_supply=c.attrs["n_lower_supply"], beta_supply_median=float(np.median(c.beta_supply)))
    if png:
        plot_coefficients(mesh, c, png)
        rec["png"] = str(png)
    print(rec, flush=True)
    return rec


def on_files(mesh_path: Path, trees_path: Path, radii: list[float], r_thresh: float) -> list[dict]:
    """`homogenize` (lumped) on a study's own mesh and forest at each AV radius."""
    mesh, forest, eta = mesh_and_forest(mesh_path, trees_path)
    return [run(mesh, forest, R, f"{mesh_path} + {trees_path}", r_thresh=r_thresh, eta=eta) for R in radii]


def brute_force_check():
    rng = np.random.default_rng(0)
    p0 = rng.uniform(-10, 10, (4000, 3))
    p1 = p0 + rng.normal(scale=0.4, size=p0.shape)
    w = rng.uniform(size=4000)
    centres = rng.uniform(-10, 10, (2000, 3))
    R = 2.0
    t0 = time.perf_counter()
    T, _ = segment_sums(centres, p0, p1, w, np.zeros((4000, 0)), R, 3)
    fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = p1 - p0
    ell = np.linalg.norm(d, axis=1)
    ref = np.empty_like(T)
    for k, c in enumerate(centres):
        a, b = clip_interval(p0, p1, c, R)
        ref[k] = np.einsum("a,ai,aj->ij", w * np.maximum(b - a, 0) / ell, d, d)
    brute = time.perf_counter() - t0
    return {"centres": 2000, "segments": 4000, "grid_s": fast, "brute_force_s": brute,
            "speed_up": brute / fast, "max_abs_difference": float(np.abs(T - ref).max()),
            "max_abs_value": float(np.abs(ref).max())}


def step(args: list[str], log: Path) -> dict:
    """Run one `liverstudy` step in its own process: wall time and that process's peak RSS."""
    t0 = time.perf_counter()
    with open(log, "a") as out:
        proc = subprocess.Popen([sys.executable, "-m", "liverstudy.cli", *args], stdout=out,
                                stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise RuntimeError(f"liverstudy {' '.join(args)} failed, see {log}")
    return {"wall_s": round(time.perf_counter() - t0, 2), "peak_rss_mib": round(usage.ru_maxrss / 1024, 1)}


def liver_matrix(terminals: list[int], mesh_sizes: list[float], work: Path) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    log = work / "log.txt"
    liver = ["--set", "domain.kind=liver"]
    meshes, trees, runs = {}, {}, []
    for h in mesh_sizes:
        path = work / f"mesh-{h:g}.msh"
        rec = step(["mesh", *liver, "--set", f"domain.mesh_size={h}", "--out", str(path)], log)
        rec["cells"] = json.loads(path.with_suffix(".json").read_text())["summary"]["n_cells"]
        meshes[h] = {"path": path, **rec}
        print("mesh", h, rec, flush=True)
    finest = min(mesh_sizes)
    for n in terminals:
        path = work / f"trees-{n}.nc"
        sets = [*liver, "--set", f"domain.mesh_size={finest}"]
        for net in ("supply", "drain"):
            sets += ["--set", f"trees.networks.{net}.terminals={n}", "--set", f"trees.networks.{net}.flow=1000"]
        rec = step(["trees", *sets, "--mesh", str(meshes[finest]["path"]), "--out", str(path)], log)
        with xr.open_dataset(path) as ds:
            rec["segments"] = int((ds["parent"] >= 0).sum())
        trees[n] = {"path": path, **rec}
        print("trees", n, rec, flush=True)
    for n in terminals:
        for h in mesh_sizes:
            out = work / f"homogenized-{n}-{h:g}.nc"
            rec = step(["homogenize", *liver, "--set", f"domain.mesh_size={h}",
                        "--set", "homogenization.av_radius=5", "--mesh", str(meshes[h]["path"]),
                        "--trees", str(trees[n]["path"]), "--out", str(out)], log)
            with xr.open_dataset(out) as ds:
                rec.update(terminals_per_tree=n, mesh_size=h, cells=int(ds.sizes["cell"]),
                           segments=trees[n]["segments"], homogenize_s=float(ds.attrs["time_s"]),
                           n_lower_supply=int(ds.attrs["n_lower_supply"]),
                           n_lower_drain=int(ds.attrs["n_lower_drain"]),
                           mass_balance_in_relative=float(ds.attrs["mass_balance_in_relative"]))
            runs.append(rec)
            print("homogenize", rec, flush=True)
    return {"meshes": {str(h): {k: v for k, v in m.items() if k != "path"} for h, m in meshes.items()},
            "trees": {str(n): {k: v for k, v in t.items() if k != "path"} for n, t in trees.items()},
            "homogenize": runs, "work_dir": str(work)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--liver-terminals", type=int, nargs="*", default=[16000])
    ap.add_argument("--liver-mesh-size", type=float, nargs="*", default=[3.5])
    ap.add_argument("--skip-disk", action="store_true")
    ap.add_argument("--name", default="homogenize")
    ap.add_argument("--liver-matrix", action="store_true",
                    help="every terminal count x every mesh size, one CLI process per step")
    ap.add_argument("--skip-brute-force", action="store_true")
    ap.add_argument("--files", nargs=2, type=Path, metavar=("MESH", "TREES"),
                    help="time homogenize on this mesh.msh and trees.nc only")
    ap.add_argument("--av", type=float, nargs="*", default=[2.5, 5.0, 10.0], help="AV radii [mm] with --files")
    ap.add_argument("--r-thresh", type=float, default=0.1, help="r_thresh [mm] with --files")
    args = ap.parse_args()
    segment_sums(np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), np.ones(1), np.ones((1, 1)), 1.0, 3)  # JIT
    if args.files:
        write(args.name, {"files": on_files(*args.files, args.av, args.r_thresh)})
        return
    results = {"targets": {"disk_av1_s": 30, "disk_av5_s": 120}}
    if not args.skip_brute_force:
        results["brute_force"] = brute_force_check()
        print(results["brute_force"], flush=True)
    if not args.skip_disk:
        _, mesh, forest, t_trees = case(["domain.mesh_size=0.125", "trees.networks.supply.terminals=21991",
                                         "trees.networks.drain.terminals=21929"])
        results["disk"] = [run(mesh, forest, R, "disk paper", OUT_DIR / f"homogenize-av{R:g}.png")
                           for R in (1.0, 5.0)]
        results["disk_trees_s"] = t_trees
    if args.liver_matrix:
        results["liver_matrix"] = liver_matrix(args.liver_terminals, args.liver_mesh_size,
                                               OUT_DIR / f"{args.name}-work")
        write(args.name, results)
        return
    results["liver"] = []
    for n, h in zip(args.liver_terminals, args.liver_mesh_size):
        _, mesh, forest, t_trees = case(["domain.kind=liver", f"domain.mesh_size={h}",
                                         f"trees.networks.supply.terminals={n}", "trees.networks.supply.flow=1000",
                                         f"trees.networks.drain.terminals={n}", "trees.networks.drain.flow=1000"])
        rec = run(mesh, forest, 5.0, f"liver, {n} terminals per tree, mesh_size {h}")
        rec["trees_s"] = t_trees
        results["liver"].append(rec)
    write(args.name, results)


if __name__ == "__main__":
    main()
