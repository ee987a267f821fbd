"""3D growth cost per time step: perfusion against mechanics on the built-in liver at three mesh sizes.

config/liver.yaml's setup (three trees of 32,000 terminals, segments II + III cut, AV 5 mm, P2
perfusion, P1 mechanics, dt 15 h); one forest, built in the finest mesh, serves every size. At
each size: healthy perfusion -> q_equi, staircase cut, remnant coefficients, then t = 0 and the
first ``--steps`` growth steps; per step the perfusion and mechanics wall times, CG and Newton/GMRES
iterations. Targets: the mechanics solve per step costs at most 2x one perfusion solve (issue 13);
a whole growth step (perfusion from the last pressures with the kept AMG hierarchy, mechanics
Newton from the last equilibrium) at most 1.5x one perfusion solve from scratch, the one at
t = 0 (issue 17). ``--reuse-preconditioner 0`` measures the loop that sets the hierarchy up at
every step.

    .venv/bin/python benchmarks/grow.py [--mesh-size 7 5 3.1] [--terminals 32000] [--steps 4]
                                        [--reuse-preconditioner 1.5] -> results/benchmarks/grow.json
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import peak_rss_mib, write

from liverstudy import config as lsconfig
from liverstudy.fem import compat
from liverstudy.grow.loop import run_growth
from liverstudy.homogenize.coefficients import with_beta_floor
from liverstudy.homogenize.compute import homogenize
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh.build import build_mesh
from liverstudy.perfuse.problem import PerfusionProblem
from liverstudy.resect.cut import cut_mesh, plane_indicator, resect_forest
from liverstudy.trees.generate import build_forest

LIVER = Path(__file__).resolve().parents[1] / "config" / "liver.yaml"


def study_config(terminals: int, av_radius: float | None, reuse: float | None) -> dict:
    """config/liver.yaml with ``terminals`` per tree and r_thresh scaled as there (Murray, r ~ N^-1/3)."""
    cfg = lsconfig.load(LIVER)
    sets = [f"trees.networks.{name}.terminals={terminals}" for name in cfg["trees"]["networks"]]
    sets.append(f"homogenization.r_thresh={0.2 * (890782 / terminals) ** (1 / 3):.4g}")
    if av_radius is not None:
        sets.append(f"homogenization.av_radius={av_radius}")
    if reuse is not None:
        sets.append(f"perfusion.reuse_preconditioner={reuse}")
    return lsconfig.load(LIVER, sets)


def dolfinx_mesh(mesh, tmp: str, name: str):
    write_mesh(mesh, Path(tmp) / f"{name}.msh", {})
    return compat.read_mesh(Path(tmp) / f"{name}.xdmf")


def one_size(cfg: dict, forest, mesh, steps: int) -> dict:
    h, pc, g = cfg["homogenization"], cfg["perfusion"], cfg["growth"]
    eta, res = cfg["trees"]["eta"], cfg["resection"]
    coefficients = lambda m, f: with_beta_floor(homogenize(m, f, h["av_radius"], h["r_thresh"],     # noqa: E731
                                                           h["source_sigma"], eta), pc["beta_floor"])[0]
    rec = {"mesh_size": cfg["domain"]["mesh_size"], "cells": len(mesh.cells)}
    removed = plane_indicator(res["plane"]["point"], res["plane"]["normal"], res["offset"])
    remnant, kept = cut_mesh(mesh, removed)
    resected, _ = resect_forest(forest, removed, res["inflow_factor"], eta, res["vessel_response"])
    t0 = time.perf_counter()
    healthy_c, remnant_c = coefficients(mesh, forest), coefficients(remnant, resected)
    rec["homogenize_s"] = round(time.perf_counter() - t0, 2)
    with tempfile.TemporaryDirectory() as tmp:
        prob = PerfusionProblem.from_config(dolfinx_mesh(mesh, tmp, "healthy"), healthy_c, pc)
        info = prob.solve()
        q_equi = prob.cell_results()["q_supply"][kept]
        p_ref = prob.cell_results()["p_micro"][kept]
        rec.update(healthy_dofs=prob.n_dofs, healthy_perfusion_s=round(info.seconds, 2),
                   healthy_cg_iterations=info.iterations)
        prob.destroy()
        growth = dict(g, t_end_h=steps * g["dt_h"], output_times_h=[0.0])
        t0 = time.perf_counter()
        hist = run_growth(dolfinx_mesh(remnant, tmp, "remnant"), remnant_c, q_equi, p_ref, growth, pc,
                          remnant.cell_volumes())
        rec["growth_s"] = round(time.perf_counter() - t0, 2)
    perf, mech = np.array(hist.perfusion_seconds), np.array(hist.mechanics_seconds)
    rec.update(remnant_cells=len(remnant.cells), steps=len(perf),
               perfusion_s=perf.round(2).tolist(), mechanics_s=mech.round(2).tolist(),
               perfusion_setup_s=np.round(hist.perfusion_setup_seconds, 2).tolist(),
               step_s=np.round(hist.step_seconds, 2).tolist(),
               perfusion_cg_iterations=hist.perfusion_iterations, newton_iterations=hist.newton_iterations,
               mechanics_gmres_iterations=hist.krylov_iterations, load_increments=hist.load_increments,
               volume_ratio_end=hist.volume[-1] / remnant.volume())
    grown = slice(1, None)              # step 0 has theta = 1: the pressure load alone
    rec["mechanics_over_perfusion"] = round(float(mech[grown].mean() / perf[grown].mean()), 3)
    rec["step_over_fresh_perfusion"] = round(float(np.mean(hist.step_seconds[1:]) / perf[0]), 3)
    rec["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(rec, flush=True)
    return rec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh-size", type=float, nargs="+", default=[7.0, 5.0, 3.1])   # 3.1 mm: > 400k cells
    ap.add_argument("--terminals", type=int, default=32000, help="per tree (config/liver.yaml: 32,000)")
    ap.add_argument("--steps", type=int, default=4, help="growth steps of dt_h (15 h) after t = 0, per size")
    ap.add_argument("--av-radius", type=float, help="mm (default: config/liver.yaml's 5 mm)")
    ap.add_argument("--reuse-preconditioner", type=float,
                    help="perfusion.reuse_preconditioner (default: the schema's; 0 sets the AMG up every step)")
    ap.add_argument("--name", default="grow")
    args = ap.parse_args()
    cfg = study_config(args.terminals, args.av_radius, args.reuse_preconditioner)
    fine_cfg = lsconfig.apply_sets(cfg, {"domain.mesh_size": min(args.mesh_size)})
    t0 = time.perf_counter()
    fine = build_mesh(fine_cfg["domain"])
    forest = build_forest(fine, fine_cfg["domain"], cfg["trees"])
    trees_s = round(time.perf_counter() - t0, 1)
    rows = []
    for h in sorted(args.mesh_size, reverse=True):
        c = lsconfig.apply_sets(cfg, {"domain.mesh_size": h})
        rows.append(one_size(c, forest, fine if h == min(args.mesh_size) else build_mesh(c["domain"]),
                             args.steps))
    h = cfg["homogenization"]
    write(args.name, {"targets": {"mechanics_over_perfusion": 2.0, "step_over_fresh_perfusion": 1.5},
                      "terminals_per_tree": args.terminals, "r_thresh": h["r_thresh"], "av_radius": h["av_radius"],
                      "reuse_preconditioner": cfg["perfusion"]["reuse_preconditioner"], "trees_s": trees_s,
                      "sizes": rows})


if __name__ == "__main__":
    main()
