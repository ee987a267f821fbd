"""The parameter sweep: the grid of runs, canonical path segments, per-step overrides.

A run's files live in nested folders, one per pipeline stage. A stage's folder name
holds only the swept keys of that stage's config section, so a step depends only on
the parameters it uses (the mesh is not rebuilt per averaging-volume radius), and a
value's folder name depends on that value alone (adding a value renames nothing)::

    results/<study>/mesh-base/trees-base/resect-base/homogenize-av_radius~1/perfuse-base/grow-k_plus~0.01/

Floats are written in their shortest round-trip positional form, so 1e-05 and 0.00001
give the same folder ``...~0.00001``.
"""
from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import config as lsconfig

#: pipeline stages in order, with the config section each one reads
STAGES: tuple[tuple[str, str], ...] = (
    ("mesh", "domain"),
    ("trees", "trees"),
    ("resect", "resection"),
    ("homogenize", "homogenization"),
    ("perfuse", "perfusion"),
    ("grow", "growth"),
)
SECTION = dict(STAGES)
STAGE_OF_SECTION = {sec: st for st, sec in STAGES}
HEALTHY = "healthy"     #: the resect segment of the unperturbed (reference) state
_SAFE = re.compile(r"^[A-Za-z0-9_.+-]+$")


def format_value(value) -> str:
    """Canonical, path-safe text of a swept value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise lsconfig.ConfigError(f"cannot sweep over non-finite value {v}")
        text = np.format_float_positional(v, unique=True, trim="-")
        if len(text) > 20:
            text = np.format_float_scientific(v, unique=True, trim="-", exp_digits=1)
        return text
    text = str(value)
    if not _SAFE.match(text):
        raise lsconfig.ConfigError(f"swept value {text!r} must match {_SAFE.pattern} to name a folder")
    return text


def _typed(key: str, value):
    """A swept value as the schema types it (numbers are floats for 'number' keys)."""
    value = lsconfig._coerce(key, value)
    t = lsconfig.key_schema(key).get("type")
    if t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    return value


def stage_of(key: str) -> str:
    return STAGE_OF_SECTION[key.split(".", 1)[0]]


def segment(stage: str, values: dict) -> str:
    """Folder name of ``stage`` for the swept values of that stage (dotted key -> value)."""
    own = {k: v for k, v in values.items() if stage_of(k) == stage}
    if not own:
        return f"{stage}-base"
    prefix = SECTION[stage] + "."
    parts = [f"{k.removeprefix(prefix)}~{format_value(_typed(k, v))}" for k, v in sorted(own.items())]
    return f"{stage}-" + ",".join(parts)


def parse_segment(stage: str, text: str) -> dict:
    """Inverse of :func:`segment`: dotted key -> typed value."""
    if text in (f"{stage}-base", HEALTHY):
        return {}
    if not text.startswith(f"{stage}-"):
        raise ValueError(f"folder {text!r} is not a {stage} folder")
    out = {}
    for part in text[len(stage) + 1:].split(","):
        short, raw = part.split("~", 1)
        key = f"{SECTION[stage]}.{short}"
        out[key] = _typed(key, raw)
    return out


def values_of_path(path) -> dict:
    """The swept values (dotted key -> typed value) encoded in the stage folders of a run's file path."""
    out = {}
    for part in Path(path).parts:
        stage = part.split("-", 1)[0]
        if stage in SECTION and part.startswith(f"{stage}-"):
            out.update(parse_segment(stage, part))
    return out


@dataclass(frozen=True)
class Run:
    """One point of the sweep grid: its swept values and folder per stage."""

    values: dict

    def segments(self) -> dict[str, str]:
        return {st: segment(st, self.values) for st, _ in STAGES}

    def folder(self, stage: str, resect: str | None = None) -> str:
        """Relative folder of ``stage`` (resect=HEALTHY for the unperturbed branch)."""
        seg = self.segments()
        parts = []
        for st, _ in STAGES:
            parts.append(resect if (st == "resect" and resect) else seg[st])
            if st == stage:
                return "/".join(parts)
        raise KeyError(stage)


def grid(cfg: dict) -> list[Run]:
    """All runs of the study: the full grid over ``study.sweep`` (one run if nothing is swept)."""
    sweep = cfg["study"]["sweep"]
    keys = list(sweep)
    runs = [Run(dict(zip(keys, combo))) for combo in itertools.product(*(sweep[k] for k in keys))]
    seen, unique = set(), []
    for r in runs:   # 1 and 1.0 in one list are the same run
        key = tuple(sorted(r.segments().items()))
        if key not in seen:
            seen.add(key)
            unique.append(r)
    return unique


def sets_for(stage: str, folders: dict[str, str]) -> dict:
    """Overrides (dotted key -> value) encoded in the folders of ``stage`` and its upstream stages."""
    out = {}
    for st, _ in STAGES:
        if st in folders:
            out.update(parse_segment(st, folders[st]))
        if st == stage:
            break
    return out


def cli_sets(values: dict) -> str:
    """``--set key=value`` arguments for a shell command."""
    return " ".join(f"--set {k}={format_value(_typed(k, v))}" for k, v in sorted(values.items()))
