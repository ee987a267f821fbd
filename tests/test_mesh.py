"""Meshes of every domain kind: measure against closed forms, liver shape, user surfaces, files."""
import math

import meshio
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from liverstudy.io.mesh_files import read_mesh, write_mesh
from liverstudy.mesh.surface_files import read_surface
from liverstudy.mesh import generate
from liverstudy import config as lsconfig
from liverstudy.mesh.build import build_mesh
from liverstudy.mesh.liver import (HEPATIC_VEIN_OUTLET, HILUM, LANDMARKS, LIVER_VOLUME_MM3, couinaud_segments,
                                   liver_sdf)
from liverstudy.mesh.surface import SurfaceError, check_closed_manifold, enclosed_volume, icosphere


def _boundary_polygon_area(mesh):
    """Area of the polygon through the boundary nodes (the disk mesh covers it exactly)."""
    nodes = np.unique(mesh.facets)
    angle = np.arctan2(mesh.points[nodes, 1], mesh.points[nodes, 0])
    p = mesh.points[nodes[np.argsort(angle)]]
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize("radius, h", [(10.0, 1.0), (10.0, 0.5), (3.0, 0.2)])
def test_disk_area(radius, h):
    mesh = generate.disk(radius, h)
    n = len(mesh.facets)
    assert mesh.dim == 2 and mesh.cells.shape[1] == 3
    assert np.all(mesh.cell_volumes() > 0)
    # the triangles tile the inscribed boundary polygon exactly ...
    assert mesh.volume() == pytest.approx(_boundary_polygon_area(mesh), rel=1e-12)
    # ... whose area misses pi r^2 by the polygon error, about pi r^2 (2 pi / n)^2 / 6
    gap = math.pi * radius**2 - mesh.volume()
    assert 0 < gap <= 1.05 * math.pi * radius**2 * (2 * math.pi / n) ** 2 / 6
    assert np.allclose(np.linalg.norm(mesh.points[np.unique(mesh.facets)], axis=1), radius)


def test_paper_disk_size():
    """The paper's disk: about 46,000 triangles on r = 10 mm at mesh_size 0.125."""
    mesh = generate.disk(10.0, 0.125)
    assert 40_000 <= len(mesh.cells) <= 52_000


def test_ellipsoid_volume_converges_at_second_order():
    a, b, c = 10.0, 8.0, 6.0
    exact = 4 / 3 * math.pi * a * b * c
    errors = [abs(exact - generate.ellipsoid((a, b, c), h).volume()) / exact for h in (2.0, 1.0, 0.5)]
    assert errors[-1] < 5e-3
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(rates > 1.5), rates


def test_ellipsoid_boundary_nodes_on_the_surface():
    mesh = generate.ellipsoid((10.0, 8.0, 6.0), 1.0)
    p = mesh.points[np.unique(mesh.facets)] / np.array([10.0, 8.0, 6.0])
    assert np.allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-6)
    assert np.all(mesh.cell_volumes() > 0)


@pytest.fixture(scope="module")
def liver_mesh():
    return generate.liver(1.0, 6.0)


def _vertical_thickness(labels_wanted, h=3.0, dz=0.5):
    """Largest extent in z [mm] of the organ's part with Couinaud labels ``labels_wanted``, over vertical lines."""
    x, y = np.meshgrid(np.arange(-130, 130, h), np.arange(-100, 100, h), indexing="ij")
    z = np.arange(-110, 110, dz)
    p = np.stack(np.broadcast_arrays(x[..., None], y[..., None], z[None, None, :]), -1)
    keep = (liver_sdf(p) < 0) & np.isin(couinaud_segments(p.reshape(-1, 3)).reshape(p.shape[:-1]), labels_wanted)
    return keep.sum(axis=-1).max() * dz


