"""The mesh step: the configured domain (``domain`` config section) as a Mesh."""
from __future__ import annotations

from .surface_files import read_surface
from . import generate
from .domain import Mesh


def build_mesh(domain: dict) -> Mesh:
    """Mesh of ``domain.kind`` at ``domain.mesh_size`` [mm]."""
    kind, h = domain["kind"], domain["mesh_size"]
    if kind == "disk":
        return generate.disk(domain["radius"], h)
    if kind == "ellipsoid":
        return generate.ellipsoid(domain["semi_axes"], h, domain["optimize"])
    if kind == "liver":
        return generate.liver(domain["liver_scale"], h, domain["optimize"])
    if kind == "surface":
        points, triangles = read_surface(domain["surface"])
        return generate.from_surface(points, triangles, h, domain["optimize"], name=domain["surface"])
    raise ValueError(f"domain.kind: unknown kind {kind!r}")
