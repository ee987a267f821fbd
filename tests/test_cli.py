"""The command line: help, validation errors, mesh outputs."""
import json
import re
import sys

import numpy as np
import pytest
import yaml

from liverstudy.cli import STEPS
from liverstudy.io.mesh_files import read_mesh


@pytest.mark.parametrize("step", list(STEPS) + ["config"])
def test_help(cli, step):
    proc = cli(step, "--help")
    assert proc.returncode == 0 and "--config" in proc.stdout and "--set" in proc.stdout


def test_step_inputs_are_required(cli, tmp_path):
    proc = cli("homogenize", "--out", tmp_path / "h.nc")
    assert proc.returncode == 2 and "--mesh" in proc.stderr and "--trees" in proc.stderr


@pytest.mark.parametrize("step", [s for s in STEPS if STEPS[s].inputs])
def test_unreadable_inputs_fail_naming_the_file_and_write_nothing(cli, tmp_path, step):
    dummy = tmp_path / "in.nc"
    dummy.write_text("x")
    args = [step, "--out", tmp_path / "out" / "result.nc"]
    for flag in STEPS[step].inputs:
        args += [f"--{flag}", dummy]
    proc = cli(*args)
    assert proc.returncode == 1 and "in.nc" in proc.stderr, proc.stderr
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
    import re
    import resource
    peak = float(re.search(r"step mesh: peak memory (\d+) MB", log.read_text()).group(1))
    assert 50 < peak <= resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 + 1   # the largest child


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


SMALL_TREES = ["--set", "trees.networks.supply.terminals=40", "--set", "trees.networks.drain.terminals=40",
               "--set", "trees.annealing.rounds=1"]


@pytest.fixture(scope="module")
def disk_mesh(tmp_path_factory):
    from conftest import run_cli
    out = tmp_path_factory.mktemp("mesh") / "mesh.msh"
    run_cli("mesh", "--set", "domain.mesh_size=1.0", "--out", out, check=True)
    return out


def test_trees_step_is_reproducible(cli, tmp_path, disk_mesh):
    import xarray as xr
    for name in ("a", "b"):
        cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", tmp_path / name / "trees.nc", check=True)
    with xr.open_dataset(tmp_path / "a/trees.nc") as a, xr.open_dataset(tmp_path / "b/trees.nc") as b:
        assert a.equals(b) and a.attrs["liverstudy_config_hash"] == b.attrs["liverstudy_config_hash"]
        assert a.attrs["supply_stat_n_terminals"] == 40
        assert a.attrs["drain_stat_murray_exponent_median"] == pytest.approx(3)
    assert (tmp_path / "a/trees.vtp").read_bytes() == (tmp_path / "b/trees.vtp").read_bytes()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "trees-statistics.csv", "trees-statistics.md", "trees.nc", "trees.vtp"]


