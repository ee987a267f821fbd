"""A picture of a forest in 3D (matplotlib, offscreen): vessels coloured by tree, orphans highlighted, line width
growing with the radius; two views, from -z and from -y (in the built-in liver's frame and in a CT's LPS frame:
inferior, as the paper's figure of the resected trees, and anterior; a RAS frame's -y is posterior)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import pyplot

#: views (elevation, azimuth) [deg], named by the axis they look from: the mesh's frame is the user's, so
#: anatomical names would be true for some files only
VIEWS = {"view from -z": (-90.0, -90.0), "view from -y": (0.0, -90.0)}


def plot_forest(forest, path: str | Path, title: str = "") -> None:
    """Segments of every tree, orphans (inactive vessels) in yellow on top."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection
    plt = pyplot()
    seg = np.flatnonzero(forest.parent >= 0)
    lines = np.stack([forest.position[forest.parent[seg]], forest.position[seg]], axis=1)
    width = np.clip(0.6 * forest.radius[seg], 0.15, 3.0)
    orphan = ~forest.active[seg]
    colours = plt.get_cmap("tab10")
    fig = plt.figure(figsize=(12, 5.5))
    for k, (view, (elev, azim)) in enumerate(VIEWS.items()):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        for t, info in enumerate(forest.trees):
            m = (forest.tree[seg] == t) & ~orphan
            ax.add_collection3d(Line3DCollection(lines[m], linewidths=width[m], colors=colours(t % 10), alpha=0.6,
                                                 label=f"{info.name} ({info.kind})"))
        if orphan.any():
            ax.add_collection3d(Line3DCollection(lines[orphan], linewidths=np.maximum(width[orphan], 0.8),
                                                 colors="gold",
                                                 label=f"orphans ({int(orphan.sum())} vessels)"))
        lo, hi = forest.position.min(axis=0), forest.position.max(axis=0)
        hi = np.maximum(hi, lo + 1e-3 * float((hi - lo).max()))       # a planar forest has no depth
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo)
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
        ax.set_title(view)
        if k == 0:
            legend = ax.legend(loc="upper left", fontsize=8)
            for handle in getattr(legend, "legend_handles", None) or legend.legendHandles:   # matplotlib < 3.7
                handle.set_linewidth(3.0)
                handle.set_alpha(1.0)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)
