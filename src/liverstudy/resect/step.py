"""The resect step: cut the mesh and the trees -> trees.nc (+ .vtp, table) and the remnant mesh.msh beside it."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.tree_figures import plot_forest
from ..io.forest_files import write_forest
from ..io.inputs import mesh_and_forest
from ..io.layout import ResectOutputs
from ..io.mesh_files import read_cell_labels, read_summary, write_mesh
from ..io.provenance import attributes
from ..logs import get_logger
from ..trees.stats import to_markdown
from .cut import ResectionError, cut_mesh, nothing_removed, resect_forest
from .plans import resection_of_run, resolve_cut
from .remesh import remeshed_remnant

log = get_logger("resect")


def run(domain: dict, resection: dict, mesh: Path, trees: Path, out: Path) -> ResectOutputs:
    """Cut the mesh and the trees by resection.plan (or resection.plane), mark orphans, redistribute flow x
    resection.inflow_factor: trees.nc (+ .vtp, table) and mesh.msh beside it. A 3D remnant of a plane cut is
    meshed anew along the clipped and capped surface at domain.mesh_size (resection.remesh); its cells map to the
    healthy cells holding their centroids. A segment plan keeps the cells outside its segments."""
    outs = ResectOutputs.at(out)
    m, forest, eta = mesh_and_forest(mesh, trees)
    cut = resolve_cut(resection, domain)
    removed = nothing_removed if cut is None else cut.indicator(domain)
    if cut is not None and not removed(m.centroids()).any():
        what = (f"point {np.round(cut.point, 6).tolist()}, normal {np.round(cut.normal, 6).tolist()}"
                if cut.is_plane else f"segments {list(cut.segments)}")
        which = "resection.plane" if cut.name == "plane" else f"resection.plan {cut.name!r}"
        raise ResectionError(f"{which} ({what}) removes no cell of --mesh {mesh}: it misses the domain")
    remeshed = cut is not None and cut.is_plane and m.dim == 3 and resection["remesh"]
    if remeshed:
        log.info("remeshing the remnant along the cut at mesh_size %g mm", domain["mesh_size"])
        remnant, kept_cells = remeshed_remnant(m, cut.point, cut.normal, 0.0, domain["mesh_size"])
    else:
        if cut is not None and not cut.is_plane:
            log.info("plan %r removes segments %s: the cells of those segments (remeshing is for planes)",
                     cut.name, list(cut.segments))
        remnant, kept_cells = cut_mesh(m, removed)
    try:
        resected, rows = resect_forest(forest, removed, resection["inflow_factor"], eta,
                                      resection["vessel_response"])
    except ResectionError as exc:
        if cut is None or cut.name == "plane":
            raise
        raise ResectionError(f"resection plan {cut.name!r}: {exc}") from None
    prov = attributes("resect", {"resection": resection_of_run(resection, domain)})
    write_forest(resected, outs.trees, prov, texts={outs.table.name: to_markdown(rows)})
    plot_forest(resected, outs.picture, "resected trees, orphans highlighted")
    extra = {"source_cells": kept_cells.tolist(), "source_n_cells": len(m.cells), "source_measure": m.volume(),
             "remeshed": remeshed, "cut": None if cut is None else cut.describe(),
             "remnant_fraction": remnant.volume() / m.volume(),
             "domain_hash": read_summary(mesh).get("domain_hash")}
    labels = {k: v[kept_cells] for k, v in read_cell_labels(mesh).items() if k != "gmsh:physical"}
    write_mesh(remnant, outs.mesh, dict(prov, source_mesh=str(mesh)), extra=extra, cell_labels=labels)
    for r in rows:
        log.info("%s: %d -> %d vessels, %d -> %d terminals, %d orphans, %d sealed, Q_perf %.6g mm^3/s",
                 r["tree"], r["N_vessel_before"], r["N_vessel"], r["N_term_before"], r["N_term"],
                 r["N_orphan"], r["N_sealed"], r["Q_perf"])
    log.info("remnant mesh: %d cells (healthy %d), measure %.6g (was %.6g)", len(remnant.cells), len(m.cells),
             remnant.volume(), m.volume())
    return outs

