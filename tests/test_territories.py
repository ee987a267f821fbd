"""Perfusion territories: the k subtrees of most flow below a tree's root, the tissue nearest their terminals,
numbered after the Couinaud segments they overlap most; territory plans cut them out."""
import itertools
import json

import numpy as np
import pytest
import xarray as xr

from liverstudy.trees.territories import TerritoryError, number_by_overlap, subtree_of_nodes, subtree_roots

#        0 (root)
#        |
#        1  (flow 8)
#      /   \
#    2 (5)   3 (3)
#   / \      / \
#  4   5    6   7          terminals 4: 2, 6: 1, 7: 2, 8: 1, 9: 2 mm^3/s
# (2) (3)  (1) (2)
#     / \
#    8   9
PARENT = np.array([-1, 0, 1, 1, 2, 2, 3, 3, 5, 5])
FLOW = np.array([np.nan, 8.0, 5.0, 3.0, 2.0, 3.0, 1.0, 2.0, 1.0, 2.0])


def _organ(cli, tmp_path, sets: list, terminals: int):
    """The mesh and a supply + drain forest of ``terminals`` each, by the CLI: (sets, mesh.msh, trees.nc)."""
    for name in ("supply", "drain"):
        sets = [*sets, "--set", f"trees.networks.{name}.terminals={terminals}"]
    mesh, trees = tmp_path / "mesh.msh", tmp_path / "trees.nc"
    cli("mesh", *sets, "--out", mesh, check=True)
    cli("trees", *sets, "--mesh", mesh, "--out", trees, check=True)
    return sets, mesh, trees


@pytest.mark.parametrize("k, roots", [
    (1, [1]),
    (2, [2, 3]),
    (3, [3, 4, 5]),           # 2 carries the most
    (4, [4, 5, 6, 7]),        # 3 and 5 both carry 3: the lower index splits first
    (5, [4, 6, 7, 8, 9]),
])
def test_subtrees_split_the_one_of_most_flow_first(k, roots):
    assert subtree_roots(PARENT, FLOW, 0, k).tolist() == roots


def test_more_territories_than_a_tree_can_give_is_an_error():
    with pytest.raises(TerritoryError, match="only 5 terminals"):
        subtree_roots(PARENT, FLOW, 0, 6)


def test_every_node_below_a_subtree_root_belongs_to_it():
    assert subtree_of_nodes(PARENT, np.array([4, 5, 6, 7])).tolist() == [-1, -1, -1, -1, 0, 1, 2, 3, 1, 1]


def test_numbers_follow_the_reference_labels_of_most_overlap_not_the_greedy_choice():
    """Overlap volumes (territory x segment): T0 overlaps segment 1 most (5), but giving T0 segment 1 leaves T1
    nothing; the best matching is T0 -> 2, T1 -> 1, T2 -> 3 (4 + 4 + 3 = 11 against 5 + 0 + 3 = 8)."""
    cells = [(0, 1, 5.0), (0, 2, 4.0), (1, 1, 4.0), (2, 3, 3.0), (2, 2, 1.0)]
    territory = np.array([c[0] for c in cells])
    reference = np.array([c[1] for c in cells])
    volume = np.array([c[2] for c in cells])
    assert number_by_overlap(territory, volume, 3, reference).tolist() == [2, 1, 3]
    # without a reference: by decreasing volume (T0 9, T1 4, T2 4: the tie by index)
    assert number_by_overlap(territory, volume, 3).tolist() == [1, 2, 3]


