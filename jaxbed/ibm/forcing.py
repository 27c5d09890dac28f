"""Direct forcing: the immersed-boundary force that makes the fluid follow the rigid bodies.

At every marker l the fluid velocity is driven toward the rigid-body velocity U_l = u_p + ω_p × r_l.
With Guo's scheme the velocity seen by the collision is u = u* + F/(2ρ), so one forcing pass is

    f_l = 2 ρ_l (U_l − I[u*](X_l)),      F(x) = Σ_l f_l ΔV_l δ_h(x − X_l),      ΔV_l = ΔA_l Δx

(Uhlmann 2005, with Δt = Δx = 1); `iterations` > 1 repeats the pass on the corrected field and
accumulates f_l, the multi-direct forcing of Luo, Wang, Fan & Cen (2007) / Breugem (2012).

Stability where marker shells overlap. One pass changes the marker slip e = U − I[u*] by the operator
A e = I[S[ΔV e]], A_lm = ΔV_m Σ_n δ_h(x_n − X_l) δ_h(x_n − X_m) (non-negative, with real eigenvalues
≥ 0). The collision sees the half impulse, u* + F/2ρ (slip (1 − A) e), but the populations carry all
of F, so the fluid the next step streams from has slip (1 − 2A) e: one pass per step is linearly
stable only while the spectral radius of A is below 1 (two passes: (1 − 2A(2 − A)), below 2). A lone
shell stays well inside (Roma 3-point, markers 0.6Δ apart, retracted 0.4Δ: row sums a_l = Σ_m A_lm
≤ 0.83 for a sphere of d = 4, 0.69 at d = 6, 0.64 at d = 8), but where the shells of particles that
overlap (soft contacts) cross, the spectral radius reaches 1.1 for two spheres overlapping by 0.2 d and
≈ 1.9 for four — the slip there oscillates with growing amplitude while the bodies hardly move
(benchmarks/RESULTS.md, "IBM stability where marker shells overlap"). With `overlap_limit` θ ∈ (0, 1) each marker's force is scaled
by r_l = min(1, θ/a_l): the spectrum of A·diag(r) is that of diag(r)·A, whose row sums are ≤ θ, so the
spectral radius is ≤ θ (a non-negative matrix's is at most its largest row sum) and one pass is stable
whatever the overlap; markers with a_l ≤ θ (every lone shell above) are forced exactly as before.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..particles import quaternion as quat
from .kernels import DeltaKernel
from .markers import marker_template
from .transfer import build_stencil, interpolate, spread

IBM_OVERLAP_LIMIT = 0.9  # θ of scenes with two or more particles (scene key numerics.ibm_overlap_limit)


class Markers(eqx.Module):
    """All markers of a scene, concatenated over particles (constant arrays, lattice units).

    points  (M, 3) body-frame positions relative to the owner's centre
    volume  (M,)   ΔV_l = surface area carried × Δx
    owner   (M,)   int32 index of the particle each marker belongs to
    """

    points: Array
    volume: Array
    owner: Array

    @staticmethod
    def from_shapes(shapes, diameters, lengths, spacing=0.6, retraction=0.0, dtype=jnp.float32):
        """Templates for each particle ('sphere'/'cylinder', lattice-unit sizes), concatenated.

        `spacing` (cells) is one number for all particles or one per particle: a dense bed can take
        coarser markers than the intruder (each marker then carries a larger ΔA; Σ ΔA stays the nominal
        surface area)."""
        spacings = np.broadcast_to(np.asarray(spacing, np.float64), (len(shapes),))
        pts, vol, own = [], [], []
        for i, (shape, d, ell, h) in enumerate(zip(shapes, diameters, lengths, spacings)):
            t = marker_template(shape, float(d), float(ell) if shape == "cylinder" else None, float(h), retraction)
            pts.append(t.points)
            vol.append(t.areas)
            own.append(np.full(len(t.areas), i, np.int32))
        return Markers(jnp.asarray(np.concatenate(pts), dtype), jnp.asarray(np.concatenate(vol), dtype),
                       jnp.asarray(np.concatenate(own)))


def marker_kinematics(position, quaternion, velocity, omega, markers: Markers):
    """World positions X_l, arms r_l = X_l − x_p and rigid velocities U_l = u_p + ω_p × r_l, each (M, 3)."""
    o = markers.owner
    arm = quat.rotate(quaternion[o], markers.points)
    return position[o] + arm, arm, velocity[o] + jnp.cross(omega[o], arm)


def direct_forcing(u, rho, x_markers, u_markers, markers: Markers, kernel: DeltaKernel, shape, boundaries,
                   iterations: int = 1, overlap_limit: float = 0.0):
    """IBM force density on the lattice F (3, nx, ny, nz) and the marker forces f_l ΔV_l (M, 3).

    `u` is the Guo-shifted velocity without the IBM force and `rho` the density (nx, ny, nz).
    `overlap_limit` θ (static; 0 = off): scale each marker's force by min(1, θ/a_l), a_l the row sum of
    the forcing operator (module docstring), which keeps one pass stable where marker shells overlap.
    """
    stencil = build_stencil(x_markers, kernel, shape, boundaries)
    channels = [rho[None], u]
    if overlap_limit:  # the row sums a_l = I[S[ΔV]]_l interpolated in the same gather as ρ and u*
        channels.append(spread(markers.volume[:, None], stencil, shape))
    sampled = interpolate(jnp.concatenate(channels), stencil)  # (M, 4), or (M, 5) with the row sums
    scale = 2.0 * sampled[:, 0]
    if overlap_limit:
        scale = scale * overlap_relaxation(sampled[:, 4], overlap_limit)
    field = jnp.zeros_like(u)
    marker_force = jnp.zeros_like(u_markers)
    for it in range(iterations):
        seen = sampled[:, 1:4] if it == 0 else interpolate(u + field / (2.0 * rho), stencil)
        df = scale[:, None] * (u_markers - seen) * markers.volume[:, None]
        marker_force = marker_force + df
        field = field + spread(df, stencil, shape)
    return field, marker_force


def forcing_row_sums(stencil, volume, shape):
    """Row sums a_l = Σ_m A_lm (M,) of the one-pass forcing operator A e = I[S[ΔV e]] (module docstring)."""
    return interpolate(spread(volume[:, None], stencil, shape), stencil)[:, 0]


def overlap_relaxation(rows, limit: float):
    """Per-marker force factor r_l = min(1, θ/a_l) (M,) for row sums a_l ≥ 0 of the forcing operator
    (a_l = 0, a marker whose whole support lies outside the fluid, gets 1)."""
    return limit / jnp.maximum(rows, limit)
