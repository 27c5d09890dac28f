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

Only cells near the surface need the sub-samples. The exact signed distance is 1-Lipschitz and a
sub-sample lies within r_n = √3 (1 − 1/n_sub)/2 of its cell centre, so a cell whose centre distance
s_c has |s_c| ≥ w + r_n has every sub-sample saturated: φ = 1 (s_c < 0) or 0, exactly. With a
`shell` capacity K the n_sub³ samples are evaluated only for the K cells of smallest |s_c| of each
particle's box (the others take 0 or 1 from s_c); K ≥ the number of cells with |s_c| < w + r_n
gives exactly the full computation. `shell_capacity` bounds that number by the volume of the
parallel shell (Steiner's formula): at n_sub = 4 a d = 12, ℓ = 24 cylinder needs 2716 of its 29³
box's cells (11 %), a d = 6 sphere 329 of 8³ (64 %, where the selection costs more than it saves).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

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


SOLID_FRACTION_SAMPLES = 4  # n_sub: sub-samples per cell axis of the solid fractions (scene default)


class SolidGroup(NamedTuple):
    """Particles whose solid fractions are evaluated together (static): their `indices` (None = all),
    the `box` of cells per axis around each, whether the group holds cylinders, the sub-samples
    `n_sub` per cell axis and the `shell` capacity (cells sub-sampled per particle, those nearest the
    surface; None = the whole box; `solid_fraction_stencil`)."""

    indices: tuple | None
    box: int
    has_cylinders: bool
    n_sub: int = SOLID_FRACTION_SAMPLES
    shell: int | None = None


def stencil_box(props: ParticleProperties) -> int:
    """Smallest valid static `box` for these particles: ceil(max extent) + 2 (host int)."""
    return int(math.ceil(props.max_extent())) + 2


def particle_box(kind: int, diameter: float, length: float) -> int:
    """Static box (cells per axis) of one particle, as `stencil_box`: ceil(extent) + 2, the extent d for
    a sphere and √(d² + ℓ²) for a cylinder (host int, lengths in cells)."""
    return int(math.ceil(math.hypot(diameter, length) if kind == CYLINDER else diameter)) + 2


def saturation_distance(n_sub: int, width: float | None = None) -> float:
    """w + √3 (1 − 1/n_sub)/2: cells whose centre lies at least this far from the surface have φ
    exactly 0 or 1 (module docstring)."""
    w = 1.0 / n_sub if width is None else float(width)
    return w + 0.5 * math.sqrt(3.0) * (1.0 - 1.0 / n_sub)


def shell_capacity(kind: int, diameter: float, length: float, n_sub: int, box: int, width: float | None = None) -> int:
    """Host bound K on the cells of one particle whose centres lie within the saturation distance r
    of its surface: the parallel shell's volume by Steiner's formula for a convex body B,
    V(B ⊕ r) − V(B ⊖ r) ≤ 2 A r + M r² + (4π/3) r³ (A the area, M the integrated mean curvature:
    4πR for a sphere, π ℓ + π² a for a cylinder of radius a), times 1.25 plus 32 cells for the
    lattice's counting error, capped at the box's box³ cells. Lengths in cells."""
    r, a = saturation_distance(n_sub, width), 0.5 * diameter
    if kind == CYLINDER:
        area, mean = 2 * math.pi * a * length + 2 * math.pi * a * a, math.pi * length + math.pi**2 * a
    else:
        area, mean = 4 * math.pi * a * a, 4 * math.pi * a
    shell = 2 * area * r + mean * r * r + 4 / 3 * math.pi * r**3
    return int(min(box**3, math.ceil(1.25 * shell) + 32))


SHELL_FRACTION = 0.25  # sub-sample only the surface cells where they are at most this fraction of the box


def shell_or_box(kind: int, diameter: float, length: float, n_sub: int, box: int) -> int | None:
    """The `shell` argument of `solid_fraction_stencil` for one particle (host): its `shell_capacity`
    where that is at most `SHELL_FRACTION` of the box (long cylinders, where the selection pays), else
    None (the whole box: small spheres, where selecting cost more than it saved)."""
    cap = shell_capacity(kind, diameter, length, n_sub, box)
    return cap if cap <= SHELL_FRACTION * box**3 else None


def sub_samples(kind: int, diameter: float, length: float, n_sub: int) -> int:
    """Sub-points evaluated per step for one free particle (host; the cost model's count): the cells
    sub-sampled (shell or whole box) times n_sub³. Lengths in cells."""
    box = particle_box(kind, diameter, length)
    shell = shell_or_box(kind, diameter, length, n_sub, box)
    return (box**3 if shell is None else shell) * n_sub**3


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
    shell: int | None = None,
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
    `width` defaults to 1/n_sub. `shell` (static) sub-samples only that many cells per particle, those
    nearest the surface (module docstring; `shell_capacity` gives a capacity that keeps φ exact);
    None sub-samples the whole box.
    """
    w = 1.0 / n_sub if width is None else float(width)
    if not 0.0 < w <= 0.5:
        raise ValueError(f"solid_fraction_stencil width = {w}; valid: 0 < width <= 0.5")
    sizes = tuple(min(box, n) if per else box for n, per in zip(shape, periodic))  # (b_x, b_y, b_z)
    dtype = position.dtype
    nb = position.shape[0]
    base = jnp.floor(jax.lax.stop_gradient(position) + 0.5 - 0.5 * jnp.asarray(sizes, dtype)).astype(jnp.int32)
    idx = [base[:, a, None] + jnp.arange(b) for a, b in enumerate(sizes)]  # per axis (N, b_a) unwrapped cells
    cells = sizes[0] * sizes[1] * sizes[2]
    if shell is not None and shell < cells:
        phi = _shell_fractions(idx, sizes, position, quaternion, props, n_sub, w, has_cylinders, shell)
    else:
        phi = _box_fractions(idx, sizes, position, quaternion, props, n_sub, w, has_cylinders)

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
    return flat.reshape(nb, cells).astype(jnp.int32), phi.reshape(nb, cells)


def _body_distance(x, y, z, quaternion, props, has_cylinders: bool, lead: int):
    """Signed distance of offsets (x, y, z) from the particle centres (world axes; broadcast arrays
    with the particle axis first and `lead` further axes)."""
    nb = props.diameter.shape[0]

    def per_particle(a):
        return a.reshape((nb,) + (1,) * lead)

    if not has_cylinders:  # spheres: rotation-invariant, |p|² is a broadcast sum of per-axis squares
        return _safe_sqrt(x * x + y * y + z * z) - 0.5 * per_particle(props.diameter)
    r = quat.to_matrix(quaternion).reshape((nb, 3, 3) + (1,) * lead)  # body = Rᵀ rel
    bx, by, bz = (r[:, 0, k] * x + r[:, 1, k] * y + r[:, 2, k] * z for k in range(3))
    return signed_distance_body(bx, by, bz, per_particle(props.kind), per_particle(props.diameter),
                                per_particle(props.length), True)


def _sub_sampled(rx, ry, rz, quaternion, props, n_sub: int, w: float, has_cylinders: bool, shape: tuple):
    """Σ over n_sub³ sub-points of H_w(−s), divided by n_sub³, for per-axis sub-point offsets rx, ry, rz
    (N, ..., n_sub) on a common cell layout `shape` (N, ...). The x and y sub-points are taken one
    (x, y) pair at a time in a scan, and within it the n_sub z sub-points one after another, each
    adding a cell-layout array: no array holds all n_sub³ sub-point values of a cell at once, only one
    sub-point's values (and, in forward mode, their tangents) are alive at a time, and no sum runs
    over a short trailing axis (which XLA's CPU backend reduced slowly). The body is checkpointed, so
    reverse mode recomputes each sub-line instead of storing its distances and Heaviside values."""
    lead = len(shape) - 1  # the cell-layout axes after the particle axis
    xs = jnp.moveaxis(rx, -1, 0)  # (n_sub, N, ...)
    ys = jnp.moveaxis(ry, -1, 0)
    pairs = (jnp.repeat(xs, n_sub, axis=0), jnp.tile(ys, (n_sub,) + (1,) * (ys.ndim - 1)))

    def sub_line(phi, xy):
        for k in range(n_sub):
            phi = phi + smooth_heaviside(-_body_distance(*xy, rz[..., k], quaternion, props, has_cylinders, lead), w)
        return phi, None

    zero = jnp.zeros(shape, rz.dtype)
    return jax.lax.scan(jax.checkpoint(sub_line), zero, pairs)[0] / n_sub**3


def _box_fractions(idx, sizes, position, quaternion, props, n_sub, w, has_cylinders):
    """φ (N, b_x, b_y, b_z) of every cell of the box (cells `idx` per axis, (N, b_a) each)."""
    sub = (jnp.arange(n_sub, dtype=position.dtype) + 0.5) / n_sub
    # sub-point offsets from the particle centre, per axis (N, b_a, n_sub), in broadcast slots
    rel = [i[..., None].astype(position.dtype) + sub - position[:, a, None, None] for a, i in enumerate(idx)]
    rx = rel[0][:, :, None, None, :]  # (N, b_x, 1, 1, n_sub)
    ry = rel[1][:, None, :, None, :]  # (N, 1, b_y, 1, n_sub)
    rz = rel[2][:, None, None, :, :]  # (N, 1, 1, b_z, n_sub)
    return _sub_sampled(rx, ry, rz, quaternion, props, n_sub, w, has_cylinders, (rel[0].shape[0],) + tuple(sizes))


def _shell_fractions(idx, sizes, position, quaternion, props, n_sub, w, has_cylinders, shell: int):
    """φ (N, b_x, b_y, b_z) with only the `shell` cells nearest each surface sub-sampled; the others
    take 1 inside and 0 outside from the centre distance (exact where they saturate)."""
    nb, dtype = position.shape[0], position.dtype
    centre = [i.astype(dtype) + 0.5 - position[:, a, None] for a, i in enumerate(idx)]  # (N, b_a)
    sd_c = _body_distance(centre[0][:, :, None, None], centre[1][:, None, :, None], centre[2][:, None, None, :],
                          quaternion, props, has_cylinders, 3).reshape(nb, -1)
    _, near = jax.lax.top_k(-jnp.abs(jax.lax.stop_gradient(sd_c)), shell)  # (N, K) flat box cells
    by, bz = sizes[1], sizes[2]
    cell = (near // (by * bz), (near // bz) % by, near % bz)
    sub = (jnp.arange(n_sub, dtype=dtype) + 0.5) / n_sub
    rel = [jnp.take_along_axis(centre[a], cell[a], axis=1)[..., None] - 0.5 + sub for a in range(3)]  # (N, K, n)
    phi_near = _sub_sampled(*rel, quaternion, props, n_sub, w, has_cylinders, (nb, shell))
    phi = jnp.where(sd_c < 0, 1.0, 0.0).astype(dtype)
    phi = phi.at[jnp.arange(nb)[:, None], near].set(phi_near)
    return phi.reshape((nb,) + tuple(sizes))


def solid_fraction_field(index, phi, shape):
    """Scatter stencils into a (nx, ny, nz) field Σ_p φ_p (overlaps add; clamped cells carry φ = 0)."""
    n = shape[0] * shape[1] * shape[2]
    return jnp.zeros(n, phi.dtype).at[index.reshape(-1)].add(phi.reshape(-1)).reshape(shape)


def solid_groups(props: ParticleProperties, n_sub=SOLID_FRACTION_SAMPLES) -> tuple:
    """Static solid-fraction groups (`SolidGroup`, ...) of ParticleProperties: free particles of one
    kind, one box size and one sub-sampling `n_sub` (one number, or one per particle), each with the
    shell capacity of its largest member where sub-sampling only the cells near the surface pays
    (`shell_or_box`: long cylinders, not small spheres).

    Fixed particles belong to no group: they never move, so their internal-fluid momentum (which
    only enters their own, unused, Newton–Euler update) is not evaluated; their hydrodynamic force is
    the marker reaction alone. With every particle fixed the result is one empty group.
    """
    kinds = np.asarray(props.kind)
    free = ~np.asarray(props.fixed, bool)
    samples = np.broadcast_to(np.asarray(n_sub, int), kinds.shape)
    d, ell = np.asarray(props.diameter, np.float64), np.asarray(props.length, np.float64)
    boxes = np.array([particle_box(k, di, li) for k, di, li in zip(kinds.tolist(), d, ell)], int)
    keys = sorted(set(zip(kinds[free].tolist(), boxes[free].tolist(), samples[free].tolist())))
    groups = []
    for k, b, n in keys:
        members = np.nonzero(free & (kinds == k) & (boxes == b) & (samples == n))[0]
        shells = [shell_or_box(k, d[i], ell[i], n, b) for i in members]
        shell = None if None in shells else max(shells)
        groups.append(SolidGroup(tuple(int(i) for i in members), int(b), bool(k == CYLINDER), int(n), shell))
    return tuple(groups) or (SolidGroup((), 1, False, int(samples.max(initial=SOLID_FRACTION_SAMPLES))),)
