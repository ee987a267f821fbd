rule mesh:
    output:
        msh=STUDY.pattern("mesh", "mesh.msh"),
        xdmf=STUDY.pattern("mesh", "mesh.xdmf"),
        h5=STUDY.pattern("mesh", "mesh.h5"),
        summary=STUDY.pattern("mesh", "mesh.json"),
    log:
        STUDY.log("mesh"),
    benchmark:
        STUDY.benchmark("mesh")
    params:
        sets=lambda w: STUDY.sets("mesh", w),
        rerun=lambda w: STUDY.params("mesh", w),
    threads: 1
    shell:
        "{LS} mesh --config {STUDY.base_config} {params.sets} --out {output.msh} --log {log}"
