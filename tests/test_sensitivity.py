"""Sensitivity analysis on synthetic studies with known answers."""
import numpy as np
import pytest
import xarray as xr
from scipy.stats import wasserstein_distance

from liverstudy.analysis.sensitivity import (main_effects, variance_shares, wasserstein_1,
                                             zero_d_volume)

AV = [2.5, 5.0, 10.0]
R = [0.1, 0.2, 0.4]
SEEDS = [1, 2, 3]
ALPHA = np.array([-0.7, 0.2, 0.5])          # zero-mean effects of av_radius
BETA = np.array([0.3, -0.1, -0.2])          # of r_thresh
SIGMA = np.array([0.05, -0.11, 0.06])       # of the seed
GAMMA = np.array([[0.04, -0.01, -0.03],     # an interaction with zero row and column means
                  [-0.06, 0.02, 0.04],
                  [0.02, -0.01, -0.01]])


def _study(mean=3.0, interaction=True):
    y = (mean + ALPHA[:, None, None] + BETA[None, :, None] + SIGMA[None, None, :]
         + (GAMMA[:, :, None] if interaction else 0.0))
    return xr.DataArray(y, dims=("homogenization.av_radius", "homogenization.r_thresh", "trees.seed"),
                        coords={"homogenization.av_radius": AV, "homogenization.r_thresh": R, "trees.seed": SEEDS})


def test_main_effects_are_the_means_over_the_other_keys_with_the_seed_spread():
    effects = main_effects(_study(), "homogenization.av_radius")
    assert [e.value for e in effects] == AV
    assert np.allclose([e.mean for e in effects], 3.0 + ALPHA, atol=1e-12)
    # per seed, the mean over r_thresh is 3 + alpha + sigma (the interaction's row means are 0)
    assert np.allclose([e.seed_spread for e in effects], np.std(SIGMA, ddof=1), atol=1e-12)
    by_seed = main_effects(_study(), "trees.seed")
    assert np.allclose([e.mean for e in by_seed], 3.0 + SIGMA) and all(e.seed_spread == 0 for e in by_seed)


def test_variance_shares_of_a_balanced_grid():
    """Each main effect's sum of squares is 9 (cells per level) x sum of its squared effects; the interaction
    takes 3 (seeds) x sum GAMMA^2; they add up to the total."""
    shares = variance_shares(_study())
    ss = {"homogenization.av_radius": 9 * np.sum(ALPHA**2), "homogenization.r_thresh": 9 * np.sum(BETA**2),
          "trees.seed": 9 * np.sum(SIGMA**2)}
    total = sum(ss.values()) + 3 * np.sum(GAMMA**2)
    for k, v in ss.items():
        assert shares[k] == pytest.approx(v / total, rel=1e-12)
    assert shares["interactions"] == pytest.approx(3 * np.sum(GAMMA**2) / total, rel=1e-9)
    assert variance_shares(_study(interaction=False))["interactions"] == pytest.approx(0.0, abs=1e-12)
    constant = xr.full_like(_study(), 89.95) + 1e-14 * (_study() > 3)         # round-off only
    assert set(variance_shares(constant).values()) == {0.0}


def test_wasserstein_distance_matches_scipy_on_weighted_samples():
    rng = np.random.default_rng(7)
    u, v = rng.gamma(2.0, 1.3, 400), rng.normal(3.1, 0.8, 250)
    wu, wv = rng.uniform(0.2, 2.0, 400), rng.uniform(0.5, 1.5, 250)
    assert wasserstein_1(u, wu, v, wv) == pytest.approx(wasserstein_distance(u, v, wu, wv), rel=1e-12)
    # a histogram shifted by d is at distance d; bins of different runs need not coincide
    c = np.linspace(0.001, 0.02, 150)
    freq = np.exp(-((c - 0.008) / 0.003) ** 2)
    assert wasserstein_1(c, freq, c + 0.0017, freq) == pytest.approx(0.0017, rel=1e-9)


def test_the_0d_baseline_follows_the_closed_form_of_constant_k():
    """m+ = 0: theta_dot = k (1 - f theta) / (f theta), so t(theta) = (u0 - u + ln((1 - u0) / (1 - u))) / (f k)
    with u = f theta; the volume f theta tends to the healthy organ (1)."""
    f, k = 0.62, 0.013
    t = np.array([0.0, 15.0, 45.0, 150.0, 300.0])
    v = zero_d_volume(t, f, k_plus=k, m_plus=0.0, theta_plus=3.7)
    u0 = f
    t_back = (u0 - v + np.log((1 - u0) / (1 - v))) / (f * k)
    assert np.allclose(t_back, t, rtol=1e-6, atol=1e-6)
    assert v[0] == pytest.approx(f) and np.all(np.diff(v) > 0) and v[-1] < 1.0


