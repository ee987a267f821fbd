"""``liverstudy perfuse|grow --ranks N``: the step re-started on N MPI ranks.

A rule passes its ``threads`` as ``--ranks`` (workflow/rules/perfuse.smk, grow.smk), so
Snakemake's core count decides the ranks and no rule knows about MPI.
"""
from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys


class LaunchError(RuntimeError):
    """No MPI launcher for a step asked to run on more than one rank."""


@functools.lru_cache(maxsize=None)
def _mpirun() -> tuple[str, bool]:
    """Path of ``mpirun`` and whether it is Open MPI's."""
    exe = shutil.which("mpirun")
    if exe is None:
        raise LaunchError("--ranks: mpirun not found on PATH: install openmpi-bin (make setup does), or run on "
                          "one rank (snakemake --set-threads perfuse=1 grow=1)")
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    return exe, "Open MPI" in version


def ranks_for(requested: int, n_cells: int, min_cells_per_rank: int) -> int:
    """Ranks for a mesh of ``n_cells``: at most ``requested``, each with at least ``min_cells_per_rank`` cells."""
    return max(1, min(requested, n_cells // min_cells_per_rank))


def launched_by_mpi() -> bool:
    """Started by mpirun (Open MPI, MPICH), or as one of several tasks of a PMIx launch such as srun. A
    one-task srun step, the way SLURM executors start every job, sets PMIX_RANK too but launches no MPI job:
    --ranks then starts mpirun inside it."""
    if "OMPI_COMM_WORLD_SIZE" in os.environ or "PMI_SIZE" in os.environ:
        return True
    if "PMIX_RANK" in os.environ:
        return os.environ.get("SLURM_STEP_NUM_TASKS") != "1"
    return False


def mpi_command(ranks: int, argv: list[str]) -> list[str]:
    """``mpirun`` command line that runs ``python -m liverstudy <argv>`` on ``ranks`` ranks.

    Ranks are not bound to cores: two jobs Snakemake runs side by side would otherwise both be
    pinned to the first cores. Snakemake's ``--cores`` already bounds the ranks of all jobs, so
    Open MPI's slot count is not checked again (--oversubscribe), and waiting ranks yield the core
    (mpi_yield_when_idle) rather than spin against other jobs; as root it needs --allow-run-as-root.
    """
    exe, openmpi = _mpirun()
    if openmpi:
        flags = ["--bind-to", "none", "--oversubscribe", "--mca", "mpi_yield_when_idle", "1"]
        flags += ["--allow-run-as-root"] if os.geteuid() == 0 else []
    else:                                # MPICH / Intel MPI (hydra)
        flags = ["-bind-to", "none"]
    return [exe, "-n", str(ranks), *flags, sys.executable, "-m", "liverstudy", *argv]


def without_ranks(argv: list[str]) -> list[str]:
    """``argv`` without its ``--ranks N`` / ``--ranks=N``."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--ranks":
            skip = True
        elif not a.startswith("--ranks="):
            out.append(a)
    return out
