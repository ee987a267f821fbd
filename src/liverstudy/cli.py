"""The ``liverstudy`` command line: one subcommand per pipeline step.

    liverstudy <step> --config FILE [--set dotted.key=value ...] [inputs] --out PATH

Each subcommand resolves the config, checks its input files exist and calls the step's front door,
``liverstudy.<step>.step.run(<config sections>, <inputs>, out)``. A problem the user can fix ends with
one message naming the key or file, exit status 2 (configuration) or 1 (inputs, solver), no output.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import resource
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from . import __version__
from . import config as lsconfig
from . import launch
from .io.mesh_files import read_summary
from .logs import get_logger, log_failure, quiet_other_ranks, setup_logging

log = get_logger("cli")


@dataclass(frozen=True)
class Step:
    """A subcommand: its front-door module, the config sections it takes and its input files."""

    module: str                          # below liverstudy, holding run(*sections, **inputs, out=...)
    sections: tuple[str, ...]
    inputs: dict[str, str]               # --flag -> keyword of run()
    help: str
    options: tuple = field(default=())   # (flag, type, help) of optional arguments passed to run()
    mpi: bool = False                    # runs on --ranks N MPI ranks (DOLFINx steps)


STEPS = {
    "mesh": Step("mesh.step", ("domain",), {},
                 "gmsh mesh of the domain: .msh plus .xdmf/.h5 for DOLFINx and ParaView, .json summary"),
    "trees": Step("trees.step", ("domain", "trees"), {"mesh": "mesh"},
                  "power-optimal, non-intersecting vascular trees in the mesh: trees.nc (+ .vtp, statistics)",
                  options=(("threads", int, "run up to N tree optimisation steps at once, one thread per tree "
                            "(default 1; the forest does not depend on N)"),)),
    "resect": Step("resect.step", ("domain", "resection"), {"mesh": "mesh", "trees": "trees"},
                   "cut mesh and trees by resection.plane, orphans, redistributed flow: trees.nc, mesh.msh"),
    "homogenize": Step("homogenize.step", ("homogenization",), {"mesh": "mesh", "trees": "trees"},
                       "averaged permeabilities, perfusion coefficients, sources and sinks: homogenized.nc"),
    "perfuse": Step("perfuse.step", ("perfusion",), {"mesh": "mesh", "coefficients": "coefficients"},
                    "three-compartment Darcy pressures, flow densities and velocities: perfusion.nc", mpi=True),
    "grow": Step("grow.step", ("domain", "growth", "perfusion"),
                 {"mesh": "mesh", "trees": "trees", "coefficients": "coefficients", "reference": "reference"},
                 "poroelastic growth against the healthy reference: growth.nc, PNGs, summary, remodelled trees",
                 mpi=True),
    "collect": Step("analysis.collect", ("study",), {"inputs": "inputs"},
                    "gather the growth runs into study.nc (one dimension per swept key, time_h, step, bin)"),
    "report": Step("analysis.report", ("study", "resection", "report", "growth"), {"study": "study_file"},
                   "Markdown/CSV comparison table, sensitivity analysis, 0D baseline and PNG plots of the study"),
    "calibrate": Step("grow.calibrate_step", ("growth",), {},
                      "fit k_plus, m_plus of the growth law to regeneration data: calibration.json (+ .png)",
                      options=(("data", Path, "time_h, percent_of_preoperative|relative_mass[, group] table "
                                "(default: the shipped Aoki et al. 2011 donor data)"),
                               ("group", str, "rows of this group only (default: the first group)"),
                               ("f0", float, "remnant mass fraction at t = 0 (default: fitted)"))),
}

INPUT_HELP = {
    "mesh": "mesh file from `liverstudy mesh` or `resect` (.msh)",
    "trees": "forest file from `liverstudy trees` or `resect` (trees.nc)",
    "coefficients": "coefficients file from `liverstudy homogenize` (homogenized.nc)",
    "reference": "healthy (pre-perturbation) perfusion file (perfusion.nc)",
    "inputs": "growth files of all runs, in their study folders (growth.nc ...)",
    "study": "study file from `liverstudy collect` (study.nc)",
}


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML config (default: all schema defaults)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="sets",
                   help="override one dotted key, value parsed as YAML (repeatable)")
    p.add_argument("--log", metavar="FILE", help="also append the log to FILE")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="liverstudy", description=__doc__.split("\n\n")[0])
    ap.add_argument("--version", action="version", version=f"liverstudy {__version__}")
    sub = ap.add_subparsers(dest="step", required=True, metavar="STEP")
    for name, step in STEPS.items():
        p = sub.add_parser(name, help=f"{name} step ({step.help})", description=f"liverstudy {name}: {step.help}")
        _common(p)
        for flag in step.inputs:
            p.add_argument(f"--{flag}", required=True, nargs="*" if flag == "inputs" else None, metavar="PATH",
                           type=Path, help=INPUT_HELP[flag])
        for flag, typ, text in step.options:
            p.add_argument(f"--{flag}", type=typ, help=text)
        if step.mpi:
            p.add_argument("--ranks", type=int, default=1, metavar="N",
                           help="run on N MPI ranks (restarts the step under mpirun; default 1)")
        p.add_argument("--out", required=True, metavar="PATH", type=Path, help="main output file")
    p = sub.add_parser("config", help="print the resolved configuration (defaults filled, validated)",
                       description="Print the resolved configuration as YAML.")
    _common(p)
    return ap


def run_step(name: str, cfg: dict, args: argparse.Namespace):
    """Check the inputs exist, then call the step's front door; returns its outputs dataclass."""
    step = STEPS[name]
    inputs = {kw: getattr(args, flag) for flag, kw in step.inputs.items()}
    for flag, kw in step.inputs.items():
        for path in inputs[kw] if isinstance(inputs[kw], list) else [inputs[kw]]:
            if not path.exists():
                raise FileNotFoundError(f"--{flag}: file not found: {path}")
    options = {flag: getattr(args, flag) for flag, _, _ in step.options}
    module = importlib.import_module(f"liverstudy.{step.module}")
    log.info("liverstudy %s: step %s", __version__, name)
    outputs = module.run(*(cfg[s] for s in step.sections), **inputs, **options, out=args.out)
    log.info("step %s: peak memory %.0f MB%s", name, peak_memory_mb(), _of_ranks())
    return outputs


