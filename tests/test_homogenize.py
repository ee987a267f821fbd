"""Averaging-volume sums with exact segment clipping (homogenization, paper eq. for K_IJ)."""
import numpy as np
import pytest

from liverstudy.homogenize.averaging import clip_interval, point_sums, segment_sums


def tensor_sums(centres, p0, p1, w, R, dim):
    return segment_sums(centres, p0, p1, w, np.zeros((len(p0), 0)), R, dim)[0]


def test_vessel_inside_crossing_and_outside_the_ball():
    p0, p1 = np.array([[-0.5, -0.2, 0.1]]), np.array([[0.4, 0.3, -0.2]])
    d = (p1 - p0)[0]
    ell = np.linalg.norm(d)
    centres = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.9, 0.0, 0.0]])
    S = tensor_sums(centres, p0, p1, np.array([2.0]), 1.0, 3)
    assert np.allclose(S[0], 2.0 * np.outer(d, d) / ell, rtol=1e-14)      # wholly inside
    assert np.all(S[1] == 0.0)                                             # outside
    t0, t1 = clip_interval(p0, p1, centres[2], 1.0)                       # crossing: clipped part
    assert 0 < t1[0] - t0[0] < 1
    assert np.allclose(S[2], 2.0 * (t1[0] - t0[0]) * np.outer(d, d) / ell, rtol=1e-13)
    # the clipped interval really is the part inside: its ends lie on the sphere
    for t in (t0[0], t1[0]):
        if 0 < t < 1:
            assert np.linalg.norm(p0[0] + t * d - centres[2]) == pytest.approx(1.0, rel=1e-12)


def test_in_plane_average_for_2d():
    """2D: the AV is a disk times unit thickness; clipping and dx use the plane, l is the 3D length."""
    p0, p1 = np.array([[0.0, 0.0, 0.0]]), np.array([[0.6, 0.0, 0.8]])
    S = tensor_sums(np.array([[0.0, 0.0]]), p0, p1, np.array([1.0]), 1.0, 2)
    assert np.allclose(S[0], [[0.36 / 1.0, 0.0], [0.0, 0.0]])


@pytest.mark.parametrize("R, spread_", [(1.7, 1.5), (6.3, 5.0)])       # long segments: cut into pieces
def test_matches_brute_force_clipping(R, spread_):
    rng = np.random.default_rng(2)
    p0 = rng.uniform(-5, 5, (300, 3))
    p1 = p0 + rng.normal(scale=spread_, size=(300, 3))
    w = rng.uniform(0.1, 2.0, 300)
    centres = rng.uniform(-5, 5, (40, 3))
    S = tensor_sums(centres, p0, p1, w, R, 3)
    d = p1 - p0
    ell = np.linalg.norm(d, axis=1)
    for c, s in zip(centres, S):
        t0, t1 = clip_interval(p0, p1, c, R)
        frac = np.maximum(t1 - t0, 0.0)
        ref = np.einsum("a,ai,aj->ij", w * frac / ell, d, d)
        assert np.allclose(s, ref, rtol=1e-12, atol=1e-14)


def test_matches_brute_force_clipping_in_2d_with_sparse_pieces():
    """2D, 400 short segments over a 40 x 30 box: bins of R / 4 would hold 0.05 pieces each, so the grid is
    coarser (about 4 per bin), and each AV's sums must still be the in-plane clipped sums (l in 3D)."""
    rng = np.random.default_rng(7)
    p0 = np.column_stack([rng.uniform(-20, 20, 400), rng.uniform(-15, 15, 400), rng.uniform(-1, 1, 400)])
    p1 = p0 + rng.normal(scale=0.4, size=(400, 3))
    w, vol = rng.uniform(0.1, 2.0, 400), rng.uniform(0.5, 1.5, 400)
    centres = np.column_stack([rng.uniform(-20, 20, 60), rng.uniform(-15, 15, 60)])
    T, S = segment_sums(centres, p0, p1, w, vol, 2.3, 2)
    d = (p1 - p0)[:, :2]
    ell = np.linalg.norm(p1 - p0, axis=1)
    for c, t, s in zip(centres, T, S):
        t0, t1 = clip_interval(p0[:, :2], p1[:, :2], c, 2.3)
        frac = np.maximum(t1 - t0, 0.0)
        assert np.allclose(t, np.einsum("a,ai,aj->ij", w * frac / ell, d, d), rtol=1e-12, atol=1e-14)
        assert s[0] == pytest.approx(np.sum(vol * frac), rel=1e-12, abs=1e-14)
    assert np.count_nonzero(S[:, 0]) > 40


