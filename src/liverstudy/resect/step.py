"""The resect step: cut the mesh and the trees -> trees.nc (+ .vtp, table) and the remnant mesh.msh beside it."""
from __future__ import annotations

from pathlib import Path

import numpy as np


from ..analysis.maps import centroid_height, plot_cell_fields
from ..analysis.tree_figures import plot_forest
from ..io.atomic import atomic_outputs
from ..io.forest_files import write_forest
from ..io.inputs import mesh_and_forest
from ..io.layout import ResectOutputs
from ..io.mesh_files import read_cell_labels, read_summary, write_mesh
from ..io.provenance import attributes
from ..logs import get_logger
from ..trees.stats import to_markdown
from ..trees.territories import TerritoryError, Territories, territories
from .cut import (ResectionError, anatomical_cut, cellwise_indicator, nothing_removed, remnant_of,
                  resect_forest)
from .plans import resection_of_run, resolve_cut
from .remesh import remeshed_remnant
from .smooth_cut import smoothed_remnant

log = get_logger("resect")


def run(domain: dict, resection: dict, mesh: Path, trees: Path, out: Path) -> ResectOutputs:
    """Cut the mesh and the trees by resection.plan (or resection.plane), mark orphans, redistribute flow x
    resection.inflow_factor: trees.nc (+ .vtp, table) and mesh.msh beside it. A 3D remnant of a plane cut is
    meshed anew along the clipped and capped surface at domain.mesh_size (resection.remesh), that of a segment or
    territory plan along the smoothed boundary of the cells it keeps; remnant cells map to the healthy cells
    holding their centroids. Without resection.remesh (and in 2D) the remnant is the kept cells, a staircase.
    The remnant mesh carries the territories of resection.territory_tree as a cell label."""
    outs = ResectOutputs.at(out)
    m, forest, eta = mesh_and_forest(mesh, trees)
    labels = read_cell_labels(mesh)
    cut = resolve_cut(resection, domain)
    anatomical = cut is not None and (bool(cut.territories) or (cut.tumour is not None
                                                                 and cut.tumour.method == "anatomical"))
    centroids = m.centroids()
    territories = _territories(forest, m, centroids, labels, resection, required=anatomical)
    if cut is not None and cut.tumour is not None:
        cut = cut.for_tumour(territories, centroids, m.cell_volumes(), forest.position[forest.roots()],
                             spacing=0.5 * domain["mesh_size"])
        log.info("plan %r: tumour at %s, radius %g mm, margin %g mm, resected %s: %s", cut.name,
                 cut.tumour.center.tolist(), cut.tumour.radius, cut.tumour.margin, cut.tumour.method, cut.what())
    removed = nothing_removed if cut is None else cut.indicator(domain, territories, centroids)
    cells_removed = removed(centroids)
    if cut is not None and not cells_removed.any():
        which = "resection.plane" if cut.name == "plane" else f"resection.plan {cut.name!r}"
        raise ResectionError(f"{which} ({cut.what()}) removes no cell of --mesh {mesh}: it misses the domain")
    remeshed = cut is not None and m.dim == 3 and resection["remesh"]
    smoothing = {}
    if remeshed and cut.is_plane:
        log.info("remeshing the remnant along the cut at mesh_size %g mm", domain["mesh_size"])
        remnant, kept_cells = remeshed_remnant(m, cut.point, cut.normal, 0.0, domain["mesh_size"])
    elif remeshed:
        log.info("plan %r removes %s: remeshing the remnant along the smoothed boundary of their cells",
                 cut.name, cut.what())
        remnant, kept_cells, smoothing = smoothed_remnant(m, cells_removed)
        cells_removed = smoothing.pop("regular_removed")
        removed = cellwise_indicator(centroids, cells_removed)
    else:
        if cut is not None and not cut.is_plane:
            log.info("plan %r removes %s: their cells (resection.remesh: false)", cut.name, cut.what())
        remnant, kept_cells = remnant_of(m, cells_removed)
    gone, ligated = (None, None) if cut is None or cut.is_plane else \
        anatomical_cut(forest, removed, territories, cut.territories)
    try:
        resected, rows = resect_forest(forest, removed, resection["inflow_factor"], eta,
                                      resection["vessel_response"], gone, ligated)
    except ResectionError as exc:
        if cut is None or cut.name == "plane":
            raise
        raise ResectionError(f"resection plan {cut.name!r}: {exc}") from None
    prov = attributes("resect", {"resection": resection_of_run(resection, domain)})
    write_forest(resected, outs.trees, prov, texts={outs.table.name: to_markdown(rows)})
    plot_forest(resected, outs.picture, "resected trees, orphans highlighted")
    extra = {"source_cells": kept_cells.tolist(), "source_n_cells": len(m.cells), "source_measure": m.volume(),
             "remeshed": remeshed, **smoothing, "cut": None if cut is None else cut.describe(),
             "remnant_fraction": remnant.volume() / m.volume(),
             "domain_hash": read_summary(mesh).get("domain_hash")}
    if territories is not None:
        labels["territory"] = territories.cell_number
        extra["territory_tree"] = territories.tree
        extra["territory_subtree_roots"] = territories.subtree_root.tolist()      # healthy forest's nodes
        extra["territory_volumes_mm3"] = territories.volumes(m.cell_volumes())
        log.info("territories of %s (volume fraction): %s", territories.tree, ", ".join(
            f"{k}: {v / m.volume():.3f}" for k, v in extra["territory_volumes_mm3"].items()))
    _plot_cut(m, cells_removed, labels, outs.cut_map, f"{'no cut' if cut is None else cut.name}: remnant "
              f"{100 * extra['remnant_fraction']:.1f} % of the healthy volume")
    labels = {k: v[kept_cells] for k, v in labels.items() if k != "gmsh:physical"}
    write_mesh(remnant, outs.mesh, dict(prov, source_mesh=str(mesh)), extra=extra, cell_labels=labels)
    for r in rows:
        log.info("%s: %d -> %d vessels, %d -> %d terminals, %d orphans, %d sealed, Q_perf %.6g mm^3/s",
                 r["tree"], r["N_vessel_before"], r["N_vessel"], r["N_term_before"], r["N_term"],
                 r["N_orphan"], r["N_sealed"], r["Q_perf"])
    log.info("remnant mesh: %d cells (healthy %d), measure %.6g (was %.6g)", len(remnant.cells), len(m.cells),
             remnant.volume(), m.volume())
    return outs



