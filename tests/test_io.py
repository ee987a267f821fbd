"""Conventions implemented once: atomic outputs, provenance, progress, seeding."""
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from liverstudy import config as lsconfig
from liverstudy.io.atomic import atomic_outputs, atomic_path
from liverstudy.logs import Progress, get_logger
from liverstudy.io.provenance import attributes
from liverstudy.seeding import rng


def test_atomic_outputs_appear_together(tmp_path):
    a, b = tmp_path / "x" / "f.xdmf", tmp_path / "x" / "f.h5"
    with atomic_outputs(a, b) as (ta, tb):
        ta.write_text("xdmf referencing f.h5")
        tb.write_text("data")
        assert not a.exists()
    assert a.read_text() == "xdmf referencing f.h5" and b.read_text() == "data"
    assert sorted(p.name for p in a.parent.iterdir()) == ["f.h5", "f.xdmf"]


def test_atomic_outputs_leave_nothing_on_failure(tmp_path):
    target = tmp_path / "out.nc"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("solver diverged")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FileNotFoundError, match="not written"):
        with atomic_outputs(tmp_path / "a.nc", tmp_path / "b.nc") as (ta, _):
            ta.write_text("only one")
    assert list(tmp_path.iterdir()) == []


def test_provenance_names_version_commit_and_config_hash():
    cfg = lsconfig.load(None)
    attrs = attributes("perfuse", {"perfusion": cfg["perfusion"]})
    assert attrs["liverstudy_step"] == "perfuse"
    assert json.loads(attrs["liverstudy_config"]) == {"perfusion": cfg["perfusion"]}
    assert attrs["liverstudy_config_hash"] == lsconfig.config_hash({"perfusion": cfg["perfusion"]})
    assert attrs["liverstudy_git_commit"] != ""
    assert all(isinstance(v, str) for v in attrs.values())   # netCDF attributes


def test_progress_reports_rate_and_eta(caplog):
    logger = get_logger("test")
    logger.propagate = True
    with caplog.at_level(logging.INFO, logger=logger.name):
        with Progress("swaps", 10, logger, interval=0.0, unit="swap") as p:
            for _ in range(10):
                p.update()
    last = caplog.records[-1].getMessage()
    assert last.startswith("swaps: 10/10 (100%)") and "swap/s" in last and "ETA 0.0 s" in last


def test_seeded_streams_are_reproducible_and_independent():
    a = rng(1, "terminals", "supply").random(5)
    assert np.array_equal(a, rng(1, "terminals", "supply").random(5))
    assert not np.array_equal(a, rng(1, "terminals", "drain").random(5))
    assert not np.array_equal(a, rng(2, "terminals", "supply").random(5))


def test_every_step_names_each_of_its_files_once():
    from dataclasses import fields

    from liverstudy.io.layout import OUTPUTS, GrowOutputs
    for step, cls in OUTPUTS.items():
        assert list(cls.NAMES) == [f.name for f in fields(cls)], step
        outs = cls.at(f"/r/{cls.MAIN}")
        assert outs.paths()[0] == Path(f"/r/{cls.MAIN}") and len({p.name for p in outs.paths()}) == len(cls.NAMES)
        assert set(cls.DIRECTORIES) <= set(cls.NAMES)
    g = GrowOutputs.at("/r/run1.nc")                      # siblings follow the --out stem
    assert g.volume_png == Path("/r/run1-volume.png") and g.remodelled_forest(46.0) == Path(
        "/r/remodelled-trees/trees-t46h.nc")


def test_write_errors_name_the_file_and_a_full_disk_but_leave_computations_alone(tmp_path, monkeypatch):
    import errno
    import shutil as sh
    from collections import namedtuple

    from liverstudy.io.atomic import write_error
    target = tmp_path / "out.nc"
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(sh, "disk_usage", lambda p: usage(10, 10, 0))
    solver = RuntimeError("perfusion solver cg/gamg failed")
    assert write_error(solver, target) is solver                     # not a write: unchanged
    full = write_error(RuntimeError("NetCDF: HDF error"), target)
    assert isinstance(full, OSError) and full.errno == errno.ENOSPC and f"cannot write {target}" in str(full)
    assert write_error(full, target) is full                         # nested writes say it once
    monkeypatch.setattr(sh, "disk_usage", lambda p: usage(10, 1, 1 << 30))
    denied = write_error(PermissionError(errno.EACCES, "Permission denied"), target)
    assert f"cannot write {target}: Permission denied" in str(denied)
    with pytest.raises(ValueError, match="not a write"):
        with atomic_outputs(target):
            raise ValueError("not a write")
    assert list(tmp_path.iterdir()) == []


