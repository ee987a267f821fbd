"""Mesh sizes, measures and timings: the paper's disk and the liver-like organ at several sizes.

    .venv/bin/python benchmarks/mesh.py [--disk-mesh-size 0.125 0.4] [--liver-mesh-size 8 5 3.5]
        ->  results/benchmarks/mesh.json
"""
import argparse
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
    ap = argparse.ArgumentParser()
    ap.add_argument("--disk-mesh-size", type=float, nargs="*", default=[0.125, 0.4],
                    help="0.125 is the paper's disk, 0.4 the default study's")
    ap.add_argument("--ellipsoid-mesh-size", type=float, nargs="*", default=[0.5])
    ap.add_argument("--liver-mesh-size", type=float, nargs="*", default=[8.0, 5.0, 3.5])
    ap.add_argument("--name", default="mesh")
    args = ap.parse_args()
    cases = [run(f"disk r=10 h={h}", lambda h=h: generate.disk(10.0, h), math.pi * 100)
             for h in args.disk_mesh_size]
    cases += [run(f"ellipsoid 10x8x6 h={h}", lambda h=h: generate.ellipsoid((10, 8, 6), h), 4 / 3 * math.pi * 480)
              for h in args.ellipsoid_mesh_size]
    cases += [run(f"liver scale=1 h={h}", lambda h=h: generate.liver(1.0, h)) for h in args.liver_mesh_size]
    write(args.name, {"cases": cases})


if __name__ == "__main__":
    main()