def test_liver_meets_the_anatomical_targets(liver_mesh):
    """The anatomy issue's targets: the paper's 2.40 L, human hull/volume and spans, a thin left lateral part."""
    vol = liver_mesh.volume()
    assert vol == pytest.approx(2_403_749, rel=0.05)
    assert ConvexHull(liver_mesh.points).volume / vol >= 1.20          # segmented livers: 1.20-1.27
    lo, hi = liver_mesh.bounding_box()
    span = hi - lo
    assert 180 <= span[0] <= 220 and 130 <= span[1] <= 170 and 120 <= span[2] <= 160
    seg = couinaud_segments(liver_mesh.centroids())
    cv = liver_mesh.cell_volumes()
    share = np.array([cv[seg == k].sum() for k in range(1, 9)]) / vol
    assert np.all(share > 0.005)                                       # all eight segments present
    assert 0.15 <= share[1] + share[2] <= 0.25                          # II + III
    assert _vertical_thickness([2, 3]) <= _vertical_thickness([5, 6, 7, 8]) / 3
    assert share[4:].sum() > 0.5                                       # the right liver is the larger part


def test_liver_segments_follow_the_textbook_layout(liver_mesh):
    """Couinaud's numbering runs clockwise seen from the front: II/III leftmost, VI/VII rightmost; superior
    segments (II, VII, VIII) above the inferior ones (III, VI, V); I posterior."""
    c = liver_mesh.centroids()
    seg = couinaud_segments(c)
    mean = {k: c[seg == k].mean(axis=0) for k in range(1, 9)}
    assert min(mean[2][0], mean[3][0]) > mean[4][0] > max(mean[k][0] for k in (5, 6, 7, 8))
    assert mean[8][2] > mean[5][2] and mean[7][2] > mean[6][2]
    assert mean[1][1] < min(mean[k][1] for k in (4, 5, 8))            # caudate: posterior
    assert mean[6][1] < mean[5][1] and mean[7][1] < mean[8][1]         # right posterior behind right anterior


def test_liver_is_non_convex_with_a_concave_visceral_side():
    rng = np.random.default_rng(0)
    p = rng.uniform([-120, -95, -90], [125, 95, 90], size=(200_000, 3))
    inside = p[liver_sdf(p) < 0]
    a, b = inside[:5000], inside[5000:10000]
    mid = 0.5 * (a + b)
    outside = liver_sdf(mid) > 0
    assert outside.mean() > 0.02                             # chords leave the organ
    assert np.median(mid[outside, 2]) < np.median(inside[:, 2])   # the dents sit on the visceral side


@pytest.mark.parametrize("chunk", [100_000, 37])
def test_points_and_segments_in_a_box_are_located_by_its_planes_also_in_blocks(chunk, monkeypatch):
    """A box of six tetrahedra: a point is inside iff within the box's planes, a segment iff both its ends
    are (convex), whether the locator takes the 5,000 points and their samples at once or 37 at a time."""
    from liverstudy.mesh.domain import Mesh
    from liverstudy.mesh.locate import MeshLocator
    monkeypatch.setattr(MeshLocator, "CHUNK", chunk)
    size = np.array([2.0, 1.3, 0.7])
    corners = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], float) * size
    cells = np.array([[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]])
    loc = MeshLocator(Mesh(corners, cells, np.zeros((0, 3), np.int64)))
    rng = np.random.default_rng(11)
    a, b = rng.uniform(-0.3, 2.3, (2, 5000, 3))
    a_in, b_in = (np.all((p > 1e-6) & (p < size - 1e-6), axis=1) for p in (a, b))
    a_out = np.any((a < -1e-6) | (a > size + 1e-6), axis=1)
    found = loc.contains(a)
    assert np.all(found[a_in]) and not np.any(found[a_out]) and a_in.sum() > 50
    inside = loc.segments_inside(a, b, 0.05)
    assert np.array_equal(inside[a_in & b_in], np.ones((a_in & b_in).sum(), bool)) and (a_in & b_in).sum() > 3
    assert not np.any(inside[a_out])