@pytest.mark.parametrize("sets, code, message", [
    (["--set", "trees.networks.supply.root=[0, 30, 0]"], 1,
     "trees.networks.supply.root = [0.0, 30.0, 0.0] lies outside"),
    (["--set", "trees.networks.supply.terminals=0"], 2, "'trees.networks.supply.terminals' = 0 is invalid"),
    (["--set", "trees.networks.drain.kind=vein"], 2, "'trees.networks.drain.kind' = \"vein\" is invalid"),
    (["--set", "domain.kind=ellipsoid"], 1, "is 2D but domain.kind = ellipsoid is 3D"),
])
def test_trees_bad_input(cli, tmp_path, disk_mesh, sets, code, message):
    out = tmp_path / "t" / "trees.nc"
    proc = cli("trees", "--mesh", disk_mesh, *SMALL_TREES, *sets, "--out", out)
    assert proc.returncode == code and message in proc.stderr
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_homogenize_step_and_bad_input(cli, tmp_path, disk_mesh):
    import xarray as xr
    trees = tmp_path / "trees.nc"
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees, check=True)
    out = tmp_path / "h" / "homogenized.nc"
    cli("homogenize", "--mesh", disk_mesh, "--trees", trees, "--set", "homogenization.av_radius=2",
        "--out", out, check=True)
    with xr.open_dataset(out) as ds:
        assert ds["K_supply"].dims == ("cell", "i", "j") and ds["K_supply"].attrs["units"] == "mm3 s kg-1"
        assert float((ds["source_in"] * ds["cell_volume"]).sum()) == pytest.approx(80.0, rel=1e-12)
        assert ds.attrs["av_radius"] == 2.0 and "K_micro" not in ds.attrs    # a perfusion parameter
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "homogenized.h5", "homogenized.nc", "homogenized.png", "homogenized.xdmf"]
    bad = tmp_path / "bad"
    proc = cli("homogenize", "--mesh", disk_mesh, "--trees", trees, "--set", "homogenization.av_radius=0",
               "--out", bad / "h.nc")
    assert proc.returncode == 2 and "'homogenization.av_radius' = 0 is invalid" in proc.stderr
    notrees = tmp_path / "notrees.nc"
    xr.Dataset({"position": (("node", "xyz"), np.zeros((2, 3)))}).to_netcdf(notrees)
    proc = cli("homogenize", "--mesh", disk_mesh, "--trees", notrees, "--out", bad / "h.nc")
    assert proc.returncode == 1 and "missing variables parent" in proc.stderr
    ball = tmp_path / "ball" / "mesh.msh"
    cli("mesh", "--set", "domain.kind=ellipsoid", "--set", "domain.mesh_size=3", "--out", ball, check=True)
    proc = cli("homogenize", "--mesh", ball, "--trees", trees, "--out", bad / "h.nc")
    assert proc.returncode == 1 and "is 3D but --trees" in proc.stderr
    assert not bad.exists()


def test_a_front_door_from_python_gives_the_cli_result(cli, tmp_path, disk_mesh):
    """liverstudy.homogenize.step.run is what `liverstudy homogenize` calls: same files, same numbers."""
    import xarray as xr

    from liverstudy import config as lsconfig
    from liverstudy.homogenize import step
    from liverstudy.io.layout import HomogenizeOutputs
    trees = tmp_path / "trees.nc"
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees, check=True)
    cli("homogenize", "--mesh", disk_mesh, "--trees", trees, "--set", "homogenization.av_radius=2",
        "--out", tmp_path / "cli" / "homogenized.nc", check=True)
    cfg = lsconfig.load(None, ["homogenization.av_radius=2"])
    outs = step.run(cfg["homogenization"], disk_mesh, trees, tmp_path / "py" / "homogenized.nc")
    assert outs == HomogenizeOutputs.at(tmp_path / "py" / "homogenized.nc")
    assert sorted(p.name for p in (tmp_path / "py").iterdir()) == sorted(p.name for p in outs.paths())
    with xr.open_dataset(tmp_path / "cli" / "homogenized.nc") as a, xr.open_dataset(outs.coefficients) as b:
        assert a.equals(b)      # data and coordinates identical
        assert a.attrs["liverstudy_config_hash"] == b.attrs["liverstudy_config_hash"]


def test_every_step_writes_exactly_its_declared_outputs(cli, tmp_path, disk_mesh):
    from liverstudy.io.layout import ResectOutputs, TreesOutputs
    trees = TreesOutputs.at(tmp_path / "t" / "trees.nc")
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees.trees, check=True)
    assert sorted(p.name for p in trees.trees.parent.iterdir()) == sorted(p.name for p in trees.paths())
    cut = ResectOutputs.at(tmp_path / "r" / "trees.nc")
    cli("resect", "--mesh", disk_mesh, "--trees", trees.trees, "--set", "resection.plane={point: [3, 0, 0], "
        "normal: [1, 0, 0]}", "--out", cut.trees, check=True)
    assert sorted(p.name for p in cut.trees.parent.iterdir()) == sorted(p.name for p in cut.paths())


