"""``python -m liverstudy`` and the ``liverstudy`` console script: the command line of :mod:`liverstudy.cli`."""
from __future__ import annotations

import logging
import os
import sys

from .cli import main


def entry() -> None:
    """Run the command line, then exit without the interpreter's shutdown: on a full disk the HDF5 library can
    crash there (exit 139) after the step has finished or given its message. Every output is closed and renamed
    by then; logs and streams are flushed and MPI is finalised here."""
    code = main()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        mpi.COMM_WORLD.Barrier()
        mpi.Finalize()
    os._exit(code)


if __name__ == "__main__":
    entry()
