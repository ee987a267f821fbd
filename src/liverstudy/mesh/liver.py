"""A liver-like organ from blended primitives (implicit surface, mm).

Axes: x from the patient's right (x < 0, right lobe) to left (x > 0, left lobe),
y posterior (y < 0) to anterior, z caudal to cranial. The right lobe is a large
ellipsoid, the left lobe a flatter one smoothly united with it; a third
ellipsoid, smoothly subtracted from below, carves the concave visceral
(inferior) surface. At scale 1 the organ encloses 2.44 L in a 192 x 164 x 167 mm box.
"""
from __future__ import annotations

import numpy as np

from .surface import star_shaped_surface

#: (center, semi-axes) of the primitives [mm]
RIGHT_LOBE = (np.array([-28.0, 0.0, 0.0]), np.array([70.0, 82.0, 85.0]))
LEFT_LOBE = (np.array([42.0, 8.0, 18.0]), np.array([52.0, 60.0, 52.0]))
VISCERAL = (np.array([18.0, -30.0, -90.0]), np.array([70.0, 55.0, 42.0]))
BLEND_UNION = 25.0      # mm, smoothing width of the lobe union
BLEND_CARVE = 15.0      # mm, smoothing width of the visceral carve
STAR_CENTER = np.array([-20.0, 0.0, 15.0])

#: enclosed volume at scale 1 [mm^3] (measured on the gmsh mesh; scales with scale^3)
LIVER_VOLUME_MM3 = 2.44e6

#: default roots at scale 1 [mm]: portal hilum on the visceral side, hepatic veins cranial-posterior
HILUM = np.array([5.0, -10.0, -30.0])
HEPATIC_VEIN_OUTLET = np.array([-5.0, -35.0, 55.0])


def _ellipsoid(p: np.ndarray, center: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Smooth approximate signed distance of an ellipsoid (negative inside) [mm]."""
    q = (p - center) / axes
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / axes, axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-300)


def _smin(a, b, k):
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def liver_sdf(p: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Implicit function of the organ, negative inside; ``p`` has shape (..., 3) [mm]."""
    p = np.asarray(p, float) / scale
    body = _smin(_ellipsoid(p, *RIGHT_LOBE), _ellipsoid(p, *LEFT_LOBE), BLEND_UNION)
    carve = _ellipsoid(p, *VISCERAL)
    return scale * -_smin(-body, carve, BLEND_CARVE)


def liver_surface(scale: float = 1.0, level: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Closed outward triangulation of the organ surface (star-shaped from STAR_CENTER)."""
    return star_shaped_surface(lambda p: liver_sdf(p, scale), STAR_CENTER * scale,
                               r_max=200.0 * scale, level=level, samples=200, name="liver")
