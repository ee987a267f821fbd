"""The ``liverstudy`` command line: one subcommand per pipeline step.

    liverstudy <step> --config FILE [--set dotted.key=value ...] [inputs] --out PATH

Each subcommand reads its inputs, calls one library function, writes its outputs
atomically with provenance, and exits 0; a problem the user can fix ends with one
message naming the key or file, exit status 2 (configuration) or 1 (inputs, solver),
and no output left behind.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from . import __version__
from . import config as lsconfig
from .io.logs import get_logger, setup_logging

log = get_logger("cli")


class StepError(RuntimeError):
    """A step failed for a reason the message states (bad input file, solver divergence...)."""


# --------------------------------------------------------------------------- steps

def run_mesh(cfg: dict, args) -> None:
    from .io.mesh_files import write_mesh
    from .io.provenance import attributes
    from .mesh.build import build_mesh

    t0 = time.perf_counter()
    mesh = build_mesh(cfg["domain"])
    s = mesh.summary()
    log.info("meshed %s: %d %s cells, %d nodes, measure %.6g %s, extent %s mm (%.2f s)",
             cfg["domain"]["kind"], s["n_cells"], s["cell_type"], s["n_nodes"], s["measure"],
             s["measure_units"], [round(e, 2) for e in s["extent"]], time.perf_counter() - t0)
    outs = write_mesh(mesh, args.out, attributes("mesh", {"domain": cfg["domain"]}))
    log.info("wrote %s", ", ".join(str(p) for p in outs.values()))


def run_trees(cfg: dict, args) -> None:
    from .io.forest_files import write_forest
    from .io.mesh_files import read_mesh
    from .io.provenance import attributes
    from .trees.generate import build_forest
    from .trees.stats import statistics_table, to_csv, to_markdown

    mesh = read_mesh(args.mesh)
    want = 2 if cfg["domain"]["kind"] == "disk" else 3
    if mesh.dim != want:
        raise StepError(f"--mesh {args.mesh} is {mesh.dim}D but domain.kind = "
                        f"{cfg['domain']['kind']} is {want}D")
    forest = build_forest(mesh, cfg["domain"], cfg["trees"])
    rows = statistics_table(forest)
    forest = forest.replace(trees=tuple(
        replace(t, attrs=dict(t.attrs, **{f"stat_{k}": v for k, v in row.items() if k not in ("tree", "kind")}))
        for t, row in zip(forest.trees, rows)))
    out = Path(args.out)
    paths = write_forest(forest, out, attributes("trees", {"domain": cfg["domain"], "trees": cfg["trees"]}),
                         texts={f"{out.stem}-statistics.md": to_markdown(rows),
                                f"{out.stem}-statistics.csv": to_csv(rows)})
    for r in rows:
        log.info("%s (%s): %d segments, %d terminals, Strahler %d, power %.6g uW, volume %.6g mm^3",
                 r["tree"], r["kind"], r["n_segments"], r["n_terminals"], r["strahler_max"],
                 r["power_uW"], r["blood_volume_mm3"])
    log.info("wrote %s", ", ".join(str(p) for p in paths))


run_trees.__doc__ = ("power-optimal, non-intersecting vascular trees in the mesh: trees.nc "
                     "(+ .vtp for ParaView, statistics .md/.csv)")


def _mesh_and_forest(args, cfg: dict):
    """The --mesh and --trees inputs, checked to be of one dimension, and the trees' viscosity."""
    from .io.forest_files import read_forest
    from .io.mesh_files import read_mesh

    mesh = read_mesh(args.mesh)
    forest = read_forest(args.trees)
    planar = bool(forest.attrs.get("planar", 0))
    if planar != (mesh.dim == 2):
        raise StepError(f"--mesh {args.mesh} is {mesh.dim}D but --trees {args.trees} was grown in a "
                        f"{'2D' if planar else '3D'} domain")
    return mesh, forest, float(forest.trees[0].attrs.get("eta", cfg["trees"]["eta"]))


