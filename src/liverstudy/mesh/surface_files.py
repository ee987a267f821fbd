"""User surfaces, the mesh step's input: points and triangles of a surface file, in mm.

Legacy VTK (.vtk, PolyData or UnstructuredGrid) and VTK XML PolyData (.vtp), the formats most
segmentation tools and public CT datasets ship, are read with VTK (polygons and triangle strips
triangulated); STL, OBJ, PLY, OFF and VTU with meshio. Identical points are merged.
"""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from .surface import SurfaceError

#: domain.surface_units -> factor to mm
UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
VTK_SUFFIXES = (".vtk", ".vtp")


def _read_with_vtk(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    if path.suffix.lower() == ".vtp":
        reader = vtk.vtkXMLPolyDataReader()
    else:
        reader = vtk.vtkGenericDataObjectReader()
    reader.SetFileName(str(path))
    reader.Update()
    data = reader.GetOutput()
    if data is None or data.GetNumberOfPoints() == 0:
        raise SurfaceError(f"cannot read surface file {path}: VTK found no points (not a VTK PolyData or "
                           "UnstructuredGrid file?)")
    if not isinstance(data, vtk.vtkPolyData):
        surface = vtk.vtkDataSetSurfaceFilter()
        surface.SetInputData(data)
        surface.Update()
        data = surface.GetOutput()
    triangulate = vtk.vtkTriangleFilter()
    triangulate.SetInputData(data)
    triangulate.PassVertsOff()
    triangulate.PassLinesOff()
    triangulate.Update()
    tri = triangulate.GetOutput()
    points = vtk_to_numpy(tri.GetPoints().GetData()).astype(float) if tri.GetNumberOfPoints() else np.zeros((0, 3))
    conn = vtk_to_numpy(tri.GetPolys().GetConnectivityArray()) if tri.GetNumberOfPolys() else np.zeros(0)
    if len(conn) == 0:
        raise SurfaceError(f"{path}: need a triangulated surface, found no polygons")
    return points, np.asarray(conn, np.int64).reshape(-1, 3)


def _read_with_meshio(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        m = meshio.read(path)
    except Exception as exc:
        raise SurfaceError(f"cannot read surface file {path}: {exc}") from None
    tris = [c.data for c in m.cells if c.type == "triangle"]
    others = sorted({c.type for c in m.cells} - {"triangle", "vertex", "line"})
    if not tris or others:
        raise SurfaceError(f"{path}: need a triangulated surface, found cell types "
                           f"{sorted({c.type for c in m.cells})}")
    return np.asarray(m.points, float), np.concatenate(tris).astype(np.int64)


def read_surface(path: str | Path, units: str = "mm") -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) [mm] and triangles (m, 3) of a surface file whose lengths are in ``units``."""
    path = Path(path)
    if units not in UNITS_TO_MM:
        raise SurfaceError(f"domain.surface_units must be one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    if not path.exists():
        raise SurfaceError(f"surface file not found: {path}")
    points, triangles = (_read_with_vtk if path.suffix.lower() in VTK_SUFFIXES else _read_with_meshio)(path)
    if points.ndim != 2 or points.shape[1] != 3:
        raise SurfaceError(f"{path}: surface points must be 3D")
    uniq, inverse = np.unique(points, axis=0, return_inverse=True)
    return uniq * UNITS_TO_MM[units], inverse.reshape(-1)[triangles]
