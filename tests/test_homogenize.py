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


def test_matches_brute_force_clipping():
    rng = np.random.default_rng(2)
    p0 = rng.uniform(-5, 5, (300, 3))
    p1 = p0 + rng.normal(scale=1.5, size=(300, 3))
    w = rng.uniform(0.1, 2.0, 300)
    centres = rng.uniform(-5, 5, (40, 3))
    R = 1.7
    S = tensor_sums(centres, p0, p1, w, R, 3)
    d = p1 - p0
    ell = np.linalg.norm(d, axis=1)
    for c, s in zip(centres, S):
        t0, t1 = clip_interval(p0, p1, c, R)
        frac = np.maximum(t1 - t0, 0.0)
        ref = np.einsum("a,ai,aj->ij", w * frac / ell, d, d)
        assert np.allclose(s, ref, rtol=1e-12, atol=1e-14)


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
