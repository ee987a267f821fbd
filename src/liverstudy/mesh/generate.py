"""gmsh meshes of the perfusion domains: disk (2D), ellipsoid, liver-like organ, user surface."""
from __future__ import annotations

import contextlib
import math
import signal
import threading
import time

import numpy as np

from ..logs import get_logger
from .domain import Mesh
from .liver import liver_surface
from .surface import SurfaceError, check_closed_manifold, split_components


@contextlib.contextmanager
def _keep_sigint():
    """Leave the caller's Ctrl-C handler as it was: gmsh's Python module sets SIGINT to SIG_DFL when imported
    and, at finalize, puts back whatever it found at import time."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = signal.getsignal(signal.SIGINT)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)


with _keep_sigint():
    import gmsh

log = get_logger(__name__)


class MeshingError(RuntimeError):
    """gmsh could not mesh the domain."""


@contextlib.contextmanager
def _gmsh(name: str, mesh_size: float):
    with _keep_sigint():
        gmsh.initialize([], False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)  # deterministic
        gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.1 * mesh_size)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.model.add(name)
        yield
    except Exception as exc:
        if isinstance(exc, (SurfaceError, MeshingError)):
            raise
        raise MeshingError(f"gmsh failed to mesh {name}: {exc}") from exc
    finally:
        with _keep_sigint():
            gmsh.finalize()


def _extract(dim: int) -> Mesh:
    """The current gmsh model's linear simplices of dimension ``dim`` and their boundary."""
    etype = {2: 2, 3: 4}[dim]        # gmsh: 3-node triangle, 4-node tetrahedron
    ftype = {2: 1, 3: 2}[dim]
    node_tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    cells = []
    for _, tag in gmsh.model.getEntities(dim):
        cells.append(gmsh.model.mesh.getElementsByType(etype, tag)[1])
    cells = np.concatenate(cells).astype(np.int64).reshape(-1, dim + 1)
    facets = []
    for _, tag in gmsh.model.getBoundary(gmsh.model.getEntities(dim), oriented=False):
        facets.append(gmsh.model.mesh.getElementsByType(ftype, abs(tag))[1])
    facets = np.concatenate(facets).astype(np.int64).reshape(-1, dim)
    used, inverse = np.unique(cells, return_inverse=True)
    index = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
    index[node_tags.astype(np.int64)] = np.arange(len(node_tags))
    points = coords[index[used], :dim].copy()
    renumber = np.full(int(node_tags.max()) + 1, -1, dtype=np.int64)
    renumber[used] = np.arange(len(used))
    if len(cells) == 0:
        raise MeshingError("gmsh produced no cells")
    mesh = Mesh(points=points, cells=inverse.reshape(cells.shape).astype(np.int64),
                facets=renumber[facets])
    _orient(mesh)
    return mesh


def _orient(mesh: Mesh) -> None:
    """Make every cell positively oriented (in place)."""
    x = mesh.points[mesh.cells]
    neg = np.linalg.det(x[:, 1:] - x[:, :1]) < 0
    mesh.cells[neg, :2] = mesh.cells[neg, 1::-1]


def _mesh(dim: int, optimize: bool) -> Mesh:
    if dim == 2:
        gmsh.option.setNumber("Mesh.Algorithm", 6)       # Frontal-Delaunay
    else:
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)     # Delaunay
        gmsh.option.setNumber("Mesh.Optimize", 1 if optimize else 0)
    t0 = time.perf_counter()
    log.info("gmsh %s: generating the %dD mesh (mesh_size %g mm)", gmsh.__version__, dim,
             gmsh.option.getNumber("Mesh.MeshSizeMax"))
    gmsh.model.mesh.generate(dim)
    mesh = _extract(dim)
    log.info("gmsh: %d cells in %.1f s", len(mesh.cells), time.perf_counter() - t0)
    return mesh


def disk(radius: float, mesh_size: float) -> Mesh:
    """Disk of ``radius`` [mm] centred at the origin in the plane z = 0."""
    with _gmsh("disk", mesh_size):
        gmsh.model.occ.addDisk(0, 0, 0, radius, radius)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(2, [1], 1)
        return _mesh(2, optimize=True)


