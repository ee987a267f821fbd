"""A clean plane cut of a 3D organ: its surface clipped by the plane and capped (VTK's
vtkClipClosedSurface), the remnant meshed anew with gmsh at the organ's mesh size, and every
remnant cell mapped to the healthy cell that holds its centroid (the same material point).

The healthy surface is the boundary of the tetrahedral mesh, so the remnant's curved surface is
the healthy one and only the cut face is new.
"""
from __future__ import annotations

import numpy as np

from ..mesh.cell_grid import CellGrid, boundary_faces
from ..mesh.domain import Mesh
from ..mesh.generate import from_surface
from ..mesh.level_set import polydata, polydata_arrays
from ..mesh.surface_clean import orient_outward, prepare_surface
from .cut import ResectionError


def clipped_surface(points: np.ndarray, triangles: np.ndarray, point, normal, offset: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The closed surface (points, triangles) of the part {(x - point) . n <= offset} of a closed body,
    n = normal / |normal| [mm]: the body's surface clipped by the plane, the cut face capped. The body's
    triangles must be consistently oriented (VTK traces the cap's loops along them)."""
    from vtkmodules.vtkCommonDataModel import vtkPlane, vtkPlaneCollection
    from vtkmodules.vtkFiltersCore import vtkCleanPolyData, vtkTriangleFilter
    from vtkmodules.vtkFiltersGeneral import vtkClipClosedSurface

    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    plane = vtkPlane()
    plane.SetOrigin(*(np.asarray(point, float) + offset * n))
    plane.SetNormal(*(-n))                           # VTK keeps the side its normal points to
    planes = vtkPlaneCollection()
    planes.AddItem(plane)
    clip = vtkClipClosedSurface()
    clip.SetInputData(polydata(points, triangles))
    clip.SetClippingPlanes(planes)
    clip.SetGenerateFaces(1)
    tri = vtkTriangleFilter()
    tri.SetInputConnection(clip.GetOutputPort())
    clean = vtkCleanPolyData()
    clean.SetInputConnection(tri.GetOutputPort())
    clean.Update()
    out = clean.GetOutput()
    if out.GetNumberOfPolys() == 0:
        raise ResectionError("the cut removes the whole organ")
    return polydata_arrays(out)


def remeshed_remnant(mesh: Mesh, point, normal, offset: float, mesh_size: float) -> tuple[Mesh, np.ndarray]:
    """The remnant of a tetrahedral mesh cut by a plane, meshed anew at ``mesh_size`` [mm]; returns
    (remnant, source cell of every remnant cell in the healthy mesh)."""
    if mesh.dim != 3:
        raise ValueError("a remeshed cut needs a 3D mesh (a 2D domain keeps the cells left of the plane)")
    surface, _ = orient_outward(boundary_faces(mesh.cells), mesh.points, "the organ's surface")
    pts, tris = clipped_surface(mesh.points, surface, point, normal, offset)
    body = prepare_surface(pts, tris, keep_components="largest", name="the cut organ's surface",
                           check_intersections=False)
    remnant = from_surface(body.points, body.triangles, mesh_size, name="the remnant after the cut")
    return remnant, healthy_cells_of(mesh, remnant)


def healthy_cells_of(healthy: Mesh, remnant: Mesh) -> np.ndarray:
    """For every remnant cell, the healthy cell that contains its centroid; a centroid just outside the
    healthy mesh (where the remeshed surface bulges by round-off) takes the nearest healthy centroid."""
    from scipy.spatial import cKDTree

    c = remnant.centroids()
    cells = CellGrid.from_mesh(healthy).locate(c)
    miss = cells < 0
    if miss.any():
        cells[miss] = cKDTree(healthy.centroids()).query(c[miss])[1]
    return cells.astype(np.int64)
