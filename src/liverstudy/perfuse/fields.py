"""Per-cell perfusion coefficients (DESIGN.md coefficients file), validated against a mesh."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCALARS = ("beta_supply", "beta_drain", "beta_out", "p_out", "source_in")
TENSORS = ("K_supply", "K_drain")


@dataclass(frozen=True)
class CoefficientFields:
    """Coefficients of the perfusion problem, per cell in mesh-file order.

    K_supply, K_drain: (m, d, d) mm^3 s kg^-1; beta_*: (m,) mm s kg^-1; p_out: (m,) kg mm^-1 s^-2;
    source_in: (m,) s^-1 (cell mean of theta_in); K_micro: isotropic, mm^3 s kg^-1.
    """

    K_supply: np.ndarray
    K_drain: np.ndarray
    beta_supply: np.ndarray
    beta_drain: np.ndarray
    beta_out: np.ndarray
    p_out: np.ndarray
    source_in: np.ndarray
    K_micro: float
    attrs: dict = field(default_factory=dict)

    @property
    def n_cells(self) -> int:
        return len(self.beta_supply)

    def scaled(self, **factors: float) -> "CoefficientFields":
        """A copy with some fields multiplied by constants (e.g. source_in=2 doubles the inflow)."""
        vals = {k: getattr(self, k) for k in (*SCALARS, *TENSORS, "K_micro")}
        for k, s in factors.items():
            vals[k] = vals[k] * s
        return CoefficientFields(**vals, attrs=dict(self.attrs))


def from_dataset(ds, K_micro: float | None = None, source: str = "coefficients") -> CoefficientFields:
    """Coefficients from a homogenized.nc dataset; K_micro from its attributes unless given."""
    missing = [v for v in (*SCALARS, *TENSORS) if v not in ds.variables]
    if missing:
        raise ValueError(f"{source}: missing variables {', '.join(missing)} (not a homogenize output?)")
    if K_micro is None:
        if "K_micro" not in ds.attrs:
            raise ValueError(f"{source}: no K_micro attribute; set homogenization.K_micro")
        K_micro = float(ds.attrs["K_micro"])
    vals = {v: np.asarray(ds[v].values, dtype=float) for v in (*SCALARS, *TENSORS)}
    return CoefficientFields(**vals, K_micro=float(K_micro), attrs=dict(ds.attrs))


def validate(c: CoefficientFields, n_cells: int, dim: int, centroids: np.ndarray | None = None,
             file_centroids: np.ndarray | None = None, source: str = "coefficients") -> None:
    """Raise ValueError naming the variable if the coefficients cannot belong to this mesh or are unphysical."""
    if c.n_cells != n_cells:
        raise ValueError(f"{source} has {c.n_cells} cells but the mesh has {n_cells}: "
                         "coefficients for another mesh")
    if centroids is not None and file_centroids is not None:
        ext = float(np.ptp(centroids, axis=0).max()) or 1.0
        err = float(np.abs(centroids[:, :dim] - file_centroids[:, :dim]).max())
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
            raise ValueError(f"{source}: {name} is not finite (NaN/inf) in {int(bad.any(axis=tuple(range(1, a.ndim))).sum())} "
                             f"cells, first cell {cell}")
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
    if not c.K_micro > 0:
        raise ValueError(f"homogenization.K_micro must be > 0, got {c.K_micro}")
    if not (c.beta_out > 0).any():
        raise ValueError(f"{source}: beta_out is zero everywhere: no outflow, the problem is singular")


def with_beta_floor(c: CoefficientFields, relative: float) -> tuple[CoefficientFields, dict]:
    """beta_supply, beta_drain raised to ``relative`` x their median positive value where smaller.

    Where an averaging volume holds no lower-hierarchy vessel a compartment has K = 0 and
    beta = 0, and its pressure is undefined (a zero row). The floor couples it weakly to the
    microcirculation instead, so p_supply (p_drain) follows p_micro there; the exchange stays
    symmetric, so mass is still conserved exactly. Returns the new fields and the number of
    floored cells per coefficient. relative = 0 leaves the fields unchanged.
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
    return CoefficientFields(**{**c.__dict__, **vals}), counts