def test_isotropic_network_gives_isotropic_spd_tensor():
    rng = np.random.default_rng(5)
    n = 200_000
    p0 = rng.uniform(-10, 10, (n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p1 = p0 + 0.3 * u
    S = tensor_sums(np.zeros((1, 3)), p0, p1, np.ones(n), 4.0, 3)[0]
    iso = np.trace(S) / 3 * np.eye(3)
    assert np.allclose(S, S.T)
    assert np.linalg.norm(S - iso) / np.linalg.norm(iso) < 0.03
    assert np.all(np.linalg.eigvalsh(S) > 0)


def test_bad_radius():
    with pytest.raises(ValueError, match="av_radius"):
        tensor_sums(np.zeros((1, 3)), np.zeros((1, 3)), np.ones((1, 3)), np.ones(1), 0.0, 3)


def test_scalar_sums_weight_the_clipped_fraction():
    p0, p1 = np.array([[-2.0, 0, 0], [0, -2.0, 0]]), np.array([[2.0, 0, 0], [0, 2.0, 0]])
    w = np.array([[3.0, 1.0], [5.0, 1.0]])
    T, S = segment_sums(np.zeros((1, 3)), p0, p1, np.ones(2), w, 1.0, 3)
    assert np.allclose(S[0], [0.5 * 3 + 0.5 * 5, 1.0])          # half of each segment is inside
    assert np.allclose(T[0], np.diag([2.0, 2.0, 0.0]))           # 0.5 * 16 / 4 per axis


def test_point_sums():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3, 3, (5000, 3))
    w = rng.uniform(size=(5000, 2))
    centres = rng.uniform(-3, 3, (30, 3))
    S = point_sums(centres, pts, w, 0.8, 3)
    for c, s in zip(centres, S):
        inside = np.linalg.norm(pts - c, axis=1) <= 0.8
        assert np.allclose(s, w[inside].sum(axis=0), rtol=1e-13)
    S2 = point_sums(centres[:, :2], pts, w, 0.8, 2)
    inside = np.linalg.norm(pts[:, :2] - centres[0, :2], axis=1) <= 0.8
    assert np.allclose(S2[0], w[inside].sum(axis=0))



def test_sums_with_one_dimensional_weights_degenerate_segments_and_few_points():
    """A zero-length segment adds nothing (no 0/0); 1-D scalar weights are one column; one point, no point."""
    p0 = np.array([[-2.0, 0.3, 0], [0.2, 0.1, 0.0]])
    p1 = np.array([[2.0, 0.3, 0], [0.2, 0.1, 0.0]])
    T, S = segment_sums(np.zeros((1, 3)), p0, p1, np.array([1.5, 7.0]), np.array([4.0, 9.0]), 1.0, 3)
    half = np.sqrt(1 - 0.3**2) / 2                                 # inside fraction of the first segment
    assert S.shape == (1, 1) and S[0, 0] == pytest.approx(4.0 * half, rel=1e-12)
    assert np.isfinite(T).all() and T[0, 0, 0] == pytest.approx(1.5 * half * 4.0, rel=1e-12)
    one = point_sums(np.array([[0.0, 0, 0], [5.0, 0, 0]]), np.array([[0.3, 0.2, 0.1]]), np.array([[2.5]]), 1.0, 3)
    assert one.tolist() == [[2.5], [0.0]]
    assert point_sums(np.zeros((2, 3)), np.zeros((0, 3)), np.zeros((0, 2)), 1.0, 3).tolist() == [[0.0, 0.0]] * 2


# ----------------------------------------------------------------------------- compartments, beta, sources

import math  # noqa: E402

from liverstudy.homogenize.compute import av_volume, homogenize  # noqa: E402
from liverstudy.homogenize.compartments import compartmentalize  # noqa: E402
from liverstudy.homogenize.sources import spread  # noqa: E402
from liverstudy.mesh import generate as meshgen  # noqa: E402
from liverstudy.trees.forest import Forest, TreeInfo  # noqa: E402
from liverstudy.trees.hydraulics import forest_hydraulics  # noqa: E402

ETA = 3.6e-6


def _two_level_forest():
    """A supplying tree root -> b (thick) -> 4 thin terminal segments, and a draining mirror image."""
    def tree(sign, offset):
        x = np.array([[0, sign * 4.0, 0], [0, sign * 1.0, 0], [-0.6, sign * 0.4, 0], [0.6, sign * 0.4, 0],
                      [-0.3, sign * 0.2, 0], [0.3, sign * 0.2, 0]])
        parent = np.array([-1, 0, 1, 1, 1, 1]) + np.array([0, offset, offset, offset, offset, offset])
        parent[0] = -1
        return x, parent
    xs, ps = tree(1, 0)
    xd, pd = tree(-1, 6)
    x = np.vstack([xs, xd])
    parent = np.concatenate([ps, pd])
    tree_id = np.repeat([0, 1], 6)
    infos = (TreeInfo("supply", "supply", 0.4, 0.2, 8.0, 4, {"eta": ETA}),
             TreeInfo("drain", "drain", 0.0, 0.2, 8.0, 4, {"eta": ETA}))
    flow, radius, pressure = forest_hydraulics(x, parent, tree_id, infos, ETA)
    return Forest(position=x, parent=parent, tree=tree_id, radius=radius, flow=flow, pressure=pressure,
                  active=np.ones(12, bool), trees=infos, attrs={"planar": 1})


def test_compartments_of_a_two_level_tree():
    f = _two_level_forest()
    thresh = 0.5 * (f.radius[1] + f.radius[2:6].max())        # root segment upper, the rest lower
    comps = compartmentalize(f, thresh)
    s = comps["supply"]
    assert s.upper.tolist() == [1] and sorted(s.lower.tolist()) == [2, 3, 4, 5]
    assert s.outlets.tolist() == [1] and s.outlet_flow[0] == pytest.approx(8.0)
    assert sorted(s.terminals.tolist()) == [2, 3, 4, 5]
    assert s.micro_pressure == pytest.approx(0.2) and comps["drain"].micro_pressure == pytest.approx(0.2)
    # everything resolved: the terminals themselves are the outlets
    allup = compartmentalize(f, 1e-6)["supply"]
    assert sorted(allup.outlets.tolist()) == [2, 3, 4, 5] and allup.outlet_flow.sum() == pytest.approx(8.0)


def test_beta_and_mean_pressure_match_a_hand_computation():
    f = _two_level_forest()
    thresh = 0.5 * (f.radius[1] + f.radius[2:6].max())
    mesh = meshgen.disk(5.0, 0.5)
    R = 1.5
    c = homogenize(mesh, f, R, thresh, None, ETA)
    cell = int(np.argmin(np.linalg.norm(mesh.centroids() - [0.0, 0.5], axis=1)))
    centre = mesh.centroids()[cell]
    # by hand: lower supplying segments 2..5, all wholly inside the AV around (0, 0.5)
    segs = [2, 3, 4, 5]
    assert all(np.linalg.norm(f.position[[s, f.parent[s]], :2] - centre, axis=1).max() < R for s in segs)
    ell = np.array([np.linalg.norm(f.position[s] - f.position[f.parent[s]]) for s in segs])
    r = f.radius[segs]
    vol = math.pi * r**2 * ell
    p_a = 0.5 * (f.pressure[segs] + f.pressure[f.parent[segs]])
    p_bar = np.sum(vol * p_a) / vol.sum()
    assert c.p_supply_bar[cell] == pytest.approx(p_bar, rel=1e-12)
    q_bar = f.flow[segs].sum() / av_volume(R, 2)
    assert c.beta_supply[cell] == pytest.approx(q_bar / abs(p_bar - 0.2), rel=1e-12)
    K = sum(r_**4 * np.outer(d, d) / l_ for r_, d, l_ in
            zip(r, [f.position[s, :2] - f.position[f.parent[s], :2] for s in segs], ell))
    assert np.allclose(c.K_supply[cell], math.pi / (8 * ETA * av_volume(R, 2)) * K, rtol=1e-12)
    assert np.allclose(c.K_supply, np.transpose(c.K_supply, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(c.K_supply) >= -1e-12 * np.abs(c.K_supply).max())


@pytest.mark.parametrize("sigma", [0.01, 0.2, 0.7, 2.0])
def test_sources_conserve_the_inflow_exactly(sigma):
    mesh = meshgen.disk(10.0, 0.5)
    rng = np.random.default_rng(0)
    pts = np.pad(rng.uniform(-9.5, 9.5, (50, 2)), ((0, 0), (0, 1)))
    pts = pts[np.linalg.norm(pts, axis=1) < 9.8]
    Q = rng.uniform(0.1, 3.0, len(pts))
    per_cell = spread(mesh, pts, Q, sigma).per_cell[:, 0]
    assert per_cell.sum() == pytest.approx(Q.sum(), rel=1e-12)
    assert np.all(per_cell >= 0)
    # brute force over every (point, cell) pair: the cell's mean Gaussian over the degree-2 points x its area,
    # on the cells whose centroid is within 4 sigma + the largest centroid-vertex distance, normalised per point
    corners = mesh.points[mesh.cells]
    centroids = corners.mean(axis=1)
    quad = np.stack([np.einsum("v,cvk->ck", w, corners) for w in ([4, 1, 1], [1, 4, 1], [1, 1, 4])], axis=1) / 6
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    reach = 4 * sigma + np.linalg.norm(corners - centroids[:, None], axis=2).max()
    r2 = np.sum((quad[None] - pts[:, None, None, :2]) ** 2, axis=3)                  # (points, cells, 3)
    g = np.exp(-r2 / (2 * sigma**2)).mean(axis=2) * area
    g[np.linalg.norm(centroids[None] - pts[:, None, :2], axis=2) > reach] = 0.0
    empty = g.sum(axis=1) == 0                                                     # sigma below the cells
    g[empty, np.argmin(np.linalg.norm(centroids[None] - pts[empty][:, None, :2], axis=2), axis=1)] = 1.0
    assert np.allclose(per_cell, Q @ (g / g.sum(axis=1, keepdims=True)), rtol=1e-12, atol=1e-14 * Q.sum())


def test_homogenized_mass_balance_and_sigma_independence():
    f = _two_level_forest()
    mesh = meshgen.disk(5.0, 0.5)
    thresh = 0.5 * (f.radius[1] + f.radius[2:6].max())        # the four thin segments are the compartment
    totals = []
    for sigma in (0.1, 0.5, None):
        c = homogenize(mesh, f, 1.0, thresh, sigma, ETA)
        assert abs(c.attrs["mass_balance_in_relative"]) < 1e-12
        assert abs(c.attrs["mass_balance_out_relative"]) < 1e-12
        totals.append(np.sum(c.source_in * c.cell_volume))
    assert np.allclose(totals, 8.0, rtol=1e-12)
    # below every vessel radius there is no compartment to carry the sources: refused, naming the keys
    with pytest.raises(ValueError, match="no averaging volume holds lower-hierarchy supply vessels.*r_thresh"):
        homogenize(mesh, f, 1.0, 0.05, None, ETA)


def test_source_only_perturbation_keeps_every_coefficient_and_scales_the_inflow():
    """resection.vessel_response = source_only with inflow_factor 1.7 (paper's disk: "the rest of the setup
    remains identical"): coefficients bit-identical to healthy, theta_in x 1.7, mass balance against 1.7 Q."""
    from liverstudy.resect.cut import ResectionError, nothing_removed, plane_indicator, resect_forest
    f = _two_level_forest()
    mesh = meshgen.disk(5.0, 0.5)
    thresh = 0.5 * (f.radius[1] + f.radius[2:6].max())
    healthy = homogenize(mesh, f, 1.5, thresh, None, ETA)
    g, rows = resect_forest(f, nothing_removed, 1.7, ETA, vessel_response="source_only")
    counts = {"N_vessel_before": 5, "N_vessel": 5, "N_term_before": 4, "N_term": 4, "N_orphan": 0, "N_removed": 0,
              "N_sealed": 0}
    assert rows == [{"tree": "supply", "kind": "supply", **counts, "Q_perf": pytest.approx(8.0 * 1.7)},
                    {"tree": "drain", "kind": "drain", **counts, "Q_perf": 8.0}]
    assert g.attrs == {"planar": 1, "resected": 1, "inflow_factor": 1.7, "vessel_response": "source_only",
                       "source_factor": 1.7}
    assert g.position is f.position and g.radius is f.radius and g.flow is f.flow      # the trees untouched
    c = homogenize(mesh, g, 1.5, thresh, None, ETA)
    for name in ("K_supply", "K_drain", "beta_supply", "beta_drain", "beta_out", "p_out", "sink_rate"):
        assert np.array_equal(getattr(c, name), getattr(healthy, name)), name
    assert np.allclose(c.source_in, 1.7 * healthy.source_in, rtol=1e-15, atol=0)
    assert np.sum(c.source_in * c.cell_volume) == pytest.approx(1.7 * 8.0, rel=1e-12)
    assert abs(c.attrs["mass_balance_in_relative"]) < 1e-12 and c.attrs["source_factor"] == 1.7
    with pytest.raises(ResectionError, match="^resection.vessel_response = source_only scales the inflow of the "
                                             "uncut organ: it needs resection.plane: null$"):
        resect_forest(f, plane_indicator([0, 0.5, 0], [0, 1, 0]), 1.7, ETA, vessel_response="source_only")


def test_sources_go_only_where_the_compartment_exists_and_mass_stays_exact():
    mesh = meshgen.disk(10.0, 0.5)
    rng = np.random.default_rng(4)
    pts = np.pad(rng.uniform(-6, 6, (40, 2)), ((0, 0), (0, 1)))
    Q = rng.uniform(0.1, 3.0, len(pts))
    allowed = mesh.centroids()[:, 0] < 1.3              # no compartment at x > 1.3 mm
    res = spread(mesh, pts, Q, 1.5, allowed=allowed)
    assert np.all(res.per_cell[~allowed] == 0.0)
    assert res.per_cell.sum() == pytest.approx(Q.sum(), rel=1e-12)
    # the displaced share of each outlet is the part of its own unrestricted Gaussian beyond x = 1.3
    for i in (0, 7, 23):
        alone = spread(mesh, pts[i:i + 1], np.ones(1), 1.5).per_cell[:, 0]
        assert res.displaced[i] == pytest.approx(alone[~allowed].sum(), rel=1e-9, abs=1e-14)
    assert 0 < res.displaced.max() <= 1 and spread(mesh, pts, Q, 1.5).displaced.max() == 0.0


def test_each_outlet_gaussian_is_centred_at_the_outlet_with_variance_d_sigma2():
    """First and second moments of one outlet's spread over the cells: mean = outlet, trace of the covariance =
    d sigma^2 (plus the cells' own spread, h^2/12-ish), for an outlet well inside the domain."""
    mesh = meshgen.disk(10.0, 0.2)
    sigma, outlet = 1.1, np.array([1.3, -0.7, 0.0])
    w = spread(mesh, outlet[None], np.ones(1), sigma).per_cell[:, 0]
    xc = mesh.centroids()
    mean = (w[:, None] * xc).sum(axis=0)
    assert np.linalg.norm(mean - outlet[:2]) < 0.01 * sigma
    var = (w * ((xc - mean) ** 2).sum(axis=1)).sum()
    assert var == pytest.approx(2 * sigma**2, rel=0.02)


def test_a_single_drain_outlet_sets_p_out_and_beta_out_by_hand():
    """One resolved drain outlet (node 7 of the mirror tree): p_out is its pressure wherever the sink acts, the
    sink carries the drain's whole flow, and beta_out = sink / |p_bar_drain - p_out| (p_micro of the drain,
    root + dp = 0.2 kPa, where the AV holds no lower draining segment)."""
    f = _two_level_forest()
    mesh = meshgen.disk(5.0, 0.5)
    thresh = 0.5 * (f.radius[1] + f.radius[2:6].max())
    c = homogenize(mesh, f, 1.0, thresh, 0.4, ETA)
    assert c.attrs["n_outlets_drain"] == 1
    acts = c.sink_rate > 0
    assert acts.sum() > 3 and np.allclose(c.p_out[acts], f.pressure[7], rtol=1e-12)
    assert float(np.sum(c.sink_rate * c.cell_volume)) == pytest.approx(8.0, rel=1e-12)
    p_ref = np.where(np.isfinite(c.p_drain_bar), c.p_drain_bar, 0.2)
    assert np.allclose(c.beta_out[acts], c.sink_rate[acts] / np.abs(p_ref[acts] - f.pressure[7]), rtol=1e-12)
    assert np.all(c.beta_out[~acts] == 0.0)


def test_a_bundle_of_parallel_tubes_has_the_poiseuille_bundle_permeability():
    """Tubes of radius r along x on a square lattice of spacing a: K_xx = pi r^4 / (8 eta a^2) (Poiseuille flow
    through n = 1/a^2 tubes per unit area), K_yy = K_zz = 0, for an averaging ball much wider than a."""
    r, a, R = 0.05, 0.5, 6.0
    ys = np.arange(-8.0, 8.0 + 1e-9, a) + 0.1234            # off-lattice with respect to the AV centre
    Y, Z = np.meshgrid(ys, ys)
    p0 = np.stack([np.full(Y.size, -10.0), Y.ravel(), Z.ravel()], axis=1)
    p1 = p0 + [20.0, 0.0, 0.0]
    centers = np.array([[0.0, 0.0, 0.0], [1.3, -0.7, 0.4]])
    T, S = segment_sums(centers, p0, p1, np.full(len(p0), r**4), np.ones((len(p0), 1)), R, 3)
    K = np.pi / (8 * ETA * av_volume(R, 3)) * T
    want = np.pi * r**4 / (8 * ETA * a**2)
    assert np.allclose(K[:, 0, 0], want, rtol=0.02)
    assert np.abs(K[:, 1:, :]).max() < 1e-12 * want and np.abs(K[:, :, 1:]).max() < 1e-12 * want


def _graded_rectangle(nx=40, ny=24):
    """Triangles on [-6, 6] x [-4, 4] with x spacing growing 8-fold from left to right (cell areas vary)."""
    from liverstudy.mesh.domain import Mesh
    s = np.geomspace(1.0, 8.0, nx)
    x = -6 + 12 * np.concatenate([[0.0], np.cumsum(s)]) / s.sum()
    y = np.linspace(-4, 4, ny + 1)
    X, Y = np.meshgrid(x, y, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], 1)
    idx = np.arange(len(pts)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    cells = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return Mesh(pts, cells, np.zeros((0, 2), np.int64))


def _cell_integrals_of_gaussian(mesh, x0, sigma, n=12):
    """int_cell exp(-|x - x0|^2 / 2 sigma^2) dx by the midpoints of n^2 congruent sub-triangles per cell."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    keep = i + j < n
    up = np.stack([(i[keep] + 1 / 3) / n, (j[keep] + 1 / 3) / n], 1)
    down = np.stack([(i[keep & (i + j < n - 1)] + 2 / 3) / n, (j[keep & (i + j < n - 1)] + 2 / 3) / n], 1)
    lam = np.concatenate([up, down])                     # n^2 sub-triangle centroids (barycentric 1, 2)
    bary = np.column_stack([1 - lam.sum(1), lam])
    x = np.einsum("qv,cvk->cqk", bary, mesh.points[mesh.cells])
    return np.exp(-0.5 * ((x - x0[:2]) ** 2).sum(-1) / sigma**2).mean(1) * mesh.cell_volumes()


def test_each_cell_receives_the_gaussian_integral_over_it_on_a_graded_mesh():
    """Per-cell weight = int_cell G / sum over the cells within 4 sigma (cell areas differ 8-fold here);
    cells farther than 4 sigma + h get nothing, every cell whose centroid is within 4 sigma gets some."""
    mesh = _graded_rectangle(80, 48)
    sigma, x0 = 0.83, np.array([0.4, -0.3, 0.0])
    w = spread(mesh, x0[None], np.array([2.5]), sigma).per_cell[:, 0]
    G = _cell_integrals_of_gaussian(mesh, x0, sigma)
    dist = np.linalg.norm(mesh.centroids()[:, :2] - x0[:2], axis=1)
    h = np.max(np.linalg.norm(mesh.points[mesh.cells] - mesh.centroids()[:, None], axis=2))
    reach = dist <= 4 * sigma + h
    big = G > 1e-3 * G.max()
    assert np.allclose(w[big], 2.5 * G[big] / G[reach].sum(), rtol=5e-3)
    assert np.all(w[dist > 4 * sigma + h] == 0.0) and np.all(w[dist < 4 * sigma] > 0.0)


def test_outlets_out_of_reach_of_every_allowed_cell_go_to_the_nearest_allowed_cell():
    mesh = meshgen.disk(10.0, 0.5)
    xc = mesh.centroids()[:, :2]
    allowed = xc[:, 0] < -4.0
    pts = np.array([[5.0, 1.0, 0.0], [-7.0, 2.0, 0.0]])
    res = spread(mesh, pts, np.array([1.7, 0.4]), 0.5, allowed=allowed)
    nearest = np.flatnonzero(allowed)[np.argmin(np.linalg.norm(xc[allowed] - pts[0, :2], axis=1))]
    assert res.per_cell[nearest, 0] == pytest.approx(1.7, rel=1e-12)
    assert res.per_cell[:, 0].sum() == pytest.approx(2.1, rel=1e-12)
    assert res.displaced.tolist() == [1.0, 0.0]


def test_a_gaussian_narrower_than_the_cells_puts_the_flow_into_its_own_cell():
    """sigma 1e-4 mm, cells 0.5 mm: no quadrature point sees the Gaussian; displaced is 1 exactly where the
    outlet's own cell is not allowed."""
    mesh = meshgen.disk(10.0, 0.5)
    xc = mesh.centroids()[:, :2]
    pts = np.pad(xc[[10, 200]], ((0, 0), (0, 1))) + [0.01, -0.02, 0.0]
    allowed = np.ones(len(xc), bool)
    allowed[200] = False
    res = spread(mesh, pts, np.array([0.8, 1.1]), 1e-4, allowed=allowed)
    assert res.per_cell[10, 0] == pytest.approx(0.8, rel=1e-12) and res.displaced.tolist() == [0.0, 1.0]
    assert res.per_cell[200, 0] == 0.0 and res.per_cell[:, 0].sum() == pytest.approx(1.9, rel=1e-12)


def test_a_narrow_gaussian_cut_by_the_compartment_reports_its_displaced_share():
    """sigma 0.3 mm (Gaussian cell sum below 1): displaced = the part of its cell integrals on cells not
    allowed."""
    mesh = _graded_rectangle(60, 40)
    x0 = np.array([0.1, 0.2, 0.0])
    allowed = mesh.centroids()[:, 0] < 0.25
    res = spread(mesh, x0[None], np.ones(1), 0.3, allowed=allowed)
    G = _cell_integrals_of_gaussian(mesh, x0, 0.3)
    assert 0.2 < res.displaced[0] < 0.8
    assert res.displaced[0] == pytest.approx(G[~allowed].sum() / G.sum(), rel=2e-3)


def test_an_outlet_beyond_the_mesh_goes_to_the_nearest_cell():
    """Outlet 30 mm outside a 10 mm disk, last of its chunk: no cell within 4 sigma, all of it to the nearest."""
    mesh = meshgen.disk(10.0, 1.0)
    pts = np.array([[2.0, 1.0, 0.0], [40.0, 0.0, 0.0]])
    res = spread(mesh, pts, np.array([0.6, 1.3]), 0.8)
    nearest = int(np.argmin(np.linalg.norm(mesh.centroids()[:, :2] - [40.0, 0.0], axis=1)))
    alone = spread(mesh, pts[:1], np.array([0.6]), 0.8).per_cell[:, 0]
    assert res.per_cell[nearest, 0] == pytest.approx(1.3 + alone[nearest], rel=1e-12)
    assert res.per_cell[:, 0].sum() == pytest.approx(1.9, rel=1e-12) and res.displaced.tolist() == [0.0, 0.0]
    only = spread(mesh, pts[1:], np.array([1.3]), 0.8)
    assert only.per_cell[nearest, 0] == pytest.approx(1.3, rel=1e-12)


def test_spread_refuses_what_it_cannot_do():
    mesh = meshgen.disk(10.0, 1.0)
    with pytest.raises(ValueError, match=r"homogenization.source_sigma must be > 0, got 0"):
        spread(mesh, np.zeros((1, 3)), np.ones(1), 0.0)
    with pytest.raises(ValueError, match="^no cell may receive the outlets' flow$"):
        spread(mesh, np.zeros((1, 3)), np.ones(1), 1.0, allowed=np.zeros(len(mesh.cells), bool))


# --------------------------------------------------------------------------- the coefficients contract

def _hand_coefficients(m=5, d=2, seed=3):
    from liverstudy.homogenize.coefficients import Coefficients
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, d, d))
    K = np.einsum("cij,ckj->cik", A, A) + 0.1 * np.eye(d)
    centroid = np.pad(rng.uniform(-3, 7, (m, d)), ((0, 0), (0, 3 - d)))
    return Coefficients(K_supply=K, K_drain=1.7 * K, beta_supply=rng.uniform(0.2, 2, m),
                        beta_drain=rng.uniform(0.2, 2, m), beta_out=rng.uniform(0.1, 1, m),
                        p_out=rng.uniform(0, 0.1, m), source_in=rng.uniform(0, 3, m), centroid=centroid,
                        attrs={"who": "hand"})


