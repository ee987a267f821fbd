"""The perfuse step: mesh + coefficients -> perfusion.nc (+ .xdmf of the pressures, a PNG map)."""
from __future__ import annotations

import time
from pathlib import Path

from mpi4py import MPI

from ..analysis.maps import plot_cell_fields
from ..fem import compat
from ..homogenize.coefficients import supplied_cells, with_beta_floor
from ..io.atomic import atomic_outputs
from ..io.coefficients_files import load_coefficients, read_coefficients
from ..io.dolfinx_mesh import read_dolfinx_mesh
from ..io.layout import PerfuseOutputs
from ..io.mesh_files import read_mesh
from ..io.perfusion_files import to_dataset
from ..io.provenance import attributes
from ..logs import get_logger, quiet_other_ranks
from .postprocess import boundary_cells
from .problem import PerfusionProblem

log = get_logger("perfuse")


def log_floor(floored: dict, n_cells: int) -> None:
    per_tree = {k.removeprefix("floored_cells_"): v for k, v in floored.items() if k.startswith("floored_cells_")}
    if per_tree and any(per_tree.values()):
        log.warning("no lower-hierarchy vessels in the AV of %s of %d cells: beta floored to %.3g (supplying) / "
                    "%.3g (draining) mm s/kg or above (perfusion.beta_floor)",
                    ", ".join(f"{v} ({k})" for k, v in per_tree.items()), n_cells, floored["beta_supply_floor"],
                    floored["beta_drain_floor"])
    elif floored["beta_supply_floored_cells"] or floored["beta_drain_floored_cells"]:
        log.warning("no lower-hierarchy vessels in the AV of %d (supply) / %d (drain) of %d cells: beta "
                    "floored to %.3g / %.3g mm s/kg (perfusion.beta_floor)", floored["beta_supply_floored_cells"],
                    floored["beta_drain_floored_cells"], n_cells, floored["beta_supply_floor"],
                    floored["beta_drain_floor"])


def run(perfusion: dict, mesh: Path, coefficients: Path, out: Path) -> PerfuseOutputs:
    """Three-compartment Darcy pressures, flow densities and velocities: perfusion.nc (+ .xdmf, .png)."""
    comm = MPI.COMM_WORLD
    quiet_other_ranks(comm)
    pc = perfusion
    outs = PerfuseOutputs.at(out)
    mesh_np = read_mesh(mesh)
    raw, _ = load_coefficients(coefficients, mesh_np, 0.0)
    coeff, floored = with_beta_floor(raw, pc["beta_floor"])
    log_floor(floored, coeff.n_cells)
    dmesh = read_dolfinx_mesh(mesh, comm)
    t0 = time.perf_counter()
    prob = PerfusionProblem.from_config(dmesh, coeff, pc)
    log.info("perfusion: P%d, %d compartments (%s), %d dofs on %d rank(s), %s solver%s", pc["degree"],
             len(prob.names), ", ".join(prob.names), prob.n_dofs, comm.size, prob.solver.method,
             ", lumped zeroth-order terms" if pc["mass_lumping"] else "")
    if pc["mass_lumping"] and pc["degree"] > 1:
        log.warning("perfusion.mass_lumping with perfusion.degree %d: the lumped rule is exact for linear "
                    "functions only, so the pressures converge at P1's orders (L2 h^2, H1 h)", pc["degree"])
    info = prob.solve()
    balance = prob.mass_balance()
    cells = prob.cell_results()
    homog = read_coefficients(coefficients).attrs
    attrs = {"solver": info.description, "solver_method": info.method, "solver_iterations": info.iterations,
             "solver_relative_residual": info.residual, "solve_time_s": info.seconds,
             "assembly_time_s": prob.assembly_seconds, "total_time_s": time.perf_counter() - t0,
             "n_dofs": prob.n_dofs, "degree": pc["degree"], "mpi_ranks": comm.size,
             "compartments": " ".join(prob.names),
             "K_micro": prob.K_micro, "av_radius": float(homog.get("av_radius", float("nan"))),
             "r_thresh": float(homog.get("r_thresh", float("nan"))),
             "total_inflow": balance["inflow"], "total_outflow": balance["outflow"],
             "mass_balance_relative": balance["mass_balance_relative"], **floored}
    log.info("solved in %.2f s (%s, %d iterations, residual %.2e); inflow %.6g, outflow %.6g mm^3/s, "
             "mass balance %.2e", info.seconds, info.description, info.iterations, info.residual,
             balance["inflow"], balance["outflow"], balance["mass_balance_relative"])
    with atomic_outputs(*outs.paths(), comm=comm) as (nc, xdmf, _h5, png):
        with compat.XDMFWriter(dmesh, xdmf, comm) as writer:
            writer.write(prob.split())
        if comm.rank == 0:
            ds = to_dataset(cells, mesh_np.cell_volumes(), boundary_cells(mesh_np.cells), attrs,
                            attributes("perfuse", {"perfusion": pc}), names=prob.names,
                            supplied=supplied_cells(raw, pc["beta_floor"]))
            ds.to_netcdf(nc, engine="netcdf4")
            n = len(prob.names)
            label = {c: r"\mathrm{" + c.replace("_", r"\ ") + "}" for c in prob.names}
            panels = [(f"$p_{{{label[c]}}}$ [kPa]", cells[f"p_{c}"]) for c in prob.names]
            panels += [(f"$|w_{{{label[c]}}}|$ [mm/s]", cells[f"w_{c}_magnitude"]) for c in prob.names]
            panels += [(f"$q_{{{label[c]}}}$ [1/s]", cells[f"q_{c}"]) for c in prob.names]
            plot_cell_fields(mesh_np, panels, png, title="perfusion", log=tuple(p[0] for p in panels[n:2 * n]),
                             ncols=n)
    prob.destroy()
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
