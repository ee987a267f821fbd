"""Tree generation: the paper's 2D disk benchmark and scaling in the 3D built-in liver.

    .venv/bin/python benchmarks/trees.py [--sizes 16000 64000 256000] [--trees 3] [--skip-disk] [--threads 2]
        [--set KEY=VALUE ...] [--name trees] -> results/benchmarks/<name>.json

--threads N: up to N trees optimised at once (the forest does not depend on it).

--trees 3: the paper's hepatic artery, portal vein and hepatic vein (Table "Parameters for synthetic
tree generation of the full liver example"); --trees 2: one supplying and one draining tree of 1,000 mm^3/s.
Every forest is checked for segments outside the organ (exact test and the locator's sampling).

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
forest = build_forest(mesh, cfg["domain"], cfg["trees"], workers=int(sys.argv[2]))
wall = time.perf_counter() - t0
import resource
import numpy as np
outside = None
if mesh.dim == 3:
    from liverstudy.mesh.cell_grid import CellGrid
    from liverstudy.mesh.locate import MeshLocator
    seg = np.flatnonzero(forest.parent >= 0)
    a, b = forest.position[forest.parent[seg]], forest.position[seg]
    outside = {"exact": int(np.sum(~CellGrid.from_mesh(mesh).segments_inside(a, b))),
               "sampled_quarter_mesh_size": int(np.sum(~MeshLocator(mesh).segments_inside(
                   a, b, 0.25 * cfg["domain"]["mesh_size"])))}
out = {"wall_s": wall, "segments_outside": outside, "mesh_cells": len(mesh.cells), "n_nodes": forest.n_nodes,
       "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
       "attrs": {k: (v if not hasattr(v, "tolist") else v.tolist()) for k, v in forest.attrs.items()},
       "trees": [{"name": t.name, **{k: (v if not hasattr(v, "tolist") else v.tolist())
                                     for k, v in t.attrs.items()}} for t in forest.trees],
       "statistics": statistics_table(forest)}
print("RESULT" + json.dumps(out))
"""


def liver_networks(n_trees: int, n: int) -> dict:
    if n_trees == 2:
        return {"supply": {"kind": "supply", "terminals": n, "flow": 1000.0, "root_pressure": 1.0,
                           "pressure_drop": 0.9},
                "drain": {"kind": "drain", "terminals": n, "flow": 1000.0, "root_pressure": 0.0,
                          "pressure_drop": 0.02}}
    # the paper's pressure drops; roots chosen so that artery and portal terminals meet at 0.1 kPa
    return {"hepatic_artery": {"kind": "supply", "terminals": n, "flow": 4000.0, "root_pressure": 1.276,
                               "pressure_drop": 1.176},
            "portal_vein": {"kind": "supply", "terminals": n, "flow": 16000.0, "root_pressure": 0.317,
                            "pressure_drop": 0.217},
            "hepatic_vein": {"kind": "drain", "terminals": n, "flow": 20000.0, "root_pressure": 0.0,
                             "pressure_drop": 0.045}}


def run_case(label, sets, threads=1):
    t0 = time.perf_counter()
    # the case's log goes to our stderr as it runs: a paper-size case takes half an hour
    proc = subprocess.run([sys.executable, "-c", CASE, json.dumps(sets), str(threads)], stdout=subprocess.PIPE,
                          text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{label} failed (exit code {proc.returncode}); its log is above")
    res = json.loads(proc.stdout.split("RESULT", 1)[1])
    res.update(case=label, sets=sets, process_wall_s=time.perf_counter() - t0)
    for t in res["trees"]:
        t["quality_ratio"] = t["f_annealed"] / t["f_initial_topology_optimal_geometry"]
    print(f"{label}: {res['wall_s']:.1f} s, peak {res['peak_rss_mib']:.0f} MiB, "
          f"outside {res['segments_outside']}, "
          f"repairs {res['attrs']['intersections_repaired']} in {res['attrs']['time_repair_s']:.1f} s, "
          f"quality {[round(t['quality_ratio'], 4) for t in res['trees']]}", flush=True)
    return res


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[16000, 64000, 256000])
    ap.add_argument("--trees", type=int, choices=[2, 3], default=3)
    ap.add_argument("--skip-disk", action="store_true")
    ap.add_argument("--liver-mesh-size", type=float, default=5.0)
    ap.add_argument("--name", default="trees", help="results/benchmarks/<name>.json")
    ap.add_argument("--threads", type=int, default=2, help="trees optimised at once (liver cases)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a further config override for the liver cases, e.g. trees.repair_rounds=400")
    args = ap.parse_args()
    results = {"threads": args.threads,
               "targets": {"disk_paper_wall_s": 180, "liver_time_exponent": 1.3, "liver_segments_outside": 0}}
    if not args.skip_disk:
        results["disk_paper"] = run_case("disk r=10, 21,991 + 21,929 terminals (paper)", [
            "domain.kind=disk", "domain.radius=10", "domain.mesh_size=0.125",
            "trees.networks.supply.terminals=21991", "trees.networks.supply.root_pressure=0.4",
            "trees.networks.supply.flow=80", "trees.networks.drain.terminals=21929",
            "trees.networks.drain.root_pressure=0.0", "trees.networks.drain.flow=80"], args.threads)
    scaling = []
    for n in args.sizes:
        scaling.append(run_case(f"liver, {args.trees} trees of {n} terminals",
                                ["domain.kind=liver", f"domain.mesh_size={args.liver_mesh_size}",
                                 f"trees.networks={json.dumps(liver_networks(args.trees, n))}", *args.set],
                                args.threads))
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
