"""Atomic outputs: write under a hidden temporary folder, rename into place on success."""
from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from pathlib import Path

#: below this much free space a failed write is reported as a full disk
FULL_DISK_BYTES = 1 << 20


def _created_dirs(path: Path) -> list[Path]:
    """The missing ancestors of ``path`` (and itself), outermost first: what mkdir(parents=True) creates."""
    missing = []
    while not path.exists():
        missing.append(path)
        path = path.parent
    return missing[::-1]


def write_error(exc: BaseException, target: Path) -> BaseException:
    """The error to report for a failed write of ``target``: the file and the OS reason, a full disk named."""
    if not isinstance(exc, OSError) and not any(w in str(exc) for w in ("HDF", "NetCDF")):
        return exc                                   # a computation that failed, not a write
    if isinstance(exc, OSError) and str(exc).startswith(f"[Errno {exc.errno}] cannot write "):
        return exc                                   # already said (a nested atomic write)
    while target.parent.name.startswith(".") and ".partial-" in target.parent.name:
        target = target.parent.parent / target.name          # name the file where it was going, not its temporary
    where = target.parent if target.parent.exists() else Path(target.anchor or ".")
    try:
        free = shutil.disk_usage(where).free
    except OSError:
        free = None
    if (free is not None and free < FULL_DISK_BYTES) or getattr(exc, "errno", None) == errno.ENOSPC:
        return OSError(errno.ENOSPC, f"cannot write {target}: no space left on device ({free} bytes free; {exc})")
    if isinstance(exc, OSError) and str(target) not in str(exc):
        return OSError(exc.errno, f"cannot write {target}: {exc.strerror or exc}")
    return exc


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
    created: list[Path] = []
    if rank == 0:
        for t in targets:
            created += [d for d in _created_dirs(t.parent) if d not in created]
            t.parent.mkdir(parents=True, exist_ok=True)
        for stale in targets[0].parent.glob(f".{targets[0].name}.partial-*"):
            shutil.rmtree(stale, ignore_errors=True)
        tmpdir = tempfile.mkdtemp(prefix=f".{targets[0].name}.partial-", dir=targets[0].parent)
    if comm is not None and comm.size > 1:
        tmpdir = comm.bcast(tmpdir, root=0)
    tmpdir = Path(tmpdir)
    ok = raised = False
    try:
        tmps = [tmpdir / t.name for t in targets]
        try:
            yield tmps
        except (OSError, RuntimeError) as exc:      # NetCDF/HDF5 report a full disk as a RuntimeError
            raised = True
            err = write_error(exc, targets[0])
            if err is exc:
                raise
            raise err from exc
        except BaseException:
            raised = True
            raise
        ok = True
    finally:
        # a rank that failed does not wait for the others (they may be inside another collective call): it
        # exits, and mpirun ends the job
        if comm is not None and comm.size > 1 and not raised:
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
                if not ok:                           # leave no empty folders behind either
                    for d in reversed(created):
                        with contextlib.suppress(OSError):
                            d.rmdir()


def _mpi_land():
    from mpi4py import MPI
    return MPI.LAND


@contextlib.contextmanager
def atomic_path(target: str | Path):
    """Single-file form of :func:`atomic_outputs`."""
    with atomic_outputs(target) as (tmp,):
        yield tmp
