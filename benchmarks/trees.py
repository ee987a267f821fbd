"""Tree generation: the paper's 2D disk benchmark and scaling in the 3D liver-like organ.

    .venv/bin/python benchmarks/trees.py [--sizes 1000 4000 16000 64000 256000] [--skip-disk]
        -> results/benchmarks/trees.json

Every case runs in its own process so that its peak memory is its own.
"""
import argparse
import json
import subprocess
import sys
import time

import numpy as np
from _common import peak_rss_mib, write

CASE = r"""
import json, sys, time
from liverstudy import config as lsconfig
from liverstudy.logs import setup_logging
from liverstudy.mesh.build import build_mesh
from liverstudy.trees.generate import build_forest
from liverstudy.trees.stats import statistics_table
setup_logging()
sets = json.loads(sys.argv[1])
cfg = lsconfig.load(None, sets)
mesh = build_mesh(cfg["domain"])
t0 = time.perf_counter()
forest = build_forest(mesh, cfg["domain"], cfg["trees"])
wall = time.perf_counter() - t0
import resource
out = {"wall_s": wall, "mesh_cells": len(mesh.cells), "n_nodes": forest.n_nodes,
       "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
       "attrs": {k: (v if not hasattr(v, "tolist") else v.tolist()) for k, v in forest.attrs.items()},
       "trees": [{"name": t.name, **{k: (v if not hasattr(v, "tolist") else v.tolist())
                                     for k, v in t.attrs.items()}} for t in forest.trees],
       "statistics": statistics_table(forest)}
print("RESULT" + json.dumps(out))
"""


def run_case(label, sets):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CASE, json.dumps(sets)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{label} failed:\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.split("RESULT", 1)[1])
    res.update(case=label, sets=sets, process_wall_s=time.perf_counter() - t0)
    for t in res["trees"]:
        t["quality_ratio"] = t["f_annealed"] / t["f_initial_topology_optimal_geometry"]
    print(f"{label}: {res['wall_s']:.1f} s, peak {res['peak_rss_mib']:.0f} MiB, "
          f"repairs {res['attrs']['intersections_repaired']} in {res['attrs']['time_repair_s']:.1f} s, "
          f"quality {[round(t['quality_ratio'], 4) for t in res['trees']]}", flush=True)
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[1000, 4000, 16000, 64000])
    ap.add_argument("--skip-disk", action="store_true")
    ap.add_argument("--liver-mesh-size", type=float, default=5.0)
    ap.add_argument("--name", default="trees", help="results/benchmarks/<name>.json")
    args = ap.parse_args()
    results = {"targets": {"disk_paper_wall_s": 180, "liver_time_exponent": 1.3}}
    if not args.skip_disk:
        results["disk_paper"] = run_case("disk r=10, 21,991 + 21,929 terminals (paper)", [
            "domain.kind=disk", "domain.radius=10", "domain.mesh_size=0.125",
            "trees.networks.supply.terminals=21991", "trees.networks.supply.root_pressure=0.4",
            "trees.networks.supply.flow=80", "trees.networks.drain.terminals=21929",
            "trees.networks.drain.root_pressure=0.0", "trees.networks.drain.flow=80"])
    scaling = []
    for n in args.sizes:
        scaling.append(run_case(f"liver, {n} terminals per tree", [
            "domain.kind=liver", f"domain.mesh_size={args.liver_mesh_size}",
            f"trees.networks.supply.terminals={n}", "trees.networks.supply.flow=1000",
            f"trees.networks.drain.terminals={n}", "trees.networks.drain.flow=1000"]))
        results["liver_scaling"] = scaling
        if len(scaling) >= 2:
            N = np.array(args.sizes[:len(scaling)], float)
            T = np.array([c["wall_s"] for c in scaling])
            results["liver_time_exponent"] = float(np.polyfit(np.log(N), np.log(T), 1)[0])
            results["liver_time_exponent_pairwise"] = (np.diff(np.log(T)) / np.diff(np.log(N))).tolist()
            print("fitted exponent of time vs N:", round(results["liver_time_exponent"], 3))
        results["driver_peak_rss_mib"] = peak_rss_mib()
        write(args.name, results)          # after every case: a long run keeps what it measured


if __name__ == "__main__":
    main()
