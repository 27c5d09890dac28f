"""Particle outlines for figures: projections of spheres and cylinders onto a coordinate plane, and
their sections by a plane. Plain NumPy on SI positions (m); quaternions (w, x, y, z), the body z axis
is a cylinder's axis.
"""

from __future__ import annotations

import numpy as np

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def cylinder_axis(quaternion) -> np.ndarray:
    """Unit axis R(q) e_z (..., 3) of quaternions (..., 4) (w, x, y, z)."""
    q = np.asarray(quaternion, np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)], axis=-1)


def convex_hull(points) -> np.ndarray:
    """Convex hull (H, 2) of 2-D points (n, 2), counter-clockwise (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(points, np.float64), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def turn(o, a, b):  # z component of (a − o) × (b − o)
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def cylinder_projection(centre, quaternion, diameter, length, plane=("x", "z"), samples: int = 48) -> np.ndarray:
    """Outline (H, 2) of a solid cylinder projected onto the coordinate plane `plane` (e.g. x–z):
    the convex hull of its two end circles (a rectangle side-on, an ellipse-capped band when tilted,
    a circle end-on)."""
    c = np.asarray(centre, np.float64)
    a = cylinder_axis(quaternion)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    th = np.linspace(0.0, 2.0 * np.pi, samples, endpoint=False)
    ring = 0.5 * diameter * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
    rims = np.concatenate([c + 0.5 * length * a + ring, c - 0.5 * length * a + ring])
    cols = [AXIS_INDEX[plane[0]], AXIS_INDEX[plane[1]]]
    return convex_hull(rims[:, cols])


def cylinder_section_field(u, v, centre, quaternion, diameter, length, normal: str = "y", level: float = 0.0):
    """f(u, v) = max(|t| − ℓ/2, ρ − d/2) on the plane `normal` = level (u, v: the other two coordinates
    in x, y, z order, any broadcastable shape): t the axial and ρ the radial distance from the cylinder
    centre. The section of the cylinder by the plane is f ≤ 0, so its outline is the contour f = 0."""
    k = AXIS_INDEX[normal]
    others = [i for i in range(3) if i != k]
    u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    p = np.empty(u.shape + (3,))
    p[..., others[0]], p[..., others[1]], p[..., k] = u, v, level
    d = p - np.asarray(centre, np.float64)
    a = cylinder_axis(quaternion)
    t = d @ a
    rho = np.linalg.norm(d - t[..., None] * a, axis=-1)
    return np.maximum(np.abs(t) - 0.5 * length, rho - 0.5 * diameter)


def periodic_shifts(lo: float, hi: float, period: float | None, box: float) -> list[float]:
    """Shifts (0 and ±period) that bring an object spanning [lo, hi] into view of [0, box]."""
    if not period:
        return [0.0]
    return [s for s in (-period, 0.0, period) if hi + s > 0.0 and lo + s < box]


def wrap(value, period: float | None):
    """`value` mapped into [0, period) (unchanged when period is None)."""
    return value if not period else np.mod(value, period)


def min_image(delta, period: float | None):
    """Minimum-image difference on a periodic axis (unchanged when period is None)."""
    return delta if not period else delta - period * np.round(np.asarray(delta) / period)
