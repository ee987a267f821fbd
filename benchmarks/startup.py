"""Start-up of `liverstudy trees`: one tree of 4,001 terminals in a sphere of radius 10 mm (mesh_size 1).

    .venv/bin/python benchmarks/startup.py [--runs 5] [--terminals 4001] -> results/benchmarks/startup.json

The whole-process wall time of the command line (median of ``--runs``, after one run that fills numba's
cache), and its split, measured in a separate process: imports of the trees step, config, mesh reading, JIT
(numba's first calls: a 40-terminal tree built twice, the first build's extra time), then the real forest's
phases (sampling, topology, geometry, annealing, check = repair and final containment check, setup = locator,
voxel grid and the rest of build_forest), and the rest (interpreter start, statistics, writing) as the CLI
wall time minus all of these. Target (issue 17): at most 1.0 s for the whole process.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from _common import write

SPLIT = r"""
import json, sys, time
t0 = time.perf_counter()
from liverstudy import config as lsconfig
from liverstudy.io.mesh_files import read_mesh
from liverstudy.trees import step
from liverstudy.trees.generate import build_forest
t_import = time.perf_counter() - t0
cfg = lsconfig.load(sys.argv[1])
t1 = time.perf_counter()
mesh = read_mesh(sys.argv[2])
t_read = time.perf_counter() - t1
small = json.loads(json.dumps(cfg["trees"]))
for net in small["networks"].values():
    net["terminals"] = 40
builds = []
for _ in range(2):
    t2 = time.perf_counter()
    build_forest(mesh, cfg["domain"], small)
    builds.append(time.perf_counter() - t2)
forest = build_forest(mesh, cfg["domain"], cfg["trees"])
tree, a = forest.trees[0].attrs, forest.attrs
phases = {"sampling_s": a["time_sampling_s"], "topology_s": tree["time_topology_s"],
          "geometry_s": tree["time_geometry_s"], "annealing_s": tree["time_annealing_s"],
          "check_s": a["time_repair_s"]}
phases["setup_s"] = a["time_total_s"] - sum(phases.values())
print("RESULT" + json.dumps({"imports_s": t_import, "config_s": t1 - t0 - t_import, "mesh_read_s": t_read,
                             "jit_s": builds[0] - builds[1], **phases}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--terminals", type=int, default=4001)
    ap.add_argument("--name", default="startup", help="results/benchmarks/<name>.json")
    args = ap.parse_args()
    cli = [str(Path(sys.executable).with_name("liverstudy"))]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        config = tmp / "sphere.yaml"
        config.write_text(yaml.safe_dump({
            "domain": {"kind": "ellipsoid", "semi_axes": [10.0, 10.0, 10.0], "mesh_size": 1.0},
            "trees": {"networks": {"supply": {"kind": "supply", "terminals": args.terminals, "flow": 80.0,
                                              "root_pressure": 0.4, "pressure_drop": 0.2}}}}))
        mesh = tmp / "mesh.msh"
        subprocess.run(cli + ["mesh", "--config", str(config), "--out", str(mesh)], check=True,
                       capture_output=True)
        walls = []
        for k in range(args.runs + 1):                  # the first run fills numba's cache
            t0 = time.perf_counter()
            subprocess.run(cli + ["trees", "--config", str(config), "--mesh", str(mesh),
                                  "--out", str(tmp / f"run{k}" / "trees.nc")], check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        proc = subprocess.run([sys.executable, "-c", SPLIT, str(config), str(mesh)], check=True,
                              capture_output=True, text=True)
    split = json.loads(proc.stdout.split("RESULT", 1)[1])
    wall = statistics.median(walls[1:])
    phases = ("imports_s", "config_s", "mesh_read_s", "jit_s", "sampling_s", "topology_s", "geometry_s",
              "annealing_s", "check_s", "setup_s")
    split["rest_s"] = wall - sum(split[k] for k in phases)
    res = {"target_wall_s": 1.0, "terminals": args.terminals, "process_wall_s": wall,
           "process_wall_runs_s": walls[1:], "first_run_s": walls[0], "split": split}
    print(f"liverstudy trees, {args.terminals} terminals: {wall:.2f} s (median of {args.runs}); split "
          + ", ".join(f"{k[:-2]} {split[k]:.2f}" for k in (*phases, "rest_s")))
    write(args.name, res)


if __name__ == "__main__":
    main()