def _plot_cut(m, cells_removed: np.ndarray, labels: dict, path: Path, title: str) -> None:
    """The healthy organ (in 3D a section at the height of the removed tissue's centroid): removed cells, and its
    territories and segments."""
    panels = [("removed (1) / kept (0)", cells_removed.astype(float))]
    panels += [(name.replace("_", " "), labels[name]) for name in ("territory", "couinaud_segment")
               if name in labels]
    z = centroid_height(m, cells_removed) if m.dim == 3 and cells_removed.any() else None
    with atomic_outputs(path) as (png,):
        plot_cell_fields(m, panels, png, ncols=len(panels), title=title, categorical=[p[0] for p in panels], z=z)


def _territories(forest, m, centroids: np.ndarray, labels: dict, resection: dict,
                 required: bool) -> Territories | None:
    """The territories of resection.territory_tree on the healthy mesh, numbered after its Couinaud labels where
    it has them; None where the forest has no such tree (an error if the plan removes territories)."""
    tree = resection["territory_tree"]
    if not required and tree not in [t.name for t in forest.trees]:
        return None
    try:
        return territories(forest, tree, resection["territory_count"], centroids, m.cell_volumes(),
                           labels.get("couinaud_segment") if resection["territory_count"] == 8 else None)
    except TerritoryError as exc:
        if required:
            raise ResectionError(f"resection.plan removes territories: {exc}") from None
        log.info("no territories of %s: %s", tree, exc)
        return None
