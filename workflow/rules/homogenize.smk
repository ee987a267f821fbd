rule homogenize:
    input:
        unpack(STUDY.branch_inputs),
    output:
        **outputs("homogenize"),
    log:
        STUDY.log("homogenize"),
    benchmark:
        STUDY.benchmark("homogenize")
    params:
        sets=lambda w: STUDY.sets("homogenize", w),
        rerun=lambda w: STUDY.params("homogenize", w),
    threads: 2
    resources:
        **STUDY.resources("homogenize"),
    shell:
        "{LS} homogenize --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --out {output.coefficients} --log {log}"