def occ_solid(name: str, build, mesh_size: float, optimize: bool = True) -> Mesh:
    """Tetrahedra of the solid that ``build(gmsh.model.occ)`` creates and returns the volume tag of."""
    with _gmsh(name, mesh_size):
        tag = build(gmsh.model.occ)
        gmsh.model.occ.synchronize()
        gmsh.model.addPhysicalGroup(3, [tag], 1)
        return _mesh(3, optimize)


def ellipsoid(semi_axes, mesh_size: float, optimize: bool = True) -> Mesh:
    """Ellipsoid with semi-axes (a, b, c) [mm] along x, y, z, centred at the origin."""
    a, b, c = map(float, semi_axes)

    def build(occ):
        tag = occ.addSphere(0, 0, 0, 1.0)
        occ.dilate([(3, tag)], 0, 0, 0, a, b, c)
        return tag
    return occ_solid("ellipsoid", build, mesh_size, optimize)


#: feature angles [deg] tried in turn to split a surface into patches gmsh can parametrise and remesh: a
#: segmented liver with creases can leave a patch that is not a disk at one angle ("Wrong topology of
#: boundary mesh for parametrization") and mesh at another
FEATURE_ANGLES_DEG = (40.0, 60.0, 80.0, 20.0)


def from_surface(points: np.ndarray, triangles: np.ndarray, mesh_size: float,
                 optimize: bool = True, name: str = "surface") -> Mesh:
    """Tetrahedra inside one closed triangulated body, its boundary remeshed to ``mesh_size``.

    Raises SurfaceError for an open, non-manifold or multi-piece surface; a user's file goes through
    :func:`liverstudy.mesh.surface_clean.prepare_surface` first. MeshingError when gmsh fails at every
    angle of FEATURE_ANGLES_DEG.
    """
    points = np.asarray(points, dtype=float)
    triangles = np.asarray(triangles, dtype=np.int64)
    check_closed_manifold(points, triangles, name)
    if len(split_components(points, triangles)) > 1:
        raise SurfaceError(f"{name}: several separate closed pieces")
    failures = []
    for angle in FEATURE_ANGLES_DEG:
        try:
            return _remesh_body(points, triangles, mesh_size, optimize, name, angle)
        except MeshingError as exc:
            failures.append(f"{angle:g} deg: {exc}")
            log.warning("%s: surface patches at feature angle %g deg failed (%s); trying the next angle",
                        name, angle, exc)
    raise MeshingError(f"gmsh could not mesh {name} at any feature angle: " + "; ".join(failures))


def _remesh_body(points, triangles, mesh_size, optimize, name, angle_deg) -> Mesh:
    """One gmsh attempt: patches split at ``angle_deg``, reparametrised, remeshed, filled with tetrahedra."""
    with _gmsh(name, mesh_size):
        surf = gmsh.model.addDiscreteEntity(2)
        tags = np.arange(1, len(points) + 1)
        gmsh.model.mesh.addNodes(2, surf, tags.tolist(), points.ravel().tolist())
        gmsh.model.mesh.addElementsByType(surf, 2, [], (triangles.ravel() + 1).tolist())
        gmsh.model.mesh.classifySurfaces(math.radians(angle_deg), True, True, math.pi)
        gmsh.model.mesh.createGeometry()
        surfaces = [t for _, t in gmsh.model.getEntities(2)]
        loop = gmsh.model.geo.addSurfaceLoop(surfaces)
        vol = gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.model.addPhysicalGroup(3, [vol], 1)
        return _mesh(3, optimize)


