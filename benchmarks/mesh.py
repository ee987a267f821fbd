"""Mesh sizes, measures and timings: the paper's disk and the liver-like organ at several sizes.

    .venv/bin/python benchmarks/mesh.py   ->  results/benchmarks/mesh.json
"""
import math

from _common import peak_rss_mib, timer, write

from liverstudy.mesh import generate


def run(name, fn, exact=None):
    rec = {"case": name}
    with timer(rec):
        mesh = fn()
    s = mesh.summary()
    rec.update(n_cells=s["n_cells"], n_nodes=s["n_nodes"], measure=s["measure"],
               measure_units=s["measure_units"], extent_mm=[round(e, 2) for e in s["extent"]],
               peak_rss_mib=round(peak_rss_mib(), 1))
    if exact:
        rec["exact_measure"] = exact
        rec["relative_error"] = (s["measure"] - exact) / exact
    print(rec)
    return rec


def main():
    cases = [
        run("disk r=10 h=0.125 (paper)", lambda: generate.disk(10.0, 0.125), math.pi * 100),
        run("disk r=10 h=0.4 (default study)", lambda: generate.disk(10.0, 0.4), math.pi * 100),
        run("ellipsoid 10x8x6 h=0.5", lambda: generate.ellipsoid((10, 8, 6), 0.5),
            4 / 3 * math.pi * 480),
    ]
    for h in (8.0, 5.0, 3.5):
        cases.append(run(f"liver scale=1 h={h}", lambda h=h: generate.liver(1.0, h)))
    write("mesh", {"cases": cases})


if __name__ == "__main__":
    main()
