"""Every file each step writes, named once: the step modules write them, the rules declare them.

``XOutputs.at(main)`` gives the paths of all files of step X from its main output (the
``--out`` path of the CLI); siblings take the main file's stem (``growth.nc`` ->
``growth.xdmf``, ``growth-volume.png``). Fields listed in ``DIRECTORIES`` are folders that
are replaced as a whole.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import ClassVar


@dataclass(frozen=True)
class StepOutputs:
    """Base: the files of one step, by name (the rule's output names)."""

    MAIN: ClassVar[str] = ""                  # file name of the main output in the workflow
    DIRECTORIES: ClassVar[tuple[str, ...]] = ()

    def files(self) -> dict[str, Path]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def paths(self) -> list[Path]:
        return list(self.files().values())


@dataclass(frozen=True)
class MeshOutputs(StepOutputs):
    """gmsh file (the cell order of record), XDMF/HDF5 for DOLFINx and ParaView, JSON summary."""

    MAIN: ClassVar[str] = "mesh.msh"
    msh: Path
    xdmf: Path
    h5: Path
    summary: Path

    @classmethod
    def at(cls, msh: str | Path) -> "MeshOutputs":
        msh = Path(msh)
        return cls(msh, msh.with_suffix(".xdmf"), msh.with_suffix(".h5"), msh.with_suffix(".json"))


@dataclass(frozen=True)
class TreesOutputs(StepOutputs):
    MAIN: ClassVar[str] = "trees.nc"
    trees: Path
    vtp: Path
    table: Path
    csv: Path

    @classmethod
    def at(cls, nc: str | Path) -> "TreesOutputs":
        nc = Path(nc)
        return cls(nc, nc.with_suffix(".vtp"), nc.with_name(f"{nc.stem}-statistics.md"),
                   nc.with_name(f"{nc.stem}-statistics.csv"))


@dataclass(frozen=True)
class ResectOutputs(StepOutputs):
    """The resected forest (+ .vtp, table) and the remnant mesh (mesh.msh and its siblings) beside it."""

    MAIN: ClassVar[str] = "trees.nc"
    trees: Path
    vtp: Path
    table: Path
    mesh: Path
    xdmf: Path
    h5: Path
    summary: Path

    @classmethod
    def at(cls, nc: str | Path) -> "ResectOutputs":
        nc = Path(nc)
        m = MeshOutputs.at(nc.with_name("mesh.msh"))
        return cls(nc, nc.with_suffix(".vtp"), nc.with_name(f"{nc.stem}-resection.md"), m.msh, m.xdmf, m.h5,
                   m.summary)

    @property
    def remnant_mesh(self) -> MeshOutputs:
        return MeshOutputs(self.mesh, self.xdmf, self.h5, self.summary)


@dataclass(frozen=True)
class HomogenizeOutputs(StepOutputs):
    MAIN: ClassVar[str] = "homogenized.nc"
    coefficients: Path
    xdmf: Path
    h5: Path
    png: Path

    @classmethod
    def at(cls, nc: str | Path) -> "HomogenizeOutputs":
        nc = Path(nc)
        return cls(nc, nc.with_suffix(".xdmf"), nc.with_suffix(".h5"), nc.with_suffix(".png"))


@dataclass(frozen=True)
class PerfuseOutputs(StepOutputs):
    MAIN: ClassVar[str] = "perfusion.nc"
    perfusion: Path
    xdmf: Path
    h5: Path
    png: Path

    @classmethod
    def at(cls, nc: str | Path) -> "PerfuseOutputs":
        nc = Path(nc)
        return cls(nc, nc.with_suffix(".xdmf"), nc.with_suffix(".h5"), nc.with_suffix(".png"))


@dataclass(frozen=True)
class GrowOutputs(StepOutputs):
    """growth.nc, the XDMF time series, PNGs, the q_supply table and a folder of remodelled forests."""

    MAIN: ClassVar[str] = "growth.nc"
    DIRECTORIES: ClassVar[tuple[str, ...]] = ("remodelled",)
    growth: Path
    xdmf: Path
    h5: Path
    volume_png: Path
    theta_png: Path
    histograms_png: Path
    q_table: Path
    remodelled: Path

    @classmethod
    def at(cls, nc: str | Path) -> "GrowOutputs":
        nc = Path(nc)
        s = nc.stem
        return cls(nc, nc.with_suffix(".xdmf"), nc.with_suffix(".h5"), nc.with_name(f"{s}-volume.png"),
                   nc.with_name(f"{s}-theta.png"), nc.with_name(f"{s}-histograms.png"),
                   nc.with_name(f"{s}-q_supply.md"), nc.with_name("remodelled-trees"))

    def remodelled_forest(self, t_h: float) -> Path:
        """The remodelled forest at output time t_h inside the ``remodelled`` folder."""
        return self.remodelled / f"trees-t{t_h:g}h.nc"


@dataclass(frozen=True)
class CollectOutputs(StepOutputs):
    MAIN: ClassVar[str] = "study.nc"
    study: Path

    @classmethod
    def at(cls, nc: str | Path) -> "CollectOutputs":
        return cls(Path(nc))


@dataclass(frozen=True)
class ReportOutputs(StepOutputs):
    MAIN: ClassVar[str] = "report.md"
    report: Path
    csv: Path
    volume_png: Path
    histograms_png: Path

    @classmethod
    def at(cls, md: str | Path) -> "ReportOutputs":
        md = Path(md)
        return cls(md, md.with_suffix(".csv"), md.with_name(f"{md.stem}-volume.png"),
                   md.with_name(f"{md.stem}-histograms.png"))


@dataclass(frozen=True)
class CalibrateOutputs(StepOutputs):
    MAIN: ClassVar[str] = "calibration.json"
    json: Path
    png: Path

    @classmethod
    def at(cls, js: str | Path) -> "CalibrateOutputs":
        js = Path(js)
        return cls(js, js.with_suffix(".png"))


#: step name -> its outputs class
OUTPUTS: dict[str, type[StepOutputs]] = {
    "mesh": MeshOutputs, "trees": TreesOutputs, "resect": ResectOutputs, "homogenize": HomogenizeOutputs,
    "perfuse": PerfuseOutputs, "grow": GrowOutputs, "collect": CollectOutputs, "report": ReportOutputs,
    "calibrate": CalibrateOutputs,
}