def test_sparse_trees_never_give_impossible_pressures(cli, tmp_path):
    """Disk h = 0.8, 500 + 500 terminals: some AVs hold no lower vessels. No source goes there; AV 1 mm is refused
    with a message naming the cells and the keys to change, AV 2 mm solves within the trees' pressures."""
    import xarray as xr
    sets = ["--set", "domain.mesh_size=0.8", "--set", "trees.networks.supply.terminals=500",
            "--set", "trees.networks.drain.terminals=500", "--set", "perfusion.degree=1"]
    mesh, trees = tmp_path / "mesh.msh", tmp_path / "trees.nc"
    cli("mesh", *sets, "--out", mesh, check=True)
    cli("trees", *sets, "--mesh", mesh, "--out", trees, check=True)
    for av in (1, 2):
        coeff = tmp_path / f"h{av}" / "homogenized.nc"
        cli("homogenize", *sets, "--set", f"homogenization.av_radius={av}", "--mesh", mesh, "--trees", trees,
            "--out", coeff, check=True)
        with xr.open_dataset(coeff) as h:
            empty = (h["beta_supply"] == 0).values
            assert np.all(h["source_in"].values[empty] == 0.0)
            assert float((h["source_in"] * h["cell_volume"]).sum()) == pytest.approx(80.0, rel=1e-12)
            assert h.attrs["cells_without_supply"] == int(empty.sum())
            if av == 1:
                assert empty.sum() > 0 and h.attrs["inflow_displaced_fraction"] > 0
        out = tmp_path / f"p{av}" / "perfusion.nc"
        proc = cli("perfuse", *sets, "--mesh", mesh, "--coefficients", coeff, "--out", out)
        if av == 1:
            assert proc.returncode == 1 and "outside the possible pressures [-0.4, 0.8] kPa" in proc.stderr
            assert re.search(r"\d+ cells hold no lower-hierarchy supplying", proc.stderr), proc.stderr
            assert "homogenization.av_radius" in proc.stderr and not out.parent.exists()
        else:
            assert proc.returncode == 0, proc.stderr
            with xr.open_dataset(out) as p:
                for c in ("supply", "micro", "drain"):
                    assert -0.4 <= float(p[f"p_{c}"].min()) and float(p[f"p_{c}"].max()) <= 0.8
                assert abs(p.attrs["mass_balance_relative"]) < 1e-10


def test_mismatched_inputs_and_impossible_cuts_are_refused(cli, tmp_path, disk_mesh):
    trees = tmp_path / "trees.nc"
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees, check=True)     # disk r = 10 mm
    small = tmp_path / "small" / "mesh.msh"
    cli("mesh", "--set", "domain.radius=5", "--set", "domain.mesh_size=1", "--out", small, check=True)
    out = tmp_path / "h" / "homogenized.nc"
    proc = cli("homogenize", "--mesh", small, "--trees", trees, "--out", out)
    assert proc.returncode == 1 and "was grown in another domain than --mesh" in proc.stderr
    import json
    summary = small.with_suffix(".json")                  # without the hash, the geometry still tells
    meta = json.loads(summary.read_text())
    summary.write_text(json.dumps({k: v for k, v in meta.items() if k != "domain_hash"}))
    proc = cli("homogenize", "--mesh", small, "--trees", trees, "--out", out)
    assert proc.returncode == 1 and "active terminals lie outside the bounding box of --mesh" in proc.stderr
    from liverstudy.io.forest_files import read_forest, write_forest
    forest = read_forest(trees)                   # same bounding box, but terminals in the corners, off the disk
    corner = forest.terminals()[:3]
    pos = forest.position.copy()
    pos[corner, :2] = [[9.5, 9.5], [-9.5, 9.5], [9.5, -9.5]]
    moved = tmp_path / "moved" / "trees.nc"
    write_forest(forest.replace(position=pos, attrs={k: v for k, v in forest.attrs.items() if k != "domain_hash"}),
                 moved)
    proc = cli("homogenize", "--mesh", disk_mesh, "--trees", moved, "--out", out)
    assert proc.returncode == 1 and "3 terminals lie outside --mesh" in proc.stderr, proc.stderr[-800:]
    cut = tmp_path / "r" / "trees.nc"
    proc = cli("resect", "--mesh", disk_mesh, "--trees", trees, "--set",
               "resection.plane={point: [30, 0, 0], normal: [1, 0, 0]}", "--out", cut)
    assert proc.returncode == 1 and "removes no cell of --mesh" in proc.stderr and "resection.plane" in proc.stderr
    assert not out.parent.exists() and not cut.parent.exists()


