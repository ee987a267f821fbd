"""The DOLFINx mesh of a mesh (or resect) step's output, for the steps that solve."""
from __future__ import annotations

from pathlib import Path

from ..fem import compat
from .inputs import InputError, dolfinx_mesh_path


def read_dolfinx_mesh(mesh_path: Path, comm):
    """The DOLFINx mesh of the XDMF/HDF5 pair beside ``mesh.msh``; an unreadable pair is named."""
    xdmf = dolfinx_mesh_path(mesh_path)
    try:
        return compat.read_mesh(xdmf, comm)
    except RuntimeError as exc:
        raise InputError(f"--mesh {mesh_path}: cannot read {xdmf.name} / {xdmf.with_suffix('.h5').name} beside it "
                         f"({exc}); rerun the step that wrote it") from None
