"""Perfusion solver timings.

- 3D liver-like organ at three mesh sizes (P2, up to > 1.5 M dofs): assembly, solve time and CG
  iterations of the coupled solve (CG + GAMG), side by side with three independent single-compartment
  solves (each compartment's diagonal block, scalar P2, same AMG and tolerance), and the coupled solve
  with lumped zeroth-order terms (perfusion.mass_lumping: diagonal coupling blocks); the lumped coupled
  solve and the three singles again with BoomerAMG (perfusion.preconditioner: hypre);
- the paper's disk (about 46,000 P2 triangles, full-size trees, AV 1 mm, r_thresh 0.1 mm):
  assembly + solve, direct and iterative, and the paper's two observations as numbers.

    .venv/bin/python benchmarks/perfuse.py [--liver-mesh-size 5 4 3.2] [--skip-disk] [--lumped-only]
        -> results/benchmarks/perfuse.json, results/benchmarks/perfuse-disk.png

--lumped-only (meshes whose consistent matrix does not fit, e.g. mesh_size 2.5 mm, 5.3 M dofs): every
coupled solve lumped, no consistent or fieldsplit solve.
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import ufl
from petsc4py import PETSc
from _common import OUT_DIR, peak_rss_mib, write

import dolfinx.fem
import dolfinx.fem.petsc
from liverstudy import config as lsconfig
from liverstudy.analysis.maps import plot_cell_fields
from liverstudy.fem import compat
from liverstudy.homogenize.compute import homogenize
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh.build import build_mesh
from liverstudy.homogenize.coefficients import with_beta_floor
from liverstudy.perfuse.problem import PerfusionProblem
from liverstudy.perfuse.solver import GAMG, HYPRE, LinearSolver
from liverstudy.trees.generate import build_forest


# schema defaults (K_micro, beta_floor, solver options), GAMG unless a case names hypre
PERFUSION = dict(lsconfig.load(None)["perfusion"], preconditioner="gamg")


def fields_of(c):
    """The pipeline's perfusion inputs: homogenized coefficients with the default beta floor."""
    return with_beta_floor(c, PERFUSION["beta_floor"])[0]


def dolfinx_mesh(mesh, tmp):
    write_mesh(mesh, Path(tmp) / "mesh.msh", {})
    return compat.read_mesh(Path(tmp) / "mesh.xdmf")


def aij_kib_per_dof(A) -> float:
    """Storage of an AIJ matrix per row [KiB]: 8-byte value + 4-byte column per stored entry, 4-byte row pointer
    (PETSc's own memory log is off in Debian's build)."""
    rows = A.getSize()[0]
    return round((12 * A.getInfo()["nz_used"] + 4 * rows) / 1024 / rows, 3)


def single_compartment_solves(prob, rtol, base=GAMG):
    """Each compartment's diagonal block as a scalar problem, solved with the same CG + AMG (``base``)."""
    mesh, c = prob.mesh, prob.coefficients
    V = compat.function_space(mesh, "Lagrange", prob.degree)
    p, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    dx = compat.ufl_mesh_measure(mesh, 2 * prob.degree)
    drains = [b + o for b, o in zip(c.beta_drain, c.beta_out)]
    mass = [*c.beta_supply, sum(c.beta_supply) + sum(c.beta_drain), *drains]
    out = []
    for i in range(len(c.names)):
        a = dolfinx.fem.form((ufl.inner(c.K[i] * ufl.grad(p), ufl.grad(v)) + mass[i] * p * v) * dx)
        L = dolfinx.fem.form(v * dx)
        A = dolfinx.fem.petsc.assemble_matrix(a)
        A.assemble()
        b = dolfinx.fem.petsc.assemble_vector(L)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        x = b.duplicate()
        s = LinearSolver(mesh.comm, "iterative", rtol, 2000, block_size=1, base=base)
        info = s.solve(A, b, x)
        out.append({"compartment": c.names[i], "iterations": info.iterations,
                    "seconds": round(info.seconds, 3), "dofs": info.n_dofs})
        s.destroy()
        A.destroy()
    return out


