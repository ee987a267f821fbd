"""The homogenize step: mesh + forest -> homogenized.nc (+ .xdmf, a PNG map of the coefficients)."""
from __future__ import annotations

import time
from pathlib import Path

from ..analysis.maps import plot_coefficients
from ..io.atomic import atomic_outputs
from ..io.coefficients_files import write_coefficients
from ..io.inputs import mesh_and_forest
from ..io.layout import HomogenizeOutputs
from ..io.mesh_files import read_cell_labels
from ..io.provenance import attributes
from ..logs import get_logger
from .compute import homogenize

log = get_logger("homogenize")


def run(homogenization: dict, mesh: Path, trees: Path, out: Path) -> HomogenizeOutputs:
    """Averaged permeabilities, perfusion coefficients, exact-mass sources and sinks per cell:
    homogenized.nc (+ .xdmf, .png)."""
    h = homogenization
    outs = HomogenizeOutputs.at(out)
    m, forest, eta = mesh_and_forest(mesh, trees)
    t0 = time.perf_counter()
    c = homogenize(m, forest, h["av_radius"], h["r_thresh"], h["source_sigma"], eta, h["compartments"])
    c.attrs["time_s"] = time.perf_counter() - t0
    with atomic_outputs(*outs.paths()) as (nc, xdmf, _h5, png):
        plot_coefficients(m, c, png)
        write_coefficients(c, m, nc, xdmf, attributes("homogenize", {"homogenization": h}), read_cell_labels(mesh))
    a = c.attrs
    outlets = ", ".join(f"{a[f'n_outlets_{n}']} {n}" for n in (*c.supply_names, *c.drain_names))
    log.info("homogenized %d cells, AV %g mm, r_thresh %g mm, %s compartments in %.1f s: inflow %.6g "
             "(error %.2e), outlets %s", len(m.cells), h["av_radius"], h["r_thresh"], h["compartments"],
             a["time_s"], a["inflow"], a["mass_balance_in_relative"], outlets)
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
