"""Every benchmark script runs at a tiny size and writes its JSON, so none of them rots."""
import json
import os
import subprocess
import sys

import pytest
import yaml

from conftest import ROOT

pytestmark = pytest.mark.slow

TINY_LIVER = ["--liver-mesh-size", "14"]
CASES = {
    "mesh": ["--disk-mesh-size", "1.0", "--ellipsoid-mesh-size", "2.0", *TINY_LIVER],
    "trees": ["--skip-disk", "--sizes", "150", "300", "--trees", "3", "--liver-mesh-size", "14"],
    "homogenize": ["--skip-disk", "--skip-brute-force", "--liver-terminals", "200", *TINY_LIVER],
    "perfuse": ["--skip-disk", "--liver-terminals", "1000", "--liver-mesh-size", "16", "14",
                "--liver-av-radius", "25"],
    "grow": ["--mesh-size", "16", "14", "--terminals", "1000", "--steps", "2", "--av-radius", "25"],
    "startup": ["--runs", "1", "--terminals", "200"],
}


def _run(script, args, out_dir):
    env = dict(os.environ, LIVERSTUDY_BENCHMARK_DIR=str(out_dir))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), *args, "--name", script],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    res = json.loads((out_dir / f"{script}.json").read_text())
    assert res["benchmark"] == script and res["machine"]["cpu_count"] >= 1
    return res


@pytest.mark.parametrize("script", list(CASES))
def test_benchmark_runs_at_a_tiny_size(script, tmp_path):
    res = _run(script, CASES[script], tmp_path)
    if script == "mesh":
        assert abs(res["cases"][0]["relative_error"]) < 0.05 and len(res["cases"]) == 3
    elif script == "trees":
        assert [c["statistics"][0]["n_terminals"] for c in res["liver_scaling"]] == [150, 300]
        assert all(c["attrs"]["violation_history"][-1] == 0 for c in res["liver_scaling"])
        none_outside = {"exact": 0, "sampled_quarter_mesh_size": 0}
        assert all(c["segments_outside"] == none_outside for c in res["liver_scaling"])
        assert [len(c["trees"]) for c in res["liver_scaling"]] == [3, 3]
    elif script == "startup":
        split = res["split"]
        assert res["terminals"] == 200 and len(res["process_wall_runs_s"]) == 1
        assert all(split[k] >= 0 for k in ("imports_s", "mesh_read_s", "sampling_s", "annealing_s", "check_s"))
        assert sum(split.values()) == pytest.approx(res["process_wall_s"], rel=1e-9)
    elif script == "homogenize":
        assert abs(res["liver"][0]["mass_balance_in_relative"]) < 1e-12
    elif script == "grow":
        sizes = res["sizes"]
        assert [s["steps"] for s in sizes] == [3, 3] and sizes[0]["cells"] < sizes[1]["cells"]
        assert all(s["volume_ratio_end"] > 1.0 and len(s["mechanics_s"]) == 3 for s in sizes)
        assert all(len(s["perfusion_setup_s"]) == 3 and s["step_over_fresh_perfusion"] > 0 for s in sizes)
    else:
        sizes = res["liver"]["sizes"]
        assert len(sizes) == 2 and all(abs(s["mass_balance_relative"]) < 1e-6 for s in sizes)
        for s in sizes:
            assert abs(s["lumped_mass_balance_relative"]) < 1e-6 and 0.3 < s["lumped_nnz"] / s["coupled_nnz"] < 0.4
            assert s["lumped_over_three_single"] > 0
            assert s["lumped_matrix_kib_per_dof"] < 0.5 * s["coupled_matrix_kib_per_dof"]
            # BoomerAMG solves the same lumped system: the pressures agree to the solver tolerance
            assert s["hypre_lumped_iterations"] > 0 and len(s["hypre_single_compartment"]) == 3
            assert s["hypre_lumped_minus_gamg_lumped_max_relative"] < 1e-5


def test_disk_benchmark_runs_a_tiny_study_to_300_h(tmp_path):
    """config/disk-paper.yaml's growth (dt 2 h to 300 h, doubled supply) on small trees: the benchmark the README
    quotes keeps running, and its area nearly doubles as the growth law alone predicts (paper: 314 -> 627 mm^2)."""
    cfg = {"study": {"name": "bench-tiny", "results_dir": str(tmp_path / "results"),
                     "sweep": {"homogenization.av_radius": [5.0], "growth.k_plus": [0.01]}},
           "domain": {"kind": "disk", "radius": 10.0, "mesh_size": 1.0},
           "trees": {"annealing": {"rounds": 1},
                     "networks": {"supply": {"kind": "supply", "terminals": 60, "flow": 80.0,
                                             "root_pressure": 0.4},
                                  "drain": {"kind": "drain", "terminals": 60, "flow": 80.0}}},
           "resection": {"inflow_factor": 2.0, "vessel_response": "source_only"},   # the paper's disk perturbation
           "homogenization": {"av_radius": 5.0, "r_thresh": 0.3},
           "perfusion": {"degree": 1},
           "growth": {"k_plus": 0.01, "dt_h": 2.0, "t_end_h": 300.0, "output_times_h": [0.0, 45.0, 150.0, 300.0]}}
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(cfg))
    res = _run("disk", ["--config", str(config)], tmp_path)
    assert res["area_t0_mm2"] > 0.95 * res["paper_area_t0_mm2"]
    assert res["area_t300_mm2"] == pytest.approx(res["law_alone_area_300h_mm2"], rel=0.1)
    assert 1.6 < res["area_t300_mm2"] / res["area_t0_mm2"] < 2.2
