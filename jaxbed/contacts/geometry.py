"""Contact geometry of one pair: gap, unit normal and contact point (lattice units).

Every function acts on ONE pair (positions (3,), quaternions (4,) body → world, scalars) and returns
`(gap, normal, point)`; callers vmap over the pair list. Conventions:

- `gap`: signed surface distance, negative when the bodies overlap (−gap is the penetration depth).
- `normal`: unit vector pointing FROM body 1 TO body 2 (for a wall, from the particle into the wall).
- `point`: world contact point, the midpoint of the two closest surface points; for an overlap the
  midpoint of the overlap along the normal. With s₁ the surface point of body 1 along the normal,
  point = s₁ + ½ gap n and s₂ = s₁ + gap n.

A cylinder has radius r and half-length h along its body z axis. All functions are pure jnp,
jit/vmap-able, and have finite gradients at degenerate inputs (coincident centres, a point on the
cylinder axis, an axis exactly parallel or perpendicular to a wall): safe norms with a zero
derivative at zero, and a fallback direction (+z, or body +x radially) for zero vectors.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..ibm.markers import cylinder_markers
from ..particles import quaternion as quat
from ..particles.rigid import CYLINDER, ParticleProperties
from ..particles.solid_fraction import _safe_sqrt

NORMAL_SOFTNESS = 1.0 / 12.0
"""Softness ε/λ of the weighted cylinder–cylinder normal: markers within ε of the deepest share it with
weights exp(−(s − gap)/ε), so it turns continuously where the deepest marker passes from one body or
one face to another (ε = 0.05 for λ = 0.6)."""

_FLAT_TOL = 1e-6
"""|cos| (axis·wall normal) or |sin| below which a cylinder counts as lying flat / standing upright on a
wall: the support point is then ramped linearly to the middle of its contact line / cap, so round-off
in the quaternion does not throw the contact point to one end. Height error ≤ max(r, h)·_FLAT_TOL/4."""


def _safe_norm(v):
    """|v| over the last axis, with a zero derivative at v = 0."""
    return _safe_sqrt(jnp.sum(v * v, axis=-1))


def _unit_or(v, fallback):
    """v/|v| over the last axis; `fallback` (broadcast) where v = 0, with finite derivatives."""
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = n2 > 0
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, n2, 1.0)), fallback)


def _e(axis: int, dtype):
    return jnp.zeros(3, dtype).at[axis].set(1.0)


# ------------------------------------------------------------------------------------- sphere pairs
def sphere_sphere(x1, r1, x2, r2):
    """Two spheres; x2 may be a minimum-image position (periodicity is the caller's business).

    gap = |x₂ − x₁| − r₁ − r₂, n = (x₂ − x₁)/|x₂ − x₁| (+z for coincident centres),
    point = ½(x₁ + x₂) + ½(r₁ − r₂) n.
    """
    dx = x2 - x1
    n = _unit_or(dx, _e(2, dx.dtype))
    gap = _safe_norm(dx) - r1 - r2
    return gap, n, 0.5 * (x1 + x2) + 0.5 * (r1 - r2) * n


def _cylinder_sdf_body(p, radius, half_length):
    """Exact signed distance s and its outward unit gradient of body-frame points p (..., 3).

    ρ = |p_xy|, a = ρ − r, b = |z| − h: rim region (a, b > 0) s = √(a² + b²), n = (a ê_ρ + b sgn z ê_z)/s;
    otherwise s = max(a, b) and n = ê_ρ (side, a ≥ b) or sgn z ê_z (cap) — inside, the direction of
    least penetration. ê_ρ = body +x on the axis, sgn 0 = +1.
    """
    pxy, z = p[..., :2], p[..., 2]
    u = _unit_or(pxy, jnp.asarray([1.0, 0.0], p.dtype))
    sz = jnp.where(z >= 0, 1.0, -1.0).astype(p.dtype)
    a = _safe_norm(pxy) - radius
    b = sz * z - half_length
    rim = (a > 0) & (b > 0)
    e = jnp.sqrt(jnp.where(rim, a * a + b * b, 1.0))
    s = jnp.where(rim, e, jnp.maximum(a, b))
    side = a >= b
    cr = jnp.where(rim, a / e, jnp.where(side, 1.0, 0.0))
    cz = jnp.where(rim, b / e, jnp.where(side, 0.0, 1.0))
    return s, jnp.concatenate([cr[..., None] * u, (cz * sz)[..., None]], axis=-1)


def _cylinder_sdf_world(p, xc, qc, rc, half_length):
    rot = quat.to_matrix(qc)
    s, nb = _cylinder_sdf_body((p - xc) @ rot, rc, half_length)  # rows: Rᵀ(p − x_c)
    return s, nb @ rot.T


def cylinder_sdf(p, xc, qc, rc, half_length):
    """Exact signed distance (negative inside) of world points p (..., 3) to a finite solid cylinder."""
    return _cylinder_sdf_world(p, xc, qc, rc, half_length)[0]


def cylinder_sdf_normal(p, xc, qc, rc, half_length):
    """Outward unit gradient ∇s of the cylinder's signed distance at world points p (..., 3), world frame.

    Analytic (not autodiff): on the axis it falls back to body +x radially; inside, it points to the
    nearest surface (least penetration).
    """
    return _cylinder_sdf_world(p, xc, qc, rc, half_length)[1]


def sphere_cylinder(xs, rs, xc, qc, rc, half_length):
    """Sphere (body 1) and finite solid cylinder (body 2), exact.

    With s, m the cylinder's signed distance and outward normal at the sphere centre (side, cap, rim
    or centre inside): gap = s − r_s, n = −m, point = x_s − ½(s + r_s) m.
    """
    s, m = _cylinder_sdf_world(xs, xc, qc, rc, half_length)
    return s - rs, -m, xs - 0.5 * (s + rs) * m


# -------------------------------------------------------------------------------------------- walls
def _wall(axis: int, side: int, dtype):
    """Unit normal from the fluid into a wall: −e_axis for the low wall (side 0), +e_axis for the high one."""
    if axis not in (0, 1, 2) or side not in (0, 1):
        raise ValueError(f"wall axis = {axis}, side = {side}; valid: axis in (0, 1, 2), side in (0, 1)")
    return (1.0 if side == 1 else -1.0), _e(axis, dtype) * (1.0 if side == 1 else -1.0)


def sphere_plane(x, r, axis: int, side: int, plane_position):
    """Sphere (body 1) and a flat wall x_axis = plane_position (body 2); `axis`, `side` static.

    side 0: the solid lies below the plane (a wall bounding the domain from below), n = −e_axis,
    gap = x_axis − plane − r; side 1: solid above (high end), n = +e_axis, gap = plane − x_axis − r.
    point = x + (r + ½ gap) n.
    """
    sgn, n = _wall(axis, side, x.dtype)
    gap = sgn * (plane_position - x[axis]) - r
    return gap, n, x + (r + 0.5 * gap) * n


def cylinder_plane(xc, qc, rc, half_length, axis: int, side: int, plane_position, width: float = 0.0):
    """Finite cylinder (body 1) and a flat wall (body 2), exact gap and normal; `axis`, `side` as in
    `sphere_plane`.

    With a the cylinder axis and n the wall normal, c = a·n and n⊥ = n − c a (|n⊥| = √(1 − c²)):
    the support point (closest to the wall) is x_c + h sgn(c) a + r n⊥/|n⊥| (a rim point),
    gap = sgn (plane − x_c,axis) − h|c| − r|n⊥|.

    `width` = 0: point = support + ½ gap n; when the axis is parallel to the wall (c = 0) the support
    is the middle of the bottom line, when perpendicular (n⊥ = 0) the cap centre, and within |c|,
    |n⊥| < _FLAT_TOL it is ramped linearly there — outside that band it sits at one end, so a cylinder
    resting on its side or its cap rocks between the ends.
    `width` = λ > 0: the point is the centroid of both rims, each rim point weighted by
    w = max(0, 1 − (s − gap)/λ) with s its distance to the wall (in closed form: with A = 1 − (D − gap)/λ
    for a cap at centre distance D and B = r|n⊥|/λ, ∫w dφ = 2Aφ_c + 2B sin φ_c and ∫w cos φ dφ =
    2A sin φ_c + B(φ_c + sin φ_c cos φ_c), cos φ_c = −A/B clipped to [−1, 1]), moved along n to the
    support's level + ½ gap. It is the middle of the line or the cap centre when the cylinder lies
    flat or stands upright, and moves continuously towards the low end as it tilts (a restoring
    torque), so a resting cylinder comes to rest.
    """
    sgn, n = _wall(axis, side, xc.dtype)
    a = quat.rotate(qc, _e(2, xc.dtype))
    c = jnp.dot(a, n)
    n_perp = n - c * a
    perp = _safe_norm(n_perp)
    centre = sgn * (plane_position - xc[axis])  # distance of the centre from the wall
    gap = centre - half_length * jnp.abs(c) - rc * perp
    if width > 0:
        b = rc * perp / width
        total, point = 0.0, 0.0
        for sigma in (1.0, -1.0):  # the two caps, centres at x_c ± h a
            big = 1.0 - (centre - sigma * half_length * c - gap) / width  # A of this cap
            ratio = jnp.clip(-big / jnp.maximum(b, 1e-12), -1.0, 1.0)  # cos φ_c
            phi = jnp.arccos(jnp.clip(ratio, -1.0 + 1e-6, 1.0 - 1e-6))  # finite derivative
            sin = _safe_sqrt(jnp.maximum(1.0 - ratio * ratio, 0.0))
            full = big >= b  # the whole rim within λ: ∫w = 2πA, ∫w cos φ / B = π
            none = big <= -b
            w = jnp.where(full, 2.0 * jnp.pi * big, jnp.where(none, 0.0, 2.0 * big * phi + 2.0 * b * sin))
            # ∫w cos φ dφ / B, written without dividing by B (A/B = −cos φ_c in the partial case)
            c_over_b = jnp.where(full, jnp.pi, jnp.where(none, 0.0, phi - ratio * sin))
            total = total + w
            point = point + w * (xc + sigma * half_length * a) + c_over_b * rc * (rc / width) * n_perp
        point = point / total
        level = jnp.dot(xc, n) + half_length * jnp.abs(c) + rc * perp + 0.5 * gap
        return gap, n, point + (level - jnp.dot(point, n)) * n
    along = jnp.clip(c / _FLAT_TOL, -1.0, 1.0)
    support = xc + half_length * along * a + rc * n_perp / jnp.maximum(perp, _FLAT_TOL)
    return gap, n, support + 0.5 * gap * n


# ---------------------------------------------------------------------------------- cylinder pairs
def cylinder_contact_markers(radius: float, half_length: float, spacing: float = 0.6) -> np.ndarray:
    """Body-frame surface points (M, 3) for `cylinder_cylinder` (host numpy, built once).

    The IBM template (`jaxbed.ibm.markers.cylinder_markers`) without retraction: side rings including
    both rims, and cap rings, ≈ `spacing` apart.
    """
    return cylinder_markers(2.0 * radius, 2.0 * half_length, spacing, retraction=0.0).points


def cylinder_rim_markers(radius: float, half_length: float, spacing: float = 0.6) -> np.ndarray:
    """The two rims (edge circles) of `cylinder_contact_markers`, (M_rim, 3): the template of a cylinder
    much larger than the one it touches (`cylinder_templates`). Against a smaller cylinder's full
    template the larger body's faces are found by the smaller one's markers inside it; only its edges
    need markers of their own."""
    pts = cylinder_contact_markers(radius, half_length, spacing)
    rho = np.hypot(pts[:, 0], pts[:, 1])
    rim = (np.abs(np.abs(pts[:, 2]) - half_length) < 1e-9 * half_length) & (np.abs(rho - radius) < 1e-9 * radius)
    return pts[rim]


def cylinder_cylinder(x1, q1, r1, h1, x2, q2, r2, h2, markers1, markers2, width: float = 0.0, weights1=None,
                      weights2=None):
    """Two finite cylinders by surface markers: body-frame points markers_i (M_i, 3) of cylinder i.

    Each body's markers are tested against the other's exact signed distance s; the deepest one gives
    the gap, gap = min(min_k s₂(X₁ₖ), min_k s₁(X₂ₖ)). A marker's normal is −∇s₂ (marker on body 1) or
    +∇s₁ (on body 2), its contact point X − ½ s ∇s_other.

    `width` = 0: normal and point are the deepest marker's (argmin; the gradient of the gap is then
    exactly the normal). Both jump when another marker becomes the deepest — across a flat cap as
    round-off decides, or from one body's markers to the other's at an edge, where the two normals
    differ by tens of degrees — and a cylinder resting on such contacts is kept rocking (the jitter
    that kept cylinder beds from coming to rest: 10× the rest threshold after 3·10⁴ damped steps).
    `width` = λ > 0 (the marker spacing, as `add_contacts` sets it) makes both continuous:
    the point is the mean of the contact points of all markers within λ of the deepest, weighted by
    w = max(0, 1 − (s − gap)/λ), so a flat face on a flat face is carried at the centroid of the
    contact patch and a tilt moves it towards the low side (a restoring torque); the normal is the
    normalised sum of the marker normals weighted by exp(−(s − gap)/ε), ε = NORMAL_SOFTNESS·λ, so it
    turns smoothly where the deepest marker changes. Both bodies' markers enter, so the rims' partial
    weights balance. The gap, and so the spring law, is the same for both settings.

    Accuracy is bounded by the marker spacing: the markers are a subset of the surface, so the gap
    is never below the exact one: gap_exact ≤ gap ≤ gap_exact + ρ_c, ρ_c ≈ spacing/√2 the covering
    radius of the markers. Between curved surfaces the excess is second order, ≈ ρ_c²/(2r) ≈
    spacing²/(4r) (0.045 for spacing 0.6, r = 2); the argmin normal is then tilted by up to ≈ ρ_c/r rad
    and its point off by up to ≈ spacing (the weighted ones average this over the patch).
    Flat-on-flat contacts (cap on cap) have the exact gap.

    `weights1`, `weights2` (M_i,): 1 for a marker, 0 for padding (templates of different cylinders padded
    to one length with copies of a marker, which leave the deepest marker unchanged); None: all markers.
    """
    m1 = jnp.asarray(markers1, x1.dtype)
    m2 = jnp.asarray(markers2, x2.dtype)
    w1 = x1 + m1 @ quat.to_matrix(q1).T  # (M₁, 3) world
    w2 = x2 + m2 @ quat.to_matrix(q2).T
    s12, n12 = _cylinder_sdf_world(w1, x2, q2, r2, h2)  # body-1 markers in body 2
    s21, n21 = _cylinder_sdf_world(w2, x1, q1, r1, h1)
    i, j = jnp.argmin(s12), jnp.argmin(s21)
    g12, g21 = s12[i], s21[j]
    on1 = g12 <= g21
    gap = jnp.where(on1, g12, g21)
    normal = jnp.where(on1, -n12[i], n21[j])
    p12 = w1 - 0.5 * s12[:, None] * n12  # (M₁, 3) contact points of the body-1 markers
    p21 = w2 - 0.5 * s21[:, None] * n21
    if width > 0:
        a1 = jnp.maximum(0.0, 1.0 - (s12 - gap) / width)
        a2 = jnp.maximum(0.0, 1.0 - (s21 - gap) / width)
        e1 = jnp.exp(-(s12 - gap) / (NORMAL_SOFTNESS * width))
        e2 = jnp.exp(-(s21 - gap) / (NORMAL_SOFTNESS * width))
        if weights1 is not None:
            a1, e1 = a1 * weights1, e1 * weights1
        if weights2 is not None:
            a2, e2 = a2 * weights2, e2 * weights2
        point = (a1 @ p12 + a2 @ p21) / (jnp.sum(a1) + jnp.sum(a2))  # the deepest has w = 1
        return gap, _unit_or(e2 @ n21 - e1 @ n12, normal), point
    return gap, normal, jnp.where(on1, p12[i], p21[j])


def cylinder_templates(props: ParticleProperties, spacing: float):
    """Contact marker templates of the cylinder shapes: (markers (K, M, 3), weights (K, M), shapes ((r, h), …)).

    One template per distinct (diameter, length). The most numerous shape (a bed's) and any shape with no
    more markers than it get their full surface (`geometry.cylinder_contact_markers`); a larger one — the
    alien cylinder over a bed of short cylinders — gets its two rims only (`geometry.cylinder_rim_markers`):
    its faces are found by the smaller body's markers inside it, so the pair costs what two bed cylinders
    cost. Two such large bodies could touch face to face unseen: more than one is an error. Templates are
    padded to one length M with copies of their first marker, weight 0.
    """
    cyl = np.asarray(props.kind) == CYLINDER
    d, ell = np.asarray(props.diameter, np.float64)[cyl], np.asarray(props.length, np.float64)[cyl]
    shapes, counts = np.unique(np.round(np.stack([d, ell], axis=1), 9), axis=0, return_counts=True)
    full = [cylinder_contact_markers(0.5 * s[0], 0.5 * s[1], spacing) for s in shapes]
    cap = len(full[int(np.argmax(counts))])
    large = [k for k in range(len(shapes)) if len(full[k]) > cap]
    if sum(int(counts[k]) for k in large) > 1:
        raise ValueError("cylinder–cylinder contacts: more than one cylinder larger than the most numerous shape "
                         f"(d, l) = {tuple(shapes[int(np.argmax(counts))])}: "
                         f"{ {tuple(shapes[k]): int(counts[k]) for k in large} }; contacts between two large "
                         "cylinders are not implemented")
    templates = [cylinder_rim_markers(0.5 * s[0], 0.5 * s[1], spacing) if k in large else full[k]
                 for k, s in enumerate(shapes)]
    m = max(len(t) for t in templates)
    markers = np.stack([np.concatenate([t, np.repeat(t[:1], m - len(t), axis=0)]) for t in templates])
    weights = np.stack([np.arange(m) < len(t) for t in templates]).astype(np.float64)
    return markers, weights, tuple((0.5 * float(s[0]), 0.5 * float(s[1])) for s in shapes)
