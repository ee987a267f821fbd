"""What a job of each step needs: peak memory and wall time from a model fitted to measurements.

``benchmarks/resources.py`` runs studies at several sizes, reads Snakemake's benchmark files
(peak RSS, wall seconds) and fits, per step and dimension, ``y = c_0 + sum_i c_i x_i`` with
non-negative ``c`` (scipy's NNLS) on the size measures of :class:`Size`. The coefficients and the
measured points go to ``liverstudy/data/resources.json``; :func:`estimate` evaluates them on a
run's resolved config, times the ``resources`` section's safety factors.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import resources as importlib_resources
from pathlib import Path

import numpy as np

from ..mesh.build import estimated_cells

#: the fitted model shipped with the package (written by benchmarks/resources.py); a model fitted on
#: another machine (run the benchmark there) is used instead when this variable names its file
MODEL_FILE = "resources.json"
MODEL_ENV = "LIVERSTUDY_RESOURCES_MODEL"

#: P1 / P2 scalar dofs per cell of gmsh meshes (triangles: V/T = 0.5, E/T = 1.5; tetrahedra of the liver
#: at 40k cells: V/T = 0.21, (V + E)/T = 1.52; 1.58 at 14k, 1.43 at 216k)
DOFS_PER_CELL = {(2, 1): 0.5, (2, 2): 2.0, (3, 1): 0.21, (3, 2): 1.5}


def n_compartments(cfg: dict) -> int:
    """Perfusion compartments: three when lumped, else one per tree plus the microcirculation."""
    if cfg["homogenization"]["compartments"] == "lumped":
        return 3
    return len(cfg["trees"]["networks"]) + 1

#: which size measures each step's memory and time are fitted on
FEATURES = {
    "mesh": {"mem": ["cells"], "time": ["cells"]},
    # the forest's peak grows faster than its size: 8.6 kB per terminal at 96k terminals, 14 kB at 384k
    "trees": {"mem": ["terminals", "terminals_1_5", "cells"], "time": ["terminals", "terminals_1_5", "cells"]},
    "resect": {"mem": ["cells", "terminals"], "time": ["cells", "terminals"]},
    "homogenize": {"mem": ["cells", "terminals"], "time": ["cells", "terminals"]},
    "perfuse": {"mem": ["dofs"], "time": ["dofs"]},
    "grow": {"mem": ["dofs", "terminals"], "time": ["dof_steps"]},
    "collect": {"mem": ["runs"], "time": ["runs"]},
    "report": {"mem": ["runs"], "time": ["runs"]},
}


class ResourceError(ValueError):
    """A job would need more than a node has."""


@dataclass(frozen=True)
class Size:
    """The size measures of one run that memory and time scale with."""
    dim: int
    cells: float          # mesh cells (estimated from the domain's measure and mesh_size)
    terminals: float      # terminals of all trees
    dofs: float           # perfusion dofs, all compartments
    steps: float          # growth time steps
    runs: float           # runs of the study (collect, report)

    def features(self) -> dict[str, float]:
        f = asdict(self)
        f["terminals_1_5"] = self.terminals ** 1.5
        f["dof_steps"] = self.dofs * self.steps
        return f


@dataclass(frozen=True)
class Estimate:
    mem_mb: int
    runtime_min: int


def size_of(cfg: dict, n_runs: int = 1) -> Size:
    """Size measures of a run from its resolved config (no file is meshed)."""
    domain = cfg["domain"]
    dim = 2 if domain["kind"] == "disk" else 3
    surface_volume = _surface_volume(domain["surface"]) if domain["kind"] == "surface" else None
    cells = float(estimated_cells(domain, surface_volume))
    terminals = float(sum(n["terminals"] for n in cfg["trees"]["networks"].values()))
    dofs = cells * DOFS_PER_CELL[dim, cfg["perfusion"]["degree"]] * n_compartments(cfg)
    steps = float(math.ceil(cfg["growth"]["t_end_h"] / cfg["growth"]["dt_h"] - 1e-9))
    return Size(dim, cells, terminals, dofs, steps, float(n_runs))


@lru_cache(maxsize=16)
def _surface_volume(path: str) -> float:
    """Enclosed volume of a closed surface file [mm^3] (orientation-free)."""
    from ..mesh.surface import enclosed_volume
    from ..mesh.surface_files import read_surface
    try:
        points, triangles = read_surface(path, "mm")
    except Exception as exc:        # the mesh job would fail on it: say so before any job runs
        raise ResourceError(f"domain.surface = {path}: cannot read it to size the jobs: {exc}") from None
    return abs(enclosed_volume(points, triangles))


@lru_cache(maxsize=1)
def model() -> dict:
    """The fitted coefficients: {step: {"2d"|"3d": {"mem": {...}, "time": {...}}}}."""
    if os.environ.get(MODEL_ENV):
        text = Path(os.environ[MODEL_ENV]).read_text()
    else:
        text = importlib_resources.files("liverstudy").joinpath("data", MODEL_FILE).read_text()
    return json.loads(text)["model"]


def predict(fit: dict, features: dict[str, float]) -> float:
    """``c_0 + sum_i c_i x_i`` for one fitted quantity."""
    return fit["intercept"] + sum(c * features[name] for name, c in fit["coefficients"].items())


#: steps that run their rule's threads as MPI ranks (liverstudy.cli Step.mpi)
MPI_STEPS = ("perfuse", "grow")


def ranks_of(step: str, cfg: dict, threads: int) -> int:
    """MPI ranks a job of ``step`` runs on with ``threads`` (as the CLI bounds --ranks, on estimated cells)."""
    if step not in MPI_STEPS:
        return 1
    from ..launch import ranks_for
    return ranks_for(threads, int(size_of(cfg).cells), cfg["perfusion"]["min_cells_per_rank"])


def estimate(step: str, cfg: dict, n_runs: int = 1, fitted: dict | None = None, ranks: int = 1) -> Estimate:
    """Peak memory [MB] and wall time [min] a job of ``step`` asks for on ``cfg`` (one run's config); on
    ``ranks`` MPI ranks every further rank adds the fit's per-process part (its intercept: Python, DOLFINx)."""
    size = size_of(cfg, n_runs)
    fit = (fitted or model())[step][f"{size.dim}d"]
    factors = cfg["resources"]
    features = size.features()
    mem = (predict(fit["mem"], features) + (ranks - 1) * fit["mem"]["intercept"]) * factors["mem_factor"]
    minutes = predict(fit["time"], features) * factors["runtime_factor"] / 60.0
    return Estimate(mem_mb=max(factors["min_mem_mb"], int(math.ceil(mem))),
                    runtime_min=max(factors["min_runtime_min"], int(math.ceil(minutes))))


def check_node(step: str, est: Estimate, cfg: dict, where: str = "") -> None:
    """Stop before submission when ``est`` exceeds ``resources.node_mem_mb``."""
    node = cfg["resources"]["node_mem_mb"]
    if node is not None and est.mem_mb > node:
        raise ResourceError(
            f"rule {step}{where}: estimated peak memory {est.mem_mb:,} MB exceeds resources.node_mem_mb = "
            f"{node:,} MB (one node): use a coarser domain.mesh_size or fewer trees.networks.*.terminals, "
            f"or a profile with larger nodes")


def fit(points: list[dict], step: str, dim: int, quantity: str) -> dict:
    """Non-negative least squares of ``quantity`` ("mem" [MB] or "time" [s]) on the step's features,
    in relative terms (each residual divided by the measured value).

    ``points``: measured jobs, each ``{"step", "size": Size-as-dict, "mem_mb", "seconds"}``.
    """
    from scipy.optimize import nnls
    names = FEATURES[step][quantity]
    rows = [p for p in points if p["step"] == step and p["size"]["dim"] == dim]
    if not rows:
        raise ValueError(f"no measured {step} jobs in {dim}D")
    y = np.array([p["mem_mb" if quantity == "mem" else "seconds"] for p in rows])
    X = np.array([[1.0] + [Size(**p["size"]).features()[n] for n in names] for p in rows])
    W = X / y[:, None]                       # relative residuals: a 100 MB job counts as much as a 5 GB one
    scale = np.abs(W).max(axis=0)
    scale[scale == 0] = 1.0
    c, _ = nnls(W / scale, np.ones_like(y))
    c /= scale
    ratio = y / (X @ c)
    return {"intercept": float(c[0]), "coefficients": dict(zip(names, map(float, c[1:]))),
            "n_points": len(rows), "max_rel_error": float(np.max(np.abs(1.0 / ratio - 1.0))),
            "max_measured_over_fit": float(ratio.max())}


def write_model(points: list[dict], path: Path, machine: dict) -> dict:
    """Fit every step in each dimension measured and write the model file."""
    out: dict = {}
    for step in FEATURES:
        for dim in sorted({p["size"]["dim"] for p in points if p["step"] == step}):
            out.setdefault(step, {})[f"{dim}d"] = {q: fit(points, step, dim, q) for q in ("mem", "time")}
    path.write_text(json.dumps({"machine": machine, "model": out, "points": points}, indent=1))
    return out