def test_liver_landmarks_lie_just_inside_where_the_vessels_enter(liver_mesh):
    from liverstudy.mesh.locate import MeshLocator
    loc = MeshLocator(liver_mesh)
    for name, p in LANDMARKS.items():
        assert -6.0 < liver_sdf(p) < 0, name                 # within 6 mm of the surface
        assert loc.contains(p[None])[0], name
    # the hilum opens downwards (visceral side), the hepatic-vein outlet backwards to the IVC
    assert liver_sdf(HILUM - [0, 0, 8]) > 0 and liver_sdf(HEPATIC_VEIN_OUTLET - [0, 8, 0]) > 0


def test_default_roots_of_three_paper_trees_lie_inside_near_the_surface_and_apart(liver_mesh):
    """Artery and portal vein at the hilum, hepatic veins at the outlet: each inside, within 10 mm of the
    surface, and farther apart than the paper trees' root radii (4.2 + 2.6 mm at 4,000 terminals) + 2 mm."""
    from liverstudy.mesh.locate import MeshLocator
    from liverstudy.trees.generate import default_root
    domain = {"kind": "liver", "liver_scale": 1.0}
    roots = {(kind, k): default_root(domain, kind, k) for kind in ("supply", "drain") for k in (0, 1)}
    loc = MeshLocator(liver_mesh)
    for key, p in roots.items():
        assert loc.contains(p[None])[0] and -10.0 < liver_sdf(p) < 0, key
    for kind in ("supply", "drain"):
        assert np.linalg.norm(roots[kind, 1] - roots[kind, 0]) > 4.2 + 2.6 + 2.0


def test_meshing_leaves_the_caller_s_ctrl_c_handler_in_place():
    """gmsh's module swaps SIGINT to SIG_DFL and back to what it saw at import: a study run from a notebook or
    a test runner must keep its own handler, and children must not inherit an ignored SIGINT."""
    import signal

    def mine(signum, frame):
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGINT, mine)
    try:
        generate.disk(3.0, 1.0)
        assert signal.getsignal(signal.SIGINT) is mine
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        generate.disk(3.0, 1.0)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)


def test_liver_scale():
    small = generate.liver(0.5, 6.0)
    assert small.volume() == pytest.approx(LIVER_VOLUME_MM3 / 8, rel=0.02)


def _ellipsoid_surface(level=3, axes=(10.0, 8.0, 6.0)):
    v, f = icosphere(level)
    return v * np.array(axes), f


def test_surface_file_becomes_tetrahedra(tmp_path):
    pts, tris = _ellipsoid_surface()
    path = tmp_path / "organ.stl"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tris)]))
    domain = {"kind": "surface", "surface": str(path), "mesh_size": 1.0, "optimize": True}
    mesh = build_mesh(lsconfig.resolve({"domain": domain})["domain"])
    assert mesh.dim == 3 and np.all(mesh.cell_volumes() > 0)
    assert mesh.volume() == pytest.approx(enclosed_volume(pts, tris), rel=0.01)


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "vtk", "off"])
def test_surface_formats_read_the_same_surface(tmp_path, ext):
    pts, tris = _ellipsoid_surface(level=2)
    path = tmp_path / f"organ.{ext}"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tris)]))
    got_pts, got_tris = read_surface(path)
    assert len(got_pts) == len(pts) and len(got_tris) == len(tris)
    assert enclosed_volume(got_pts, got_tris) == pytest.approx(enclosed_volume(pts, tris), rel=1e-6)


def test_open_and_non_manifold_surfaces_are_refused():
    pts, tris = _ellipsoid_surface(level=2)
    with pytest.raises(SurfaceError, match="not closed"):
        check_closed_manifold(pts, tris[:-3])
    fin = np.vstack([tris, [[tris[0, 0], tris[0, 1], len(pts)]]])
    with pytest.raises(SurfaceError, match="non-manifold"):
        check_closed_manifold(np.vstack([pts, [[0, 0, 20.0]]]), fin)
    with pytest.raises(SurfaceError, match="non-manifold"):      # closed, but doubled
        check_closed_manifold(pts, np.vstack([tris, tris]))
    with pytest.raises(SurfaceError, match="not closed"):
        generate.from_surface(pts, tris[:-1], 1.0)


