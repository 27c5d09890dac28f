"""Unit quaternions q = (w, x, y, z) for rigid-body orientation, body frame → world frame.

All functions act on the last axis and broadcast over leading axes. Rotation of a vector:
v' = q ⊗ (0, v) ⊗ q*. Angular velocity in the world frame ω drives dq/dt = ½ (0, ω) ⊗ q; in the body
frame Ω = R(q)ᵀ ω, dq/dt = ½ q ⊗ (0, Ω).

Everything is gradient-safe at zero rotation (no norm of a zero vector in a derivative path).
"""

from __future__ import annotations

import jax.numpy as jnp

_SMALL_ANGLE2 = 1e-6  # θ² below which exp(θ) uses its Taylor series (error < θ⁶/46080)


def identity(shape=(), dtype=jnp.float32):
    """Identity quaternion(s) of shape (*shape, 4)."""
    return jnp.zeros((*shape, 4), dtype).at[..., 0].set(1.0)


def multiply(p, q):
    """Hamilton product p ⊗ q; the rotation q is applied first, then p."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def conjugate(q):
    """q* = (w, −x, −y, −z): the inverse rotation of a unit quaternion."""
    return q * jnp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def normalize(q):
    """q / |q| (|q| > 0 assumed; a zero quaternion maps to the identity instead of NaN)."""
    n2 = jnp.sum(q * q, axis=-1, keepdims=True)
    ok = n2 > 0
    n = jnp.sqrt(jnp.where(ok, n2, 1.0))
    return jnp.where(ok, q / n, identity(q.shape[:-1], q.dtype))


def _cross(a, b):
    return jnp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def rotate(q, v):
    """R(q) v for a unit quaternion: v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def to_matrix(q):
    """Rotation matrix R(q), shape (..., 3, 3), with R v = rotate(q, v)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def from_axis_angle(axis, angle):
    """Rotation by `angle` (rad, right-handed) about `axis` (any length > 0)."""
    axis = jnp.asarray(axis)
    angle = jnp.asarray(angle)
    batch = jnp.broadcast_shapes(axis.shape[:-1], angle.shape)
    axis = jnp.broadcast_to(axis, (*batch, 3))
    angle = jnp.broadcast_to(angle, batch)
    n2 = jnp.sum(axis * axis, axis=-1, keepdims=True)
    ok = n2 > 0
    unit = jnp.where(ok, axis / jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)
    half = 0.5 * angle[..., None]
    return jnp.concatenate([jnp.cos(half), jnp.sin(half) * unit], axis=-1)


def from_rotation_vector(r):
    """exp(½ r): rotation by θ = |r| about r/|r|, i.e. (cos θ/2, sin(θ/2) r/θ).

    Taylor series below θ² = 1e-6 and a double-`where` safe norm, so values and all derivatives are
    finite at r = 0 (where the derivative of the vector part is ½ I).
    """
    t2 = jnp.sum(r * r, axis=-1, keepdims=True)
    small = t2 < _SMALL_ANGLE2
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    s = jnp.where(small, 0.5 - t2 / 48.0 + t2 * t2 / 3840.0, jnp.sin(0.5 * t) / t)
    c = jnp.where(small, 1.0 - t2 / 8.0 + t2 * t2 / 384.0, jnp.cos(0.5 * t))
    return jnp.concatenate([c, s * r], axis=-1)


def from_cayley(a):
    """Cayley rotation cay(â) = (I − â/2)⁻¹ (I + â/2) as a quaternion: (1, a/2)/√(1 + |a|²/4).

    A rotation about a by 2 arctan(|a|/2) = |a| − |a|³/12 + …; smooth everywhere (norm ≥ 1).
    """
    q = jnp.concatenate([jnp.ones_like(a[..., :1]), 0.5 * a], axis=-1)
    return q / jnp.sqrt(1.0 + 0.25 * jnp.sum(a * a, axis=-1, keepdims=True))


def integrate_orientation(q, omega_world, dt):
    """One step of dq/dt = ½ (0, ω) ⊗ q for constant world-frame ω: q ← exp(½ ω dt) ⊗ q, renormalised.

    Exact for constant ω; stays on the unit sphere to round-off; gradient-safe at ω = 0.
    """
    return normalize(multiply(from_rotation_vector(omega_world * dt), q))
