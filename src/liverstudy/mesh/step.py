"""The mesh step: the ``domain`` config section -> mesh.msh, .xdmf/.h5 and a .json summary."""
from __future__ import annotations

import time
from pathlib import Path

from ..io.layout import MeshOutputs
from ..io.mesh_files import write_mesh
from ..config import config_hash
from ..io.provenance import attributes
from ..logs import get_logger
from .build import build_mesh
from .liver import couinaud_segments

log = get_logger("mesh")


def run(domain: dict, out: Path) -> MeshOutputs:
    """gmsh mesh of the domain: .msh plus .xdmf/.h5 for DOLFINx and ParaView, .json summary."""
    t0 = time.perf_counter()
    mesh = build_mesh(domain)
    s = mesh.summary()
    log.info("meshed %s: %d %s cells, %d nodes, measure %.6g %s, extent %s mm (%.2f s)",
             domain["kind"], s["n_cells"], s["cell_type"], s["n_nodes"], s["measure"],
             s["measure_units"], [round(e, 2) for e in s["extent"]], time.perf_counter() - t0)
    labels, extra = {}, {"domain_hash": config_hash(domain)}
    if domain["kind"] == "liver":
        labels["couinaud_segment"] = couinaud_segments(mesh.centroids(), domain["liver_scale"])
        vol = mesh.cell_volumes()
        extra["couinaud_segment_volumes_mm3"] = {
            int(k): float(vol[labels["couinaud_segment"] == k].sum()) for k in range(1, 9)}
        log.info("Couinaud segments (volume fraction): %s", ", ".join(
            f"{k}: {v / vol.sum():.3f}" for k, v in extra["couinaud_segment_volumes_mm3"].items()))
    outs = write_mesh(mesh, out, attributes("mesh", {"domain": domain}), extra=extra, cell_labels=labels)
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
