"""Closed triangulated surfaces of implicit shapes that need not be star-shaped (VTK).

The zero level set of a signed function sampled on a grid (flying edges), smoothed with a
windowed-sinc filter (which keeps the enclosed volume) and decimated to about the triangle
count the mesher needs, by quadric error with volume preservation.
"""
from __future__ import annotations

from typing import Callable

import numpy as np


def polydata(points: np.ndarray, triangles: np.ndarray):
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData

    poly = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, float), deep=1))
    poly.SetPoints(pts)
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(triangles) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=1),
                  numpy_to_vtkIdTypeArray(np.ascontiguousarray(triangles, np.int64).ravel(), deep=1))
    poly.SetPolys(cells)
    return poly


def polydata_arrays(poly) -> tuple[np.ndarray, np.ndarray]:
    from vtkmodules.util.numpy_support import vtk_to_numpy

    points = vtk_to_numpy(poly.GetPoints().GetData()).astype(float)
    triangles = vtk_to_numpy(poly.GetPolys().GetConnectivityArray()).reshape(-1, 3).astype(np.int64)
    return points, triangles


def level_set_surface(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, spacing: float,
                      n_triangles: int | None = None, smoothing: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """(points, triangles) of {sdf = 0} in the box lo..hi sampled every ``spacing`` [mm].

    ``sdf`` maps (..., 3) points to values negative inside; it must be positive on the box's
    faces. ``n_triangles``: decimate to about this many (None: keep the extraction).
    Orientation is whatever VTK returns; :func:`liverstudy.mesh.surface_clean.prepare_surface`
    orients it.
    """
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonDataModel import vtkImageData
    from vtkmodules.vtkFiltersCore import vtkFlyingEdges3D, vtkQuadricDecimation, vtkWindowedSincPolyDataFilter

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = np.ceil((hi - lo) / spacing).astype(int) + 1
    axes = [lo[k] + spacing * np.arange(n[k]) for k in range(3)]
    values = np.empty(tuple(n))
    yz = np.stack(np.meshgrid(axes[1], axes[2], indexing="ij"), axis=-1)
    for i, x in enumerate(axes[0]):                      # one x-slice at a time: bounded memory
        values[i] = sdf(np.concatenate([np.full(yz.shape[:-1] + (1,), x), yz], axis=-1))
    faces = [values[[0, -1]], values[:, [0, -1]], values[:, :, [0, -1]]]
    if any(np.any(f <= 0) for f in faces):
        raise ValueError("the shape reaches beyond its sampling box")
    image = vtkImageData()
    image.SetDimensions(*n.tolist())
    image.SetOrigin(*lo.tolist())
    image.SetSpacing(spacing, spacing, spacing)
    image.GetPointData().SetScalars(numpy_to_vtk(np.ascontiguousarray(values.transpose(2, 1, 0)).ravel(), deep=1))
    contour = vtkFlyingEdges3D()
    contour.SetInputData(image)
    contour.SetValue(0, 0.0)
    contour.ComputeNormalsOff()
    contour.Update()
    poly = contour.GetOutput()
    if smoothing:
        smooth = vtkWindowedSincPolyDataFilter()
        smooth.SetInputData(poly)
        smooth.SetNumberOfIterations(smoothing)
        smooth.SetPassBand(0.1)
        smooth.NormalizeCoordinatesOn()
        smooth.Update()
        poly = smooth.GetOutput()
    n_now = poly.GetNumberOfPolys()
    if n_triangles is not None and n_triangles < n_now:
        decimate = vtkQuadricDecimation()
        decimate.SetInputData(poly)
        decimate.SetTargetReduction(1.0 - n_triangles / n_now)
        decimate.VolumePreservationOn()
        decimate.Update()
        poly = decimate.GetOutput()
    return polydata_arrays(poly)
