"""A clean plane cut of a 3D organ: its boundary mesh clipped exactly by the plane, the cut face meshed at
the organ's mesh size (gmsh, planar), the remnant filled with tetrahedra (gmsh), and every remnant cell
mapped to the healthy cell that holds its centroid (the same material point).

The remnant's curved surface is the healthy boundary mesh itself, triangle for triangle (nodes near the
plane moved onto it along the surface first, so no slivers are left), so no surface is reparametrised:
gmsh's surface classification of a creased, segmented liver once ran for more than 10 minutes here.
"""
from __future__ import annotations

import numpy as np

from ..mesh.cell_grid import CellGrid, boundary_faces
from ..mesh.domain import Mesh
from ..mesh.generate import fill_surface, planar_region
from ..mesh.surface import directed_edges
from ..mesh.surface_clean import orient_outward, prepare_surface
from .cut import ResectionError


#: healthy surface nodes closer to the cut plane than this fraction of the mesh size move onto it (along a
#: surface edge that crosses it), so that clipping leaves no sliver triangles along the cut
SNAP_FRACTION = 0.3


def remeshed_remnant(mesh: Mesh, point, normal, offset: float, mesh_size: float) -> tuple[Mesh, np.ndarray]:
    """The remnant of a tetrahedral mesh cut by a plane, meshed anew at ``mesh_size`` [mm]; returns
    (remnant, source cell of every remnant cell in the healthy mesh).

    The remnant's surface is the healthy boundary mesh clipped by the plane (its triangles kept as they
    are: no reparametrisation of a user's creased surface) and a planar cap meshed at ``mesh_size``."""
    if mesh.dim != 3:
        raise ValueError("a remeshed cut needs a 3D mesh (a 2D domain keeps the cells left of the plane)")
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    origin = np.asarray(point, float) + offset * n
    faces, _ = orient_outward(boundary_faces(mesh.cells), mesh.points, "the organ's surface")
    used, faces = np.unique(faces, return_inverse=True)
    faces = faces.reshape(-1, 3)
    pts = snapped_to_plane(mesh.points[used], faces, origin, n, SNAP_FRACTION * mesh_size)
    pts, tris = clipped_surface(pts, faces, origin, n, 1e-9 * mesh_size)
    pts, tris = capped(pts, tris, origin, n, mesh_size)
    body = prepare_surface(pts, tris, keep_components="largest", name="the cut organ's surface",
                           check_intersections=False)
    remnant = fill_surface(body.points, body.triangles, name="the remnant after the cut")
    return remnant, healthy_cells_of(mesh, remnant)


def snapped_to_plane(points: np.ndarray, triangles: np.ndarray, origin: np.ndarray, n: np.ndarray,
                     tol: float) -> np.ndarray:
    """Points of a surface with the nodes within ``tol`` [mm] of the plane (origin, unit n) moved to where one
    of their edges crosses the plane (the crossing closest to the node: a point of the surface), nearest
    first. A node stays where it is if the move would put a triangle into the plane, turn a triangle over,
    leave the cut line anything but a simple curve through it (its neighbours must cross the plane exactly
    twice around it, and an edge to a neighbour on the plane must have the plane's two sides beside it), or
    follow a node already moved onto the same edge."""
    from scipy.sparse import csr_matrix

    d = (points - origin) @ n
    e = directed_edges(triangles)
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[d[e[:, 0]] * d[e[:, 1]] < 0]
    partner = np.full(len(points), -1, np.int64)            # the other end of the chosen crossing edge
    for v, w in np.concatenate([e, e[:, ::-1]]).tolist():
        if abs(d[v]) < tol and (partner[v] < 0 or abs(d[w]) > abs(d[partner[v]])):
            partner[v] = w
    incident = csr_matrix((np.ones(triangles.size), (triangles.ravel(), np.repeat(np.arange(len(triangles)), 3))),
                          shape=(len(points), len(triangles)))
    out, on_plane = points.copy(), d == 0
    moved_along = np.full(len(points), -1, np.int64)
    for v in np.flatnonzero(partner >= 0)[np.argsort(np.abs(d[partner >= 0]))].tolist():
        w = partner[v]
        if moved_along[w] == v:
            continue
        tris = triangles[incident.indices[incident.indptr[v]:incident.indptr[v + 1]]]
        if np.any(on_plane[tris].sum(axis=1) - on_plane[v] >= 2):
            continue
        x = out[tris]
        before = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        x[tris == v] = points[v] + d[v] / (d[v] - d[w]) * (points[w] - points[v])
        after = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
        if np.any(np.sum(before * after, axis=1) <= 0) or _crossings_around(v, tris, d, on_plane) != 2 \
                or _touches_along_an_edge(v, tris, d, on_plane):
            continue
        out[v], on_plane[v], moved_along[v] = x[tris == v][0], True, w
    return out


