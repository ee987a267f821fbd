"""What the Snakefile needs to know about a study: file paths, overrides and rerun parameters.

No science here: only which file of which run lives where, and which ``--set``
overrides a rule passes to the ``liverstudy`` CLI.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import yaml

from .. import __version__
from .. import config as lsconfig
from .sweep import HEALTHY, STAGES, Run, cli_sets, grid, sets_for

PACKAGE_DIR = Path(__file__).resolve().parents[1]

#: library code each step's output depends on, beyond its inputs (for rerun detection)
STEP_CODE = {
    "mesh": ("mesh",),
    "trees": ("trees",),
    "resect": ("resect", "trees"),
    "homogenize": ("homogenize",),
    "perfuse": ("perfuse", "fem"),
    "grow": ("grow", "perfuse", "fem", "trees"),
    "collect": ("analysis",),
    "report": ("analysis",),
}

#: the main output file of each step inside its folder
OUTPUT = {
    "mesh": "mesh.msh",
    "trees": "trees.nc",
    "resect": "trees.nc",
    "homogenize": "homogenized.nc",
    "perfuse": "perfusion.nc",
    "grow": "growth.nc",
}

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
    """Package version plus a hash of the step's library source, so a code change reruns it."""
    h = hashlib.sha256()
    for sub in STEP_CODE[step]:
        for f in sorted((PACKAGE_DIR / sub).rglob("*.py")):
            h.update(f.relative_to(PACKAGE_DIR).as_posix().encode())
            h.update(f.read_bytes())
    return f"{__version__}+{h.hexdigest()[:12]}"


class Study:
    """The runs of a resolved config and the paths of their files."""

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.name = cfg["study"]["name"]
        self.root = Path(cfg["study"]["results_dir"]) / self.name
        self.runs: list[Run] = grid(cfg)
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
        return str(self.root / "/".join(parts) / (filename or OUTPUT[step]))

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

    def params(self, step: str, wildcards) -> dict:
        """What a step's output depends on besides its input files: its section and its code."""
        folders = {st: wildcards[WILDCARD[st]] for st, _ in STAGES if WILDCARD[st] in wildcards.keys()}
        cfg = lsconfig.apply_sets(self.cfg, sets_for(step, folders))
        section = dict(STAGES).get(step)
        return {"config": lsconfig.to_json(cfg[section]) if section else "",
                "code": code_version(step)}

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
                out.append(str(self.root / folder / OUTPUT[step]))
        return list(dict.fromkeys(out))

    def study_file(self, name: str) -> str:
        return str(self.root / "study" / name)