ONE_RANK_FAILS = """
import sys
from pathlib import Path
from mpi4py import MPI
from liverstudy.io.atomic import atomic_outputs
comm = MPI.COMM_WORLD
out = Path(sys.argv[1])
try:
    with atomic_outputs(out, comm=comm) as (tmp,):
        if comm.rank == 1:
            raise ValueError("only rank 1 fails")
        comm.barrier()              # rank 0 waits in a collective call that rank 1 never joins
        tmp.write_text("x")
except ValueError:
    comm.Abort(1)                   # what liverstudy.cli does on a failed step under MPI
"""


def test_a_step_failing_on_one_rank_ends_the_mpi_job_instead_of_hanging(tmp_path):
    import subprocess
    import sys

    from conftest import clean_mpi_env
    script = tmp_path / "fail.py"
    script.write_text(ONE_RANK_FAILS)
    cmd = ["mpirun", "-n", "2", "--oversubscribe", sys.executable, str(script), str(tmp_path / "o.txt")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=clean_mpi_env())
    assert proc.returncode != 0
    assert not (tmp_path / "o.txt").exists()


# --------------------------------------------------------------------------- gmsh 2.2 ASCII reader

GMSH22 = """$MeshFormat
2.2 0 8
$EndMeshFormat
$PhysicalNames
1
3 7 "liver"
$EndPhysicalNames
$Nodes
6
10 0 0 0
11 1.5 0 0
13 0 2.25 0
14 0 0 3.125
20 1 1 1
21 -1 0.5 0.25
$EndNodes
$Elements
5
1 2 2 0 1 10 11 13
2 4 3 7 1 0 10 11 13 14
3 4 3 7 1 0 11 13 14 20
4 2 2 0 1 13 14 21
5 1 2 0 1 10 21
$EndElements
"""


def test_the_lean_gmsh_reader_gives_meshio_s_points_and_cells(tmp_path):
    """Against meshio: a hand-written file (node ids with gaps, physical names, element types interleaved, 2 and 3
    tags), meshes the mesh step writes in 2D and 3D; gmsh 4.1 and binary files are left to meshio."""
    import meshio
    from liverstudy.io.gmsh_ascii import read_gmsh22
    from liverstudy.io.mesh_files import read_mesh, write_mesh
    from liverstudy.mesh import generate

    hand = tmp_path / "hand.msh"
    hand.write_text(GMSH22)
    rng_ = np.random.default_rng(4)
    pts = rng_.uniform(size=(300, 3))
    own = {}
    for dim, mesh in ((2, generate.disk(5.0, 1.3)), (3, generate.ellipsoid((4.0, 3.0, 2.5), 1.7))):
        own[dim] = tmp_path / f"own{dim}.msh"
        write_mesh(mesh, own[dim], {})
    for path in (hand, own[2], own[3]):
        points, blocks = read_gmsh22(path)
        ref = meshio.read(path)
        assert np.array_equal(points, ref.points)
        want = {}
        for c in ref.cells:
            want.setdefault(c.type, []).append(c.data)
        assert sorted(blocks) == sorted(want)
        for k, v in want.items():
            assert np.array_equal(blocks[k], np.concatenate(v)), (path.name, k)
    assert np.array_equal(read_gmsh22(hand)[1]["tetra"], [[0, 1, 2, 3], [1, 2, 3, 4]])
    mesh = read_mesh(own[3])
    assert mesh.dim == 3 and mesh.cells.shape[1] == 4 and len(mesh.facets) > 0
    tets = meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3], [4, 5, 6, 7]]))])
    for fmt, binary in (("gmsh", False), ("gmsh22", True)):
        other = tmp_path / f"other-{fmt}-{binary}.msh"
        meshio.write(other, tets, file_format=fmt, binary=binary)
        assert read_gmsh22(other) is None
        assert np.array_equal(read_mesh(other).cells, [[0, 1, 2, 3], [4, 5, 6, 7]])


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("6\n10 0 0 0", "7\n10 0 0 0"), "announces 7 nodes"),
    (lambda t: t.replace("5\n1 2 2", "6\n1 2 2"), "announces 6 elements but holds 5"),
    (lambda t: t.replace("10 21\n", "10 99\n"), "node ids that are not in"),
    (lambda t: t.replace("$EndNodes", ""), "not closed"),
])
def test_a_broken_gmsh_file_is_an_error_naming_the_file_and_the_fault(tmp_path, edit, message):
    from liverstudy.io.mesh_files import MeshFileError, read_mesh
    bad = tmp_path / "bad.msh"
    bad.write_text(edit(GMSH22))
    with pytest.raises(MeshFileError, match=f"bad.msh.*{message}"):
        read_mesh(bad)
