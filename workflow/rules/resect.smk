# The perturbed state (cut and/or changed inflow). The unperturbed branch is the
# resect folder "healthy", which reads the mesh and trees directly (no rule).
rule resect:
    input:
        mesh=STUDY.pattern("mesh"),
        trees=STUDY.pattern("trees"),
    output:
        **outputs("resect"),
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
    resources:
        **STUDY.resources("resect"),
    shell:
        "{LS} resect --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --out {output.trees} --log {log}"