def test_a_mesh_too_large_is_refused_before_meshing(cli, tmp_path):
    out = tmp_path / "m" / "mesh.msh"
    proc = cli("mesh", "--set", "domain.kind=liver", "--set", "domain.mesh_size=0.4", "--out", out)
    assert proc.returncode == 1 and "would give about" in proc.stderr
    assert "domain.max_cells = 5,000,000" in proc.stderr
    assert not out.parent.exists()


def test_a_killed_run_s_temporary_folder_is_removed_by_the_next_run(cli, tmp_path):
    out = tmp_path / "m" / "mesh.msh"
    stale = out.parent / ".mesh.msh.partial-killed"
    stale.mkdir(parents=True)
    (stale / "mesh.msh").write_text("half")
    cli("mesh", "--set", "domain.mesh_size=2", "--out", out, check=True)
    assert sorted(p.name for p in out.parent.iterdir()) == ["mesh.h5", "mesh.json", "mesh.msh", "mesh.xdmf"]


@pytest.fixture
def full_disk(tmp_path):
    """A 64 kB tmpfs filled up (skipped where mounting is not allowed)."""
    import subprocess
    where = tmp_path / "full"
    where.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        with open(where / "filler", "wb") as fh:
            with pytest.raises(OSError):
                fh.write(b"\0" * (1 << 20))
                fh.flush()
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


def test_a_full_disk_is_named_and_leaves_nothing(cli, tmp_path, disk_mesh, full_disk):
    trees = tmp_path / "trees.nc"
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees, check=True)
    out = full_disk / "h" / "homogenized.nc"
    proc = cli("homogenize", "--mesh", disk_mesh, "--trees", trees, "--out", out)
    assert proc.returncode == 1 and f"cannot write {out}: no space left on device" in proc.stderr, proc.stderr
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]        # no partial file, no empty folder
    log = full_disk / "mesh.log"
    proc = cli("mesh", "--set", "domain.mesh_size=2", "--out", tmp_path / "m" / "mesh.msh", "--log", log)
    assert proc.returncode == 1 and f"cannot write log file {log}" in proc.stderr
    assert proc.stderr.count("Traceback") == 0


def test_a_disk_that_fills_up_during_the_write_still_ends_with_exit_1(cli, tmp_path, disk_mesh):
    """Disks that fill at different points of the write (netCDF header, data, XDMF/HDF5): exit 1 with the file
    named, or success; never a crash at shutdown (was exit 139), never a partial file."""
    import subprocess
    trees = tmp_path / "trees.nc"
    cli("trees", "--mesh", disk_mesh, *SMALL_TREES, "--out", trees, check=True)
    where = tmp_path / "small"
    where.mkdir()
    codes = []
    for size in ("24k", "96k", "160k", "240k", "320k"):
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode != 0:
            pytest.skip("cannot mount a tmpfs here (needs root)")
        try:
            out = where / "h" / "homogenized.nc"
            proc = cli("homogenize", "--mesh", disk_mesh, "--trees", trees, "--out", out)
            codes.append(proc.returncode)
            if proc.returncode:
                assert proc.returncode == 1 and f"cannot write {out}: no space left on device" in proc.stderr
                assert list(where.iterdir()) == []
        finally:
            subprocess.run(["umount", str(where)], check=True)
    assert 1 in codes