def test_mesh_files_keep_cell_order(tmp_path):
    mesh = generate.disk(5.0, 0.5)
    out = write_mesh(mesh, tmp_path / "mesh.msh", {"liverstudy_step": "mesh"})
    for key in ("msh", "xdmf"):
        back = read_mesh(getattr(out, key))
        assert np.array_equal(back.cells, mesh.cells)
        assert np.array_equal(back.points, mesh.points)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mesh.h5", "mesh.json", "mesh.msh", "mesh.xdmf"]


def test_meshing_is_deterministic():
    a, b = generate.ellipsoid((5.0, 4.0, 3.0), 0.8), generate.ellipsoid((5.0, 4.0, 3.0), 0.8)
    assert np.array_equal(a.cells, b.cells) and np.array_equal(a.points, b.points)


def test_a_detached_piece_is_dropped_and_the_largest_body_meshed(tmp_path, cli):
    """A sphere of radius 6 with a detached sphere of radius 1.5 beside it: the mesh is the big sphere
    (volume within 1 %), and the log names the dropped piece's volume."""
    from liverstudy.mesh.surface import icosphere
    p, t = icosphere(4)
    pts = np.vstack([6.0 * p, 1.5 * p + [12.0, 0.0, 0.0]])
    tris = np.vstack([t, t + len(p)])
    path = tmp_path / "two.stl"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tris)]))
    out = tmp_path / "m" / "mesh.msh"
    proc = cli("mesh", "--set", "domain.kind=surface", "--set", f"domain.surface={path}",
               "--set", "domain.mesh_size=1.0", "--out", out)
    assert proc.returncode == 0, proc.stderr
    big = abs(enclosed_volume(6.0 * p, t))
    from liverstudy.io.mesh_files import read_mesh
    assert read_mesh(out).volume() == pytest.approx(big, rel=0.01)
    small = abs(enclosed_volume(1.5 * p, t))
    assert "2 separate closed pieces" in proc.stderr and f"{small:.6g}" in proc.stderr


# ------------------------------------------------------------------------- user surfaces from segmentations

def _sphere(radius=6.0, level=4):
    p, t = icosphere(level)
    return radius * p, t


def _write_vtk_polydata(path, pts, tris):
    """The file a segmentation tool writes: VTK PolyData (legacy .vtk or XML .vtp), via VTK's own writers."""
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    poly = vtk.vtkPolyData()
    vp = vtk.vtkPoints()
    vp.SetData(numpy_to_vtk(np.ascontiguousarray(pts, float), deep=True))
    poly.SetPoints(vp)
    cells = vtk.vtkCellArray()
    cells.SetCells(len(tris), numpy_to_vtkIdTypeArray(np.hstack([np.full((len(tris), 1), 3), tris]).ravel().astype(
        np.int64), deep=True))
    poly.SetPolys(cells)
    writer = vtk.vtkXMLPolyDataWriter() if str(path).endswith(".vtp") else vtk.vtkPolyDataWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(poly)
    writer.Write()


def _surface_domain(path, **extra):
    domain = {"kind": "surface", "surface": str(path), "mesh_size": 0.8, **extra}
    return lsconfig.resolve({"domain": domain})["domain"]


@pytest.mark.parametrize("ext", ["vtk", "vtp"])
def test_vtk_polydata_of_a_sphere_meshes_to_its_volume(tmp_path, ext):
    pts, tris = _sphere()
    path = tmp_path / f"sphere.{ext}"
    _write_vtk_polydata(path, pts, tris)
    assert "POLYDATA" in path.read_text()[:300] if ext == "vtk" else "PolyData" in path.read_text()[:300]
    got_pts, got_tris = read_surface(path)
    assert len(got_pts) == len(pts) and len(got_tris) == len(tris)
    assert build_mesh(_surface_domain(path)).volume() == pytest.approx(4 / 3 * np.pi * 6.0**3, rel=0.01)