def test_a_territory_plan_removes_the_tissue_of_its_subtrees_on_the_built_in_liver(cli, tmp_path):
    """Built-in liver, mesh_size 14, 400 terminals per tree, the supply tree's 8 territories, II and III cut out.
    Checked against the forest file and brute-force distances: the territories partition the terminals, every
    split subtree carried more flow than any final one, each cell lies in the territory of its nearest terminal,
    the numbering is the permutation of most overlap with the Couinaud labels (all 8! tried), and the cut keeps
    exactly the other cells and no terminal of the removed subtrees."""
    from liverstudy.io.forest_files import read_forest
    from liverstudy.io.mesh_files import read_cell_labels, read_mesh
    sets = ["--set", "domain.kind=liver", "--set", "domain.mesh_size=14",
            "--set", "resection.territory_tree=supply"]
    sets, mesh, trees = _organ(cli, tmp_path, sets, terminals=400)
    cut = tmp_path / "r" / "trees.nc"
    plan = ["--set", "resection.plans={lateral: {territories: [2, 3]}}", "--set", "resection.plan=lateral"]
    cli("resect", *sets, *plan, "--set", "resection.remesh=false", "--mesh", mesh, "--trees", trees, "--out", cut,
        check=True)
    summary = json.loads((cut.parent / "mesh.json").read_text())
    assert summary["cut"] == {"plan": "lateral", "territories": [2, 3]} and summary["territory_tree"] == "supply"
    roots = np.array(summary["territory_subtree_roots"])           # territory 1 ... 8
    f = read_forest(trees)
    (tree,) = [i for i, t in enumerate(f.trees) if t.name == "supply"]
    terminals = np.intersect1d(f.terminals(), np.flatnonzero(f.tree == tree))
    def chain(n):
        """n and its ancestors up to the root."""
        out = []
        while n >= 0:
            out.append(n)
            n = f.parent[n]
        return out

    ancestors = {t: chain(t) for t in terminals}
    owner = np.array([[r in ancestors[t] for r in roots] for t in terminals])
    assert np.all(owner.sum(axis=1) == 1)                            # a partition of the terminals
    number = owner.argmax(axis=1) + 1
    split = list(set().union(*(chain(r)[1:-1] for r in roots)))         # between the root and the subtrees
    assert min(f.flow[list(split)]) >= max(f.flow[roots])
    healthy = read_mesh(mesh)
    x = healthy.centroids()
    nearest = np.argmin(((x[:, None, :] - f.position[terminals][None]) ** 2).sum(-1), axis=1)
    label = number[nearest]
    # numbering: the permutation of most overlap with the geometric Couinaud segments
    couinaud = read_cell_labels(mesh)["couinaud_segment"]
    V = healthy.cell_volumes()
    overlap = np.zeros((8, 8))
    np.add.at(overlap, (label - 1, couinaud - 1), V)
    perms = np.array(list(itertools.permutations(range(8))))
    score = overlap[np.arange(8)[None, :], perms].sum(axis=1)
    assert score.max() - overlap.trace() <= 1e-9 * score.max()      # the identity: numbers as they are
    # and they resemble the segments: 3x the overlap a random numbering gets on average (1/8 of the volume);
    # measured: above 0.5 on Debian 12, 0.498 on Debian 13 (another mesh), at these 400 terminals
    assert overlap.trace() > 3 * V.sum() / 8
    # kept: the cells outside II and III, and those holding a kept supply terminal (by nearest centroid)
    kept = ~np.isin(label, [2, 3])
    kept_ends = terminals[~np.isin(number, [2, 3])]
    kept[np.argmin(((f.position[kept_ends][:, None] - x[None]) ** 2).sum(-1), axis=1)] = True
    assert summary["source_cells"] == np.flatnonzero(kept).tolist()
    assert summary["remnant_fraction"] == pytest.approx(V[kept].sum() / V.sum(), rel=1e-12)
    assert np.array_equal(read_cell_labels(cut.parent / "mesh.msh")["territory"], label[kept])
    hom = tmp_path / "h" / "homogenized.nc"
    proc = cli("homogenize", *sets, "--set", "homogenization.av_radius=20", "--set", "homogenization.r_thresh=1.5",
               "--mesh", cut.parent / "mesh.msh", "--trees", cut, "--out", hom)
    assert proc.returncode == 0, proc.stderr
    with xr.open_dataset(hom) as h:
        assert np.array_equal(h["territory"].values, label[kept])
        assert np.array_equal(h["couinaud_segment"].values, couinaud[kept])
    # the supply tree loses the removed subtrees whole (no node of them is active) and keeps every other terminal
    after = read_forest(cut)
    (tree_after,) = [i for i, t in enumerate(after.trees) if t.name == "supply"]
    active = after.position[(after.tree == tree_after) & after.active]
    d = np.sqrt(((f.position[terminals][:, None] - active[None]) ** 2).sum(-1)).min(axis=1)
    gone = np.isin(number, [2, 3])
    assert gone.sum() > 20 and np.all(d[gone] > 1e-6) and np.all(d[~gone] == 0.0)
    # its vessels into the removed subtrees are tied off at their branch points: no stump, so its active
    # leaves are exactly the kept terminals (a stump at a branch point deep in II + III lies beyond the remnant)
    leaves = np.setdiff1d(np.flatnonzero((after.tree == tree_after) & after.active & (after.parent >= 0)),
                          after.parent)
    assert len(leaves) == (~gone).sum()
    assert np.array_equal(np.sort(after.position[leaves], axis=0), np.sort(f.position[terminals[~gone]], axis=0))
    inner = np.unique(np.concatenate([ancestors[t][:-1] for t in terminals[gone]]))
    inner = inner[~np.isin(inner, split) & (f.parent[inner] >= 0)]      # the removed subtrees' other nodes
    d_inner = np.sqrt(((f.position[inner][:, None] - active[None]) ** 2).sum(-1)).min(axis=1)
    assert np.all(d_inner > 1e-6)
    # remeshed (the default): the smoothed boundary of the kept cells holds about their volume, little of II + III
    # and every kept terminal, so homogenize accepts the forest
    smooth = tmp_path / "s" / "trees.nc"
    cli("resect", *sets, *plan, "--mesh", mesh, "--trees", trees, "--out", smooth, check=True)
    remeshed = json.loads((smooth.parent / "mesh.json").read_text())
    assert remeshed["remeshed"] and remeshed["smoothing_rounds"] > 0
    assert remeshed["remnant_fraction"] == pytest.approx(summary["remnant_fraction"], rel=0.05)
    after = read_mesh(smooth.parent / "mesh.msh")
    in_cut = np.isin(read_cell_labels(smooth.parent / "mesh.msh")["territory"], [2, 3])
    assert after.cell_volumes()[in_cut].sum() < 0.05 * after.volume()
    cli("homogenize", *sets, "--set", "homogenization.av_radius=20", "--set", "homogenization.r_thresh=1.5",
        "--mesh", smooth.parent / "mesh.msh", "--trees", smooth, "--out", tmp_path / "hs" / "homogenized.nc",
        check=True)