def run_resect(cfg: dict, args) -> None:
    from .io.forest_files import write_forest
    from .io.mesh_files import write_mesh
    from .io.provenance import attributes
    from .resect.cut import cut_mesh, plane_indicator, resect_forest
    from .trees.stats import to_markdown

    res = cfg["resection"]
    mesh, forest, eta = _mesh_and_forest(args, cfg)
    if res["plane"] is None:
        removed = lambda x: np.zeros(np.asarray(x).shape[:-1], bool)
    else:
        removed = plane_indicator(res["plane"]["point"], res["plane"]["normal"], res["offset"])
    remnant, kept_cells = cut_mesh(mesh, removed)
    resected, rows = resect_forest(forest, removed, res["inflow_factor"], eta)
    out = Path(args.out)
    prov = attributes("resect", {"resection": res})
    write_forest(resected, out, prov, texts={f"{out.stem}-resection.md": to_markdown(rows)})
    write_mesh(remnant, out.with_name("mesh.msh"), dict(prov, source_mesh=str(args.mesh)),
               extra={"source_cells": kept_cells.tolist()})
    for r in rows:
        log.info("%s: %d -> %d vessels, %d -> %d terminals, %d orphans, %d sealed, Q_perf %.6g mm^3/s",
                 r["tree"], r["N_vessel_before"], r["N_vessel"], r["N_term_before"], r["N_term"],
                 r["N_orphan"], r["N_sealed"], r["Q_perf"])
    log.info("remnant mesh: %d of %d cells, measure %.6g (was %.6g)", len(remnant.cells),
             len(mesh.cells), remnant.volume(), mesh.volume())


run_resect.__doc__ = ("cut the mesh and the trees by resection.plane, mark orphans, redistribute "
                      "flow x resection.inflow_factor: trees.nc (+ .vtp, table) and mesh.msh beside it")


def run_homogenize(cfg: dict, args) -> None:
    from .homogenize.coefficients import homogenize
    from .io.coefficients_files import write_coefficients
    from .io.provenance import attributes

    h = cfg["homogenization"]
    mesh, forest, eta = _mesh_and_forest(args, cfg)
    t0 = time.perf_counter()
    coeff = homogenize(mesh, forest, h["av_radius"], h["r_thresh"], h["source_sigma"], eta)
    coeff.attrs.update(K_micro=h["K_micro"], time_s=time.perf_counter() - t0)
    paths = write_coefficients(coeff, mesh, args.out, attributes("homogenize", {"homogenization": h}))
    a = coeff.attrs
    log.info("homogenized %d cells, AV %g mm, r_thresh %g mm in %.1f s: inflow %.6g (error %.2e), "
             "%d/%d outlets", len(mesh.cells), h["av_radius"], h["r_thresh"], a["time_s"], a["inflow"],
             a["mass_balance_in_relative"], a["n_outlets_supply"], a["n_outlets_drain"])
    log.info("wrote %s", ", ".join(str(p) for p in paths))


run_homogenize.__doc__ = ("averaged permeabilities, perfusion coefficients, exact-mass sources and "
                          "sinks per cell: homogenized.nc (+ .xdmf, .png in 2D)")


def _dolfinx_mesh_path(mesh_arg: str | Path) -> Path:
    """The XDMF that the mesh (or resect) step wrote beside ``mesh.msh``."""
    from .io.mesh_files import mesh_outputs

    path = Path(mesh_arg)
    xdmf = path if path.suffix == ".xdmf" else mesh_outputs(path)["xdmf"]
    if not xdmf.exists():
        raise StepError(f"--mesh {mesh_arg}: no {xdmf.name} beside it (written by `liverstudy mesh`)")
    return xdmf


def _quiet_other_ranks(comm) -> None:
    if comm.rank != 0:
        import logging
        logging.getLogger("liverstudy").setLevel(logging.WARNING)


