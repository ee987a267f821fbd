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
    # one core: the averaging kernels (numba) are serial; measured CPU load 63 % of one core at 216k cells
    threads: 1
    resources:
        **STUDY.resources("homogenize"),
    shell:
        "{LS} homogenize --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --out {output.coefficients} --log {log}"
