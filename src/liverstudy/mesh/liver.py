"""An anatomically shaped liver from blended primitives (implicit surface, mm), its landmarks and segments.

Axes: x from the patient's right (x < 0, right lobe) to left (x > 0, left lobe), y posterior
(y < 0) to anterior, z caudal to cranial. Construction (each step a smooth union or
subtraction of the previous shape with one primitive):

1. the right lobe dome and the medial part (segment IV, caudate) as superellipsoids,
   ended smoothly at the plane x = CORE_END, just right of the umbilical fissure;
2. the left lateral section (segments II + III), a flat ellipsoid thinner than a third of the
   right lobe, tapering to an edge;
3. the caudate lobe, a bulge on the posterior visceral side beside the IVC;
4. carved out: the concave visceral (inferior) surface with the hilum, the gallbladder fossa
   under the right lobe, the groove of the inferior vena cava on the posterior side, and the
   notch of the falciform ligament at the anterior edge of the fissure.

At scale 1 the organ encloses the paper's 2.40 L (measured on the gmsh mesh, LIVER_VOLUME_MM3)
with hull/volume 1.24 and a left lateral section of about 17 % (tests assert the targets).
The surface is the zero level set extracted on a grid finer than the mesh
(:mod:`liverstudy.mesh.level_set`), then remeshed by gmsh (:func:`liverstudy.mesh.generate.liver`).

Couinaud segments (:func:`couinaud_segments`) are assigned from the same geometry by five
planes and the caudate primitive, the textbook division (Couinaud 1957; Bismuth 1982):
the umbilical fissure (x = UMBILICAL_X) separates the left lateral section (II, III) from IV;
Cantlie's line (the middle hepatic vein plane, from the gallbladder fossa to the IVC) the left
liver from the right; the right hepatic vein plane the right anterior (V, VIII) from the right
posterior section (VI, VII); the portal plane (z = PORTAL_Z) the superior segments (VII, VIII,
IVa) from the inferior ones (V, VI, IVb); the left hepatic vein plane II (posterior-superior)
from III (anterior-inferior). Segment I is the caudate primitive. IVa and IVb are both 4.
"""
from __future__ import annotations

import numpy as np

from .level_set import level_set_surface

#: (center, semi-axes) of the primitives [mm] at scale 1
RIGHT_LOBE = (np.array([-37.0, -5.0, -4.0]), np.array([73.0, 77.0, 78.0]))
MEDIAL = (np.array([-8.0, 8.0, 10.0]), np.array([38.0, 60.0, 50.0]))
LEFT_LATERAL = (np.array([36.0, 12.0, 33.0]), np.array([71.0, 72.0, 24.0]))
CAUDATE = (np.array([2.0, -48.0, -12.0]), np.array([20.0, 16.0, 30.0]))
VISCERAL = (np.array([10.0, -30.0, -82.0]), np.array([80.0, 66.0, 58.0]))
GALLBLADDER_FOSSA = (np.array([-22.0, 42.0, -52.0]), np.array([13.0, 28.0, 13.0]))
IVC = (np.array([-6.0, -72.0]), 14.0)                   # vertical cylinder: (x, y) of the axis, radius
FALCIFORM_NOTCH = (np.array([10.0, 80.0, 2.0]), np.array([5.0, 24.0, 40.0]))
SUPERELLIPSE_POWER = 3.2     # of the right lobe and the medial part: fuller than ellipsoids
CORE_END = 7.0               # mm, where the right and medial parts end towards the left lateral section
BLENDS = {"core": 20.0, "core_end": 4.0, "lateral": 6.0, "caudate": 6.0, "visceral": 10.0,
          "fossa": 4.0, "ivc": 4.0, "notch": 3.0}       # smoothing widths [mm]
#: geometric scale so that the meshed organ encloses the paper's 2,403,749 mm^3 at liver_scale 1
SIZE = 1.009

#: enclosed volume at scale 1 [mm^3] (measured on the gmsh mesh at mesh_size 6; scales with scale^3)
LIVER_VOLUME_MM3 = 2.384e6

#: planes of the Couinaud division [mm, scale 1]
UMBILICAL_X = 11.0
CANTLIE = (np.array([-22.0, 42.0]), np.array([-6.0, -72.0]))            # gallbladder fossa -> IVC (x, y)
RIGHT_HEPATIC_VEIN = (np.array([-6.0, -72.0]), np.array([-110.0, 20.0]))  # IVC -> right lateral border (x, y)
PORTAL_Z = -8.0
LEFT_HEPATIC_VEIN = (np.array([0.0, 12.0, 33.0]), np.array([0.0, -0.8, 0.6]))   # point, normal: II side

