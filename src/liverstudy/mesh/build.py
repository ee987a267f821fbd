"""The mesh step: the configured domain (``domain`` config section) as a Mesh."""
from __future__ import annotations

import math

from ..logs import get_logger
from . import generate
from .domain import Mesh
from .liver import LIVER_VOLUME_MM3
from .surface import enclosed_volume
from .surface_files import read_surface

log = get_logger("mesh")

#: cells per unit measure at mesh_size h: 5.0 V / h^3 tetrahedra and 2.3 A / h^2 triangles
#: (gmsh on the built-in liver at h = 3.5 and 2.85 mm and on the disk at h = 0.125 mm)
CELLS_PER_H3, CELLS_PER_H2 = 5.0, 2.3


def estimated_cells(domain: dict, surface_volume: float | None = None) -> int:
    """Cell count gmsh will produce for ``domain``, from its measure and mesh_size (within about 20 %)."""
    kind, h = domain["kind"], domain["mesh_size"]
    if kind == "disk":
        return int(CELLS_PER_H2 * math.pi * domain["radius"] ** 2 / h**2)
    if kind == "ellipsoid":
        volume = 4.0 / 3.0 * math.pi * math.prod(domain["semi_axes"])
    elif kind == "liver":
        volume = LIVER_VOLUME_MM3 * domain["liver_scale"] ** 3
    else:
        volume = surface_volume
    return int(CELLS_PER_H3 * volume / h**3)


def _check_size(domain: dict, surface_volume: float | None = None) -> None:
    n = estimated_cells(domain, surface_volume)
    log.info("domain %s at mesh_size %g mm: about %d cells expected", domain["kind"], domain["mesh_size"], n)
    if n > domain["max_cells"]:
        raise ValueError(f"domain.mesh_size = {domain['mesh_size']:g} mm would give about {n:,} cells, more than "
                         f"domain.max_cells = {domain['max_cells']:,}: use a larger mesh_size or raise max_cells")


def build_mesh(domain: dict) -> Mesh:
    """Mesh of ``domain.kind`` at ``domain.mesh_size`` [mm], after checking its estimated size."""
    kind, h = domain["kind"], domain["mesh_size"]
    if kind != "surface":
        _check_size(domain)
    if kind == "disk":
        return generate.disk(domain["radius"], h)
    if kind == "ellipsoid":
        return generate.ellipsoid(domain["semi_axes"], h, domain["optimize"])
    if kind == "liver":
        return generate.liver(domain["liver_scale"], h, domain["optimize"])
    if kind == "surface":
        points, triangles = read_surface(domain["surface"])
        _check_size(domain, abs(enclosed_volume(points, triangles)))
        return generate.from_surface(points, triangles, h, domain["optimize"], name=domain["surface"])
    raise ValueError(f"domain.kind: unknown kind {kind!r}")
