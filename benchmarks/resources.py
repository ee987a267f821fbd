"""Peak memory and wall time of every rule, measured at several sizes, and the model fitted to them.

Runs the whole workflow (Snakemake, workflow/profiles/default, 2 cores) on the default disk study
and on config/liver.yaml at three sizes each, with a short growth, then reads every job's
Snakemake benchmark file (max_rss [MB], s). Finished studies can be added with ``--include``
(e.g. results/liver-paper: 216k cells, 3 x 128k terminals). A job's memory is the larger of
Snakemake's sampled max_rss and the peak the step logs itself. Fits each rule's memory and time,
per dimension, with liverstudy.study.resources.fit and writes the model the workflow's rules
request from (src/liverstudy/data/resources.json), plus the points and fit errors as JSON.

    .venv/bin/python benchmarks/resources.py [--include results/liver-paper] [--quick]
        -> results/benchmarks/resources.json, src/liverstudy/data/resources.json
"""
import argparse
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import yaml
from _common import ROOT, machine, write

from liverstudy import config as lsconfig
from liverstudy.study import resources
from liverstudy.study.sweep import values_of_path

SNAKEMAKE = Path(sys.executable).parent / "snakemake"
MODEL = ROOT / "src" / "liverstudy" / "data" / resources.MODEL_FILE


def disk_case(mesh_size: float, terminals: int) -> dict:
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    cfg["study"] = {"name": f"disk-h{mesh_size}-n{terminals}", "sweep": {}}
    cfg["domain"]["mesh_size"] = mesh_size
    for net in cfg["trees"]["networks"].values():
        net["terminals"] = terminals
    cfg["growth"].update(t_end_h=6.0, output_times_h=[0.0, 6.0])
    return cfg


def liver_case(mesh_size: float, terminals: int, av_radius: float) -> dict:
    """config/liver.yaml with r_thresh scaled with the terminal count as there (r ~ N^-1/3).

    Coarse trees need wide AVs: at 1,000 terminals per tree and AV 5 mm two thirds of the cells
    see no small vessel, and CG + GAMG stalls at a relative residual of 4e-8."""
    cfg = yaml.safe_load((ROOT / "config" / "liver.yaml").read_text())
    cfg["study"] = {"name": f"liver-h{mesh_size}-n{terminals}", "sweep": {}}
    cfg["domain"]["mesh_size"] = mesh_size
    for net in cfg["trees"]["networks"].values():
        net["terminals"] = terminals
    cfg["homogenization"]["av_radius"] = av_radius
    cfg["homogenization"]["r_thresh"] = round(0.2 * (890782 / terminals) ** (1 / 3), 4)
    cfg["growth"].update(t_end_h=45.0, output_times_h=[0.0, 45.0])
    return cfg


CASES = [disk_case(0.8, 500), disk_case(0.4, 2000), disk_case(0.2, 8000),
         liver_case(10.0, 3000, 10.0), liver_case(8.5, 12000, 7.0), liver_case(7.0, 32000, 5.0)]
QUICK = [disk_case(0.8, 500), disk_case(0.5, 1000), liver_case(12.0, 2000, 10.0), liver_case(10.0, 3000, 10.0)]


def flat_model(path: Path) -> Path:
    """1 GB and 1 min for every job: what the measuring runs request (a local run does not enforce it)."""
    flat = {"intercept": 0.0, "coefficients": {}}
    model = {step: {d: {"mem": dict(flat, intercept=1000.0), "time": dict(flat, intercept=60.0)}
                    for d in ("2d", "3d")} for step in resources.FEATURES}
    path.write_text(json.dumps({"model": model}))
    return path


def run_study(cfg: dict, workdir: Path, model: Path) -> tuple[Path, float]:
    """The case's whole study through Snakemake (requesting from ``model``); its results folder and wall time."""
    workdir.mkdir(parents=True)
    shutil.copy(ROOT / "Snakefile", workdir / "Snakefile")
    shutil.copytree(ROOT / "workflow", workdir / "workflow")
    (workdir / "config").mkdir()
    (workdir / "config" / "config.yaml").write_text(yaml.safe_dump(cfg))
    t0 = time.perf_counter()
    env = dict(os.environ, **{resources.MODEL_ENV: str(model)})
    proc = subprocess.run([str(SNAKEMAKE), "--profile", str(ROOT / "workflow/profiles/default"), "--cores", "2"],
                          cwd=workdir, capture_output=True, text=True, env=env)
    if proc.returncode:
        raise SystemExit(f"{cfg['study']['name']} failed:\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}")
    return workdir / "results" / cfg["study"]["name"], time.perf_counter() - t0