def run_perfuse(cfg: dict, args) -> None:
    from mpi4py import MPI

    from .fem import compat
    from .io.coefficients_files import read_coefficients
    from .io.mesh_files import read_mesh
    from .io.perfusion_files import write_perfusion
    from .io.provenance import attributes
    from .perfuse.fields import from_dataset, validate, with_beta_floor
    from .perfuse.postprocess import boundary_cells
    from .perfuse.problem import PerfusionProblem

    comm = MPI.COMM_WORLD
    _quiet_other_ranks(comm)
    pc = cfg["perfusion"]
    mesh_np = read_mesh(args.mesh)
    ds = read_coefficients(args.coefficients)
    fields = from_dataset(ds, source=f"--coefficients {args.coefficients}")
    validate(fields, len(mesh_np.cells), mesh_np.dim, mesh_np.centroids(),
             ds["centroid"].values if "centroid" in ds else None, source=f"--coefficients {args.coefficients}")
    fields, floored = with_beta_floor(fields, pc["beta_floor"])
    if floored["beta_supply_floored_cells"] or floored["beta_drain_floored_cells"]:
        log.warning("no lower-hierarchy vessels in the AV of %d (supply) / %d (drain) of %d cells: beta "
                    "floored to %.3g / %.3g mm s/kg (perfusion.beta_floor)", floored["beta_supply_floored_cells"],
                    floored["beta_drain_floored_cells"], fields.n_cells, floored["beta_supply_floor"],
                    floored["beta_drain_floor"])
    mesh = compat.read_mesh(_dolfinx_mesh_path(args.mesh), comm)
    t0 = time.perf_counter()
    prob = PerfusionProblem(mesh, fields, degree=pc["degree"], solver=pc["solver"],
                            direct_max_dofs=pc["direct_max_dofs"], rtol=pc["rtol"], max_it=pc["max_it"],
                            preconditioner=pc["preconditioner"], petsc_options=pc["petsc_options"])
    log.info("perfusion: P%d, %d dofs on %d rank(s), %s solver", pc["degree"], prob.n_dofs, comm.size,
             prob.solver.method)
    info = prob.solve()
    balance = prob.mass_balance()
    cells = prob.cell_results()
    attrs = {"solver": info.description, "solver_method": info.method, "solver_iterations": info.iterations,
             "solver_relative_residual": info.residual, "solve_time_s": info.seconds,
             "assembly_time_s": prob.assembly_seconds, "total_time_s": time.perf_counter() - t0,
             "n_dofs": prob.n_dofs, "degree": pc["degree"], "mpi_ranks": comm.size,
             "K_micro": fields.K_micro, "av_radius": float(ds.attrs.get("av_radius", np.nan)),
             "r_thresh": float(ds.attrs.get("r_thresh", np.nan)),
             "total_inflow": balance["inflow"], "total_outflow": balance["outflow"],
             "mass_balance_relative": balance["mass_balance_relative"], **floored}
    log.info("solved in %.2f s (%s, %d iterations, residual %.2e); inflow %.6g, outflow %.6g mm^3/s, "
             "mass balance %.2e", info.seconds, info.description, info.iterations, info.residual,
             balance["inflow"], balance["outflow"], balance["mass_balance_relative"])
    paths = write_perfusion(args.out, mesh_np, prob.split(), cells, mesh_np.cell_volumes(),
                            boundary_cells(mesh_np.cells), attrs,
                            attributes("perfuse", {"perfusion": pc}), comm)
    prob.destroy()
    log.info("wrote %s", ", ".join(str(p) for p in paths))


run_perfuse.__doc__ = ("three-compartment Darcy pressures, flow densities and velocities: perfusion.nc "
                       "(+ .xdmf, .png)")


def _source_cells(mesh_arg, n_cells: int) -> np.ndarray:
    """Cells of the source (healthy) mesh that the cells of this mesh came from (resect step)."""
    import json

    from .io.mesh_files import mesh_outputs
    js = mesh_outputs(mesh_arg)["json"]
    extra = json.loads(js.read_text()) if js.exists() else {}
    cells = np.asarray(extra.get("source_cells", np.arange(n_cells)), dtype=np.int64)
    if len(cells) != n_cells:
        raise StepError(f"--mesh {mesh_arg}: {js.name} lists {len(cells)} source cells for {n_cells} cells")
    return cells