@pytest.mark.parametrize("change, message", [
    ({"beta_drain": np.array([0.3, -0.02, 0.0, -0.5, 0.1])},
     r"src: beta_drain is negative in 2 cells \(min -0.5 at cell 3\)"),
    ({"K_drain": np.where(np.arange(5)[:, None, None] == 1, np.nan, np.ones((5, 2, 2)))},
     r"src: K_drain is not finite \(NaN/inf\) in 1 cells, first cell 1"),
    ({"source_in": np.array([0.3, 0.1, np.nan, 0.4, np.inf])},
     r"src: source_in is not finite \(NaN/inf\) in 2 cells, first cell 2"),
    ({"beta_out": np.zeros(5)}, "src: beta_out is zero everywhere: no outflow"),
    ({"p_out": np.zeros(4)}, r"src: p_out has shape \(4,\), expected \(5,\)"),
])
def test_validate_names_the_variable_the_cells_and_the_value(change, message):
    from dataclasses import replace as dc_replace

    from liverstudy.homogenize.coefficients import validate
    c = _hand_coefficients()
    validate(c, 5, 2, c.centroid, source="src")
    with pytest.raises(ValueError, match=message):
        validate(dc_replace(c, **change), 5, 2, c.centroid, source="src")


def test_validate_tensor_checks_and_the_mesh_match():
    from dataclasses import replace as dc_replace

    from liverstudy.homogenize.coefficients import validate
    c = _hand_coefficients()
    K = c.K_drain.copy()
    K[1, 0, 1] += 1e-6 * np.abs(K).max()
    with pytest.raises(ValueError, match=r"coefficients: K_drain is not symmetric \(max \|K - K\^T\| = "):
        validate(dc_replace(c, K_drain=K), 5, 2)
    K = c.K_supply.copy()
    K[2] = [[1.0, 0.0], [0.0, -1e-9]]
    K[4] = [[1.0, 0.0], [0.0, -2e-3]]
    with pytest.raises(ValueError, match=r"K_supply has a negative eigenvalue in 2 cells \(min -0.002 at cell 4"):
        validate(dc_replace(c, K_supply=K), 5, 2)
    K[4] = [[1.0, 0.0], [0.0, -1e-13]]                  # round-off below 1e-12 x max |K|: accepted
    K[2] = [[1.0, 0.0], [0.0, 0.0]]
    validate(dc_replace(c, K_supply=K), 5, 2)
    with pytest.raises(ValueError, match="has 5 cells but the mesh has 6: coefficients for another mesh$"):
        validate(c, 6, 2)
    ext = np.ptp(c.centroid, axis=0).max()
    moved = c.centroid + [0.0, 3e-6 * ext, 0.0]
    with pytest.raises(ValueError, match=f"cell centroids differ from the mesh's by up to {3e-6 * ext:.3g} mm"):
        validate(c, 5, 2, moved)
    validate(c, 5, 2, c.centroid + [0.3e-6 * ext, 0.0, 0.0])          # within 1e-6 of the extent
    validate(c, 5, 2, c.centroid + [0.0, 0.0, 50.0])                   # 2D: z is not compared
    validate(dc_replace(c, centroid=None), 5, 2, moved)                # nothing to compare with
    far = dc_replace(c, centroid=c.centroid * [0.1, 0.1, 0.0] + [100.0, 0.0, 0.0])   # extent 1 mm, at x = 100
    with pytest.raises(ValueError, match="by up to 2e-06 mm: coefficients for another mesh$"):
        validate(far, 5, 2, far.centroid + [2e-6, 0.0, 0.0])
    big = dc_replace(c, K_supply=1e3 * c.K_supply)                    # round-off asymmetry relative to max |K|
    K = big.K_supply.copy()
    K[0, 0, 1] += 1e-12 * np.abs(K).max()
    validate(dc_replace(big, K_supply=K), 5, 2)


