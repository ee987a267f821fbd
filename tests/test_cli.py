"""The command line: help, validation errors, not-yet-implemented steps, mesh outputs."""
import json

import numpy as np
import pytest
import yaml

from liverstudy.cli import STEPS, implemented_steps
from liverstudy.io.mesh_files import read_mesh


@pytest.mark.parametrize("step", list(STEPS) + ["config"])
def test_help(cli, step):
    proc = cli(step, "--help")
    assert proc.returncode == 0 and "--config" in proc.stdout and "--set" in proc.stdout


def test_step_inputs_are_required(cli, tmp_path):
    proc = cli("homogenize", "--out", tmp_path / "h.nc")
    assert proc.returncode == 2 and "--mesh" in proc.stderr and "--trees" in proc.stderr


@pytest.mark.parametrize("step", [s for s in STEPS if s not in implemented_steps()])
def test_unimplemented_steps_fail_and_write_nothing(cli, tmp_path, step):
    dummy = tmp_path / "in.nc"
    dummy.write_text("x")
    args = [step, "--out", tmp_path / "out" / "result.nc"]
    for flag in STEPS[step][0]:
        args += [f"--{flag}", dummy]
    proc = cli(*args)
    assert proc.returncode == 3 and "not implemented yet" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.nc"]


def test_missing_input_file_is_named(cli, tmp_path):
    proc = cli("trees", "--mesh", tmp_path / "nope.msh", "--out", tmp_path / "t.nc")
    assert proc.returncode == 1 and "--mesh: file not found" in proc.stderr and "nope.msh" in proc.stderr


def test_bad_set_names_the_key_and_writes_nothing(cli, tmp_path):
    proc = cli("mesh", "--set", "domain.mesh_size=-1", "--out", tmp_path / "m" / "mesh.msh")
    assert proc.returncode == 2
    assert "'domain.mesh_size' = -1 is invalid; allowed: number > 0 [mm]" in proc.stderr
    assert not (tmp_path / "m").exists()
    proc = cli("mesh", "--set", "domain.size=1", "--out", tmp_path / "m" / "mesh.msh")
    assert proc.returncode == 2 and "unknown key 'domain.size'" in proc.stderr


def test_config_prints_the_resolved_config(cli, root):
    proc = cli("config", "--config", root / "config/config.yaml", "--set", "growth.k_plus=0.5")
    cfg = yaml.safe_load(proc.stdout)
    assert cfg["growth"]["k_plus"] == 0.5 and cfg["growth"]["theta_plus"] == 2.0


def test_mesh_step_writes_mesh_with_provenance(cli, tmp_path):
    out = tmp_path / "run" / "mesh.msh"
    log = tmp_path / "run" / "mesh.log"
    cli("mesh", "--set", "domain.mesh_size=0.5", "--out", out, "--log", log, check=True)
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["summary"]["n_cells"] == len(read_mesh(out).cells)
    assert summary["summary"]["measure"] == pytest.approx(np.pi * 100, rel=1e-3)
    prov = summary["provenance"]
    assert prov["liverstudy_step"] == "mesh" and len(prov["liverstudy_config_hash"]) == 16
    assert json.loads(prov["liverstudy_config"])["domain"]["mesh_size"] == 0.5
    assert "meshed disk" in log.read_text()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]   # no temporaries


def test_mesh_step_is_reproducible(cli, tmp_path):
    for name in ("a", "b"):
        cli("mesh", "--set", "domain.kind=ellipsoid", "--set", "domain.semi_axes=[4, 3, 2]",
            "--set", "domain.mesh_size=0.7", "--out", tmp_path / name / "mesh.msh", check=True)
    assert (tmp_path / "a/mesh.msh").read_bytes() == (tmp_path / "b/mesh.msh").read_bytes()


def test_bad_surface_fails_cleanly(cli, tmp_path):
    surf = tmp_path / "open.obj"
    surf.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\n")
    out = tmp_path / "m" / "mesh.msh"
    proc = cli("mesh", "--set", "domain.kind=surface", "--set", f"domain.surface={surf}",
               "--out", out)
    assert proc.returncode == 1 and "not closed" in proc.stderr and str(surf) in proc.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())