def _clipped_area(rect, normal, level):
    """Exact area of the rectangle (x0, x1, y0, y1) where x . normal > level (Sutherland-Hodgman)."""
    x0, x1, y0, y1 = rect
    poly = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    out = []
    for a, b in zip(poly, poly[1:] + poly[:1]):
        da, db = np.dot(a, normal) - level, np.dot(b, normal) - level
        if da > 0:
            out.append(a)
        if da * db < 0:
            t = da / (da - db)
            out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])))
    if len(out) < 3:
        return 0.0
    x, y = np.array(out).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_the_tumour_plane_removes_the_least_tissue_and_no_root():
    """A 100 x 20 mm strip of 0.25 mm cells, a tumour of radius 3 at (90, 13) with a 2 mm margin, a root at
    (96, 2): the plane's removed area against the exact minimum over all tangent half-planes that leave the root
    (polygon clipping, 20,000 angles)."""
    from liverstudy.resect.plans import Tumour, least_tissue_plane
    h = 0.25
    xs, ys = np.meshgrid(np.arange(h / 2, 100, h), np.arange(h / 2, 20, h), indexing="ij")
    centroids = np.stack([xs.ravel(), ys.ravel()], axis=1)
    volumes = np.full(len(centroids), h * h)
    tumour = Tumour(np.array([90.0, 13.0, 0.0]), 3.0, 2.0, "plane")
    root = np.array([[96.0, 2.0, 0.0]])
    point, normal, removed = least_tissue_plane(tumour, centroids, volumes, root)
    angles = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    best = np.inf
    for a in angles:
        n = np.array([np.cos(a), np.sin(a)])
        level = n @ tumour.center[:2] - 5.0
        if root[0, :2] @ n > level:
            continue
        best = min(best, _clipped_area((0, 100, 0, 20), n, level))
    assert removed == pytest.approx(best, rel=0.01)
    assert (root[0] - point) @ normal <= 0                              # the root stays
    assert abs(np.linalg.norm(normal) - 1) < 1e-12 and normal[2] == 0
    # the ball lies in the removed part, touching the plane
    assert (tumour.center - point) @ normal == pytest.approx(5.0, abs=1e-12)
    assert _clipped_area((0, 100, 0, 20), normal[:2], point[:2] @ normal[:2]) == pytest.approx(removed, rel=0.01)


