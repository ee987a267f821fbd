# Helpers every rule file uses. What each step writes comes from liverstudy.io.layout (one
# source of truth), the folders of a run from liverstudy.study.workflow.Study.

# Outputs shown in `snakemake --report`: step -> {output name: (caption in workflow/report/, category,
# subcategory)}. Wildcards in a subcategory name the run.
RUN = "{mesh} {trees} {resect} {homog} {perf}"
REPORTED = {
    "report": {"report": ("report-table.rst", "Study", "tables"), "csv": ("report-table.rst", "Study", "tables"),
               "volume_png": ("report-volume.rst", "Study", "figures"),
               "histograms_png": ("report-histograms.rst", "Study", "figures"),
               "effects_png": ("report-main-effects.rst", "Study", "figures"),
               "by_value_png": ("report-histograms-by-value.rst", "Study", "figures")},
    "resect": {"cut_map": ("cut.rst", "Cut", "{mesh} {trees} {resect}"),
               "picture": ("resected-trees.rst", "Cut", "{mesh} {trees} {resect}")},
    "perfuse": {"png": ("perfusion.rst", "Perfusion", RUN)},
    "grow": {"volume_png": ("growth-volume.rst", "Growth", RUN + " {grow}"),
             "sections_png": ("growth-sections.rst", "Growth", RUN + " {grow}"),
             "orphaned_png": ("growth-orphaned.rst", "Growth", RUN + " {grow}"),
             "regrowth_histograms_png": ("growth-histograms.rst", "Growth", RUN + " {grow}")},
}


def outputs(step, move=None, **kw):
    """Every file the step writes, by name (each path passed through ``move`` where given); folders
    (remodelled forests) as directory(), pictures and tables of REPORTED as report() entries with their
    captions."""
    files = STUDY.outputs(step, **kw)
    if move is not None:
        files = {k: move(v) for k, v in files.items()}
    out = {}
    for k, v in files.items():
        if k in STUDY.directories(step):
            out[k] = directory(v)
        elif k in REPORTED.get(step, {}):
            caption, category, subcategory = REPORTED[step][k]
            out[k] = report(v, caption=f"../report/{caption}", category=category, subcategory=subcategory)
        else:
            out[k] = v
    return out