def test_beta_floor_by_hand():
    """Median of the positive beta_supply (0.4, 0.8, 1.0, 3.0) is 0.9; floor 0.25 x 0.9 = 0.225."""
    from dataclasses import replace as dc_replace

    from liverstudy.homogenize.coefficients import with_beta_floor
    c = dc_replace(_hand_coefficients(), beta_supply=np.array([0.4, 0.0, 0.8, 3.0, 1.0]),
                   beta_drain=np.array([0.0, 0.225, 0.5, 0.0, 0.9]))
    f, counts = with_beta_floor(c, 0.25)
    assert f.beta_supply.tolist() == [0.4, 0.225, 0.8, 3.0, 1.0]
    assert f.beta_drain.tolist() == pytest.approx([0.125, 0.225, 0.5, 0.125, 0.9])   # median 0.5
    assert counts == {"beta_supply_floored_cells": 1, "beta_supply_floor": pytest.approx(0.225),
                      "beta_drain_floored_cells": 2, "beta_drain_floor": pytest.approx(0.125)}
    same, counts = with_beta_floor(c, 0.0)
    assert np.array_equal(same.beta_drain, c.beta_drain) and counts["beta_drain_floored_cells"] == 0
    none = dc_replace(c, beta_drain=np.zeros(5))
    floored, counts = with_beta_floor(none, 0.25)
    assert floored.beta_drain.tolist() == [0.0] * 5 and counts["beta_drain_floor"] == 0.0