def test_a_tumour_plan_removes_the_territories_or_the_plane_around_tumour_and_margin(cli, tmp_path):
    """Built-in liver, mesh_size 14: a tumour of radius 6 mm with a 9 mm margin in segment III. Anatomically the
    cut removes exactly the territories that a brute-force nearest-terminal search finds for points of the ball
    (the centre, a 7 mm grid, the cell centroids inside); by plane it removes every cell inside the ball, no
    tree root, and less tissue than any of the six axis-aligned tangent planes that keep the roots."""
    from liverstudy.io.forest_files import read_forest
    from liverstudy.io.mesh_files import read_cell_labels, read_mesh
    sets = ["--set", "domain.kind=liver", "--set", "domain.mesh_size=14",
            "--set", "resection.territory_tree=supply"]
    sets, mesh, trees = _organ(cli, tmp_path, sets, terminals=400)
    healthy = read_mesh(mesh)
    x, V = healthy.centroids(), healthy.cell_volumes()
    seg3 = read_cell_labels(mesh)["couinaud_segment"] == 3
    centre = np.round(x[seg3][np.argmin(np.linalg.norm(x[seg3] - x[seg3].mean(axis=0), axis=1))], 6)
    reach = 15.0
    tumour = f"{{center: [{centre[0]:.6f}, {centre[1]:.6f}, {centre[2]:.6f}], radius: 6, margin: 9"
    summaries = {}
    for method in ("anatomical", "plane"):
        out = tmp_path / method / "trees.nc"
        cli("resect", *sets, "--set", f"resection.plans={{t: {{tumour: {tumour}, method: {method}}}}}}}",
            "--set", "resection.plan=t", "--set", f"resection.remesh={str(method == 'plane').lower()}",
            "--mesh", mesh, "--trees", trees, "--out", out, check=True)
        summaries[method] = json.loads((out.parent / "mesh.json").read_text())
    f = read_forest(trees)
    inside = np.linalg.norm(x - centre, axis=1) <= reach
    assert inside.sum() >= 3
    # anatomical: the territories of the ball's points, by brute force from the forest and the mesh labels
    a = summaries["anatomical"]
    assert a["cut"]["tumour"] == {"center": centre.tolist(), "radius": 6.0, "margin": 9.0, "method": "anatomical"}
    label = read_cell_labels(tmp_path / "anatomical" / "mesh.msh")["territory"]
    kept = np.array(a["source_cells"])
    terminal_label = {}                   # territory of each supply terminal: that of the cell it lies nearest
    (tree,) = [i for i, t in enumerate(f.trees) if t.name == "supply"]
    ends = np.intersect1d(f.terminals(), np.flatnonzero(f.tree == tree))
    roots = np.array(a["territory_subtree_roots"])
    for t in ends:
        n = t
        while n not in roots:
            n = f.parent[n]
        terminal_label[t] = int(np.flatnonzero(roots == n)[0]) + 1
    g = np.arange(-reach, reach + 1e-9, 7.0)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    pts = np.vstack([centre, centre + grid[np.linalg.norm(grid, axis=1) <= reach]])
    nearest = np.argmin(((pts[:, None] - f.position[ends][None]) ** 2).sum(-1), axis=1)
    held = sorted({terminal_label[ends[i]] for i in nearest})
    assert a["cut"]["territories"] == held
    assert not np.isin(label, held).any() and len(kept) < len(x)
    assert not np.isin(kept, np.flatnonzero(inside)).any()             # the tumour's cells are gone
    # plane: the tumour's cells gone, the roots kept, less tissue than the axis-aligned tangent planes
    p = summaries["plane"]
    point, normal = np.array(p["cut"]["point"]), np.array(p["cut"]["normal"])
    assert (centre - point) @ normal == pytest.approx(reach, abs=1e-9)
    assert np.all((f.position[f.roots()] - point) @ normal <= 0)
    removed = V.sum() - V[p["source_cells"]].sum() if not p["remeshed"] else V[(x - point) @ normal > 0].sum()
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        level = axis @ centre - reach
        if np.all(f.position[f.roots()] @ axis <= level):
            assert removed <= V[x @ axis > level].sum() * (1 + 1e-9)
    assert V[(x - point) @ normal > 0].sum() == pytest.approx(removed, rel=1e-12)


