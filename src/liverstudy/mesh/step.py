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

log = get_logger("mesh")


def run(domain: dict, out: Path) -> MeshOutputs:
    """gmsh mesh of the domain: .msh plus .xdmf/.h5 for DOLFINx and ParaView, .json summary."""
    t0 = time.perf_counter()
    mesh = build_mesh(domain)
    s = mesh.summary()
    log.info("meshed %s: %d %s cells, %d nodes, measure %.6g %s, extent %s mm (%.2f s)",
             domain["kind"], s["n_cells"], s["cell_type"], s["n_nodes"], s["measure"],
             s["measure_units"], [round(e, 2) for e in s["extent"]], time.perf_counter() - t0)
    outs = write_mesh(mesh, out, attributes("mesh", {"domain": domain}),
                      extra={"domain_hash": config_hash(domain)})
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