def test_the_0d_baseline_with_a_decaying_rate_matches_small_euler_steps():
    f, k, m, tp = 0.71, 0.02, 1.4, 1.6
    t = np.array([0.0, 45.0, 150.0, 300.0])
    v = zero_d_volume(t, f, k_plus=k, m_plus=m, theta_plus=tp)
    dt, th, out = 0.001, 1.0, [1.0]
    for n in range(1, 300001):
        g = max(1.0 / (f * th) - 1.0, 0.0)
        th += dt * k * ((tp - th) / (tp - 1.0)) ** m * g
        if n in (45000, 150000, 300000):
            out.append(th)
    assert np.allclose(v, f * np.array(out), rtol=1e-4)


def _growth(av, r_thresh, seed, k_plus=0.012, dt_h=15.0, output_times_h=(0.0, 150.0, 300.0)):
    """A growth file's study variables for a run whose q_supply mean at t = 0 is 0.010 + 0.001 av - 0.002
    r_thresh + a seed offset, and whose histogram is a Gaussian around it."""
    offset = {1: 0.0002, 2: -0.0001, 3: 0.0, 4: 0.0003, 5: -0.0004}[seed]
    q0 = 0.010 + 0.001 * av - 0.002 * r_thresh + offset
    t, steps = np.array(output_times_h), np.arange(0.0, 300.0 + dt_h / 2, dt_h)
    centres = np.linspace(0.0, 0.05, 150)
    hist = np.stack([np.exp(-((centres - q0 * s) / 0.002) ** 2) for s in (1.0, 0.8, 0.7)])
    hist /= hist.sum(axis=1, keepdims=True)
    volume_steps = 714.0 * (1 + 0.3 * (1 - np.exp(-steps / 100.0)))     # 2 % poroelastic swelling at t = 0
    return xr.Dataset({
        "volume": ("time_h", np.interp(t, steps, volume_steps)), "q_supply_max": ("time_h", 2 * q0 * np.ones(3)),
        "q_supply_mean": ("time_h", q0 * np.array([1.0, 0.8, 0.7])),
        "q_supply_std": ("time_h", 0.1 * q0 * np.ones(3)),
        "q_supply_histogram": (("time_h", "bin"), hist), "orphaned_volume": ("time_h", [40.0, 41.0, 42.0]),
        "q_bin_centre": ("bin", centres), "cell_volume": ("cell", np.full(10, 70.0)),
        "theta": (("time_h", "cell"), np.ones((3, 10))),
        "step_time_h": ("step", steps), "step_volume": ("step", volume_steps),
        **{f"step_theta_{s}": ("step", 1 + 0.3 * steps / 300) for s in ("min", "mean", "max", "std")},
        "step_seconds": ("step", np.ones(len(steps)))},
        coords={"time_h": t}, attrs={"full_volume": 1000.0, "volume_initial": 700.0, "total_time_s": 30.0})


def test_the_report_of_30_runs_has_the_sensitivity_tables_and_the_0d_baseline(tmp_path):
    """3 AV radii x 2 r_thresh x 5 seeds, collected and reported in under 30 s: the main effect of the AV radius on
    q_supply mean at t = 0 is 0.010 + 0.001 av - 0.002 x mean r_thresh + the mean seed offset; the seeds'
    spread is that of the offsets; every run's 0D baseline is the growth law's volume from the undeformed remnant
    (70 % of the organ; the volume at t = 0 is 2 % above it)."""
    import time

    from liverstudy import config as lsconfig
    from liverstudy.analysis import report
    from liverstudy.analysis.study import collect
    keys = ["homogenization.av_radius", "homogenization.r_thresh", "trees.seed"]
    t0 = time.perf_counter()
    runs = [({keys[0]: av, keys[1]: r, keys[2]: s}, _growth(av, r, s))
            for av in (2.5, 5.0, 10.0) for r in (0.1, 0.4) for s in (1, 2, 3, 4, 5)]
    study = collect(runs, keys)
    study.to_netcdf(tmp_path / "study.nc")
    cfg = lsconfig.load(None, ["study.sweep={homogenization.av_radius: [2.5, 5.0, 10.0], "
                               "homogenization.r_thresh: [0.1, 0.4], trees.seed: [1, 2, 3, 4, 5]}",
                               "growth.k_plus=0.017"])
    outs = report.run(cfg["study"], cfg["resection"], cfg["report"], cfg["growth"], tmp_path / "study.nc",
                      tmp_path / "out" / "report.md")
    assert time.perf_counter() - t0 < 30.0
    text = outs.report.read_text()
    mean_offset = np.mean([0.0002, -0.0001, 0.0, 0.0003, -0.0004])
    for av in (2.5, 5.0, 10.0):
        expected = 0.010 + 0.001 * av - 0.002 * 0.25 + mean_offset
        spread = np.std([0.0002, -0.0001, 0.0, 0.0003, -0.0004], ddof=1)
        assert f"| homogenization.av_radius | {av:g} | {expected:.4g} ± {spread:.2g} |" in text
    assert "## Sensitivity" in text and outs.effects_png.exists() and outs.by_value_png.exists()
    import csv
    rows = list(csv.DictReader(outs.csv.open()))
    assert len(rows) == 30
    expected_0d = 100 * zero_d_volume(np.arange(21) * 15.0, 0.7, 0.017, cfg["growth"]["m_plus"],
                                      cfg["growth"]["theta_plus"])[-1]
    for r in rows:
        assert float(r["volume_0d_end"]) == pytest.approx(expected_0d, rel=1e-9)
        assert float(r["volume_minus_0d_end"]) == pytest.approx(float(r["volume_percent_end"]) - expected_0d)


