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
    # the trees are optimised one per thread (numba kernels without the GIL); sampling and the
    # intersection repair of the whole forest are serial
    threads: lambda w: min(2, len(STUDY.config_of("trees", w)["trees"]["networks"]))
    resources:
        **STUDY.resources("trees"),
    shell:
        "{LS} trees --threads {threads} --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --out {output.trees} --log {log}"
