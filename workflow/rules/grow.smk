# Growth of the perturbed branch against the healthy perfusion of the same parameters.
rule grow:
    input:
        mesh=STUDY.pattern("resect", "mesh.msh"),
        trees=STUDY.pattern("resect"),
        coefficients=STUDY.pattern("homogenize"),
        reference=STUDY.pattern("perfuse", resect=HEALTHY),
    output:
        **outputs("grow"),
    log:
        STUDY.log("grow"),
    benchmark:
        STUDY.benchmark("grow")
    wildcard_constraints:
        resect=r"resect-[^/]+",
    params:
        sets=lambda w: STUDY.sets("grow", w),
        rerun=lambda w: STUDY.params("grow", w),
    threads: STUDY.threads("grow", most=2)
    resources:
        **STUDY.resources("grow"),
    shell:
        "{LS} grow --ranks {threads} --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --coefficients {input.coefficients}"
        " --reference {input.reference} --out {output.growth} --log {log}"
