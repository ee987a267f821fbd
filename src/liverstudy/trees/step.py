"""The trees step: power-optimal, non-intersecting vascular trees in the mesh -> trees.nc (+ .vtp, statistics)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..io.forest_files import write_forest
from ..io.inputs import InputError
from ..io.layout import TreesOutputs
from ..io.mesh_files import read_mesh, read_summary
from ..io.provenance import attributes
from ..logs import get_logger
from .generate import build_forest
from .stats import statistics_table, to_csv, to_markdown

log = get_logger("trees")


def run(domain: dict, trees: dict, mesh: Path, out: Path, threads: int | None = None) -> TreesOutputs:
    """Power-optimal, non-intersecting vascular trees in the mesh: trees.nc (+ .vtp, statistics .md/.csv);
    up to ``threads`` tree optimisation steps run at once."""
    if threads is not None and threads < 1:
        raise InputError(f"--threads {threads}: at least 1")
    outs = TreesOutputs.at(out)
    m = read_mesh(mesh)
    want = 2 if domain["kind"] == "disk" else 3
    if m.dim != want:
        raise InputError(f"--mesh {mesh} is {m.dim}D but domain.kind = {domain['kind']} is {want}D")
    forest = build_forest(m, domain, trees, workers=threads or 1)
    grown_on = read_summary(mesh).get("domain_hash")       # the forest belongs to the mesh it was grown in
    if grown_on:
        forest = forest.replace(attrs=dict(forest.attrs, domain_hash=grown_on))
    rows = statistics_table(forest)
    forest = forest.replace(trees=tuple(
        replace(t, attrs=dict(t.attrs, **{f"stat_{k}": v for k, v in row.items() if k not in ("tree", "kind")}))
        for t, row in zip(forest.trees, rows)))
    write_forest(forest, outs.trees, attributes("trees", {"domain": domain, "trees": trees}),
                 texts={outs.table.name: to_markdown(rows), outs.csv.name: to_csv(rows)})
    for r in rows:
        log.info("%s (%s): %d segments, %d terminals, Strahler %d, power %.6g uW, volume %.6g mm^3",
                 r["tree"], r["kind"], r["n_segments"], r["n_terminals"], r["strahler_max"],
                 r["power_uW"], r["blood_volume_mm3"])
    log.info("wrote %s", ", ".join(str(p) for p in outs.paths()))
    return outs
