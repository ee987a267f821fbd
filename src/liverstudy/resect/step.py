"""The resect step: cut the mesh and the trees -> trees.nc (+ .vtp, table) and the remnant mesh.msh beside it."""
from __future__ import annotations

from pathlib import Path

from ..analysis.tree_figures import plot_forest
from ..io.forest_files import write_forest
from ..io.inputs import mesh_and_forest
from ..io.layout import ResectOutputs
from ..io.mesh_files import read_summary, write_mesh
from ..io.provenance import attributes
from ..logs import get_logger
from ..trees.stats import to_markdown
from .cut import ResectionError, cut_mesh, nothing_removed, plane_indicator, resect_forest
from .remesh import remeshed_remnant

log = get_logger("resect")


def run(domain: dict, resection: dict, mesh: Path, trees: Path, out: Path) -> ResectOutputs:
    """Cut the mesh and the trees by resection.plane, mark orphans, redistribute flow x resection.inflow_factor:
    trees.nc (+ .vtp, table) and mesh.msh beside it. A 3D remnant is meshed anew along the clipped and capped
    surface at domain.mesh_size (resection.remesh); its cells map to the healthy cells holding their centroids."""
    outs = ResectOutputs.at(out)
    m, forest, eta = mesh_and_forest(mesh, trees)
    plane = resection["plane"]
    removed = nothing_removed if plane is None else \
        plane_indicator(plane["point"], plane["normal"], resection["offset"])
    if plane is not None and not removed(m.centroids()).any():
        raise ResectionError(f"resection.plane (point {plane['point']}, normal {plane['normal']}, offset "
                             f"{resection['offset']:g} mm) removes no cell of --mesh {mesh}: it misses the domain")
    remeshed = plane is not None and m.dim == 3 and resection["remesh"]
    if remeshed:
        log.info("remeshing the remnant along the cut at mesh_size %g mm", domain["mesh_size"])
        remnant, kept_cells = remeshed_remnant(m, plane["point"], plane["normal"], resection["offset"],
                                               domain["mesh_size"])
    else:
        remnant, kept_cells = cut_mesh(m, removed)
    resected, rows = resect_forest(forest, removed, resection["inflow_factor"], eta,
                                  resection["vessel_response"])
    prov = attributes("resect", {"resection": resection})
    write_forest(resected, outs.trees, prov, texts={outs.table.name: to_markdown(rows)})
    plot_forest(resected, outs.picture, "resected trees, orphans highlighted")
    extra = {"source_cells": kept_cells.tolist(), "source_n_cells": len(m.cells), "source_measure": m.volume(),
             "remeshed": remeshed,
             "domain_hash": read_summary(mesh).get("domain_hash")}
    write_mesh(remnant, outs.mesh, dict(prov, source_mesh=str(mesh)), extra=extra)
    for r in rows:
        log.info("%s: %d -> %d vessels, %d -> %d terminals, %d orphans, %d sealed, Q_perf %.6g mm^3/s",
                 r["tree"], r["N_vessel_before"], r["N_vessel"], r["N_term_before"], r["N_term"],
                 r["N_orphan"], r["N_sealed"], r["Q_perf"])
    log.info("remnant mesh: %d cells (healthy %d), measure %.6g (was %.6g)", len(remnant.cells), len(m.cells),
             remnant.volume(), m.volume())
    return outs