#: landmarks at scale 1 [mm]: where the vessels meet the liver
HILUM = np.array([-3.0, -10.0, -23.0])             # portal vein and hepatic artery enter (visceral side)
HEPATIC_VEIN_OUTLET = np.array([-6.0, -54.0, 42.0])  # the hepatic veins join the IVC (posterior, cranial)
LANDMARKS = {"hilum": HILUM, "hepatic_vein_outlet": HEPATIC_VEIN_OUTLET}
#: default roots [mm, scale 1]: the k-th supplying tree's at HILUM + k ROOT_STEP["supply"] (hepatic
#: artery, portal vein), the k-th draining tree's at HEPATIC_VEIN_OUTLET + k ROOT_STEP["drain"]
#: artery and portal vein side by side (the portal vein posterior), hepatic veins along the IVC. The steps
#: (11.4 and 14 mm) exceed the two root vessels' radii plus clearance with the paper's flows: portal vein
#: 4.2 mm + artery 2.6 mm at 4,000 terminals per tree, growing like the number of levels^(1/4).
ROOT_STEP = {"supply": np.array([0.0, -11.0, 3.0]), "drain": np.array([-14.0, 0.0, 0.0])}


def _ellipsoid(p, center, axes):
    """Smooth approximate signed distance of an ellipsoid (negative inside) [mm]."""
    q = (p - center) / axes
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / axes, axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-300)


def _superellipsoid(p, center, axes, power=SUPERELLIPSE_POWER):
    """Approximate signed distance of |x/a|^n + |y/b|^n + |z/c|^n = 1 (negative inside) [mm]."""
    q = np.abs((p - center) / axes)
    return (np.sum(q**power, axis=-1) ** (1.0 / power) - 1.0) * np.min(axes)


def _vertical_cylinder(p, axis_xy, radius):
    return np.hypot(p[..., 0] - axis_xy[0], p[..., 1] - axis_xy[1]) - radius


def _smin(a, b, k):
    """Smooth union of two signed distances (polynomial, width k)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _smax(a, b, k):
    """Smooth intersection; _smax(a, -b, k) subtracts b."""
    return -_smin(-a, -b, k)


def liver_sdf(p: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Implicit function of the organ, negative inside; ``p`` has shape (..., 3) [mm]."""
    p = np.asarray(p, float) / (scale * SIZE)
    b = BLENDS
    core = _smin(_superellipsoid(p, *RIGHT_LOBE), _superellipsoid(p, *MEDIAL), b["core"])
    core = _smax(core, p[..., 0] - CORE_END, b["core_end"])
    body = _smin(core, _ellipsoid(p, *LEFT_LATERAL), b["lateral"])
    body = _smin(body, _ellipsoid(p, *CAUDATE), b["caudate"])
    body = _smax(body, -_ellipsoid(p, *VISCERAL), b["visceral"])
    body = _smax(body, -_ellipsoid(p, *GALLBLADDER_FOSSA), b["fossa"])
    body = _smax(body, -_vertical_cylinder(p, *IVC), b["ivc"])
    body = _smax(body, -_ellipsoid(p, *FALCIFORM_NOTCH), b["notch"])
    return scale * SIZE * body


def _side(p, line) -> np.ndarray:
    """Sign of the (x, y) cross product: > 0 left of the line a -> b seen from above."""
    a, b = line
    d = b - a
    return d[0] * (p[:, 1] - a[1]) - d[1] * (p[:, 0] - a[0])


def couinaud_segments(points: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Couinaud segment 1..8 of points (m, 3) inside the organ [mm] (construction in the module docstring)."""
    p = np.asarray(points, float) / (scale * SIZE)
    seg = np.zeros(len(p), dtype=np.int64)
    superior = p[:, 2] > PORTAL_Z
    lateral = p[:, 0] > UMBILICAL_X
    # Cantlie's line runs from the fossa (anterior) to the IVC (posterior); the left liver lies on its +x side
    left = (_side(p, CANTLIE) > 0) | lateral
    posterior_right = _side(p, RIGHT_HEPATIC_VEIN) > 0
    ii_side = (p - LEFT_HEPATIC_VEIN[0]) @ LEFT_HEPATIC_VEIN[1] > 0
    seg[lateral] = np.where(ii_side[lateral], 2, 3)
    medial = left & ~lateral
    seg[medial] = 4
    right = ~left
    seg[right & ~posterior_right] = np.where(superior[right & ~posterior_right], 8, 5)
    seg[right & posterior_right] = np.where(superior[right & posterior_right], 7, 6)
    seg[_ellipsoid(p, *CAUDATE) < 0] = 1
    return seg


#: sampling box of the level set at scale 1 [mm]
BOX = (np.array([-125.0, -100.0, -95.0]), np.array([125.0, 100.0, 95.0]))
#: surface area at scale 1 [mm^2] (measured), to size the decimated surface
LIVER_AREA_MM2 = 1.15e5


def liver_surface(scale: float = 1.0, spacing: float = 2.0,
                  edge: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Closed triangulation of the organ: level set sampled every ``spacing`` mm, decimated to
    triangles of about ``edge`` mm (None: as extracted)."""
    n = None if edge is None else max(4000, int(LIVER_AREA_MM2 * scale**2 / (0.43 * edge**2)))
    lo, hi = (b * scale * SIZE for b in BOX)
    return level_set_surface(lambda p: liver_sdf(p, scale), lo, hi, spacing, n)
