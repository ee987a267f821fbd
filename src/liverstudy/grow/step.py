"""The grow step: perturbed mesh, trees and coefficients + the healthy perfusion -> growth.nc and its pictures."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..analysis.growth_figures import plot_growth, plot_regrowth_histograms, q_table
from ..analysis.maps import plot_cell_fields, plot_sections
from ..analysis.regrowth_summary import plot_orphaned, summary_rows
from ..analysis.regrowth_summary import to_csv as summary_csv
from ..analysis.regrowth_summary import to_markdown as summary_markdown
from ..fem import compat
from ..io.atomic import atomic_outputs
from ..io.coefficients_files import load_coefficients
from ..io.forest_files import write_forest
from ..io.growth_files import write_growth
from ..io.dolfinx_mesh import read_dolfinx_mesh
from ..io.inputs import InputError, mesh_and_forest, source_cells
from ..io.layout import GrowOutputs
from ..io.mesh_files import read_summary
from ..io.perfusion_files import read_perfusion
from ..io.provenance import attributes
from ..logs import get_logger, quiet_other_ranks
from ..perfuse.postprocess import boundary_cells
from ..trees.remodel import remodel_forest
from .history import to_dataset
from .loop import output_times, run_growth

log = get_logger("grow")


def healthy_reference(ref, reference: Path, mesh: Path, cell_volume: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """q_supply [1/s] and p_micro [kPa] of the healthy perfusion ``ref`` (read from ``reference``) at the cells
    this mesh came from."""
    src = source_cells(mesh, len(cell_volume))
    summary = read_summary(mesh)
    n_ref = ref.sizes.get("cell", 0)
    if "q_supply" not in ref or src.max(initial=-1) >= n_ref or summary.get("source_n_cells", n_ref) != n_ref:
        wanted = summary.get("source_n_cells", src.max() + 1)
        raise InputError(f"--reference {reference}: no q_supply for the {wanted} source cells of --mesh {mesh} "
                         "(perfusion file of another mesh?)")
    if summary.get("remeshed"):
        same = abs(ref["cell_volume"].values.sum() - summary["source_measure"]) <= 1e-9 * summary["source_measure"]
    else:
        same = np.abs(ref["cell_volume"].values[src] - cell_volume).max() <= 1e-9 * cell_volume.max()
    if not same:
        raise InputError(f"--reference {reference}: cell volumes differ from --mesh {mesh}'s source cells "
                         "(perfusion file of another mesh)")
    q_equi = ref["q_supply"].values[src]
    if "supply_vessels" in ref:
        q_equi = homeostatic_supply(q_equi, ref["supply_vessels"].values[src] > 0, cell_volume)
    else:
        log.warning("--reference %s has no supply_vessels (perfusion file of an older liverstudy): cells that "
                    "were supplied only through perfusion.beta_floor keep their tiny q_supply as q_equi; rerun "
                    "the healthy perfuse step", reference)
    return q_equi, ref["p_micro"].values[src]


def homeostatic_supply(q_supply: np.ndarray, supplied: np.ndarray, cell_volume: np.ndarray) -> np.ndarray:
    """q_equi [1/s]: the healthy q_supply, 0 where the healthy AV held no supplying vessel (its supply was only
    the beta floor's, about 1e-6 of the others: against it any later supply would be a hyperperfusion of
    10^6 and more). q_equi = 0 gives no growth stimulus (law.gamma)."""
    if not supplied.all():
        log.info("healthy reference: %d cells (%.2f %% of the volume) without a supplying vessel in their AV have "
                 "q_equi = 0 (no growth stimulus)", int((~supplied).sum()),
                 100.0 * cell_volume[~supplied].sum() / cell_volume.sum())
    return np.where(supplied, q_supply, 0.0)


def remodelled_tree_times(growth: dict, t_out: list[float]) -> list[float]:
    """The output times (h) at which remodelled trees are written: growth.remodelled_trees_h on the time steps."""
    asked = growth["remodelled_trees_h"]
    if asked is None:
        return list(t_out)
    t_trees = output_times(asked, growth["dt_h"], growth["t_end_h"])
    extra = [t for t in asked if t > growth["t_end_h"]] + [t for t in t_trees if t not in t_out]
    if extra:
        raise InputError(f"growth.remodelled_trees_h = {asked}: {extra} h (on the time steps) are not among "
                         f"growth.output_times_h on the time steps, {t_out} h")
    return t_trees


def run(domain: dict, growth: dict, perfusion: dict, mesh: Path, trees: Path, coefficients: Path, reference: Path,
        out: Path) -> GrowOutputs:
    """Poroelastic growth driven by hyperperfusion against the healthy reference: growth.nc
    (+ .xdmf, PNGs, q_supply table, summary against the full organ, remodelled trees); on the built-in
    liver the summary shows the paper's values beside ours."""
    comm = MPI.COMM_WORLD
    quiet_other_ranks(comm)
    g = growth
    outs = GrowOutputs.at(out)
    mesh_np, forest, eta = mesh_and_forest(mesh, trees)
    n = len(mesh_np.cells)
    coeff, _ = load_coefficients(coefficients, mesh_np, perfusion["beta_floor"])
    cell_volume = mesh_np.cell_volumes()
    healthy = read_perfusion(reference)
    q_equi, p_micro_healthy = healthy_reference(healthy, reference, mesh, cell_volume)
    p_ref = p_micro_healthy if g["pressure_reference"] == "healthy" else None
    on_boundary = boundary_cells(mesh_np.cells)
    q_max = g["histogram_max_factor"] * float(np.average(np.abs(q_equi), weights=cell_volume))
    t_out = output_times(g["output_times_h"], g["dt_h"], g["t_end_h"])
    if set(t_out) != {float(t) for t in g["output_times_h"] if t <= g["t_end_h"]}:
        log.warning("growth.output_times_h %s moved to the nearest time steps: %s h", g["output_times_h"], t_out)
    t_trees = remodelled_tree_times(g, t_out)
    dmesh = read_dolfinx_mesh(mesh, comm)
    prov = attributes("grow", {"growth": g, "perfusion": perfusion})
    log.info("growth: %d cells, %g h in steps of %g h, k+ %g /h, m+ %g, theta+ %g, outputs at %s h", n,
             g["t_end_h"], g["dt_h"], g["k_plus"], g["m_plus"], g["theta_plus"], t_out)
    t0 = time.perf_counter()
    with atomic_outputs(*outs.paths(), comm=comm) as tmp_paths:
        tmp = GrowOutputs(*tmp_paths)
        if comm.rank == 0:
            tmp.remodelled.mkdir()
        V0 = compat.function_space(dmesh, "DG", 0)
        with compat.XDMFWriter(dmesh, tmp.xdmf, comm) as xdmf:
            sections = []

            def on_output(t, mech, snap):
                q = compat.cell_values_to_function(V0, snap["q_supply"], "q_supply")
                xdmf.write([mech.u, mech.theta, q], t)
                u = mech.displacement_at()
                if mesh_np.dim == 3:
                    sections.append((f"t = {t:g} h", mesh_np.points + u(mesh_np.points), mesh_np.cells,
                                     np.array(snap["q_supply"], float)))
                moved = remodel_forest(forest, u, eta) if t in t_trees else None
                if comm.rank == 0:
                    note = ""
                    if moved is not None:
                        write_forest(moved, tmp.remodelled_forest(t), dict(prov, time_h=t))
                        note = ", remodelled forest written"
                    log.info("t = %g h: volume %.6g, theta mean %.4f%s", t, snap["volume"],
                             float(snap["theta"].mean()), note)

            hist = run_growth(dmesh, coeff, q_equi, p_ref, g, perfusion, cell_volume, on_output)
        if comm.rank == 0:
            attrs = {"total_time_s": time.perf_counter() - t0, "n_steps": len(hist.step_time_h),
                     "mean_step_s": float(np.mean(hist.step_seconds)), "mpi_ranks": comm.size,
                     "pressure_reference": g["pressure_reference"],
                     "staggered_iterations_per_step": 1, "q_histogram_max": q_max,
                     "volume_initial": float(mesh_np.volume()), **prov}
            gds = to_dataset(hist, cell_volume, on_boundary, q_equi, g["histogram_bins"], q_max, attrs,
                             mesh_np.dim)
            rows = summary_rows(gds, healthy)
            gds.attrs["full_volume"] = rows[0]["volume_mm3"]
            gds["orphaned_volume"] = ("time_h", [r["orphaned_volume_mm3"] for r in rows[1:]],
                                      {"units": gds["volume"].attrs["units"],
                                       "long_name": "current volume of the cells with q_supply < 0.1 q_equi"})
            write_growth(gds, tmp.growth)
            plot_growth(gds, tmp.volume_png, tmp.theta_png, tmp.histograms_png)
            tmp.q_table.write_text(q_table(gds))
            plot_regrowth_histograms(gds, healthy, tmp.regrowth_histograms_png, g["histogram_bins"])
            if sections:
                z = 0.5 * (mesh_np.points[:, 2].min() + mesh_np.points[:, 2].max())
                plot_sections(sections, z, tmp.sections_png, r"$q_{supply}$ [1/s]")
            else:
                plot_cell_fields(mesh_np, [(f"q_supply [1/s], t = {t:g} h", gds.q_supply.values[i])
                                           for i, t in enumerate(gds.time_h.values)], tmp.sections_png,
                                 ncols=len(gds.time_h), title="q_supply on the reference configuration")
            plot_orphaned(mesh_np, gds, tmp.orphaned_png)
            tmp.summary.write_text(summary_markdown(rows, with_paper=domain["kind"] == "liver"))
            tmp.summary_csv.write_text(summary_csv(rows))
    v = hist.volume
    log.info("grew from %.6g to %.6g (x%.4f) in %.1f s (%.2f s per step)", mesh_np.volume(), v[-1],
             v[-1] / mesh_np.volume(), time.perf_counter() - t0, float(np.mean(hist.step_seconds)))
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