def run_grow(cfg: dict, args) -> None:
    from mpi4py import MPI

    from .fem import compat
    from .grow.loop import output_times, run_growth
    from .io.atomic import atomic_outputs
    from .io.coefficients_files import read_coefficients
    from .io.forest_files import read_forest, vtp_path, write_forest
    from .io.growth_files import plot_growth, q_table, to_dataset
    from .io.mesh_files import read_mesh
    from .io.perfusion_files import read_perfusion
    from .io.provenance import attributes
    from .perfuse.fields import from_dataset, validate, with_beta_floor
    from .perfuse.postprocess import boundary_cells
    from .trees.remodel import remodel_forest

    comm = MPI.COMM_WORLD
    _quiet_other_ranks(comm)
    g, pc = cfg["growth"], cfg["perfusion"]
    mesh_np = read_mesh(args.mesh)
    n = len(mesh_np.cells)
    ds = read_coefficients(args.coefficients)
    fields = from_dataset(ds, source=f"--coefficients {args.coefficients}")
    validate(fields, n, mesh_np.dim, mesh_np.centroids(), ds["centroid"].values if "centroid" in ds else None,
             source=f"--coefficients {args.coefficients}")
    fields, _ = with_beta_floor(fields, pc["beta_floor"])
    ref = read_perfusion(args.reference)
    src = _source_cells(args.mesh, n)
    if "q_supply" not in ref or src.max(initial=-1) >= ref.sizes.get("cell", 0):
        raise StepError(f"--reference {args.reference}: no q_supply for the {src.max() + 1} source cells of "
                        f"--mesh {args.mesh} (perfusion file of another mesh?)")
    if np.abs(ref["cell_volume"].values[src] - mesh_np.cell_volumes()).max() > 1e-9 * mesh_np.cell_volumes().max():
        raise StepError(f"--reference {args.reference}: cell volumes differ from --mesh {args.mesh}'s source cells "
                        "(perfusion file of another mesh)")
    q_equi = ref["q_supply"].values[src]
    p_ref = ref["p_micro"].values[src] if g["pressure_reference"] == "healthy" else None
    forest = read_forest(args.trees)
    eta = float(forest.trees[0].attrs.get("eta", cfg["trees"]["eta"]))
    cell_volume = mesh_np.cell_volumes()
    on_boundary = boundary_cells(mesh_np.cells)
    q_max = g["histogram_max_factor"] * float(np.average(np.abs(q_equi), weights=cell_volume))
    out = Path(args.out)
    stem = out.stem
    t_out = output_times(g["output_times_h"], g["dt_h"], g["t_end_h"])
    if set(t_out) != {float(t) for t in g["output_times_h"] if t <= g["t_end_h"]}:
        log.warning("growth.output_times_h %s moved to the nearest time steps: %s h", g["output_times_h"], t_out)
    tree_names = {t: out.with_name(f"trees-t{t:g}h.nc") for t in t_out}
    targets = [out, out.with_suffix(".xdmf"), out.with_suffix(".h5"), out.with_name(f"{stem}-volume.png"),
               out.with_name(f"{stem}-theta.png"), out.with_name(f"{stem}-histograms.png"),
               out.with_name(f"{stem}-q_supply.md")]
    for t in t_out:
        targets += [tree_names[t], vtp_path(tree_names[t])]
    mesh = compat.read_mesh(_dolfinx_mesh_path(args.mesh), comm)
    prov = attributes("grow", {"growth": g, "perfusion": pc})
    sweep = {f"sweep_{k}": lsconfig.get(cfg, k) for k in cfg["study"]["sweep"]}
    log.info("growth: %d cells, %g h in steps of %g h, k+ %g /h, m+ %g, theta+ %g, outputs at %s h", n,
             g["t_end_h"], g["dt_h"], g["k_plus"], g["m_plus"], g["theta_plus"], t_out)
    t0 = time.perf_counter()
    with atomic_outputs(*targets, comm=comm) as tmps:
        tmp = dict(zip(targets, tmps))
        V0 = compat.function_space(mesh, "DG", 0)
        with compat.XDMFWriter(mesh, tmp[targets[1]], comm) as xdmf:
            def on_output(t, mech, snap):
                q = compat.cell_values_to_function(V0, snap["q_supply"], "q_supply")
                xdmf.write([mech.u, mech.theta, q], t)
                moved = remodel_forest(forest, mech.displacement_at(), eta)
                if comm.rank == 0:
                    write_forest(moved, tmp[tree_names[t]], dict(prov, time_h=t))
                    log.info("t = %g h: volume %.6g, theta mean %.4f, remodelled forest written", t,
                             snap["volume"], float(snap["theta"].mean()))

            hist = run_growth(mesh, fields, q_equi, p_ref, g, pc, cell_volume, on_output)
        if comm.rank == 0:
            attrs = {"total_time_s": time.perf_counter() - t0, "n_steps": len(hist.step_time_h),
                     "mean_step_s": float(np.mean(hist.step_seconds)), "pressure_reference": g["pressure_reference"],
                     "staggered_iterations_per_step": 1, "q_histogram_max": q_max,
                     "volume_initial": float(mesh_np.volume()), **sweep, **prov}
            gds = to_dataset(hist, cell_volume, on_boundary, q_equi, g["histogram_bins"], q_max, attrs, mesh_np.dim)
            gds.to_netcdf(tmp[out], engine="netcdf4")
            plot_growth(gds, tmp[targets[3]], tmp[targets[4]], tmp[targets[5]])
            tmp[targets[6]].write_text(q_table(gds))
    v = hist.volume
    log.info("grew from %.6g to %.6g (x%.4f) in %.1f s (%.2f s per step)", mesh_np.volume(), v[-1],
             v[-1] / mesh_np.volume(), time.perf_counter() - t0, float(np.mean(hist.step_seconds)))
    log.info("wrote %s", ", ".join(str(p) for p in targets))


