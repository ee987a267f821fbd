rule mesh:
    output:
        **outputs("mesh"),
    log:
        STUDY.log("mesh"),
    benchmark:
        STUDY.benchmark("mesh")
    params:
        sets=lambda w: STUDY.sets("mesh", w),
        rerun=lambda w: STUDY.params("mesh", w),
    threads: 1
    resources:
        **STUDY.resources("mesh"),
    shell:
        "{LS} mesh --config {STUDY.base_config} {params.sets} --out {output.msh} --log {log}"