def peak_memory_mb() -> float:
    """Peak resident memory of this process [MB] (Snakemake's benchmark files sample every 30 s and miss
    short peaks)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0      # kB on Linux


def _of_ranks() -> str:
    if not launch.launched_by_mpi():
        return ""
    from mpi4py import MPI
    return f" on rank {MPI.COMM_WORLD.rank} of {MPI.COMM_WORLD.size}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parser().parse_args(argv)
    if getattr(args, "ranks", 1) < 1:
        sys.stderr.write(f"liverstudy {args.step}: --ranks {args.ranks}: at least 1\n")
        return 2
    try:
        setup_logging(args.log)
    except OSError as exc:
        sys.stderr.write(f"liverstudy {args.step}: cannot open log file {args.log}: {exc}\n")
        return 1
    if getattr(args, "ranks", 1) > 1 and not launch.launched_by_mpi():
        ranks = _ranks_for_mesh(args)
        if ranks > 1:
            try:
                cmd = launch.mpi_command(ranks, launch.without_ranks(argv))
            except launch.LaunchError as exc:
                sys.stderr.write(f"liverstudy {args.step}: {exc}\n")
                return 1
            logging.shutdown()
            sys.stdout.flush()
            os.execv(cmd[0], cmd)
    if launch.launched_by_mpi():
        from mpi4py import MPI
        quiet_other_ranks(MPI.COMM_WORLD)
        if getattr(args, "ranks", 1) > 1 and MPI.COMM_WORLD.size != args.ranks:
            log.warning("--ranks %d ignored: already started by an MPI launcher on %d rank(s)", args.ranks,
                        MPI.COMM_WORLD.size)
    code, failure = _run(args), log_failure()
    if failure:
        sys.stderr.write(f"liverstudy {args.step}: {failure}\n")
    code = code or (1 if failure else 0)
    if code and launch.launched_by_mpi():
        from mpi4py import MPI
        if MPI.COMM_WORLD.size > 1:         # the other ranks may wait in a collective call: end them all
            logging.shutdown()
            sys.stderr.flush()
            MPI.COMM_WORLD.Abort(code)
    return code


def _ranks_for_mesh(args: argparse.Namespace) -> int:
    """--ranks N bounded by perfusion.min_cells_per_rank on the --mesh (1 where the config or mesh is unreadable:
    the step itself then names the problem)."""
    try:
        cfg = lsconfig.load(args.config, args.sets)
        n_cells = int(read_summary(args.mesh)["summary"]["n_cells"])
    except (lsconfig.ConfigError, OSError, KeyError, ValueError):
        return 1
    ranks = launch.ranks_for(args.ranks, n_cells, cfg["perfusion"]["min_cells_per_rank"])
    if ranks < args.ranks:
        log.info("--ranks %d: %d rank(s) for %d cells (perfusion.min_cells_per_rank = %d)", args.ranks, ranks,
                 n_cells, cfg["perfusion"]["min_cells_per_rank"])
    return ranks


def _run(args: argparse.Namespace) -> int:
    sys.unraisablehook = lambda u: log.debug("ignored in %s: %s", u.object, u.exc_value)   # after a failed write
    try:
        cfg = lsconfig.load(args.config, args.sets)
        if args.step == "config":
            sys.stdout.write(yaml.safe_dump(cfg, sort_keys=False))
        else:
            run_step(args.step, cfg, args)
    except lsconfig.ConfigError as exc:
        log.error("%s", exc)
        return 2
    except (ValueError, RuntimeError, OSError) as exc:
        log.error("%s failed: %s", args.step, exc)
        return 1
    return 0
