# Helpers every rule file uses. What each step writes comes from liverstudy.io.layout (one
# source of truth), the folders of a run from liverstudy.study.workflow.Study.


def outputs(step, **kw):
    """Every file the step writes, by name; folders (remodelled forests) as directory()."""
    files = STUDY.outputs(step, **kw)
    return {k: directory(v) if k in STUDY.directories(step) else v for k, v in files.items()}
