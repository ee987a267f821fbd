"""User surfaces (STL, OBJ, PLY, OFF, VTK/VTU), the mesh step's input, read by meshio as points and triangles."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from .surface import SurfaceError


def read_surface(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) [mm] and triangles (m, 3) of a surface file; duplicate points merged."""
    path = Path(path)
    if not path.exists():
        raise SurfaceError(f"surface file not found: {path}")
    try:
        m = meshio.read(path)
    except Exception as exc:
        raise SurfaceError(f"cannot read surface file {path}: {exc}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    others = sorted({c.type for c in m.cells} - {"triangle", "vertex", "line"})
    if not tris or others:
        raise SurfaceError(f"{path}: need a triangulated surface, found cell types "
                           f"{sorted({c.type for c in m.cells})}")
    points = np.asarray(m.points, float)
    if points.shape[1] != 3:
        raise SurfaceError(f"{path}: surface points must be 3D")
    uniq, inverse = np.unique(points, axis=0, return_inverse=True)
    triangles = inverse.reshape(-1)[np.concatenate(tris)]
    return uniq, triangles