def test_runs_with_other_time_steps_are_collected_each_with_its_own_steps_and_end(tmp_path):
    """A sweep over growth.dt_h: 21 steps of 15 h and 6 of 60 h (output at 180 h instead of 150 h). The study pads
    the shorter run with NaN (not broadcast along step), and the report reads each run at its own end: volume,
    theta max (1.3 at 300 h) and the 0D baseline at its own step times."""
    from liverstudy import config as lsconfig
    from liverstudy.analysis import report
    from liverstudy.analysis.sensitivity import outcomes
    from liverstudy.analysis.study import collect
    keys = ["growth.dt_h", "trees.seed"]
    runs = [({keys[0]: dt, keys[1]: s}, _growth(5.0, 0.2, s, dt_h=dt, output_times_h=out))
            for dt, out in ((15.0, (0.0, 150.0, 300.0)), (60.0, (0.0, 180.0, 300.0))) for s in (1, 2)]
    study = collect(runs, keys)
    assert study.sizes["step"] == 21 and list(study.time_h.values) == [0.0, 150.0, 180.0, 300.0]
    assert "step" not in study.volume.dims
    coarse = study.sel({"growth.dt_h": 60.0, "trees.seed": 1})
    assert int(coarse.step_time_h.notnull().sum()) == 6 and np.isnan(float(coarse.volume.sel(time_h=150.0)))
    assert np.allclose(outcomes(study)["theta_max_end"].values, 1.3)
    study.to_netcdf(tmp_path / "study.nc")
    cfg = lsconfig.load(None, ["study.sweep={growth.dt_h: [15.0, 60.0], trees.seed: [1, 2]}"])
    outs = report.run(cfg["study"], cfg["resection"], cfg["report"], cfg["growth"], tmp_path / "study.nc",
                      tmp_path / "out" / "report.md")
    import csv
    rows = list(csv.DictReader(outs.csv.open()))
    assert len(rows) == 4
    g = cfg["growth"]
    for r in rows:
        dt = float(r["growth.dt_h"])
        steps = np.arange(0.0, 300.0 + dt / 2, dt)
        volume_end = 714.0 * (1 + 0.3 * (1 - np.exp(-3.0)))
        assert float(r["volume_percent_end"]) == pytest.approx(100 * volume_end / 1000.0)
        assert float(r["theta_max_end"]) == pytest.approx(1.3)
        assert float(r["volume_0d_end"]) == pytest.approx(
            100 * zero_d_volume(steps, 0.7, g["k_plus"], g["m_plus"], g["theta_plus"])[-1], rel=1e-9)


def test_a_weighted_quantile_is_the_value_where_the_cumulative_weight_reaches_it():
    """Values 5, 1, 3, NaN, 2 with weights 0.1, 0.4, 0.3, 9 (left out with its NaN), 0.2: cumulative weight in
    value order 0.4 (1), 0.6 (2), 0.9 (3), 1.0 (5)."""
    from liverstudy.analysis.study import weighted_quantile
    v, w = np.array([5.0, 1.0, 3.0, np.nan, 2.0]), np.array([0.1, 0.4, 0.3, 9.0, 0.2])
    qs = (0.3, 0.39, 0.5, 0.85, 0.95, 0.99)
    assert [weighted_quantile(v, w, q) for q in qs] == [1.0, 1.0, 2.0, 3.0, 5.0, 5.0]
    assert np.isnan(weighted_quantile(np.array([np.nan]), np.array([1.0]), 0.5))
