"""Shared by the benchmark scripts: machine description, timing, JSON output."""
from __future__ import annotations

import json
import os
import platform
import resource
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: where the JSON (and PNG) files go; the test suite points it at a temporary folder
OUT_DIR = Path(os.environ.get("LIVERSTUDY_BENCHMARK_DIR", ROOT / "results" / "benchmarks"))


def machine() -> dict:
    import dolfinx
    import gmsh
    import numpy

    import liverstudy
    from liverstudy.io.provenance import git_commit
    try:
        os_name = dict(line.strip().split("=", 1) for line in open("/etc/os-release")
                       if "=" in line).get("PRETTY_NAME", "").strip('"')
    except OSError:
        os_name = platform.platform()
    return {
        "host": platform.node(), "os": os_name, "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "memory_gib": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1),
        "python": platform.python_version(), "numpy": numpy.__version__,
        "dolfinx": dolfinx.__version__, "gmsh": gmsh.__version__,
        "liverstudy": liverstudy.__version__, "git_commit": git_commit(),
    }


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far [MiB]."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@contextmanager
def timer(record: dict, key: str = "seconds"):
    t0 = time.perf_counter()
    yield
    record[key] = round(time.perf_counter() - t0, 4)


def write(name: str, results: dict) -> Path:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    path = OUT_DIR / f"{name}.json"
    path.write_text(json.dumps({"benchmark": name, "machine": machine(), **results}, indent=2))
    print(f"wrote {path}")
    return path
