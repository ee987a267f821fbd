"""Every file each step writes, named once: the step modules write them, the rules declare them.

``XOutputs.at(main)`` gives the paths of all files of step X from its main output (the
``--out`` path of the CLI). ``NAMES`` maps each field to its file name, ``{stem}`` being the
main file's stem (``growth.nc`` -> ``growth.xdmf``, ``growth-volume.png``). Fields listed in
``DIRECTORIES`` are folders that are replaced as a whole.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import ClassVar


@dataclass(frozen=True)
class StepOutputs:
    """Base: the files of one step, by name (the rule's output names)."""

    MAIN: ClassVar[str] = ""                      # file name of the main output in the workflow
    NAMES: ClassVar[dict[str, str]] = {}          # field -> file name ({stem}: the main file's stem)
    DIRECTORIES: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def at(cls, main: str | Path):
        """All files from the main output's path (the first field is that path itself)."""
        main = Path(main)
        first, *rest = cls.NAMES
        return cls(**{first: main}, **{k: main.with_name(cls.NAMES[k].format(stem=main.stem)) for k in rest})

    def files(self) -> dict[str, Path]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def paths(self) -> list[Path]:
        return list(self.files().values())


@dataclass(frozen=True)
class MeshOutputs(StepOutputs):
    """gmsh file (the cell order of record), XDMF/HDF5 for DOLFINx and ParaView, JSON summary."""

    MAIN: ClassVar[str] = "mesh.msh"
    NAMES: ClassVar[dict[str, str]] = {"msh": "{stem}.msh", "xdmf": "{stem}.xdmf", "h5": "{stem}.h5",
                                       "summary": "{stem}.json"}
    msh: Path
    xdmf: Path
    h5: Path
    summary: Path


@dataclass(frozen=True)
class TreesOutputs(StepOutputs):
    MAIN: ClassVar[str] = "trees.nc"
    NAMES: ClassVar[dict[str, str]] = {"trees": "{stem}.nc", "vtp": "{stem}.vtp",
                                       "table": "{stem}-statistics.md", "csv": "{stem}-statistics.csv"}
    trees: Path
    vtp: Path
    table: Path
    csv: Path


@dataclass(frozen=True)
class ResectOutputs(StepOutputs):
    """The resected forest (+ .vtp, table, picture), the remnant mesh (mesh.msh and its siblings) beside it, and
    a map of the cut on the healthy organ (removed cells, territories)."""

    MAIN: ClassVar[str] = "trees.nc"
    NAMES: ClassVar[dict[str, str]] = {"trees": "{stem}.nc", "vtp": "{stem}.vtp", "table": "{stem}-resection.md",
                                       "picture": "{stem}-resection.png", "cut_map": "cut.png", "mesh": "mesh.msh",
                                       "xdmf": "mesh.xdmf", "h5": "mesh.h5", "summary": "mesh.json"}
    trees: Path
    vtp: Path
    table: Path
    picture: Path
    cut_map: Path
    mesh: Path
    xdmf: Path
    h5: Path
    summary: Path


@dataclass(frozen=True)
class HomogenizeOutputs(StepOutputs):
    MAIN: ClassVar[str] = "homogenized.nc"
    NAMES: ClassVar[dict[str, str]] = {"coefficients": "{stem}.nc", "xdmf": "{stem}.xdmf", "h5": "{stem}.h5",
                                       "png": "{stem}.png"}
    coefficients: Path
    xdmf: Path
    h5: Path
    png: Path


@dataclass(frozen=True)
class PerfuseOutputs(StepOutputs):
    MAIN: ClassVar[str] = "perfusion.nc"
    NAMES: ClassVar[dict[str, str]] = {"perfusion": "{stem}.nc", "xdmf": "{stem}.xdmf", "h5": "{stem}.h5",
                                       "png": "{stem}.png"}
    perfusion: Path
    xdmf: Path
    h5: Path
    png: Path


@dataclass(frozen=True)
class GrowOutputs(StepOutputs):
    """growth.nc, the XDMF time series, PNGs (with a map of the orphaned region at t = 0), the q_supply table,
    the regrowth summary (Markdown, CSV) and a folder of remodelled forests."""

    MAIN: ClassVar[str] = "growth.nc"
    NAMES: ClassVar[dict[str, str]] = {"growth": "{stem}.nc", "xdmf": "{stem}.xdmf", "h5": "{stem}.h5",
                                       "volume_png": "{stem}-volume.png", "theta_png": "{stem}-theta.png",
                                       "histograms_png": "{stem}-histograms.png", "q_table": "{stem}-q_supply.md",
                                       "regrowth_histograms_png": "{stem}-regrowth-histograms.png",
                                       "sections_png": "{stem}-sections.png",
                                       "orphaned_png": "{stem}-orphaned.png",
                                       "summary": "{stem}-summary.md", "summary_csv": "{stem}-summary.csv",
                                       "remodelled": "remodelled-trees"}
    DIRECTORIES: ClassVar[tuple[str, ...]] = ("remodelled",)
    growth: Path
    xdmf: Path
    h5: Path
    volume_png: Path
    theta_png: Path
    histograms_png: Path
    q_table: Path
    regrowth_histograms_png: Path
    sections_png: Path
    orphaned_png: Path
    summary: Path
    summary_csv: Path
    remodelled: Path

    def remodelled_forest(self, t_h: float) -> Path:
        """The remodelled forest at output time t_h inside the ``remodelled`` folder."""
        return self.remodelled / f"trees-t{t_h:g}h.nc"


@dataclass(frozen=True)
class CollectOutputs(StepOutputs):
    MAIN: ClassVar[str] = "study.nc"
    NAMES: ClassVar[dict[str, str]] = {"study": "{stem}.nc"}
    study: Path


@dataclass(frozen=True)
class ReportOutputs(StepOutputs):
    MAIN: ClassVar[str] = "report.md"
    NAMES: ClassVar[dict[str, str]] = {"report": "{stem}.md", "csv": "{stem}.csv",
                                       "volume_png": "{stem}-volume.png",
                                       "histograms_png": "{stem}-histograms.png",
                                       "effects_png": "{stem}-main-effects.png",
                                       "by_value_png": "{stem}-histograms-by-value.png"}
    report: Path
    csv: Path
    volume_png: Path
    histograms_png: Path
    effects_png: Path
    by_value_png: Path


@dataclass(frozen=True)
class CalibrateOutputs(StepOutputs):
    MAIN: ClassVar[str] = "calibration.json"
    NAMES: ClassVar[dict[str, str]] = {"json": "{stem}.json", "png": "{stem}.png"}
    json: Path
    png: Path


#: step name -> its outputs class
OUTPUTS: dict[str, type[StepOutputs]] = {
    "mesh": MeshOutputs, "trees": TreesOutputs, "resect": ResectOutputs, "homogenize": HomogenizeOutputs,
    "perfuse": PerfuseOutputs, "grow": GrowOutputs, "collect": CollectOutputs, "report": ReportOutputs,
    "calibrate": CalibrateOutputs,
}
