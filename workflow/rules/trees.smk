rule trees:
    input:
        mesh=STUDY.pattern("mesh", "mesh.msh"),
    output:
        trees=STUDY.pattern("trees", "trees.nc"),
        vtp=STUDY.pattern("trees", "trees.vtp"),
        table=STUDY.pattern("trees", "trees-statistics.md"),
        csv=STUDY.pattern("trees", "trees-statistics.csv"),
    log:
        STUDY.log("trees"),
    benchmark:
        STUDY.benchmark("trees")
    params:
        sets=lambda w: STUDY.sets("trees", w),
        rerun=lambda w: STUDY.params("trees", w),
    threads: 2
    shell:
        "{LS} trees --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --out {output.trees} --log {log}"
