"""The per-cell coefficients of the perfusion problem: the one contract of ``homogenized.nc``.

The homogenize step computes them (compute.py), the perfuse and grow steps read them
(io.coefficients_files.load_coefficients), checked against the mesh they are used on
(:func:`validate`) and with the beta floor applied (:func:`with_beta_floor`).
See docs/design.md, "Coefficients file".

``homogenization.compartments: lumped`` (the paper's three compartments): one supplying and one
draining compartment, arrays per cell, (m,) and (m, d, d). ``per_tree``: every tree its own
compartment; ``supply_trees`` / ``drain_trees`` name them and the arrays of each side are stacked
along a leading compartment axis, (n, m) and (n, m, d, d). :meth:`Coefficients.stacked` gives
either layout stacked, so code written for N compartments serves both.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

#: per-cell scalars and tensors the perfusion forms use
SCALARS = ("beta_supply", "beta_drain", "beta_out", "p_out", "source_in")
TENSORS = ("K_supply", "K_drain")
#: per-cell bookkeeping the homogenize step records beside them (None in hand-made coefficients)
BOOKKEEPING = ("sink_rate", "p_supply_bar", "p_drain_bar", "cell_volume", "centroid")
#: the fields that belong to one supplying / one draining compartment (stacked per tree with per_tree)
SUPPLY_SIDE = ("K_supply", "beta_supply", "source_in", "p_supply_bar")
DRAIN_SIDE = ("K_drain", "beta_drain", "beta_out", "p_out", "sink_rate", "p_drain_bar")


@dataclass(frozen=True)
class Coefficients:
    """Per-cell coefficients in mesh-file cell order.

    K_supply, K_drain: (m, d, d) mm^3 s kg^-1; beta_supply, beta_drain, beta_out: (m,) mm s kg^-1;
    p_out: (m,) kg mm^-1 s^-2; source_in: (m,) s^-1, the cell mean of theta_in.
    Bookkeeping: sink_rate (m,) s^-1, the cell mean of the distributed outflow; p_supply_bar,
    p_drain_bar (m,) AV mean pressures (NaN where the AV holds no lower segment);
    cell_volume (m,) mm^3 (area x 1 mm in 2D); centroid (m, 3) mm.
    supply_trees, drain_trees: None (lumped) or the trees of the per-tree compartments, whose
    side's fields (SUPPLY_SIDE, DRAIN_SIDE) then carry a leading axis of that length.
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
    supply_trees: tuple[str, ...] | None = None
    drain_trees: tuple[str, ...] | None = None

    @property
    def n_cells(self) -> int:
        return self.beta_supply.shape[-1]

    @property
    def per_tree(self) -> bool:
        return self.supply_trees is not None

    @property
    def supply_names(self) -> tuple[str, ...]:
        """Names of the supplying compartments: ("supply",) when lumped, else the trees'."""
        return ("supply",) if self.supply_trees is None else tuple(self.supply_trees)

    @property
    def drain_names(self) -> tuple[str, ...]:
        return ("drain",) if self.drain_trees is None else tuple(self.drain_trees)

    def stacked(self, name: str) -> np.ndarray | None:
        """Field ``name`` with a leading compartment axis in either layout (one row when lumped)."""
        a = getattr(self, name)
        if a is None:
            return None
        side = self.supply_trees if name in SUPPLY_SIDE else self.drain_trees if name in DRAIN_SIDE else ()
        return a[None] if side is None else a

    def total(self, name: str) -> np.ndarray:
        """Sum of field ``name`` over its side's compartments (the lumped field itself when lumped)."""
        return self.stacked(name).sum(axis=0)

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
    if (c.supply_trees is None) != (c.drain_trees is None):
        raise ValueError(f"{source}: per-tree compartments on one side only (supply_trees "
                         f"{c.supply_trees}, drain_trees {c.drain_trees})")
    for name in (*SCALARS, *TENSORS):
        names = c.supply_names if name in SUPPLY_SIDE else c.drain_names
        want = (n_cells, dim, dim) if name in TENSORS else (n_cells,)
        if c.per_tree:
            want = (len(names), *want)
        a = getattr(c, name)
        if a.shape != want:
            raise ValueError(f"{source}: {name} has shape {a.shape}, expected {want}")
        for what, b in zip(names, c.stacked(name)):
            label = name if not c.per_tree else f"{name} of compartment {what}"
            _check_values(b, label, source, tensor=name in TENSORS,
                          signed=name not in ("beta_supply", "beta_drain", "beta_out", "source_in"))
    if not (c.stacked("beta_out") > 0).any():
        raise ValueError(f"{source}: beta_out is zero everywhere: no outflow, the problem is singular")