def test_a_3d_cut_remeshes_the_remnant_and_maps_its_cells_to_the_healthy_mesh(cli, tmp_path):
    """Ellipsoid 12 x 9 x 7 mm, 2 x 150 terminals, cut at x > 4 mm: the remnant is a new mesh with a flat cut face,
    its source_cells hold each remnant centroid, and the cut vessels end on the plane."""
    import json
    from liverstudy.io.forest_files import read_forest
    from liverstudy.io.mesh_files import read_mesh
    sets = ["--set", "domain.kind=ellipsoid", "--set", "domain.semi_axes=[12, 9, 7]",
            "--set", "domain.mesh_size=1.5", "--set", "trees.networks.supply.terminals=150",
            "--set", "trees.networks.drain.terminals=150",
            "--set", "trees.annealing.rounds=1"]
    mesh, trees, cut = tmp_path / "mesh.msh", tmp_path / "trees.nc", tmp_path / "r" / "trees.nc"
    cli("mesh", *sets, "--out", mesh, check=True)
    cli("trees", *sets, "--mesh", mesh, "--out", trees, check=True)
    cli("resect", *sets, "--set", "resection.plane={point: [4, 0, 0], normal: [1, 0, 0]}", "--mesh", mesh,
        "--trees", trees, "--out", cut, check=True)
    healthy, remnant = read_mesh(mesh), read_mesh(cut.parent / "mesh.msh")
    src = np.asarray(json.loads((cut.parent / "mesh.json").read_text())["source_cells"])
    assert len(src) == len(remnant.cells) and remnant.points[:, 0].max() == pytest.approx(4.0, abs=1e-9)
    assert np.sum(np.abs(remnant.points[:, 0] - 4.0) < 1e-9) > 20                  # a flat cut face
    x = healthy.points[healthy.cells[src]]
    lam = np.linalg.solve(np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1)), (remnant.centroids() - x[:, 0])[..., None])
    assert (1 - lam.sum(axis=1)).min() > -1e-9 and lam.min() > -1e-9
    f = read_forest(cut)
    assert f.position[:, 0].max() <= 4.0 and np.sum(np.abs(f.position[:, 0] - 4.0) < 1e-9) >= 2


@pytest.mark.parametrize("env,launched", [
    ({}, False),
    ({"OMPI_COMM_WORLD_SIZE": "2", "PMIX_RANK": "1"}, True),              # Open MPI's mpirun
    ({"PMI_SIZE": "1"}, True),                                            # MPICH's, one rank
    ({"PMIX_RANK": "0", "SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "1"}, False),   # srun -n1 (a SLURM job)
    ({"PMIX_RANK": "1", "SLURM_STEP_ID": "0", "SLURM_STEP_NUM_TASKS": "3"}, True),    # srun -n3
    ({"PMIX_RANK": "0"}, True)])                                          # another PMIx launcher
def test_which_environments_are_an_mpi_launch(monkeypatch, env, launched):
    from liverstudy import launch
    for v in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "SLURM_STEP_ID", "SLURM_STEP_NUM_TASKS"):
        monkeypatch.delenv(v, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert launch.launched_by_mpi() is launched


def test_ranks_restart_the_step_under_mpirun(cli, tmp_path, monkeypatch):
    """--ranks N becomes `mpirun -n N ... python -m liverstudy <the same arguments>`; N < 1 is refused."""
    from liverstudy import launch

    argv = ["grow", "--ranks", "3", "--config", "c.yaml", "--out", "g.nc"]
    assert launch.without_ranks(argv) == ["grow", "--config", "c.yaml", "--out", "g.nc"]
    assert launch.without_ranks(["perfuse", "--ranks=2", "--out", "p.nc"]) == ["perfuse", "--out", "p.nc"]
    cmd = launch.mpi_command(3, launch.without_ranks(argv))
    assert cmd[1:3] == ["-n", "3"] and cmd[-8:] == [sys.executable, "-m", "liverstudy", *argv[:1], *argv[3:]]
    assert "--bind-to" in cmd and cmd[cmd.index("--bind-to") + 1] == "none"
    # at least min_cells_per_rank cells per rank, never more ranks than asked for
    assert [launch.ranks_for(r, n, 20000) for r, n in ((2, 761), (2, 39999), (2, 40000), (4, 61000), (3, 10**6))] \
        == [1, 1, 2, 3, 3]
    proc = cli("perfuse", "--ranks", "0", "--mesh", tmp_path / "m.msh", "--coefficients", tmp_path / "c.nc",
               "--out", tmp_path / "p.nc")
    assert proc.returncode == 2 and "--ranks 0: at least 1" in proc.stderr
    monkeypatch.setenv("PATH", str(tmp_path))          # no mpirun
    launch._mpirun.cache_clear()
    with pytest.raises(launch.LaunchError, match="mpirun not found"):
        launch.mpi_command(2, ["grow"])
    launch._mpirun.cache_clear()
