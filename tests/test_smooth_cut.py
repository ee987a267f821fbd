"""A cut along cells, remeshed: the kept cells made a regular body, its steps smoothed away, the organ's own
surface kept node for node."""
import numpy as np
import pytest

from liverstudy.mesh.cell_grid import boundary_faces
from liverstudy.mesh.domain import Mesh
from liverstudy.resect.cut import remnant_of
from liverstudy.resect.smooth_cut import _singular_nodes, regular_cells, smoothed_remnant, taubin_smoothed


def _cubes(n: int) -> Mesh:
    """The unit cube grid n x n x n [mm], each cube in 6 tetrahedra around its main diagonal (Kuhn)."""
    g = np.arange(n + 1)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
    index = lambda i, j, k: (i * (n + 1) + j) * (n + 1) + k  # noqa: E731
    cells = []
    for i, j, k in np.ndindex(n, n, n):
        corner = np.array([i, j, k])
        for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
            path = [corner.copy()]
            for axis in perm:
                path.append(path[-1] + np.eye(3, dtype=int)[axis])
            cells.append([index(*p) for p in path])
    cells = np.array(cells)
    return Mesh(points=pts, cells=cells, facets=boundary_faces(cells))


def _cube_cells(n: int, cubes) -> np.ndarray:
    """Bool per cell of _cubes(n): the cells of the listed cubes (i, j, k)."""
    sel = np.zeros(n ** 3 * 6, bool)
    for i, j, k in cubes:
        c = (i * n + j) * n + k
        sel[6 * c:6 * c + 6] = True
    return sel


def test_around_a_non_manifold_edge_the_minority_side_joins_the_majority():
    """Removed: cubes (1,2,1) and (2,1,1) of a 4^3 grid, which touch along the edge x = y = 2: around its two ends
    most cells are kept, so the removed cells there are kept too (and nothing else changes). Kept instead: the
    same two cubes and the top layer of cubes, which they do not touch: around the edge most cells are removed, so
    the kept cells there go, and of the pieces left only the largest, the layer, stays. Either way the surface
    becomes a 2-manifold."""
    m = _cubes(4)
    pair = _cube_cells(4, [(1, 2, 1), (2, 1, 1)])
    at_edge = np.isin(m.cells, np.flatnonzero((m.points[:, :2] == [2.0, 2.0]).all(axis=1)
                                              & (m.points[:, 2] >= 1) & (m.points[:, 2] <= 2))).any(axis=1)
    assert len(_singular_nodes(boundary_faces(m.cells[~pair]))) == 2         # the two ends of the common edge
    removed = regular_cells(m, pair)
    assert np.array_equal(removed, pair & ~at_edge) and 0 < removed.sum() < pair.sum()
    assert len(_singular_nodes(boundary_faces(m.cells[~removed]))) == 0

    block = _cube_cells(4, [(i, j, 3) for i in range(4) for j in range(4)])
    body = ~regular_cells(m, ~(pair | block))
    assert np.array_equal(body, block)
    assert len(_singular_nodes(boundary_faces(m.cells[body]))) == 0


def test_taubin_smoothing_flattens_a_zigzag_and_keeps_the_fixed_nodes():
    """A strip of triangles whose inner row zigzags by +-0.3 mm in z around z = 0 and whose outer rows are fixed
    at z = 0: smoothing brings the inner row to within 0.05 mm of the plane; the fixed rows do not move."""
    x = np.arange(12, dtype=float)
    pts = np.concatenate([np.stack([x, np.zeros(12), np.zeros(12)], 1),
                          np.stack([x, np.ones(12), 0.3 * (-1.0) ** np.arange(12)], 1),
                          np.stack([x, 2 * np.ones(12), np.zeros(12)], 1)])
    tris = []
    for r in range(2):
        for i in range(11):
            a, b, c, d = 12 * r + i, 12 * r + i + 1, 12 * (r + 1) + i, 12 * (r + 1) + i + 1
            tris += [(a, b, d), (a, d, c)]
    fixed = np.ones(36, bool)
    fixed[13:23] = False                                   # the inner row, its two end nodes fixed
    out = taubin_smoothed(pts, np.array(tris), fixed)
    assert np.array_equal(out[fixed], pts[fixed])
    assert np.abs(out[13:23, 2]).max() < 0.05