run_grow.__doc__ = ("poroelastic growth driven by hyperperfusion against the healthy reference: growth.nc "
                    "(+ .xdmf, PNGs, q_supply table, remodelled trees)")


def run_collect(cfg: dict, args) -> None:
    from .analysis.study import collect, sweep_values
    from .io.atomic import atomic_path
    from .io.growth_files import read_growth
    from .io.provenance import attributes

    keys = list(cfg["study"]["sweep"])
    runs = []
    for path in args.inputs:
        ds = read_growth(path)
        runs.append((sweep_values(ds, keys, str(path)), ds))
    study = collect(runs, keys)
    study.attrs.update(attributes("collect", {"study": cfg["study"]}), n_runs=len(runs),
                       swept_keys=",".join(keys))
    with atomic_path(args.out) as tmp:
        study.to_netcdf(tmp, engine="netcdf4")
    log.info("collected %d runs over %s into %s (dims %s)", len(runs), keys or "no sweep", args.out,
             dict(study.sizes))


run_collect.__doc__ = "gather the growth runs into study.nc (one dimension per swept key, time_h, step, bin)"


def run_report(cfg: dict, args) -> None:
    from .analysis.study import comparison_rows, markdown, plot_comparison
    from .io.atomic import atomic_outputs
    from .io.netcdf import read_dataset

    keys = list(cfg["study"]["sweep"])
    study = read_dataset(args.study, "study file")
    missing = [k for k in keys if k not in study.coords]
    if missing:
        raise StepError(f"--study {args.study}: no coordinate for swept key(s) {', '.join(missing)}")
    out = Path(args.out)
    vol_png, hist_png = out.with_name(f"{out.stem}-volume.png"), out.with_name(f"{out.stem}-histograms.png")
    csv_path = out.with_suffix(".csv")
    rows = comparison_rows(study, keys)
    with atomic_outputs(out, vol_png, hist_png, csv_path) as (md, vp, hp, cp):
        plot_comparison(study, keys, vp, hp)
        text = [f"# Study {cfg['study']['name']}", "",
                f"{len(rows)} runs; swept: {', '.join(keys) or 'nothing'}.", "",
                "## Comparison", "", markdown(rows),
                f"![volume]({vol_png.name})", "", f"![histograms]({hist_png.name})", ""]
        md.write_text("\n".join(text))
        cols = list(rows[0]) if rows else []
        cp.write_text(",".join(cols) + "\n" + "".join(",".join(str(r[c]) for c in cols) + "\n" for r in rows))
    log.info("report of %d runs: %s", len(rows), ", ".join(str(p) for p in (out, vol_png, hist_png, csv_path)))


run_report.__doc__ = "Markdown/CSV comparison table and PNG plots of the study"


def run_calibrate(cfg: dict, args) -> None:
    """Least-squares fit of k_plus and m_plus (theta_plus = growth.theta_plus, gamma = 1, forward Euler with
    growth.dt_h) and, unless --f0 is given, the remnant fraction f0 to (time, relative mass) data:
    calibration.json with the fit and its residual, calibration.png with model vs data."""
    import json

    from .analysis.figures import calibration_plot
    from .grow.calibrate import fit, read_data
    from .io.atomic import atomic_outputs
    from .io.provenance import attributes

    g = cfg["growth"]
    data = read_data(args.data, args.group)
    res = fit(data, g["theta_plus"], g["dt_h"], f0=args.f0)
    out = Path(args.out)
    with atomic_outputs(out, out.with_suffix(".png")) as (js, png):
        js.write_text(json.dumps({**res.as_dict(), "provenance": attributes("calibrate", {"growth": g})}, indent=2))
        calibration_plot(res, png)
    log.info("fit to %s (%s, %d points): k+ = %.5g /h, m+ = %.4g, f0 = %.4g%s; rms residual %.4g, max %.4g "
             "(relative mass)", data.source, data.group, len(data.time_h), res.k_plus, res.m_plus, res.f0,
             " (fitted)" if res.f0_fitted else "", res.rms_residual, res.max_residual)