def _crossings_around(v: int, tris: np.ndarray, d: np.ndarray, on_plane: np.ndarray) -> int:
    """How often the ring of neighbours of node v (its oriented triangles ``tris``) changes sides of the
    plane, neighbours on the plane left out."""
    rotated = np.array([np.roll(t, -int(np.flatnonzero(t == v)[0])) for t in tris])
    following = dict(zip(rotated[:, 1].tolist(), rotated[:, 2].tolist()))
    ring, a = [], int(rotated[0, 1])
    for _ in range(len(rotated)):
        ring.append(a)
        a = following[a]
    side = np.sign(d[ring])[~on_plane[ring]]
    return int(np.sum(side != np.roll(side, 1))) if len(side) else 0


def _touches_along_an_edge(v: int, tris: np.ndarray, d: np.ndarray, on_plane: np.ndarray) -> bool:
    """Whether an edge from node v to a neighbour on the plane has both its triangles on one side (the surface
    would touch the plane along it instead of crossing it)."""
    third = {}
    for t in tris.tolist():
        for w in t:
            if w != v and on_plane[w]:
                third.setdefault(w, []).append(next(x for x in t if x not in (v, w)))
    return any(len(xs) != 2 or np.sign(d[xs[0]]) == np.sign(d[xs[1]]) for xs in third.values())


