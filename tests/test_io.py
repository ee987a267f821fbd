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