def measured_jobs(study_dir: Path) -> list[dict]:
    """Every job's benchmark file in a finished study, with the size measures of its run."""
    base = lsconfig.load(next((study_dir / "config").glob("*.yaml")))
    n_runs = len(list((study_dir / "benchmarks").rglob("grow.tsv")))
    points = []
    for tsv in sorted((study_dir / "benchmarks").rglob("*.tsv")) + sorted((study_dir / "study").rglob("*.tsv")):
        step = tsv.stem
        if step not in resources.FEATURES:
            continue
        cfg = lsconfig.apply_sets(base, values_of_path(tsv.relative_to(study_dir)))
        with tsv.open() as f:
            row = next(csv.DictReader(f, delimiter="\t"))
        logged = _logged_peak(study_dir, tsv)
        points.append({"study": study_dir.name, "step": step, "file": str(tsv.relative_to(study_dir)),
                       "config": {s: cfg[s] for s in ("domain", "trees", "perfusion", "growth")},
                       "n_runs": n_runs, "size": asdict(resources.size_of(cfg, n_runs)),
                       "max_rss_sampled_mb": float(row["max_rss"]), "peak_logged_mb": logged,
                       "mem_mb": max(float(row["max_rss"]), logged or 0.0), "seconds": float(row["s"])})
    return points


def refit(earlier: Path, model: Path) -> None:
    old = json.loads(earlier.read_text())
    points = old["points"]
    for p in points:
        cfg = lsconfig.resolve(p["config"], source=f"{earlier}: {p['file']}")
        p["size"] = asdict(resources.size_of(cfg, p["n_runs"]))
    fitted = resources.write_model(points, model, old["machine"])
    print(f"wrote {model}")
    write("resources", {"studies": old["studies"], "refit_of": str(earlier), "model": fitted, "points": points})


PEAK = re.compile(r"step \w+: peak memory (\d+) MB")


def _logged_peak(study_dir: Path, tsv: Path) -> float | None:
    """The step's own peak RSS from its log (getrusage; Snakemake samples max_rss every 30 s only)."""
    rel = tsv.relative_to(study_dir)
    log = study_dir / (Path("logs", *rel.parts[1:]) if rel.parts[0] == "benchmarks" else
                       Path(rel.parts[0], "logs", *rel.parts[2:])).with_suffix(".log")
    found = PEAK.findall(log.read_text()) if log.exists() else []
    return float(found[-1]) if found else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--include", nargs="*", default=[], type=Path, help="finished study folders to add")
    ap.add_argument("--quick", action="store_true", help="small cases only (the test suite's check)")
    ap.add_argument("--model", type=Path, default=MODEL, help="where the fitted model goes")
    ap.add_argument("--refit", type=Path, help="no runs: refit the points of an earlier results/benchmarks/"
                                                 "resources.json, with their sizes recomputed by today's code")
    args = ap.parse_args()
    if args.refit:
        return refit(args.refit, args.model)
    points, studies = [], []
    with tempfile.TemporaryDirectory(prefix="liverstudy-resources-") as tmp:
        flat = flat_model(Path(tmp) / "flat-model.json")
        for i, cfg in enumerate(QUICK if args.quick else CASES):
            study_dir, seconds = run_study(cfg, Path(tmp) / f"case{i}", flat)
            jobs = measured_jobs(study_dir)
            studies.append({"study": cfg["study"]["name"], "wall_s": round(seconds, 1), "jobs": len(jobs)})
            print(f"{cfg['study']['name']}: {len(jobs)} jobs in {seconds:.0f} s", flush=True)
            points += jobs
    for folder in args.include:
        points += measured_jobs(folder)
        studies.append({"study": folder.name, "included": str(folder)})
    info = machine()
    model = resources.write_model(points, args.model, info)
    print(f"wrote {args.model}")
    write("resources", {"studies": studies, "model": model, "points": points})


if __name__ == "__main__":
    main()