def test_inverted_and_mixed_normals_are_oriented_outward(tmp_path):
    from liverstudy.mesh.surface_clean import prepare_surface
    pts, tris = _sphere(level=3)
    rng = np.random.default_rng(5)
    mixed = rng.random(len(tris)) < 0.37
    s = prepare_surface(pts, np.where(mixed[:, None], tris[:, ::-1], tris))
    assert s.reoriented == mixed.sum() and s.volume == pytest.approx(enclosed_volume(pts, tris), rel=1e-12)
    assert prepare_surface(pts, tris[:, ::-1]).reoriented == len(tris)
    path = tmp_path / "inward.stl"
    big, faces = _sphere()
    meshio.write(path, meshio.Mesh(big, [("triangle", faces[:, ::-1])]))
    assert build_mesh(_surface_domain(path)).volume() == pytest.approx(4 / 3 * np.pi * 6.0**3, rel=0.01)


def test_collapsed_triangles_are_dropped_and_a_second_body_refused_on_request():
    from liverstudy.mesh.surface_clean import prepare_surface
    pts, tris = _sphere(level=2)
    s = prepare_surface(pts, np.vstack([tris, [[3, 3, 7]], [[5, 9, 9]]]))
    assert s.degenerate_dropped == 2 and len(s.triangles) == len(tris)
    two = np.vstack([tris, tris + len(pts)])
    both = np.vstack([pts, 0.3 * pts + [20.0, 0, 0]])
    kept = prepare_surface(both, two)
    assert kept.dropped_volumes == [pytest.approx(0.3**3 * enclosed_volume(pts, tris), rel=1e-12)]
    with pytest.raises(SurfaceError, match="2 separate closed bodies .* but domain.keep_components = one"):
        prepare_surface(both, two, keep_components="one")


def _triangles_cross(A, B):
    """Brute force: some edge of one triangle meets the other at an interior point (3x3 solve per edge)."""
    for P, Q in ((A, B), (B, A)):
        for k in range(3):
            p0, p1 = P[k], P[(k + 1) % 3]
            M = np.column_stack([p1 - p0, Q[0] - Q[1], Q[0] - Q[2]])
            if abs(np.linalg.det(M)) < 1e-12:
                continue
            t, u, v = np.linalg.solve(M, Q[0] - p0)
            if 1e-9 < t < 1 - 1e-9 and u > 1e-9 and v > 1e-9 and u + v < 1 - 1e-9:
                return True
    return False


def test_self_intersections_found_as_by_brute_force_over_all_pairs():
    from liverstudy.mesh.surface_intersect import first_intersecting_pair
    pts, tris = _sphere(1.0, level=2)
    assert first_intersecting_pair(pts, tris) is None
    rng = np.random.default_rng(11)
    for trial in range(4):
        jittered = pts * rng.uniform(0.6, 1.4, (len(pts), 1))
        jittered[trial] *= -2.0                          # one vertex pushed through the far side
        want = None
        for i in range(len(tris)):
            for j in range(i + 1, len(tris)):
                if not set(tris[i]) & set(tris[j]) and _triangles_cross(jittered[tris[i]], jittered[tris[j]]):
                    want = (i, j)
                    break
            if want:
                break
        assert want is not None and first_intersecting_pair(jittered, tris) == want


