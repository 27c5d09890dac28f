"""Analytic signed distance and cell solid fractions φ of spheres and finite cylinders (lattice units).

φ is the fraction of a lattice cell covered by a particle; the volume integrals of the fluid inside a
particle (internal-fluid momentum for light particles: Kempe & Fröhlich 2012, J. Comput. Phys. 231;
Breugem 2012, J. Comput. Phys. 231) sum φ-weighted cell values. Cell (i, j, k) spans
[i, i+1) × [j, j+1) × [k, k+1) with its node at the centre.

Method: each cell is sub-sampled by n_sub³ points at the centres of its sub-cells, and each point
contributes a smoothed Heaviside H(−s) of the exact signed distance s (C¹ smoothstep over
|s| < w, w = 1/n_sub by default). The step is symmetric, H(s) + H(−s) = 1, so a flat interface keeps
its exact volume; the smoothing makes Σ φ f a C¹ function of the particle pose (useful gradients,
unlike a sharp point count, whose derivative vanishes almost everywhere).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from . import quaternion as quat
from .rigid import CYLINDER, ParticleProperties


def _safe_sqrt(x2):
    """√x for x ≥ 0 with a finite (zero) derivative at x = 0."""
    ok = x2 > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x2, 1.0)), 0.0)


def signed_distance_body(x, y, z, kind, diameter, length, has_cylinders: bool = True):
    """Exact signed distance (negative inside) of body-frame point components x, y, z (broadcast).
    With `has_cylinders` False (static) only the sphere branch is traced.

    Sphere: |p| − r. Finite cylinder of radius r, half-length h = ℓ/2 along z, with
    a = ρ − r, b = |z| − h: √(max(a,0)² + max(b,0)²) + min(max(a, b), 0).
    """
    r = 0.5 * diameter
    sphere = _safe_sqrt(x * x + y * y + z * z) - r
    if not has_cylinders:
        return sphere
    a = _safe_sqrt(x * x + y * y) - r
    b = jnp.abs(z) - 0.5 * length
    ap, bp = jnp.maximum(a, 0.0), jnp.maximum(b, 0.0)
    cylinder = _safe_sqrt(ap * ap + bp * bp) + jnp.minimum(jnp.maximum(a, b), 0.0)
    return jnp.where(kind == CYLINDER, cylinder, sphere)


def signed_distance(points, position, quaternion, kind, diameter, length):
    """Signed distance of world `points` (..., 3) to one particle (position (3,), quaternion (4,))."""
    p = quat.rotate(quat.conjugate(quaternion), points - position)
    return signed_distance_body(p[..., 0], p[..., 1], p[..., 2], kind, diameter, length)


def smooth_heaviside(s, width):
    """H_w(s): 0 for s ≤ −w, 1 for s ≥ w, C¹ cubic smoothstep between; H_w(s) + H_w(−s) = 1."""
    t = jnp.clip(0.5 + 0.5 * s / width, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def stencil_box(props: ParticleProperties) -> int:
    """Smallest valid static `box` for these particles: ceil(max extent) + 2 (host int)."""
    return int(math.ceil(props.max_extent())) + 2


def solid_fraction_stencil(
    position,
    quaternion,
    props: ParticleProperties,
    shape: tuple[int, int, int],
    box: int,
    n_sub: int = 4,
    periodic: tuple[bool, bool, bool] = (True, True, True),
    width: float | None = None,
    has_cylinders: bool = True,
):
    """Cells around each particle and their solid fractions.

    position (N, 3), quaternion (N, 4); `shape` (nx, ny, nz), `box`, `n_sub`, `periodic`, `width`
    static. Returns (index (N, B) int32 flat C-order cell indices i·ny·nz + j·nz + k, φ (N, B)),
    B = b_x b_y b_z: the box of cells [i₀, i₀ + b_a) per axis with i₀ = ⌊x + ½ − b_a/2⌋, which covers
    at least b_a/2 − ½ on each side of the centre; b_a = `box`, or the axis length n_a on a periodic
    axis shorter than `box` (each cell then enters once, from the image within n_a/2 of the centre:
    exact while the body reaches less than n_a/2 − 1 from its centre along that axis, i.e. does not
    touch its own periodic image — a long cylinder in a narrow box, upright or leaning). `box` ≥
    ceil(max extent) + 2 keeps the smoothed shape (which reaches `width` ≤ ½ beyond the surface) inside
    it. Periodic axes wrap indices; on the others out-of-range cells get φ = 0 and a clamped index.
    `width` defaults to 1/n_sub.
    """
    w = 1.0 / n_sub if width is None else float(width)
    if not 0.0 < w <= 0.5:
        raise ValueError(f"solid_fraction_stencil width = {w}; valid: 0 < width <= 0.5")
    sizes = tuple(min(box, n) if per else box for n, per in zip(shape, periodic))  # (b_x, b_y, b_z)
    dtype = position.dtype
    nb = position.shape[0]
    sub = (jnp.arange(n_sub, dtype=dtype) + 0.5) / n_sub

    base = jnp.floor(jax.lax.stop_gradient(position) + 0.5 - 0.5 * jnp.asarray(sizes, dtype)).astype(jnp.int32)
    idx = [base[:, a, None] + jnp.arange(b) for a, b in enumerate(sizes)]  # per axis (N, b_a) unwrapped cells
    # sub-point offsets from the particle centre, per axis: (N, b_a, n_sub)
    rel = [i[..., None].astype(dtype) + sub - position[:, a, None, None] for a, i in enumerate(idx)]
    # world axes in broadcast slots (N, b_x, b_y, b_z, sub_z); the x and y sub-points are summed
    # one (x, y) pair at a time in a scan, so no array holds all n_sub³ sub-point values of a cell at
    # once and only one sub-line's values (and, in forward mode, their tangents) are alive at a time;
    # the body is checkpointed, so reverse mode recomputes each sub-line instead of storing n_sub²
    # arrays of (N, B, n_sub) distances and Heaviside values.
    rx = jnp.moveaxis(rel[0], -1, 0)[:, :, :, None, None, None]  # (n_sub, N, b_x, 1, 1, 1)
    ry = jnp.moveaxis(rel[1], -1, 0)[:, :, None, :, None, None]  # (n_sub, N, 1, b_y, 1, 1)
    rz = rel[2][:, None, None, :, :]  # (N, 1, 1, b_z, n_sub)
    pairs = (jnp.repeat(rx, n_sub, axis=0), jnp.tile(ry, (n_sub,) + (1,) * (ry.ndim - 1)))

    def per_particle(a):
        return a.reshape(nb, 1, 1, 1, 1)

    radius = 0.5 * per_particle(props.diameter)
    if has_cylinders:
        r = quat.to_matrix(quaternion).reshape(nb, 3, 3, 1, 1, 1, 1)  # body = Rᵀ rel
        kind, diameter, length = per_particle(props.kind), per_particle(props.diameter), per_particle(props.length)

    def sub_line(phi, xy):
        x, y = xy
        if has_cylinders:
            bx, by, bz = (r[:, 0, k] * x + r[:, 1, k] * y + r[:, 2, k] * rz for k in range(3))
            sd = signed_distance_body(bx, by, bz, kind, diameter, length, True)
        else:  # spheres: rotation-invariant, |p|² is a broadcast sum of per-axis squares
            sd = _safe_sqrt(x * x + y * y + rz * rz) - radius
        return phi + jnp.sum(smooth_heaviside(-sd, w), axis=-1), None

    phi = jax.lax.scan(jax.checkpoint(sub_line), jnp.zeros((nb,) + sizes, dtype), pairs)[0] / n_sub**3  # (N, b_x, b_y, b_z)

    valid = jnp.ones((nb,) + sizes, bool)
    wrapped = []
    for a, (n, per) in enumerate(zip(shape, periodic)):
        ia = idx[a]
        if per:
            ia = jnp.mod(ia, n)
        else:
            inside = (ia >= 0) & (ia < n)
            sl = [slice(None), None, None, None]
            sl[a + 1] = slice(None)
            valid = valid & inside[tuple(sl)]
            ia = jnp.clip(ia, 0, n - 1)
        wrapped.append(ia)
    nx, ny, nz = shape
    flat = (wrapped[0][:, :, None, None] * ny + wrapped[1][:, None, :, None]) * nz + wrapped[2][:, None, None, :]
    phi = jnp.where(valid, phi, 0.0)
    cells = sizes[0] * sizes[1] * sizes[2]
    return flat.reshape(nb, cells).astype(jnp.int32), phi.reshape(nb, cells)


def solid_fraction_field(index, phi, shape):
    """Scatter stencils into a (nx, ny, nz) field Σ_p φ_p (overlaps add; clamped cells carry φ = 0)."""
    n = shape[0] * shape[1] * shape[2]
    return jnp.zeros(n, phi.dtype).at[index.reshape(-1)].add(phi.reshape(-1)).reshape(shape)
