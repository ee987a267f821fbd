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
    # one core: the tree kernels (numba) and the KD-tree queries are serial; measured CPU load 97 % of one
    # core on the paper-size forest (results/*/benchmarks/**/trees.tsv, mean_load)
    threads: 1
    resources:
        **STUDY.resources("trees"),
    shell:
        "{LS} trees --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --out {output.trees} --log {log}"
