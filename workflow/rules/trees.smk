rule trees:
    input:
        mesh=STUDY.pattern("mesh"),
    output:
        **outputs("trees"),
    log:
        STUDY.log("trees"),
    benchmark:
        STUDY.benchmark("trees")
    params:
        sets=lambda w: STUDY.sets("trees", w),
        rerun=lambda w: STUDY.params("trees", w),
    threads: 2
    resources:
        **STUDY.resources("trees"),
    shell:
        "{LS} trees --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --out {output.trees} --log {log}"
