"""Physical plausibility of a perfusion solution: every pressure within the range of the trees' pressures.

The homogenized compartments are fed and drained by the trees, so their pressures lie
between the lowest and the highest node pressure of the trees, within a tolerance: the
averaging smooths, and for fixed coefficients the deviations grow linearly with the
inflow, so the tolerance is scaled by the inflow factor of a perturbed forest. A pressure
far outside means that the coefficients cannot carry the sources somewhere (a compartment
without vessels) and the result is not physics; it is an error, never an output.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI

class PerfusionError(RuntimeError):
    """A perfusion solution outside the physically possible pressures; the message says where and why."""


@dataclass(frozen=True)
class PressureBounds:
    """Allowed pressures [kg mm^-1 s^-2]: [p_min - w, p_max + w], w = tol max(1, inflow factor) (p_max - p_min)."""

    p_min: float
    p_max: float
    tolerance: float            # fraction of the span (perfusion.pressure_tolerance)
    inflow_factor: float = 1.0  # of a resected forest (resection.inflow_factor)
    note: str = ""              # what the coefficients say about cells without vessels

    @property
    def margin(self) -> float:
        return self.tolerance * max(1.0, self.inflow_factor) * (self.p_max - self.p_min)

    @property
    def low(self) -> float:
        return self.p_min - self.margin

    @property
    def high(self) -> float:
        return self.p_max + self.margin

    @classmethod
    def of(cls, attrs: dict, tolerance: float) -> "PressureBounds | None":
        """From the coefficients' attributes (the trees' pressure range); None if they do not record it."""
        if "tree_pressure_min" not in attrs or "tree_pressure_max" not in attrs:
            return None
        note = ""
        if "cells_without_supply" in attrs:
            note = (f"; {int(attrs['cells_without_supply'])} cells hold no lower-hierarchy supplying and "
                    f"{int(attrs['cells_without_drain'])} no draining vessels in their AV, and "
                    f"{100 * float(attrs['inflow_displaced_fraction']):.3g} % of the inflow, "
                    f"{100 * float(attrs['outflow_displaced_fraction']):.3g} % of the outflow moved off them")
        return cls(float(attrs["tree_pressure_min"]), float(attrs["tree_pressure_max"]), float(tolerance),
                   float(attrs.get("tree_inflow_factor", 1.0)), note)


def check_pressures(p, bounds: PressureBounds, names: tuple[str, ...] = ("supply", "micro", "drain")) -> None:
    """Raise PerfusionError if a pressure dof of the blocked Function ``p`` (components ``names``) leaves
    ``bounds`` (all ranks)."""
    n_compartments = len(names)
    V = p.function_space
    n_owned = V.dofmap.index_map.size_local
    values = p.x.array[: n_owned * n_compartments].reshape(-1, n_compartments)
    comm = V.mesh.comm
    lo = values.min(axis=0) if n_owned else np.full(n_compartments, np.inf)
    hi = values.max(axis=0) if n_owned else np.full(n_compartments, -np.inf)
    comm.Allreduce(MPI.IN_PLACE, lo, op=MPI.MIN)
    comm.Allreduce(MPI.IN_PLACE, hi, op=MPI.MAX)
    bad = [i for i in range(n_compartments) if lo[i] < bounds.low or hi[i] > bounds.high]
    if not bad:
        return
    i = bad[0]
    worst = hi[i] if hi[i] > bounds.high else lo[i]
    where = ""
    hit = np.flatnonzero(values[:, i] == worst) if n_owned else []
    if len(hit):
        x = V.tabulate_dof_coordinates()[hit[0]][: V.mesh.geometry.dim]
        where = " at x = (" + ", ".join(f"{c:.3g}" for c in x) + ") mm"
    where = next((w for w in comm.allgather(where) if w), "")
    raise PerfusionError(
        f"p_{names[i]} reaches {worst:.4g} kPa{where}, outside the possible pressures "
        f"[{bounds.low:.4g}, {bounds.high:.4g}] kPa (the trees' pressures {bounds.p_min:.4g} .. "
        f"{bounds.p_max:.4g} kPa widened by perfusion.pressure_tolerance = {bounds.tolerance:g} x inflow factor "
        f"{max(1.0, bounds.inflow_factor):g} of their span): "
        f"the homogenized coefficients cannot carry the flow there{bounds.note}; change "
        "homogenization.av_radius, homogenization.r_thresh or the numbers of terminals")
