"""Atomic outputs: write under a hidden temporary folder, rename into place on success."""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_outputs(*targets: str | Path, comm=None):
    """Yield one temporary path per target; rename them onto the targets only on success.

    The temporary files keep the targets' names (inside a hidden folder next to the
    first target), so writers that pick the format by extension, or that reference a
    sibling file by name (XDMF and its .h5), work unchanged. If the block raises, or a
    target was not written, nothing is left behind. With an MPI ``comm`` every rank gets
    the same temporary folder (for collective writers) and rank 0 does the renaming.
    A target may be a folder (the block creates it at its temporary path): it replaces the
    old folder as a whole. Temporary folders that a killed earlier run of the same outputs
    left behind are removed first.
    """
    targets = [Path(t) for t in targets]
    if len({t.name for t in targets}) != len(targets):
        raise ValueError("atomic_outputs needs targets with distinct file names")
    rank = comm.rank if comm is not None else 0
    tmpdir = None
    if rank == 0:
        for t in targets:
            t.parent.mkdir(parents=True, exist_ok=True)
        for stale in targets[0].parent.glob(f".{targets[0].name}.partial-*"):
            shutil.rmtree(stale, ignore_errors=True)
        tmpdir = tempfile.mkdtemp(prefix=f".{targets[0].name}.partial-", dir=targets[0].parent)
    if comm is not None and comm.size > 1:
        tmpdir = comm.bcast(tmpdir, root=0)
    tmpdir = Path(tmpdir)
    ok = False
    try:
        tmps = [tmpdir / t.name for t in targets]
        yield tmps
        ok = True
    finally:
        if comm is not None and comm.size > 1:
            ok = comm.allreduce(ok, op=_mpi_land())
        try:
            if rank == 0 and ok:
                missing = [str(t) for tmp, t in zip(tmps, targets) if not tmp.exists()]
                if missing:
                    raise FileNotFoundError(f"outputs not written: {', '.join(missing)}")
                for tmp, t in zip(tmps, targets):
                    if tmp.is_dir() and t.is_dir():
                        shutil.rmtree(t)
                    os.replace(tmp, t)
        finally:
            if rank == 0:
                shutil.rmtree(tmpdir, ignore_errors=True)


def _mpi_land():
    from mpi4py import MPI
    return MPI.LAND


@contextlib.contextmanager
def atomic_path(target: str | Path):
    """Single-file form of :func:`atomic_outputs`."""
    with atomic_outputs(target) as (tmp,):
        yield tmp