def test_the_tumour_plane_in_an_ellipsoid_cuts_the_cap_beyond_the_tumour():
    """Ellipsoid (30, 20, 15) mm, tumour radius 2 mm + margin 3 mm at (22, 0, 0), root at (-25, 0, 0): the best
    plane is x = 17 (the cap at the tip of the long axis). Its removed volume is within 3 % of the cap's
    closed form pi b c / a^2 [a^2 (a - h) - (a^3 - h^3) / 3] and no larger than the best tangent plane of a
    brute-force search over the 98 normals of a 5 x 5 x 5 grid's surface."""
    from liverstudy.mesh import generate
    from liverstudy.resect.plans import Tumour, least_tissue_plane
    a, b, c, h = 30.0, 20.0, 15.0, 17.0
    m = generate.ellipsoid((a, b, c), 2.0)
    x, V = m.centroids(), m.cell_volumes()
    tumour = Tumour(np.array([22.0, 0.0, 0.0]), 2.0, 3.0, "plane")
    root = np.array([[-25.0, 0.0, 0.0]])
    point, normal, removed = least_tissue_plane(tumour, x, V, root)
    cap = np.pi * b * c / a**2 * (a**2 * (a - h) - (a**3 - h**3) / 3)
    assert removed == pytest.approx(cap, rel=0.03)
    assert np.degrees(np.arccos(normal[0])) < 4.0
    g = np.arange(-2, 3)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
    coarse = grid[np.abs(grid).max(axis=1) == 2]
    coarse /= np.linalg.norm(coarse, axis=1, keepdims=True)
    best = min(V[x @ n > n @ tumour.center - 5.0].sum() for n in coarse if root[0] @ n <= n @ tumour.center - 5.0)
    assert removed <= best * (1 + 1e-12)


def test_a_territory_plan_on_an_ellipsoid_numbers_by_volume_and_removes_exactly_its_cells(cli, tmp_path):
    """Ellipsoid, no Couinaud labels: 4 territories of the supply tree numbered 1 ... 4 by decreasing volume; the
    plan removing territory 1 keeps exactly the cells of the others."""
    from liverstudy.io.mesh_files import read_cell_labels, read_mesh
    sets = ["--set", "domain.kind=ellipsoid", "--set", "domain.semi_axes=[30, 20, 15]",
            "--set", "domain.mesh_size=4", "--set", "resection.territory_tree=supply",
            "--set", "resection.territory_count=4"]
    sets, mesh, trees = _organ(cli, tmp_path, sets, terminals=200)
    cut = tmp_path / "r" / "trees.nc"
    cli("resect", *sets, "--set", "resection.plans={big: {territories: [1]}}", "--set", "resection.plan=big",
        "--set", "resection.remesh=false", "--mesh", mesh, "--trees", trees, "--out", cut, check=True)
    summary = json.loads((cut.parent / "mesh.json").read_text())
    volumes = [summary["territory_volumes_mm3"][str(k)] for k in range(1, 5)]
    assert volumes == sorted(volumes, reverse=True) and min(volumes) > 0
    healthy = read_mesh(mesh)
    assert sum(volumes) == pytest.approx(healthy.volume(), rel=1e-12)
    label = read_cell_labels(cut.parent / "mesh.msh")["territory"]
    assert set(label.tolist()) == {2, 3, 4}
    assert summary["remnant_fraction"] == pytest.approx(1 - volumes[0] / sum(volumes), rel=1e-12)
