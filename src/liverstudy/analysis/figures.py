"""Small plotting helpers shared by the PNG writers (matplotlib with the Agg backend)."""
from __future__ import annotations


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def finish(fig, ax, path, xlabel: str, ylabel: str, legend: bool = True) -> None:
    """Label, grid, legend, save as PNG and close."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    pyplot().close(fig)


def calibration_plot(res, path) -> None:
    """Model vs data of a growth-law calibration (grow.calibrate.Fit)."""
    import numpy as np
    plt = pyplot()
    t = np.linspace(0, res.data.time_h.max() * 1.05, 400)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(res.data.time_h, res.data.relative_mass, "o", label=f"data ({res.data.group})")
    ax.plot(t, res.model(t), label=f"model: k+ = {res.k_plus:.3g}/h, m+ = {res.m_plus:.3g}, f0 = {res.f0:.3g}")
    finish(fig, ax, path, "t [h]", "mass / preoperative mass")
