def branch_inputs(w):
    """Mesh and trees of a branch: the originals for 'healthy', the resected ones otherwise."""
    if w.resect == HEALTHY:
        return {"mesh": STUDY.pattern("mesh", "mesh.msh").format(**w),
                "trees": STUDY.pattern("trees", "trees.nc").format(**w)}
    return {"mesh": STUDY.pattern("resect", "mesh.msh").format(**w),
            "trees": STUDY.pattern("resect", "trees.nc").format(**w)}


rule homogenize:
    input:
        unpack(branch_inputs),
    output:
        coefficients=STUDY.pattern("homogenize", "homogenized.nc"),
    log:
        STUDY.log("homogenize"),
    benchmark:
        STUDY.benchmark("homogenize")
    params:
        sets=lambda w: STUDY.sets("homogenize", w),
        rerun=lambda w: STUDY.params("homogenize", w),
    threads: 2
    shell:
        "{LS} homogenize --config {STUDY.base_config} {params.sets} --mesh {input.mesh}"
        " --trees {input.trees} --out {output.coefficients} --log {log}"
