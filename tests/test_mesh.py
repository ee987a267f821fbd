"""Meshes of every domain kind: measure against closed forms, liver shape, user surfaces, files."""
import math

import meshio
import numpy as np
import pytest

from liverstudy.io.mesh_files import read_mesh, write_mesh
from liverstudy.mesh.surface_files import read_surface
from liverstudy.mesh import generate
from liverstudy import config as lsconfig
from liverstudy.mesh.build import build_mesh
from liverstudy.mesh.liver import HEPATIC_VEIN_OUTLET, HILUM, liver_sdf, liver_surface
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
    return generate.liver(1.0, 10.0)


def test_liver_volume_and_size(liver_mesh):
    s = liver_mesh.summary()
    assert 2.3e6 < s["measure"] < 2.5e6                      # about 2.4 L
    assert 150 <= max(s["extent"]) <= 200                    # 15-20 cm across
    pts, tris = liver_surface(1.0, level=5)
    assert liver_mesh.volume() == pytest.approx(enclosed_volume(pts, tris), rel=0.02)


def test_liver_right_lobe_larger_than_left(liver_mesh):
    vol, x = liver_mesh.cell_volumes(), liver_mesh.centroids()[:, 0]
    assert vol[x < 0].sum() > 1.5 * vol[x > 0].sum()


def test_liver_is_non_convex_with_a_concave_visceral_side():
    rng = np.random.default_rng(0)
    p = rng.uniform([-100, -85, -85], [95, 85, 90], size=(200_000, 3))
    inside = p[liver_sdf(p) < 0]
    a, b = inside[:5000], inside[5000:10000]
    mid = 0.5 * (a + b)
    outside = liver_sdf(mid) > 0
    assert outside.sum() > 0                                 # not convex
    # the dents sit on the inferior (visceral) side
    assert np.median(mid[outside, 2]) < np.median(inside[:, 2])
    assert liver_sdf(HILUM) < 0 and liver_sdf(HEPATIC_VEIN_OUTLET) < 0


def test_liver_scale():
    small = generate.liver(0.5, 6.0)
    assert small.volume() == pytest.approx(2.44e6 / 8, rel=0.04)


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