def _check_values(a: np.ndarray, name: str, source: str, tensor: bool, signed: bool) -> None:
    """Finite; non-negative unless ``signed``; tensors symmetric positive semi-definite."""
    bad = ~np.isfinite(a)
    if bad.any():
        cell = int(np.argwhere(bad)[0][0])
        n_bad = int(bad.any(axis=tuple(range(1, a.ndim))).sum())
        raise ValueError(f"{source}: {name} is not finite (NaN/inf) in {n_bad} cells, first cell {cell}")
    if not signed and (a < 0).any():
        raise ValueError(f"{source}: {name} is negative in {int((a < 0).sum())} cells "
                         f"(min {a.min():.3g} at cell {int(a.argmin())})")
    if not tensor:
        return
    asym = np.abs(a - a.transpose(0, 2, 1)).max()
    scale = np.abs(a).max() or 1.0
    if asym > 1e-10 * scale:
        raise ValueError(f"{source}: {name} is not symmetric (max |K - K^T| = {asym:.3g})")
    lam = np.linalg.eigvalsh(a).min(axis=1)
    neg = lam < -1e-12 * scale
    if neg.any():
        cell = int(np.argmin(lam))
        raise ValueError(f"{source}: {name} has a negative eigenvalue in {int(neg.sum())} cells "
                         f"(min {lam[cell]:.3g} at cell {cell})")


def supplied_cells(c: Coefficients, relative: float) -> np.ndarray:
    """(n_cells,) bool: True where the AV holds a lower-hierarchy supplying vessel, i.e. some supplying
    compartment's beta is positive and not raised by :func:`with_beta_floor` at ``relative``. Elsewhere the
    supply reaches the microcirculation only through the floor: such a healthy cell has no homeostatic
    perfusion to compare with (paper, growth stimulus)."""
    out = np.zeros(c.n_cells, bool)
    for b in c.stacked("beta_supply"):
        out |= (b > 0) & (b >= beta_floor_value(b, relative))
    return out


def beta_floor_value(beta: np.ndarray, relative: float) -> float:
    """The floor of one compartment's beta: ``relative`` x the median of its positive values (0 if none)."""
    pos = beta[beta > 0]
    return relative * float(np.median(pos)) if relative > 0 and len(pos) else 0.0


def with_beta_floor(c: Coefficients, relative: float) -> tuple[Coefficients, dict]:
    """beta_supply, beta_drain raised to ``relative`` x their median positive value where smaller
    (per compartment; the counts are summed over the compartments, the floor is the lowest; with per-tree
    compartments also ``floored_cells_<name>`` per compartment).

    Where an averaging volume holds no lower-hierarchy vessel a compartment has K = 0 and
    beta = 0, and its pressure is undefined (a zero row). The floor couples it weakly to the
    microcirculation instead, so p_supply (p_drain) follows p_micro there; the exchange stays
    symmetric, so mass is still conserved exactly. Returns the new coefficients and the number
    of floored cells per coefficient. relative = 0 leaves the coefficients unchanged.
    """
    counts = {}
    vals = {}
    for name, names in (("beta_supply", c.supply_names), ("beta_drain", c.drain_names)):
        rows = []
        floors = []
        for what, b in zip(names, c.stacked(name)):
            floor = beta_floor_value(b, relative)
            rows.append(np.where(b < floor, floor, b))
            floors.append(floor)
            counts[f"{name}_floored_cells"] = counts.get(f"{name}_floored_cells", 0) + int((b < floor).sum())
            if c.per_tree:
                counts[f"floored_cells_{what}"] = int((b < floor).sum())
        counts[f"{name}_floor"] = min(floors)
        vals[name] = np.stack(rows) if c.per_tree else rows[0]
    return replace(c, **vals), counts
