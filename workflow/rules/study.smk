rule collect:
    input:
        STUDY.targets("grow"),
    output:
        **outputs("collect"),
    log:
        STUDY.study_file("logs/collect.log"),
    benchmark:
        STUDY.study_file("benchmarks/collect.tsv")
    params:
        rerun=lambda w: STUDY.params("collect", w),
    threads: 1
    resources:
        **STUDY.resources("collect"),
    shell:
        "{LS} collect --config {STUDY.base_config} --inputs {input} --out {output.study} --log {log}"


rule report:
    input:
        study=STUDY.study_file("study.nc"),
    output:
        **outputs("report"),
    log:
        STUDY.study_file("logs/report.log"),
    benchmark:
        STUDY.study_file("benchmarks/report.tsv")
    params:
        rerun=lambda w: STUDY.params("report", w),
    threads: 1
    resources:
        **STUDY.resources("report"),
    shell:
        "{LS} report --config {STUDY.base_config} --study {input.study} --out {output.report} --log {log}"


# `snakemake report_partial`: the report over the runs that have finished, naming those that have not
# (after a failed run with --keep-going, or while a study is under way), in study/partial/.
def finished_runs(wildcards):
    return [p for p in STUDY.targets("grow") if Path(p).exists()]


def partial(path):
    folder = STUDY.study_file("")
    return str(path).replace(folder, str(Path(folder) / "partial"), 1)


# The finished growth files are a parameter, not an input: Snakemake must not bring them up to date (after a
# code change that would rerun the whole study); the rule reruns when the set of finished runs changes.
rule collect_partial:
    output:
        **outputs("collect", move=partial),
    log:
        STUDY.study_file("logs/collect_partial.log"),
    params:
        runs=finished_runs,
        rerun=lambda w: STUDY.params("collect", w),
    threads: 1
    resources:
        **STUDY.resources("collect"),
    shell:
        "{LS} collect --config {STUDY.base_config} --inputs {params.runs} --out {output.study} --log {log}"


rule report_partial:
    input:
        study=STUDY.study_file("partial/study.nc"),
    output:
        **outputs("report", move=partial),
    log:
        STUDY.study_file("logs/report_partial.log"),
    params:
        rerun=lambda w: STUDY.params("report", w),
    threads: 1
    resources:
        **STUDY.resources("report"),
    shell:
        "{LS} report --config {STUDY.base_config} --study {input.study} --out {output.report} --log {log}"


# `snakemake report_partial_html --report results/<study>/report-partial.html` (after report_partial): the HTML
# report of a partly done study, its partial tables and figures and the pictures of the runs that finished.
# Only a target for --report: the finished growth files are inputs here, so that their jobs' pictures are in the
# DAG, and the runs that failed are not.
rule report_partial_html:
    input:
        rules.report_partial.output,
        finished_runs,
