import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")


def clean_mpi_env() -> dict:
    """Environment for a child ``mpirun``.

    MPI_Init in this process (DOLFINx imports mpi4py) setenv()s singleton variables in
    the C environment, which a child would inherit and which break a nested mpirun.
    ``os.environ`` is Python's snapshot from start-up, without them.
    """
    return dict(os.environ)


def run_cli(*args, cwd=None, check=False):
    """Run the installed ``liverstudy`` console script; returns CompletedProcess."""
    proc = subprocess.run([str(BIN / "liverstudy"), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"liverstudy {' '.join(map(str, args))} failed:\n{proc.stderr}")
    return proc


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(scope="session")
def root():
    return ROOT


def pytest_addoption(parser):
    parser.addoption("--slurm", action="store_true",
                     help="run the tests on a one-node SLURM cluster (tests/test_slurm.py; make test-slurm)")


def pytest_collection_modifyitems(config, items):
    skip_slurm = pytest.mark.skip(reason="needs --slurm: make test-slurm installs SLURM and runs them")
    for item in items:
        if "cli" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.subprocess)
        if "slurm" in item.keywords and not config.getoption("--slurm"):
            item.add_marker(skip_slurm)