def test_supplied_cells_by_hand():
    """A cell is supplied where its beta_supply is positive and not raised by the floor: median of the positive
    (1e-9, 0.5, 2.0, 3.0) is 1.25, floor 0.01 x 1.25; with no floor every positive beta counts."""
    from dataclasses import replace as dc_replace

    from liverstudy.homogenize.coefficients import supplied_cells
    c = dc_replace(_hand_coefficients(), beta_supply=np.array([0.0, 1e-9, 0.5, 2.0, 3.0]))
    assert supplied_cells(c, 0.01).tolist() == [False, False, True, True, True]
    assert supplied_cells(c, 0.0).tolist() == [False, True, True, True, True]
    assert supplied_cells(c, 0.5).tolist() == [False, False, False, True, True]        # floor 0.625


def test_coefficients_arrays_and_scaled():
    c = _hand_coefficients()
    assert sorted(c.arrays()) == sorted(["K_supply", "K_drain", "beta_supply", "beta_drain", "beta_out", "p_out",
                                         "source_in", "centroid"])
    assert c.arrays()["p_out"] is c.p_out
    s = c.scaled(source_in=2.5)
    assert np.array_equal(s.source_in, 2.5 * c.source_in) and np.array_equal(s.beta_out, c.beta_out)
    assert s.attrs == {"who": "hand"} and s.attrs is not c.attrs


