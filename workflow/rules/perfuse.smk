rule perfuse:
    input:
        mesh=lambda w: STUDY.branch_inputs(w)["mesh"],
        coefficients=STUDY.pattern("homogenize"),
    output:
        **outputs("perfuse"),
    log:
        STUDY.log("perfuse"),
    benchmark:
        STUDY.benchmark("perfuse")
    params:
        sets=lambda w: STUDY.sets("perfuse", w),
        rerun=lambda w: STUDY.params("perfuse", w),
    threads: STUDY.threads("perfuse", most=2)
    resources:
        **STUDY.resources("perfuse"),
    shell:
        "{LS} perfuse --ranks {threads} --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --coefficients {input.coefficients} --out {output.perfusion} --log {log}"