#: step name -> (input flags, runner); the order is the pipeline's
STEPS = {
    "mesh": ((), run_mesh),
    "trees": (("mesh",), run_trees),
    "resect": (("mesh", "trees"), run_resect),
    "homogenize": (("mesh", "trees"), run_homogenize),
    "perfuse": (("mesh", "coefficients"), run_perfuse),
    "grow": (("mesh", "trees", "coefficients", "reference"), run_grow),
    "collect": (("inputs",), run_collect),
    "report": (("study",), run_report),
}

INPUT_HELP = {
    "mesh": "mesh file from `liverstudy mesh` (.msh)",
    "trees": "forest file from `liverstudy trees` or `resect` (trees.nc)",
    "coefficients": "coefficients file from `liverstudy homogenize` (homogenized.nc)",
    "reference": "healthy (pre-perturbation) perfusion file (perfusion.nc)",
    "inputs": "growth files of all runs (growth.nc ...)",
    "study": "study file from `liverstudy collect` (study.nc)",
}


# --------------------------------------------------------------------------- parser

def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML config (default: all schema defaults)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="sets",
                   help="override one dotted key, value parsed as YAML (repeatable)")
    p.add_argument("--log", metavar="FILE", help="also append the log to FILE")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="liverstudy", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"liverstudy {__version__}")
    sub = ap.add_subparsers(dest="step", required=True, metavar="STEP")
    for name, (inputs, fn) in STEPS.items():
        doc = (fn.__doc__ or "").strip() or name
        p = sub.add_parser(name, help=f"{name} step ({doc})", description=f"liverstudy {name}: {doc}")
        _common(p)
        for flag in inputs:
            nargs = "+" if flag == "inputs" else None
            p.add_argument(f"--{flag}", required=True, nargs=nargs, metavar="PATH",
                           help=INPUT_HELP[flag])
        p.add_argument("--out", required=True, metavar="PATH", help="output file")
    p = sub.add_parser("config", help="print the resolved configuration (defaults filled, validated)",
                       description="Print the resolved configuration as YAML.")
    _common(p)
    p = sub.add_parser("calibrate", help="fit k_plus, m_plus of the growth law to regeneration data",
                       description=run_calibrate.__doc__)
    _common(p)
    p.add_argument("--data", metavar="CSV", help="time_h, percent_of_preoperative|relative_mass[, group] table "
                   "(default: the shipped Aoki et al. 2011 donor data)")
    p.add_argument("--group", help="rows of this group only (default: the first group)")
    p.add_argument("--f0", type=float, help="remnant mass fraction at t = 0 (default: fitted)")
    p.add_argument("--out", required=True, metavar="PATH", help="calibration.json (+ .png beside it)")
    return ap


run_mesh.__doc__ = "gmsh mesh of the domain: .msh plus .xdmf/.h5 for DOLFINx and ParaView, .json summary"


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    setup_logging(args.log)
    try:
        cfg = lsconfig.load(args.config, args.sets)
        if args.step == "config":
            sys.stdout.write(yaml.safe_dump(cfg, sort_keys=False))
            return 0
        if args.step == "calibrate":
            run_calibrate(cfg, args)
            return 0
        for flag in STEPS[args.step][0]:
            for path in (getattr(args, flag) if flag == "inputs" else [getattr(args, flag)]):
                if not Path(path).exists():
                    raise StepError(f"--{flag}: file not found: {path}")
        log.info("liverstudy %s: step %s", __version__, args.step)
        STEPS[args.step][1](cfg, args)
    except lsconfig.ConfigError as exc:
        log.error("%s", exc)
        return 2
    except (StepError, ValueError, RuntimeError, OSError) as exc:
        log.error("%s failed: %s", args.step, exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
