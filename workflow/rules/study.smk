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