def test_a_self_intersecting_surface_is_refused_and_nothing_written(tmp_path, cli):
    pts, tris = _sphere(6.0, level=3)
    pts[0] *= -1.4
    path = tmp_path / "knot.stl"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tris)]))
    out = tmp_path / "m" / "mesh.msh"
    proc = cli("mesh", "--set", "domain.kind=surface", "--set", f"domain.surface={path}",
               "--set", "domain.mesh_size=1.5", "--out", out)
    assert proc.returncode == 1
    assert f"{path}: the surface intersects itself (triangles " in proc.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_surface_units_scale_to_mm_and_an_implausible_volume_is_named(tmp_path, cli):
    pts, tris = _sphere(6.0, level=3)                      # 6 cm: 0.9 L; read as mm: 0.9 mL
    path = tmp_path / "organ.stl"
    meshio.write(path, meshio.Mesh(pts, [("triangle", tris)]))
    mm, _ = read_surface(path, "cm")
    assert np.abs(np.linalg.norm(mm, axis=1) - 60.0).max() < 1e-9
    assert np.allclose(read_surface(path, "m")[0], 100 * mm)
    with pytest.raises(SurfaceError, match="domain.surface_units must be one of mm, cm, m, got 'inch'"):
        read_surface(path, "inch")
    out = tmp_path / "cm" / "mesh.msh"
    proc = cli("mesh", "--set", "domain.kind=surface", "--set", f"domain.surface={path}",
               "--set", "domain.surface_units=cm", "--set", "domain.mesh_size=12", "--out", out)
    assert proc.returncode == 0, proc.stderr
    from liverstudy.io.mesh_files import read_mesh
    assert read_mesh(out).volume() == pytest.approx(4 / 3 * np.pi * 60.0**3, rel=0.03)
    assert "check the units" not in proc.stderr
    proc = cli("mesh", "--set", "domain.kind=surface", "--set", f"domain.surface={path}",
               "--set", "domain.mesh_size=1.2", "--out", tmp_path / "mm" / "mesh.msh")
    assert proc.returncode == 0, proc.stderr
    assert "encloses 0.000897 L" in proc.stderr and "domain.surface_units = mm, outside 0.5-4 L" in proc.stderr


def _creased_liver():
    """A segmented-looking liver: the built-in shape at 90 %, sheared and bent (the warp once made gmsh 4.8
    fail at its first feature angle with "Wrong topology of boundary mesh for parametrization")."""
    from liverstudy.mesh.liver import liver_surface
    from liverstudy.mesh.surface_clean import prepare_surface
    v, t = liver_surface(1.0, 2.0, 4.0)
    p = 0.9 * v
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    w = np.stack([x + 0.002 * z**2, 0.95 * y + 0.08 * x - 0.001 * x * z, 0.95 * z + 0.0012 * x**2 - 10], axis=1)
    return prepare_surface(w, t, name="creased")


def test_a_creased_segmented_liver_meshes_to_its_enclosed_volume():
    s = _creased_liver()
    mesh = generate.from_surface(s.points, s.triangles, 6.0, name="creased")
    assert mesh.volume() == pytest.approx(s.volume, rel=0.01)
    assert 1.4e6 < s.volume < 1.8e6


def test_a_feature_angle_that_gmsh_cannot_parametrise_is_retried_at_the_next(monkeypatch, caplog):
    """The first attempt fails as gmsh does on a creased surface; the body is meshed at the second angle, and
    when every angle fails the error lists each of them."""
    import logging
    p, t = _sphere()
    real, angles = generate._remesh_body, []

    def flaky(*args):
        angles.append(args[-1])
        if len(angles) == 1:
            raise generate.MeshingError("gmsh failed to mesh sphere: Wrong topology of boundary mesh")
        return real(*args)

    monkeypatch.setattr(generate, "_remesh_body", flaky)
    with caplog.at_level(logging.WARNING):
        mesh = generate.from_surface(p, t, 1.0, name="sphere")
    assert angles == list(generate.FEATURE_ANGLES_DEG[:2])
    assert "feature angle 40 deg failed" in caplog.text
    assert mesh.volume() == pytest.approx(enclosed_volume(p, t), rel=0.01)

    def broken(*args):
        raise generate.MeshingError(f"no luck at {args[-1]:g}")

    monkeypatch.setattr(generate, "_remesh_body", broken)
    with pytest.raises(generate.MeshingError, match="any feature angle") as err:
        generate.from_surface(p, t, 1.0, name="sphere")
    assert all(f"no luck at {a:g}" in str(err.value) for a in generate.FEATURE_ANGLES_DEG)
