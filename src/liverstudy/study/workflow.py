"""What the Snakefile needs to know about a study: file paths, overrides and rerun parameters.

No science here: only which file of which run lives where, and which ``--set``
overrides a rule passes to the ``liverstudy`` CLI.
"""
from __future__ import annotations

from pathlib import Path

import yaml

from .. import config as lsconfig
from ..cli import STEPS
from ..io.layout import OUTPUTS
from ..resect.cut import ResectionError
from ..resect.plans import resection_of_run, resolve_cut
from . import resources as job_resources
from .code import code_version as module_code_version
from .sweep import HEALTHY, STAGES, Run, cli_sets, grid, sets_for

WILDCARD = {"mesh": "mesh", "trees": "trees", "resect": "resect", "homogenize": "homog",
            "perfuse": "perf", "grow": "grow"}

WILDCARD_CONSTRAINTS = {
    "mesh": r"mesh-[^/]+",
    "trees": r"trees-[^/]+",
    "resect": rf"{HEALTHY}|resect-[^/]+",
    "homog": r"homogenize-[^/]+",
    "perf": r"perfuse-[^/]+",
    "grow": r"grow-[^/]+",
}


def code_version(step: str) -> str:
    """Package version plus a hash of the source the step's front door imports (study.code)."""
    return module_code_version(f"liverstudy.{STEPS[step].module}")


class Study:
    """The runs of a resolved config and the paths of their files."""

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.name = cfg["study"]["name"]
        self.root = Path(cfg["study"]["results_dir"]) / self.name
        self.runs: list[Run] = grid(cfg)
        for run in self.runs:          # keys that must agree, for every swept combination, before any job
            run_cfg = lsconfig.apply_sets(cfg, run.values)
            where = f" (study run {run.values})" if run.values else ""
            if run.values:
                lsconfig.check_semantics(run_cfg, where)
            try:
                resolve_cut(run_cfg["resection"], run_cfg["domain"])
            except ResectionError as exc:
                raise lsconfig.ConfigError(f"invalid configuration{where}: {exc}") from None
            for step in job_resources.FEATURES:     # a job larger than a node stops the study before submission
                job_resources.check_node(step, self._estimate(step, run_cfg), run_cfg, where)
        self.base_config = self._write_base_config()

    def _write_base_config(self) -> Path:
        """The resolved config, stored under its hash (so rewriting it never touches mtimes)."""
        path = self.root / "config" / f"{lsconfig.config_hash(self.cfg)}.yaml"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(yaml.safe_dump(self.cfg, sort_keys=False))
            tmp.replace(path)
        return path

    # ------------------------------------------------------------------ patterns
    def pattern(self, step: str, filename: str | None = None, resect: str | None = None) -> str:
        """Path pattern with wildcards up to ``step`` (resect fixed to a value if given)."""
        parts = []
        for st, _ in STAGES:
            parts.append(resect if (st == "resect" and resect) else "{%s}" % WILDCARD[st])
            if st == step:
                break
        return str(self.root / "/".join(parts) / (filename or OUTPUTS[step].MAIN))

    def outputs(self, step: str, resect: str | None = None) -> dict[str, str]:
        """Every file the step writes (name -> path pattern), as the rule declares them."""
        if step in ("collect", "report"):
            main = self.study_file(OUTPUTS[step].MAIN)
        else:
            main = self.pattern(step, resect=resect)
        return {k: str(v) for k, v in OUTPUTS[step].at(main).files().items()}

    def directories(self, step: str) -> tuple[str, ...]:
        """Names of the step's outputs that are folders (declared with directory())."""
        return OUTPUTS[step].DIRECTORIES

    def log(self, step: str) -> str:
        return str(self.root / "logs" / Path(self.pattern(step)).relative_to(self.root)
                   .with_name(f"{step}.log"))

    def benchmark(self, step: str) -> str:
        return str(self.root / "benchmarks" / Path(self.pattern(step)).relative_to(self.root)
                   .with_name(f"{step}.tsv"))

    # ------------------------------------------------------------------ per job
    def sets(self, step: str, wildcards) -> str:
        folders = {st: wildcards[WILDCARD[st]] for st, _ in STAGES if WILDCARD[st] in wildcards.keys()}
        return cli_sets(sets_for(step, folders))

    def config_of(self, step: str, wildcards) -> dict:
        """The resolved config a job of ``step`` runs with (base config plus its folders' values)."""
        folders = {st: wildcards[WILDCARD[st]] for st, _ in STAGES if WILDCARD[st] in wildcards.keys()}
        return lsconfig.apply_sets(self.cfg, sets_for(step, folders))

    def params(self, step: str, wildcards) -> dict:
        """What a step's output depends on besides its input files: the config sections it takes and its code."""
        cfg = self.config_of(step, wildcards)
        sections = {s: lsconfig.without_execution_keys(s, cfg[s]) for s in STEPS[step].sections}
        if "resection" in sections:         # the selected plan only: a new plan reruns nothing that exists
            sections["resection"] = resection_of_run(cfg["resection"], cfg["domain"])
        return {"config": lsconfig.to_json(sections), "code": code_version(step)}

    def _estimate(self, step: str, cfg: dict, ranks: int = 1) -> job_resources.Estimate:
        return job_resources.estimate(step, cfg, n_runs=len(self.runs), ranks=ranks)

    def threads(self, step: str, most: int):
        """Threads of a job of ``step`` as a function of its wildcards: the MPI ranks it runs (``most``, bounded
        by perfusion.min_cells_per_rank on the run's estimated healthy cells), so a serial job leaves the other
        cores to other jobs."""
        return lambda w: job_resources.ranks_of(step, self.config_of(step, w), most)

    def resources(self, step: str) -> dict:
        """Snakemake resources of a job of ``step``: mem_mb [MB] and runtime [min] from the fitted model,
        times the attempt (a retried job asks for twice as much)."""
        def of(w, threads):
            cfg = self.config_of(step, w) if step not in ("collect", "report") else self.cfg
            return self._estimate(step, cfg, job_resources.ranks_of(step, cfg, threads))
        return {"mem_mb": lambda w, attempt, threads: of(w, threads).mem_mb * attempt,
                "runtime": lambda w, attempt, threads: of(w, threads).runtime_min * attempt}

    def branch_inputs(self, wildcards) -> dict[str, str]:
        """Mesh and trees of a branch: the originals for the healthy branch, the resected ones otherwise."""
        step = "trees" if wildcards["resect"] == HEALTHY else "resect"
        files = {"mesh": self.pattern("mesh") if step == "trees" else self.pattern("resect", "mesh.msh"),
                 "trees": self.pattern(step, "trees.nc")}
        return {k: v.format(**dict(wildcards.items())) for k, v in files.items()}

    # ------------------------------------------------------------------ targets
    def targets(self, step: str) -> list[str]:
        """Main output of ``step`` for every run (both branches for homogenize and perfuse)."""
        out = []
        branches = [None]
        if step in ("homogenize", "perfuse"):
            branches = [HEALTHY, None]
        for run in self.runs:
            for br in branches:
                folder = run.folder(step, resect=br)
                out.append(str(self.root / folder / OUTPUTS[step].MAIN))
        return list(dict.fromkeys(out))

    def study_file(self, name: str) -> str:
        return str(self.root / "study" / name)