def liver(mesh_sizes, terminals, rtol, av_radius, lumped_only=False):
    cfg = lsconfig.load(None, ["domain.kind=liver", f"domain.mesh_size={min(mesh_sizes)}",
                               f"trees.networks.supply.terminals={terminals}", "trees.networks.supply.flow=1000",
                               f"trees.networks.drain.terminals={terminals}", "trees.networks.drain.flow=1000"])
    t0 = time.perf_counter()
    fine = build_mesh(cfg["domain"])
    forest = build_forest(fine, cfg["domain"], cfg["trees"])
    t_trees = time.perf_counter() - t0
    seg = forest.parent >= 0
    r_thresh = float(np.quantile(forest.radius[seg], 0.8))
    rows = []
    for h in sorted(mesh_sizes, reverse=True):
        dom = dict(cfg["domain"], mesh_size=h)
        mesh = fine if h == min(mesh_sizes) else build_mesh(dom)
        rec = {"mesh_size": h, "cells": len(mesh.cells), "r_thresh": r_thresh, "av_radius": av_radius}
        t0 = time.perf_counter()
        c = homogenize(mesh, forest, av_radius, r_thresh, None, cfg["trees"]["eta"])
        rec["beta_supply_zero_cells"] = int(np.sum(c.beta_supply == 0))
        rec["homogenize_s"] = round(time.perf_counter() - t0, 2)
        with tempfile.TemporaryDirectory() as tmp:
            dm = dolfinx_mesh(mesh, tmp)
            prob = PerfusionProblem.from_config(dm, fields_of(c), dict(PERFUSION, degree=2, solver="iterative",
                                                                       rtol=rtol, mass_lumping=lumped_only))
            info = prob.solve()
            mb = prob.mass_balance()
            rec.update(dofs=prob.n_dofs, assembly_s=round(prob.assembly_seconds, 3),
                       coupled_solve_s=round(info.seconds, 3), coupled_setup_s=round(info.setup_seconds, 3),
                       coupled_iterations=info.iterations, residual=info.residual,
                       mass_balance_relative=mb["mass_balance_relative"],
                       coupled_nnz=int(prob.A.getInfo()["nz_used"]),
                       coupled_matrix_kib_per_dof=aij_kib_per_dof(prob.A))
            single = single_compartment_solves(prob, rtol)
            rec["single_compartment"] = single
            rec["three_single_s"] = round(sum(s["seconds"] for s in single), 3)
            rec["coupled_over_three_single"] = round(info.seconds / rec["three_single_s"], 3)
            p_consistent = prob.p.x.array.copy()
            prob.destroy()
            if not lumped_only:
                split = dict(PERFUSION, degree=2, solver="iterative", rtol=rtol, preconditioner="fieldsplit",
                             max_it=5000)
                fs = PerfusionProblem.from_config(dm, fields_of(c), split)
                try:
                    fi = fs.solve()
                    rec.update(fieldsplit_iterations=fi.iterations, fieldsplit_solve_s=round(fi.seconds, 3))
                except RuntimeError as exc:
                    rec["fieldsplit"] = str(exc)
                fs.destroy()
            lumped = PerfusionProblem.from_config(dm, fields_of(c), dict(PERFUSION, degree=2, solver="iterative",
                                                                         rtol=rtol, mass_lumping=True))
            li = lumped.solve()
            lmb = lumped.mass_balance()
            rec.update(lumped_weights_s=round(lumped.lumped.weights_seconds, 3),
                       lumped_assembly_s=round(lumped.assembly_seconds, 3), lumped_solve_s=round(li.seconds, 3),
                       lumped_setup_s=round(li.setup_seconds, 3), lumped_iterations=li.iterations,
                       lumped_nnz=int(lumped.A.getInfo()["nz_used"]),
                       lumped_matrix_kib_per_dof=aij_kib_per_dof(lumped.A),
                       lumped_over_three_single=round(li.seconds / rec["three_single_s"], 3),
                       lumped_mass_balance_relative=lmb["mass_balance_relative"],
                       lumped_p_max=float(lumped.p.x.array.max()), consistent_p_max=float(p_consistent.max()),
                       lumped_minus_consistent_max_relative=float(np.abs(lumped.p.x.array - p_consistent).max()
                                                                 / np.abs(p_consistent).max()))
            p_lumped = lumped.p.x.array.copy()
            lumped.destroy()
            single = single_compartment_solves(prob, rtol, HYPRE)
            hyp = PerfusionProblem.from_config(dm, fields_of(c), dict(PERFUSION, degree=2, solver="iterative",
                                                                      rtol=rtol, mass_lumping=True,
                                                                      preconditioner="hypre"))
            hi = hyp.solve()
            rec.update(hypre_single_compartment=single,
                       hypre_three_single_s=round(sum(s["seconds"] for s in single), 3),
                       hypre_lumped_solve_s=round(hi.seconds, 3), hypre_lumped_setup_s=round(hi.setup_seconds, 3),
                       hypre_lumped_iterations=hi.iterations,
                       hypre_lumped_over_gamg_three_single=round(hi.seconds / rec["three_single_s"], 3),
                       hypre_lumped_minus_gamg_lumped_max_relative=float(
                           np.abs(hyp.p.x.array - p_lumped).max() / np.abs(p_lumped).max()))
            rec["hypre_lumped_over_hypre_three_single"] = round(hi.seconds / rec["hypre_three_single_s"], 3)
            hyp.destroy()
        rec["peak_rss_mib"] = round(peak_rss_mib(), 1)
        print(rec, flush=True)
        rows.append(rec)
    return {"terminals_per_tree": terminals, "trees_s": round(t_trees, 1), "sizes": rows}


