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
    for name in ("supply", "drain"):
        sets += ["--set", f"trees.networks.{name}.terminals=400"]
    mesh, trees, cut = tmp_path / "mesh.msh", tmp_path / "trees.nc", tmp_path / "r" / "trees.nc"
    cli("mesh", *sets, "--out", mesh, check=True)
    cli("trees", *sets, "--mesh", mesh, "--out", trees, check=True)
    cli("resect", *sets, "--set", "resection.plans={lateral: {territories: [2, 3]}}", "--set",
        "resection.plan=lateral", "--mesh", mesh, "--trees", trees, "--out", cut, check=True)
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
    assert overlap.trace() > 0.5 * V.sum()                           # and they overlap the segments well
    kept = ~np.isin(label, [2, 3])
    assert summary["source_cells"] == np.flatnonzero(kept).tolist()
    assert summary["remnant_fraction"] == pytest.approx(V[kept].sum() / V.sum(), rel=1e-12)
    assert np.array_equal(read_cell_labels(cut.parent / "mesh.msh")["territory"], label[kept])
    hom = tmp_path / "h" / "homogenized.nc"
    cli("homogenize", *sets, "--set", "homogenization.av_radius=20", "--set", "homogenization.r_thresh=1.5",
        "--mesh", cut.parent / "mesh.msh", "--trees", cut, "--out", hom, check=True)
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
    inner = np.unique(np.concatenate([ancestors[t][:-1] for t in terminals[gone]]))
    inner = inner[~np.isin(inner, split) & (f.parent[inner] >= 0)]      # the removed subtrees' other nodes
    d_inner = np.sqrt(((f.position[inner][:, None] - active[None]) ** 2).sum(-1)).min(axis=1)
    assert np.all(d_inner > 1e-6)
