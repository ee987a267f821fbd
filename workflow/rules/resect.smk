# The perturbed state (cut and/or changed inflow). The unperturbed branch is the
# resect folder "healthy", which reads the mesh and trees directly (no rule).
rule resect:
    input:
        mesh=STUDY.pattern("mesh", "mesh.msh"),
        trees=STUDY.pattern("trees", "trees.nc"),
    output:
        mesh=STUDY.pattern("resect", "mesh.msh"),
        xdmf=STUDY.pattern("resect", "mesh.xdmf"),
        h5=STUDY.pattern("resect", "mesh.h5"),
        summary=STUDY.pattern("resect", "mesh.json"),
        trees=STUDY.pattern("resect", "trees.nc"),
        vtp=STUDY.pattern("resect", "trees.vtp"),
        table=STUDY.pattern("resect", "trees-resection.md"),
    log:
        STUDY.log("resect"),
    benchmark:
        STUDY.benchmark("resect")
    wildcard_constraints:
        resect=r"resect-[^/]+",
    params:
        sets=lambda w: STUDY.sets("resect", w),
        rerun=lambda w: STUDY.params("resect", w),
    threads: 1
    shell:
        "{LS} resect --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --out {output.trees} --log {log}"
