"""Direct forcing: the immersed-boundary force that makes the fluid follow the rigid bodies.

At every marker l the fluid velocity is driven toward the rigid-body velocity U_l = u_p + ω_p × r_l.
With Guo's scheme the velocity seen by the collision is u = u* + F/(2ρ), so one forcing pass is

    f_l = 2 ρ_l (U_l − I[u*](X_l)),      F(x) = Σ_l f_l ΔV_l δ_h(x − X_l),      ΔV_l = ΔA_l Δx

(Uhlmann 2005, with Δt = Δx = 1); `iterations` > 1 repeats the pass on the corrected field and
accumulates f_l, the multi-direct forcing of Luo, Wang, Fan & Cen (2007) / Breugem (2012).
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
        """Templates for each particle ('sphere'/'cylinder', lattice-unit sizes), concatenated."""
        pts, vol, own = [], [], []
        for i, (shape, d, ell) in enumerate(zip(shapes, diameters, lengths)):
            t = marker_template(shape, float(d), float(ell) if shape == "cylinder" else None, spacing, retraction)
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
                   iterations: int = 1):
    """IBM force density on the lattice F (3, nx, ny, nz) and the marker forces f_l ΔV_l (M, 3).

    `u` is the Guo-shifted velocity without the IBM force and `rho` the density (nx, ny, nz).
    """
    stencil = build_stencil(x_markers, kernel, shape, boundaries)
    rho_m = interpolate(rho[None], stencil)[:, 0]
    field = jnp.zeros_like(u)
    marker_force = jnp.zeros_like(u_markers)
    for it in range(iterations):
        current = u if it == 0 else u + field / (2.0 * rho)
        df = 2.0 * rho_m[:, None] * (u_markers - interpolate(current, stencil)) * markers.volume[:, None]
        marker_force = marker_force + df
        field = field + spread(df, stencil, shape)
    return field, marker_force
