"""Provenance attributes carried by every output file (docs/design.md, "File contracts")."""
from __future__ import annotations

import functools
import platform
import subprocess
from pathlib import Path

from .. import __version__
from ..config import config_hash, to_json


@functools.lru_cache(maxsize=1)
def git_commit() -> str:
    """Commit of the source tree (with '-dirty' for local changes), or 'unknown'."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], check=True,
                             capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--", "."],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")


def attributes(step: str, step_config: dict) -> dict[str, str]:
    """Attributes naming the package version, commit, the step's resolved config and its hash."""
    return {
        "liverstudy_version": __version__,
        "liverstudy_git_commit": git_commit(),
        "liverstudy_step": step,
        "liverstudy_config": to_json(step_config),
        "liverstudy_config_hash": config_hash(step_config),
        "python": platform.python_version(),
    }