def test_compartments_of_a_hand_forest():
    """r_thresh 0.2: 1, 2 resolved (2 a resolved terminal), 3 (r = r_thresh), 4, 5, 10 lower; 6 sealed (no flow),
    7 -> 8 an inactive orphan piece; the drain 11 -> 12 is lower from its root on. Flows below 1 mm^3/s."""
    x = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [2, -1, 0], [3, -1.5, 0], [3, -0.5, 0], [1.5, 0.8, 0],
                  [0, 3, 0], [1, 3, 0], [0, 0, 0], [-1, 0.5, 0], [0, -3, 0], [1, -3, 0]], float)
    parent = np.array([-1, 0, 1, 1, 3, 3, 1, -1, 7, -1, 0, -1, 11])
    tree = np.array([0] * 11 + [1, 1])
    radius = np.array([np.nan, 0.3, 0.25, 0.2, 0.1, 0.1, 0.15, np.nan, 0.1, np.nan, 0.1, np.nan, 0.1])
    flow = np.array([np.nan, 0.8, 0.35, 0.45, 0.2, 0.25, 0.0, np.nan, 0.0, np.nan, 0.05, np.nan, 0.3])
    active = np.ones(13, bool)
    active[[7, 8, 9]] = False
    infos = (TreeInfo("pv", "supply", 1.1, 0.3, 0.85, 4), TreeInfo("hv", "drain", 0.05, 0.02, 0.3, 1))
    f = Forest(position=x, parent=parent, tree=tree, radius=radius, flow=flow, pressure=np.zeros(13),
               active=active, trees=infos)
    c = compartmentalize(f, 0.2)
    s, d = c["supply"], c["drain"]
    assert (s.kind, d.kind) == ("supply", "drain")
    assert s.lower.tolist() == [3, 4, 5, 10] and s.upper.tolist() == [1, 2]
    assert s.terminals.tolist() == [2, 4, 5, 10]
    assert s.outlets.tolist() == [0, 1, 2] and s.outlet_flow.tolist() == [0.05, 0.45, 0.35]
    assert (s.micro_pressure, s.flow) == (pytest.approx(0.8), 0.85)
    assert d.lower.tolist() == [12] and d.upper.tolist() == [] and d.outlets.tolist() == []
    assert (d.micro_pressure, d.flow) == (pytest.approx(0.07), 0.3)
    supply_only = compartmentalize(f.replace(trees=(infos[0], infos[0]), tree=np.zeros(13, np.int64)), 0.2)
    assert np.isnan(supply_only["drain"].micro_pressure) and supply_only["drain"].flow == 0.0
    assert supply_only["supply"].micro_pressure == pytest.approx(0.8) and supply_only["supply"].flow == 1.7
    with pytest.raises(ValueError, match="homogenization.r_thresh must be > 0, got 0"):
        compartmentalize(f, 0.0)
    # a root with a resolved child 1 and a lower terminal 2: the root itself is the outlet of 2
    g = Forest(position=x[:3], parent=np.array([-1, 0, 0]), tree=np.zeros(3, np.int64),
               radius=np.array([np.nan, 0.3, 0.1]), flow=np.array([np.nan, 0.6, 0.2]), pressure=np.zeros(3),
               active=np.ones(3, bool), trees=(infos[0],))
    root_out = compartmentalize(g, 0.2)["supply"]
    assert root_out.outlets.tolist() == [0, 1] and root_out.outlet_flow.tolist() == [0.2, 0.6]


def test_point_sums_for_a_single_centre():
    pts = np.array([[0.3, 0.2, 0.1], [2.0, 0.0, 0.0], [-0.5, 0.4, 0.0]])
    S = point_sums(np.array([[0.1, 0.1, 0.0]]), pts, np.array([[1.5], [4.0], [0.25]]), 1.0, 3)
    assert S.tolist() == [[1.75]]