def disk(rtol):
    cfg = lsconfig.load(None, ["domain.mesh_size=0.125", "trees.networks.supply.terminals=21991",
                               "trees.networks.drain.terminals=21929"])
    mesh = build_mesh(cfg["domain"])
    t0 = time.perf_counter()
    forest = build_forest(mesh, cfg["domain"], cfg["trees"])
    rec = {"cells": len(mesh.cells), "trees_s": round(time.perf_counter() - t0, 1), "av_radius": 1.0,
           "r_thresh": 0.1, "K_micro": PERFUSION["K_micro"]}
    c = homogenize(mesh, forest, 1.0, 0.1, None, cfg["trees"]["eta"])
    with tempfile.TemporaryDirectory() as tmp:
        dm = dolfinx_mesh(mesh, tmp)
        for solver in ("direct", "iterative"):
            t0 = time.perf_counter()
            pc = dict(PERFUSION, degree=2, solver=solver, rtol=rtol)
            prob = PerfusionProblem.from_config(dm, fields_of(c), pc)
            setup = time.perf_counter() - t0
            info = prob.solve()
            cells = prob.cell_results()
            mb = prob.mass_balance()
            rec[solver] = {"dofs": prob.n_dofs, "setup_s": round(setup, 3),
                           "assembly_s": round(prob.assembly_seconds, 3),
                           "solve_s": round(info.seconds, 3), "iterations": info.iterations,
                           "mass_balance_relative": mb["mass_balance_relative"]}
            prob.destroy()
    ratio_w = float(np.median(cells["w_micro_magnitude"]) / np.median(cells["w_supply_magnitude"]))
    ratio_q = float(np.abs(cells["q_micro"]).max() / np.abs(cells["q_supply"]).max())
    rec["median_w_micro_over_median_w_supply"] = ratio_w
    rec["max_q_micro_over_max_q_supply"] = ratio_q
    rec["orders_w"] = round(-np.log10(ratio_w), 2)
    rec["orders_q"] = round(-np.log10(ratio_q), 2)
    png = OUT_DIR / "perfuse-disk.png"
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    panels = [(k, cells[k]) for k in ("p_supply", "p_micro", "p_drain", "w_supply_magnitude",
                                       "w_micro_magnitude", "w_drain_magnitude", "q_supply", "q_micro", "q_drain")]
    plot_cell_fields(mesh, panels, png, log=("w_supply_magnitude", "w_micro_magnitude", "w_drain_magnitude"))
    rec["png"] = str(png)
    rec["peak_rss_mib"] = round(peak_rss_mib(), 1)
    print(rec, flush=True)
    return rec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--liver-mesh-size", type=float, nargs="+", default=[5.0, 4.0, 3.2])
    ap.add_argument("--liver-terminals", type=int, default=16000)
    ap.add_argument("--liver-av-radius", type=float, default=8.0)
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--skip-disk", action="store_true")
    ap.add_argument("--skip-liver", action="store_true")
    ap.add_argument("--lumped-only", action="store_true",
                    help="large meshes: the 'coupled' solve lumped too, no consistent or fieldsplit solve")
    ap.add_argument("--name", default="perfuse")
    args = ap.parse_args()
    results = {"targets": {"coupled_over_three_single": 1.5, "iterations": "flat in refinement"},
               "rtol": args.rtol}
    if not args.skip_liver:
        results["liver"] = liver(args.liver_mesh_size, args.liver_terminals, args.rtol, args.liver_av_radius,
                                 args.lumped_only)
        results["liver"]["lumped_only"] = args.lumped_only
    if not args.skip_disk:
        results["disk"] = disk(args.rtol)
    write(args.name, results)


if __name__ == "__main__":
    main()
