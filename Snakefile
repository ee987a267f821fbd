# liverstudy: mesh -> trees -> resect -> homogenize -> perfuse -> grow -> collect -> report,
# fanned out over `study.sweep`. Rules only wire files to `liverstudy` CLI calls.
import shutil
import sys
from pathlib import Path

from snakemake.utils import min_version

from liverstudy import config as lsconfig
from liverstudy.study.resources import ResourceError
from liverstudy.study.workflow import Study, WILDCARD_CONSTRAINTS
from liverstudy.study.sweep import HEALTHY

min_version("8.0")

report: "workflow/report/workflow.rst"


# A --configfile stands alone over the schema defaults; without one the default study is
# config/config.yaml. --config KEY=VALUE overrides either, key by key.
if not workflow.overwrite_configfiles:
    workflow.configfile("config/config.yaml")


try:
    _resolved = lsconfig.resolve(dict(config), source="snakemake config")
except lsconfig.ConfigError as exc:
    raise WorkflowError(str(exc)) from None
config.clear()
config.update(_resolved)     # validated once, against the schema, by liverstudy.config

try:
    STUDY = Study(config)
except (lsconfig.ConfigError, ResourceError) as exc:
    raise WorkflowError(str(exc)) from None
# the CLI installed beside the Python that runs Snakemake (make setup: .venv/bin/liverstudy)
LS = shutil.which("liverstudy", path=str(Path(sys.executable).parent)) or "liverstudy"


wildcard_constraints:
    **WILDCARD_CONSTRAINTS,


include: "workflow/rules/common.smk"
include: "workflow/rules/mesh.smk"
include: "workflow/rules/trees.smk"
include: "workflow/rules/resect.smk"
include: "workflow/rules/homogenize.smk"
include: "workflow/rules/perfuse.smk"
include: "workflow/rules/grow.smk"
include: "workflow/rules/study.smk"


localrules:
    all,
    stage_mesh,
    stage_trees,
    stage_resect,
    stage_homogenize,
    stage_perfuse,
    stage_grow,


rule all:
    default_target: True
    input:
        STUDY.study_file("report.md"),
        STUDY.targets("perfuse"),       # both branches, for the perfusion maps


# One target rule per stage, e.g. `snakemake -n stage_grow` shows the whole DAG.
rule stage_mesh:
    input:
        STUDY.targets("mesh"),


rule stage_trees:
    input:
        STUDY.targets("trees"),


rule stage_resect:
    input:
        STUDY.targets("resect"),


rule stage_homogenize:
    input:
        STUDY.targets("homogenize"),


rule stage_perfuse:
    input:
        STUDY.targets("perfuse"),


rule stage_grow:
    input:
        STUDY.targets("grow"),