def clipped_surface(points: np.ndarray, triangles: np.ndarray, origin, n, eps: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The part {(x - origin) . n <= 0} of a closed, consistently oriented surface [mm], n a unit vector:
    (points, triangles) of an open surface whose boundary loops lie exactly on the plane. Nodes within ``eps``
    [mm] of the plane count as on it; a triangle the plane crosses keeps the one or two triangles of its kept
    part, with the crossings of its edges (shared by the neighbours) as new nodes."""
    d = (points - origin) @ n
    side = np.where(np.abs(d) <= eps, 0, np.sign(d)).astype(np.int64)
    s = side[triangles]
    mixed = (s < 0).any(axis=1) & (s > 0).any(axis=1)
    kept = [triangles[~(s > 0).any(axis=1) & (s < 0).any(axis=1)]]
    tri = triangles[mixed]
    s = s[mixed]
    # rotate so that the pattern is (-, +|0, +|0) (one node inside) or (-, -, +) (two inside)
    one = (s < 0).sum(axis=1) == 1
    shift = np.where(one, np.argmax(s < 0, axis=1), (np.argmax(s >= 0, axis=1) + 1) % 3)
    rows = np.arange(len(tri))[:, None]
    tri = tri[rows, (shift[:, None] + np.arange(3)) % 3]
    s = s[rows, (shift[:, None] + np.arange(3)) % 3]
    crossings: dict[tuple[int, int], int] = {}
    new_points = []

    def crossing(i: int, j: int) -> int:
        key = (min(i, j), max(i, j))
        if key not in crossings:
            x = points[i] + d[i] / (d[i] - d[j]) * (points[j] - points[i])
            new_points.append(x - ((x - origin) @ n) * n)
            crossings[key] = len(points) + len(new_points) - 1
        return crossings[key]

    out = []
    for (a, b, c), (_, sb, sc), single in zip(tri.tolist(), s.tolist(), one.tolist()):
        if not single:                                       # (-, -, +)
            bc, ac = crossing(b, c), crossing(a, c)
            out += [(a, b, bc), (a, bc, ac)]
        else:                                                # (-, +|0, +|0), not both 0
            ab = b if sb == 0 else crossing(a, b)
            ac = c if sc == 0 else crossing(a, c)
            out.append((a, ab, ac))
    kept.append(np.array(out, np.int64).reshape(-1, 3))
    tris = np.concatenate(kept)
    if len(tris) == 0:
        raise ResectionError("the cut removes the whole organ")
    pts = np.concatenate([points, np.array(new_points).reshape(-1, 3)])
    on = np.flatnonzero(side == 0)
    pts[on] -= d[on, None] * n
    used, inverse = np.unique(tris, return_inverse=True)
    return pts[used], inverse.reshape(-1, 3)


def capped(points: np.ndarray, triangles: np.ndarray, origin, n, mesh_size: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """The open surface closed by a cap on the plane (origin, unit n) meshed at ``mesh_size`` [mm], facing +n;
    the cap's nodes on its boundary are the surface's own boundary nodes."""
    loops = boundary_loops(triangles)
    if not loops:
        return points, triangles
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)                                    # (e1, e2, n) right-handed
    uv = (points - origin) @ np.stack([e1, e2], axis=1)
    cap_uv, cap = planar_region([uv[loop] for loop in loops], mesh_size, name="the cut face")
    fixed = np.concatenate(loops)
    new = origin + cap_uv[len(fixed):] @ np.stack([e1, e2])
    index = np.concatenate([fixed, len(points) + np.arange(len(new))])
    cap = index[cap]
    x = np.concatenate([points, new])
    normals = np.cross(x[cap[:, 1]] - x[cap[:, 0]], x[cap[:, 2]] - x[cap[:, 0]])
    cap = np.where((normals @ n < 0)[:, None], cap[:, ::-1], cap)
    return x, np.concatenate([triangles, cap])


def boundary_edges(triangles: np.ndarray) -> np.ndarray:
    """The directed edges (k, 2) of a triangulated surface that belong to one triangle only."""
    directed = directed_edges(triangles)
    _, inverse, count = np.unique(np.sort(directed, axis=1), axis=0, return_inverse=True, return_counts=True)
    return directed[count[inverse.ravel()] == 1]


def boundary_loops(triangles: np.ndarray) -> list[np.ndarray]:
    """The closed boundary loops of an oriented manifold surface, each traversed opposite to its triangles'
    edges (so counter-clockwise around the hole seen from outside the body)."""
    edges = boundary_edges(triangles)[:, ::-1]               # reversed: the cap's edges
    nxt = dict(zip(edges[:, 0].tolist(), edges[:, 1].tolist()))
    if len(nxt) != len(edges):
        _, count = np.unique(edges[:, 0], return_counts=True)
        raise ResectionError(f"the cut line passes {int((count > 1).sum())} times through a surface node where "
                             "two pieces of the cut face touch; shift the plane by a fraction of a mm "
                             "(resection.offset)")
    loops = []
    while nxt:
        start, loop = next(iter(nxt)), []
        v = start
        while True:
            loop.append(v)
            v = nxt.pop(v)
            if v == start:
                break
        loops.append(np.array(loop, np.int64))
    return loops


def healthy_cells_of(healthy: Mesh, remnant: Mesh) -> np.ndarray:
    """For every remnant cell, the healthy cell that contains its centroid; a centroid just outside the
    healthy mesh (next to the cut line, where nodes moved onto the plane) takes the nearest healthy centroid."""
    from scipy.spatial import cKDTree

    c = remnant.centroids()
    cells = CellGrid.from_mesh(healthy).locate(c)
    miss = cells < 0
    if miss.any():
        cells[miss] = cKDTree(healthy.centroids()).query(c[miss])[1]
    return cells.astype(np.int64)