def test_a_cut_of_an_ellipsoid_along_cells_is_smoothed_towards_the_plane_they_approximate():
    """Ellipsoid (30, 20, 15) mm at mesh_size 3, the cells with centroid beyond the oblique plane n . x = 7.3 mm
    removed: the RMS distance of the remnant's cut nodes (its surface nodes that are not healthy surface nodes)
    from the plane is below 0.3 of the staircase's (measured: 0.19 against 1.39 mm), every one lies within a
    cell size of it, and the volume is within 0.6 % of the closed-form volume below the plane (measured 0.37 %;
    the staircase 0.64 %)."""
    from liverstudy.mesh.generate import ellipsoid
    s = np.array([30.0, 20.0, 15.0])
    m = ellipsoid(s, 3.0)
    n = np.array([1.0, 0.6, 0.3]) / np.linalg.norm([1.0, 0.6, 0.3])
    d0 = 7.3
    cut_cells = m.centroids() @ n > d0
    stair, _ = remnant_of(m, cut_cells)
    remnant, source, record = smoothed_remnant(m, cut_cells)
    assert record["smoothing_rounds"] > 0 and len(source) == len(remnant.cells)
    h = d0 / np.linalg.norm(n * s)                       # the plane's distance from the centre of the unit ball
    exact = np.prod(s) * (4 * np.pi / 3 - np.pi * (1 - h) ** 2 * (2 + h) / 3)
    assert remnant.volume() == pytest.approx(exact, rel=0.006)

    healthy_surface = m.points[np.unique(boundary_faces(m.cells))]
    def cut_nodes(mesh):
        x = mesh.points[np.unique(boundary_faces(mesh.cells))]
        d = np.min(np.linalg.norm(x[:, None] - healthy_surface[None], axis=2), axis=1)
        return x[d > 1e-9]
    rms = lambda x: np.sqrt(np.mean((x @ n - d0) ** 2))  # noqa: E731
    assert rms(cut_nodes(remnant)) < 0.3 * rms(cut_nodes(stair))
    assert np.all(np.abs(cut_nodes(remnant) @ n - d0) < 3.0)      # nothing of the organ's surface moved


def test_where_gmsh_cannot_fill_the_smoothed_body_the_smoothing_is_halved(monkeypatch):
    """gmsh refuses the first two bodies (as its PLC check did on a user's liver): the remnant is meshed after 5
    smoothing rounds instead of 20, and the record says so; refusing every body names resection.remesh."""
    from liverstudy.mesh.generate import MeshingError, ellipsoid
    from liverstudy.resect import smooth_cut
    from liverstudy.resect.cut import ResectionError
    m = ellipsoid([30.0, 20.0, 15.0], 4.0)
    cut_cells = m.centroids()[:, 0] > 9.1
    real, calls = smooth_cut.fill_surface, []

    def flaky(points, triangles, name):
        calls.append(len(points))
        if len(calls) <= 2:
            raise MeshingError("gmsh failed to mesh the remnant after the cut: PLC Error: A segment and a facet "
                               "intersect")
        return real(points, triangles, name=name)
    monkeypatch.setattr(smooth_cut, "fill_surface", flaky)
    remnant, _, record = smoothed_remnant(m, cut_cells)
    assert record["smoothing_rounds"] == 5 and len(calls) == 3 and remnant.volume() > 0

    def never(points, triangles, name):
        raise MeshingError("PLC Error")
    monkeypatch.setattr(smooth_cut, "fill_surface", never)
    with pytest.raises(ResectionError, match="resection.remesh: false"):
        smoothed_remnant(m, cut_cells)
