"""The Snakemake DAG: job counts per rule on sweeps, rerun on config changes, real mesh runs."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import ROOT

SNAKEMAKE = Path(sys.executable).parent / "snakemake"
pytestmark = pytest.mark.workflow


def _workdir(tmp_path, cfg: dict) -> Path:
    """A copy of the workflow (Snakefile, workflow/, config) with ``cfg`` as config/config.yaml."""
    shutil.copy(ROOT / "Snakefile", tmp_path / "Snakefile")
    shutil.copytree(ROOT / "workflow", tmp_path / "workflow")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text(yaml.safe_dump(cfg))
    return tmp_path


def _snakemake(wd, *args, check=True):
    proc = subprocess.run([str(SNAKEMAKE), "--cores", "2", *args], cwd=wd,
                          capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stdout + proc.stderr)
    return proc


def _job_counts(output: str) -> dict:
    table = output.split("Job stats:")[1].split("total")[0]
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}


BASE = {"domain": {"kind": "disk", "radius": 10.0, "mesh_size": 1.0},
        "trees": {"annealing": {"rounds": 1},
                  "networks": {"supply": {"kind": "supply", "terminals": 60, "flow": 80.0, "root_pressure": 0.4},
                               "drain": {"kind": "drain", "terminals": 60, "flow": 80.0}}}}


def test_two_by_two_sweep_builds_mesh_and_trees_once(tmp_path):
    cfg = dict(BASE, study={"sweep": {"homogenization.av_radius": [1.0, 5.0],
                                      "growth.k_plus": [0.01, 0.02]}})
    out = _snakemake(_workdir(tmp_path, cfg), "-n", "stage_grow").stdout
    assert _job_counts(out) == {"mesh": 1, "trees": 1, "resect": 1, "homogenize": 4,
                                "perfuse": 2, "grow": 4, "stage_grow": 1}
    out = _snakemake(tmp_path, "-n", "stage_perfuse").stdout
    assert _job_counts(out)["perfuse"] == 4     # healthy and perturbed per AV radius


def test_mesh_sweep_fans_out_from_the_mesh(tmp_path):
    cfg = dict(BASE, study={"sweep": {"domain.mesh_size": [1.0, 0.5],
                                      "trees.seed": [1, 2]}})
    out = _snakemake(_workdir(tmp_path, cfg), "-n", "stage_homogenize").stdout
    assert _job_counts(out) == {"mesh": 2, "trees": 4, "resect": 4, "homogenize": 8,
                                "stage_homogenize": 1}


def test_command_line_sweep(tmp_path):
    wd = _workdir(tmp_path, BASE)
    out = _snakemake(wd, "-n", "stage_grow", "--config",
                     "study={sweep: {growth.k_plus: [0.01, 0.02, 0.04]}}").stdout
    assert _job_counts(out)["grow"] == 3 and _job_counts(out)["homogenize"] == 2


def test_bad_config_stops_with_the_key(tmp_path):
    proc = _snakemake(_workdir(tmp_path, {"domain": {"kind": "cube"}}), "-n", check=False)
    assert proc.returncode != 0
    assert "'domain.kind' = \"cube\" is invalid" in proc.stderr + proc.stdout


def test_default_target_runs_the_implemented_steps_and_reruns_only_what_changed(tmp_path):
    """`all` builds the deepest implemented stage; a config edit reruns exactly the affected jobs."""
    wd = _workdir(tmp_path, dict(BASE, study={"sweep": {"growth.k_plus": [0.01, 0.02]}}))
    _snakemake(wd)                                           # `all`: the implemented stages
    run = wd / "results/default/mesh-base"
    for name in ("mesh.msh", "mesh.xdmf", "mesh.h5", "mesh.json",
                 "trees-base/trees.nc", "trees-base/trees.vtp", "trees-base/trees-statistics.md",
                 "trees-base/resect-base/trees.nc", "trees-base/resect-base/mesh.xdmf",
                 "trees-base/healthy/homogenize-base/homogenized.nc",
                 "trees-base/resect-base/homogenize-base/homogenized.nc",
                 "trees-base/healthy/homogenize-base/perfuse-base/perfusion.nc",
                 "trees-base/resect-base/homogenize-base/perfuse-base/perfusion.xdmf"):
        assert (run / name).exists(), name
    assert (wd / "results/default/logs/mesh-base/mesh.log").read_text().count("meshed disk") == 1
    assert (wd / "results/default/benchmarks/mesh-base/trees-base/trees.tsv").exists()
    assert "Nothing to be done" in _snakemake(wd, "-n").stdout

    def edit(section, values):
        """Change the config, list what would rerun, then bring the study up to date."""
        cfg = yaml.safe_load((wd / "config/config.yaml").read_text())
        cfg.setdefault(section, {}).update(values)
        (wd / "config/config.yaml").write_text(yaml.safe_dump(cfg))
        dry = _snakemake(wd, "-n")
        _snakemake(wd)
        return dry

    # a growth parameter touches neither the mesh nor the trees ...
    assert "Nothing to be done" in edit("growth", {"E": 6.0}).stdout
    # ... the resection reruns only the resection, the tree seed the trees and what follows ...
    assert _job_counts(edit("resection", {"inflow_factor": 3.0}).stdout) == {"resect": 1, "homogenize": 1, "perfuse": 1,
                                                                                 "all": 1}
    assert _job_counts(edit("homogenization", {"av_radius": 2.0}).stdout) == {"homogenize": 2, "perfuse": 2, "all": 1}
    assert _job_counts(edit("perfusion", {"degree": 1}).stdout) == {"perfuse": 2, "all": 1}
    assert _job_counts(edit("trees", {"seed": 2}).stdout) == {"trees": 1, "resect": 1, "homogenize": 2, "perfuse": 2,
                                                              "all": 1}
    # ... and a mesh parameter reruns everything from the mesh on
    out = edit("domain", {"mesh_size": 0.8}).stdout
    assert _job_counts(out) == {"mesh": 1, "trees": 1, "resect": 1, "homogenize": 2, "perfuse": 2, "all": 1}
    assert "params" in out.lower()
