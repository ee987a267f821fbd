"""Picture of the built-in liver from three sides, coloured by Couinaud segment, for the README.

    .venv/bin/python scripts/liver_figure.py [docs/images/liver.png]
"""
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from liverstudy.mesh.liver import HEPATIC_VEIN_OUTLET, HILUM, couinaud_segments, liver_surface  # noqa: E402

VIEWS = [("anterior (from the front)", 0, 90), ("cranial (from above)", 90, -90),
         ("visceral (from below)", -90, -90), ("right lateral", 0, 180)]


def main(out="docs/images/liver.png"):
    pts, tris = liver_surface(1.0, spacing=1.5, edge=3.0)
    tri = pts[tris]
    seg = couinaud_segments(tri.mean(axis=1))
    colours = plt.get_cmap("tab10")(np.arange(10))[[0, 1, 2, 3, 4, 5, 6, 8, 9]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
    fig = plt.figure(figsize=(16, 4.6))
    for k, (title, elev, azim) in enumerate(VIEWS):
        ax = fig.add_subplot(1, len(VIEWS), k + 1, projection="3d")
        e, a = np.radians(elev), np.radians(azim)
        eye = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        shade = 0.45 + 0.55 * np.abs(normal @ eye)[:, None]
        face = np.clip(colours[seg][:, :3] * shade, 0, 1)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=face, edgecolors="none"))
        for p, m in ((HILUM, "o"), (HEPATIC_VEIN_OUTLET, "^")):
            ax.scatter(*p, color="k", marker=m, s=30, depthshade=False)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c, r = 0.5 * (lo + hi), 0.5 * (hi - lo).max()
        ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r), title=title)
        ax.view_init(elev, azim)
        ax.set_axis_off()
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[s]) for s in range(1, 9)]
    fig.legend(handles, [f"segment {r}" for r in ("I", "II", "III", "IV", "V", "VI", "VII", "VIII")],
               loc="lower center", ncol=8, frameon=False)
    fig.suptitle("Built-in liver (domain.kind: liver), Couinaud segments; o hilum, ^ hepatic-vein outlet")
    fig.savefig(out, dpi=110, bbox_inches="tight")
    print("wrote", out)


if __name__ == "__main__":
    main(*sys.argv[1:])
