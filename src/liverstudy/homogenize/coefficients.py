"""The per-cell coefficients of the perfusion problem: the one contract of ``homogenized.nc``.

The homogenize step computes them (compute.py), the perfuse and grow steps read them
(io.coefficients_files.load_coefficients), checked against the mesh they are used on
(:func:`validate`) and with the beta floor applied (:func:`with_beta_floor`).
See docs/design.md, "Coefficients file".
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

#: per-cell scalars and tensors the perfusion forms use
SCALARS = ("beta_supply", "beta_drain", "beta_out", "p_out", "source_in")
TENSORS = ("K_supply", "K_drain")
#: per-cell bookkeeping the homogenize step records beside them (None in hand-made coefficients)
BOOKKEEPING = ("sink_rate", "p_supply_bar", "p_drain_bar", "cell_volume", "centroid")


@dataclass(frozen=True)
class Coefficients:
    """Per-cell coefficients in mesh-file cell order.

    K_supply, K_drain: (m, d, d) mm^3 s kg^-1; beta_supply, beta_drain, beta_out: (m,) mm s kg^-1;
    p_out: (m,) kg mm^-1 s^-2; source_in: (m,) s^-1, the cell mean of theta_in.
    Bookkeeping: sink_rate (m,) s^-1, the cell mean of the distributed outflow; p_supply_bar,
    p_drain_bar (m,) AV mean pressures (NaN where the AV holds no lower segment);
    cell_volume (m,) mm^3 (area x 1 mm in 2D); centroid (m, 3) mm.
    """

    K_supply: np.ndarray
    K_drain: np.ndarray
    beta_supply: np.ndarray
    beta_drain: np.ndarray
    beta_out: np.ndarray
    p_out: np.ndarray
    source_in: np.ndarray
    sink_rate: np.ndarray | None = None
    p_supply_bar: np.ndarray | None = None
    p_drain_bar: np.ndarray | None = None
    cell_volume: np.ndarray | None = None
    centroid: np.ndarray | None = None
    attrs: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return len(self.beta_supply)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every per-cell array that is set, by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if f.name != "attrs" and getattr(self, f.name) is not None}

    def scaled(self, **factors: float) -> "Coefficients":
        """A copy with some fields multiplied by constants (e.g. source_in=2 doubles the inflow)."""
        return replace(self, **{k: getattr(self, k) * s for k, s in factors.items()}, attrs=dict(self.attrs))


def validate(c: Coefficients, n_cells: int, dim: int, centroids: np.ndarray | None = None,
             source: str = "coefficients") -> None:
    """Raise ValueError naming the variable if the coefficients cannot belong to this mesh or are unphysical."""
    if c.n_cells != n_cells:
        raise ValueError(f"{source} has {c.n_cells} cells but the mesh has {n_cells}: "
                         "coefficients for another mesh")
    if centroids is not None and c.centroid is not None:
        ext = float(np.ptp(centroids, axis=0).max()) or 1.0
        err = float(np.abs(centroids[:, :dim] - c.centroid[:, :dim]).max())
        if err > 1e-6 * ext:
            raise ValueError(f"{source}: cell centroids differ from the mesh's by up to {err:.3g} mm: "
                             "coefficients for another mesh")
    for name in (*SCALARS, *TENSORS):
        a = getattr(c, name)
        want = (n_cells, dim, dim) if name in TENSORS else (n_cells,)
        if a.shape != want:
            raise ValueError(f"{source}: {name} has shape {a.shape}, expected {want}")
        bad = ~np.isfinite(a)
        if bad.any():
            cell = int(np.argwhere(bad)[0][0])
            n_bad = int(bad.any(axis=tuple(range(1, a.ndim))).sum())
            raise ValueError(f"{source}: {name} is not finite (NaN/inf) in {n_bad} cells, first cell {cell}")
    for name in ("beta_supply", "beta_drain", "beta_out", "source_in"):
        a = getattr(c, name)
        if (a < 0).any():
            raise ValueError(f"{source}: {name} is negative in {int((a < 0).sum())} cells "
                             f"(min {a.min():.3g} at cell {int(a.argmin())})")
    for name in TENSORS:
        K = getattr(c, name)
        asym = np.abs(K - K.transpose(0, 2, 1)).max()
        scale = np.abs(K).max() or 1.0
        if asym > 1e-10 * scale:
            raise ValueError(f"{source}: {name} is not symmetric (max |K - K^T| = {asym:.3g})")
        lam = np.linalg.eigvalsh(K).min(axis=1)
        neg = lam < -1e-12 * scale
        if neg.any():
            cell = int(np.argmin(lam))
            raise ValueError(f"{source}: {name} has a negative eigenvalue in {int(neg.sum())} cells "
                             f"(min {lam[cell]:.3g} at cell {cell})")
    if not (c.beta_out > 0).any():
        raise ValueError(f"{source}: beta_out is zero everywhere: no outflow, the problem is singular")


def with_beta_floor(c: Coefficients, relative: float) -> tuple[Coefficients, dict]:
    """beta_supply, beta_drain raised to ``relative`` x their median positive value where smaller.

    Where an averaging volume holds no lower-hierarchy vessel a compartment has K = 0 and
    beta = 0, and its pressure is undefined (a zero row). The floor couples it weakly to the
    microcirculation instead, so p_supply (p_drain) follows p_micro there; the exchange stays
    symmetric, so mass is still conserved exactly. Returns the new coefficients and the number
    of floored cells per coefficient. relative = 0 leaves the coefficients unchanged.
    """
    counts = {}
    vals = {}
    for name in ("beta_supply", "beta_drain"):
        b = getattr(c, name)
        pos = b[b > 0]
        floor = relative * float(np.median(pos)) if relative > 0 and len(pos) else 0.0
        low = b < floor
        counts[f"{name}_floored_cells"] = int(low.sum())
        counts[f"{name}_floor"] = floor
        vals[name] = np.where(low, floor, b)
    return replace(c, **vals), counts