def fill_surface(points: np.ndarray, triangles: np.ndarray, optimize: bool = True, name: str = "surface") -> Mesh:
    """Tetrahedra inside one closed triangulated body whose triangles are kept as the boundary mesh (no
    reparametrisation, so the triangles must already have the wanted size and shape)."""
    points = np.asarray(points, dtype=float)
    triangles = np.asarray(triangles, dtype=np.int64)
    check_closed_manifold(points, triangles, name)
    edges = np.linalg.norm(points[triangles] - points[np.roll(triangles, 1, axis=1)], axis=2)
    with _gmsh(name, float(edges.max())):
        surf = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, surf, np.arange(1, len(points) + 1).tolist(), points.ravel().tolist())
        gmsh.model.mesh.addElementsByType(surf, 2, [], (triangles.ravel() + 1).tolist())
        vol = gmsh.model.geo.addVolume([gmsh.model.geo.addSurfaceLoop([surf])])
        gmsh.model.geo.synchronize()
        gmsh.model.addPhysicalGroup(3, [vol], 1)
        return _mesh(3, optimize)


def planar_region(loops: list[np.ndarray], mesh_size: float, name: str = "planar region"
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (points (n, 2), triangles (m, 3)) of the plane region bounded by closed polygons ``loops``
    ((k, 2) each, counter-clockwise around the region, clockwise around its holes) at ``mesh_size`` [mm];
    the polygons' vertices are the first points, in order, and no node is added on their edges."""
    area = [0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])) for p in loops]
    outer = [i for i, a in enumerate(area) if a > 0]
    if not outer:
        raise MeshingError(f"{name}: no counter-clockwise boundary loop")
    owner = {}
    for i in (i for i, a in enumerate(area) if a <= 0):
        inside = [o for o in outer if _inside_polygon(loops[i][0], loops[o])]
        if not inside:
            raise MeshingError(f"{name}: a hole outside every boundary loop")
        owner.setdefault(min(inside, key=lambda o: area[o]), []).append(i)
    first = np.cumsum([0] + [len(p) for p in loops])
    with _gmsh(name, mesh_size):
        geo = gmsh.model.geo
        curve_loops = []
        for k, p in enumerate(loops):
            tags = [geo.addPoint(u, v, 0.0, mesh_size, tag=int(first[k] + j + 1)) for j, (u, v) in enumerate(p)]
            lines = [geo.addLine(a, b) for a, b in zip(tags, tags[1:] + tags[:1])]
            for line in lines:
                geo.mesh.setTransfiniteCurve(line, 2)
            curve_loops.append(geo.addCurveLoop(lines))
        for o in outer:
            geo.addPlaneSurface([curve_loops[o]] + [curve_loops[i] for i in owner.get(o, [])])
        geo.synchronize()
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        fixed = {int(gmsh.model.mesh.getNodes(0, t)[0][0]): t - 1 for _, t in gmsh.model.getEntities(0)}
        curves = gmsh.model.getEntities(1)
        if any(len(gmsh.model.mesh.getNodes(1, t, includeBoundary=False)[0]) for _, t in curves):
            raise MeshingError(f"{name}: gmsh added nodes on the boundary loops")
        node_tags, coords, _ = gmsh.model.mesh.getNodes(2, -1, includeBoundary=False)
        tris = np.concatenate([gmsh.model.mesh.getElementsByType(2, t)[1] for _, t in gmsh.model.getEntities(2)])
    n_fixed = int(first[-1])
    index = dict(fixed)
    index.update({int(t): n_fixed + i for i, t in enumerate(node_tags)})
    pts = np.concatenate([np.concatenate(loops), coords.reshape(-1, 3)[:, :2]])
    return pts, np.array([index[int(t)] for t in tris], np.int64).reshape(-1, 3)


def _inside_polygon(q: np.ndarray, poly: np.ndarray) -> bool:
    """Whether the point q (2,) is inside the closed polygon (k, 2) (even-odd rule)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[:, 1] > q[1]) != (b[:, 1] > q[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (q[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.sum(crosses & (x > q[0])) % 2)


def liver(scale: float, mesh_size: float, optimize: bool = True) -> Mesh:
    """The anatomical organ of :mod:`liverstudy.mesh.liver`, its level set sampled finer than mesh_size."""
    from .surface_clean import prepare_surface

    spacing = float(np.clip(mesh_size / 3.0, 1.0, 2.0)) * scale
    pts, tris = liver_surface(scale, spacing=spacing, edge=0.75 * mesh_size)
    s = prepare_surface(pts, tris, "largest", name="liver")
    return from_surface(s.points, s.triangles, mesh_size, optimize, name="liver")
