"""Resection and remodelling primitives on hand-built and generated forests."""
import math

import numpy as np
import pytest

from liverstudy.mesh import generate as meshgen
from liverstudy.resect.cut import ResectionError, cut_mesh, plane_indicator, resect_forest
from liverstudy.trees.forest import Forest, TreeInfo
from liverstudy.trees.hydraulics import forest_hydraulics
from liverstudy.trees.remodel import remodel_forest

ETA = 3.6e-6


def _hand_forest():
    """root 0 -> 1 -> {2 (terminal), 3}; 3 -> {4, 5} (terminals)."""
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [3, -1, 0], [2, -2, 0], [4, -1, 0]], float)
    parent = np.array([-1, 0, 1, 1, 3, 3])
    tree = np.zeros(6, dtype=np.int64)
    info = TreeInfo("supply", "supply", root_pressure=0.4, pressure_drop=0.2, flow=3.0, n_terminals=3,
                    attrs={"eta": ETA, "m_b": 0.6})
    flow, radius, pressure = forest_hydraulics(x, parent, tree, [info], ETA)
    return Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=pressure,
                  active=np.ones(6, bool), trees=(info,))


def test_known_cut_gives_known_counts_and_flows():
    f = _hand_forest()
    out, rows = resect_forest(f, plane_indicator([2.5, 0, 0], [1, 0, 0]), inflow_factor=2.0, eta=ETA)
    (row,) = rows
    assert row == {"tree": "supply", "kind": "supply", "N_vessel_before": 5, "N_vessel": 2,
                   "N_term_before": 3, "N_term": 1, "N_orphan": 1, "N_removed": 2, "N_sealed": 0,
                   "Q_perf": 6.0}
    # kept nodes 0, 1, 2, 4 in order; 4 lost its parent 3: an orphan
    assert out.parent.tolist() == [-1, 0, 1, -1]
    assert out.active.tolist() == [True, True, True, False]
    assert out.flow[1] == pytest.approx(6.0) and out.flow[2] == pytest.approx(6.0)
    # same radii, Poiseuille with the new flow
    assert np.array_equal(out.radius[:3], f.radius[:3], equal_nan=True)
    dp = 8 * ETA * 1.0 * 6.0 / (math.pi * f.radius[1] ** 4)
    assert out.pressure[1] == pytest.approx(0.4 - dp, rel=1e-12)
    assert np.isnan(out.pressure[3])


def test_sealed_end():
    f = _hand_forest()
    # removes 2 and 3 (and 5): node 1 keeps no child -> sealed; 4 orphan
    removed = lambda p: (np.asarray(p)[..., 0] > 1.5) & (np.asarray(p)[..., 1] > -1.5)
    with pytest.raises(ResectionError, match="without an active terminal"):
        resect_forest(f, removed, 1.0, ETA)
    with pytest.raises(ResectionError, match="removes the root"):
        resect_forest(f, plane_indicator([-0.5, 0, 0], [-1, 0, 0], offset=-1.0), 1.0, ETA)


def test_cut_mesh_keeps_cells_on_one_side():
    mesh = meshgen.disk(10.0, 0.5)
    half, kept = cut_mesh(mesh, plane_indicator([0, 0, 0], [1, 0, 0]))
    assert half.volume() == pytest.approx(mesh.cell_volumes()[kept].sum(), rel=1e-12)
    assert abs(half.volume() - mesh.volume() / 2) < 2 * 0.5 * 10.0       # one cell layer at the cut
    assert np.all(mesh.centroids()[kept, 0] <= 0)
    # the boundary of the half disk: arc + cut line, each facet in exactly one cell
    assert len(half.facets) > 0 and np.all(half.cell_volumes() > 0)


def test_uniform_stretch_scales_radii_by_the_fourth_root():
    f = _hand_forest()
    s = 1.5
    g = remodel_forest(f, lambda x: (s - 1) * x, ETA)
    seg = f.parent >= 0
    assert np.allclose(g.position, s * f.position)
    assert np.allclose(g.radius[seg], f.radius[seg] * s ** 0.25, rtol=1e-12)
    assert np.allclose(g.flow[seg], f.flow[seg])
    term = [2, 4, 5]
    assert np.allclose(g.pressure[term], 0.2, atol=1e-14)
