"""The mesh step: the configured domain (``domain`` config section) as a Mesh."""
from __future__ import annotations

import math

from ..logs import get_logger
from . import generate
from .domain import Mesh
from .liver import LIVER_VOLUME_MM3
from .surface_clean import prepare_surface
from .surface_files import read_surface

log = get_logger("mesh")

#: enclosed volumes of human livers [mm^3]: a surface outside this range is probably in other units
LIVER_VOLUME_RANGE_MM3 = (0.5e6, 4.0e6)
#: cells per unit measure at mesh_size h: 6.0 V / h^3 tetrahedra and 2.3 A / h^2 triangles
#: (gmsh on the built-in liver at h = 3.5, 6 and 10 mm: 5.8-6.2; on the disk at h = 0.125 mm)
CELLS_PER_H3, CELLS_PER_H2 = 6.0, 2.3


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
        return _surface_mesh(domain)
    raise ValueError(f"domain.kind: unknown kind {kind!r}")


def _surface_mesh(domain: dict) -> Mesh:
    name = domain["surface"]
    points, triangles = read_surface(name, domain["surface_units"])
    s = prepare_surface(points, triangles, domain["keep_components"], name=name)
    if s.degenerate_dropped:
        log.info("%s: dropped %d collapsed triangles (a repeated vertex)", name, s.degenerate_dropped)
    if s.reoriented:
        log.info("%s: reoriented %d of %d triangles so that all normals point outward", name, s.reoriented,
                 len(s.triangles))
    if s.dropped_volumes:
        log.warning("%s: %d separate closed pieces; meshing the largest (%.6g mm^3), dropping %s mm^3", name,
                    len(s.dropped_volumes) + 1, s.volume, ", ".join(f"{v:.6g}" for v in s.dropped_volumes))
    lo, hi = LIVER_VOLUME_RANGE_MM3
    if not lo <= s.volume <= hi:
        log.warning("%s encloses %.4g L with domain.surface_units = %s, outside %g-%g L (human livers): "
                    "check the units", name, s.volume * 1e-6, domain["surface_units"], lo * 1e-6, hi * 1e-6)
    _check_size(domain, s.volume)
    return generate.from_surface(s.points, s.triangles, domain["mesh_size"], domain["optimize"], name=name)
