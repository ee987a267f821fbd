"""The coupled growth time loop (docs/design.md, "Coupling per time step").

For t_n = 0, dt, ..., t_end (one staggered pass per step, not iterated):

1. perfusion in the reference configuration with the current F (K_micro pulled back;
   supply and drain coefficients constant there), from the previous step's displacement;
2. mechanics with theta_n and the microcirculation pressure change p_micro - p_micro_ref
   (p_micro_ref: the homeostatic p_micro at the same material point, so that the meshed,
   perfused organ is the stress-free reference; growth.pressure_reference = zero uses p_micro);
3. q_supply in the current configuration, q = q_0 / J, per cell;
4. theta_{n+1} = theta_n + dt k(theta_n) gamma(q, q_equi) (forward Euler, law.py).

The coupling is explicit in theta; the step-size error is measured in benchmarks/disk.py
(dt_h halved) and the pair (perfusion, mechanics) is not iterated within a step.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np
import ufl

from ..analysis.histograms import weighted_stats
from ..fem import cellwise, compat
from ..logs import Progress, get_logger
from ..homogenize.coefficients import Coefficients
from ..perfuse.bounds import PerfusionError
from ..perfuse.postprocess import flow_densities
from ..perfuse.problem import PerfusionProblem
from ..perfuse.solver import SolverError
from . import law
from .history import GrowthHistory
from .mechanics import Mechanics

log = get_logger("grow")


def times(dt_h: float, t_end_h: float) -> np.ndarray:
    n = int(round(t_end_h / dt_h))
    if abs(n * dt_h - t_end_h) > 1e-9 * max(t_end_h, 1.0):
        raise ValueError(f"growth.t_end_h = {t_end_h} is not a multiple of growth.dt_h = {dt_h}")
    return np.arange(n + 1) * dt_h


def output_times(requested, dt_h: float, t_end_h: float) -> list[float]:
    """Requested output times moved to the nearest time step (45 h with dt 2 h -> 46 h), within [0, t_end]."""
    out = {min(float(np.floor(t / dt_h + 0.5)) * dt_h, t_end_h) for t in requested if t <= t_end_h + 1e-9}
    return sorted(out)


def run_growth(mesh, coefficients: Coefficients, q_equi: np.ndarray, p_micro_ref: np.ndarray | None,
               growth: dict, perfusion: dict, cell_volume: np.ndarray,
               on_output: Callable | None = None) -> GrowthHistory:
    """The staggered loop on a DOLFINx mesh; q_equi, p_micro_ref, cell_volume per cell (mesh-file order).

    ``on_output(t_h, mech, snapshot)`` is called at each output time (for files, on every rank).
    """
    comm = mesh.comm
    g = growth
    steps = times(g["dt_h"], g["t_end_h"])
    out_times = output_times(g["output_times_h"], g["dt_h"], g["t_end_h"])
    mech = Mechanics(mesh, g["E"], g["nu"], g["alpha"], g["u0"], degree=g["degree"],
                     quadrature_degree=g["quadrature_degree"], k_tangential=g["tangential_stiffness"])
    perf = PerfusionProblem.from_config(mesh, coefficients, perfusion, F=mech.F(),
                                        quadrature_degree=g["quadrature_degree"], repeated=True)
    p_micro = perf.p[perf.micro]
    if p_micro_ref is not None:
        ref = compat.cell_values_to_function(compat.function_space(mesh, "DG", 0), p_micro_ref, "p_micro_ref")
        mech.set_pressure(p_micro - ref, degree=perf.degree)
    else:
        mech.set_pressure(p_micro, degree=perf.degree)
    q_current = flow_densities(perf.p, perf.coefficients)["q_supply"] / ufl.det(mech.F())

    theta = np.ones(coefficients.n_cells)
    hist = GrowthHistory()
    progress = Progress("growth", len(steps), log, interval=10.0, unit="step")
    for n, t in enumerate(steps):
        t0 = time.perf_counter()
        try:
            pinfo = perf.solve()
        except (SolverError, PerfusionError) as exc:
            raise type(exc)(f"perfusion at growth step {n} (t = {t:g} h): {exc}") from None
        t1 = time.perf_counter()
        ninfo = mech.solve_growth(theta, step=f"{n} (t = {t:g} h)")
        t2 = time.perf_counter()
        q_cells = cellwise.cell_means(mesh, q_current, g["quadrature_degree"])
        q = comm.bcast(compat.function_to_cell_values(q_cells),
                       root=0)
        vol = mech.current_volume()
        hist.step_time_h.append(float(t))
        hist.volume.append(vol)
        hist.theta_stats.append(weighted_stats(theta, cell_volume))
        hist.newton_iterations.append(ninfo.iterations)
        hist.krylov_iterations.append(ninfo.krylov_iterations)
        hist.perfusion_seconds.append(t1 - t0)
        hist.perfusion_setup_seconds.append(pinfo.setup_seconds)
        hist.mechanics_seconds.append(t2 - t1)
        hist.load_increments.append(ninfo.increments)
        hist.perfusion_iterations.append(pinfo.iterations)
        hist.mass_balance.append(perf.mass_balance()["mass_balance_relative"])
        if any(abs(t - ot) < 1e-9 for ot in out_times):
            hist.snapshots[float(t)] = {"theta": theta.copy(), "q_supply": q,
                                        "J": comm.bcast(mech.J_cells(), root=0),
                                        "volume": vol}
            if on_output is not None:
                on_output(float(t), mech, hist.snapshots[float(t)])
        theta = law.euler_step(theta, law.gamma(q, q_equi), g["dt_h"], g["k_plus"], g["m_plus"], g["theta_plus"])
        hist.step_seconds.append(time.perf_counter() - t0)
        progress.update()
    perf.destroy()
    return hist
