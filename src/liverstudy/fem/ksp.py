"""Names of PETSc Krylov solver outcomes, for messages a person can read."""
from __future__ import annotations

from petsc4py import PETSc

_NAMES = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int) and k.isupper()}


def reason_name(code: int) -> str:
    """PETSc's name of a KSP converged/diverged reason with its code, e.g. -3 -> 'DIVERGED_MAX_IT (-3)'."""
    return f"{_NAMES.get(code, 'reason')} ({code})"
