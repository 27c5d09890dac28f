"""Hydrodynamic force and torque on the particles (lattice units).

    F_p = −Σ_{l∈p} f_l ΔV_l + d/dt ∫_{V_p} ρu dV,
    T_p = −Σ_{l∈p} r_l × f_l ΔV_l + d/dt ∫_{V_p} (x − x_p) × ρu dV

The first terms are the reaction to the immersed-boundary force (segment sums over the marker
owners); the second are the rate of change of the momentum of the fluid inside the particle, computed
explicitly from the lattice with cell solid fractions of the analytic shape (Kempe & Fröhlich 2012;
Breugem 2012) rather than with Uhlmann's rigid-body approximation, which is unstable for density
ratios near one — the paper's bed particles have ρ_p/ρ = 1.1.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .solid_fraction import solid_fraction_stencil


class Coupling(eqx.Module):
    """Fluid–particle memory carried between steps, and the last hydrodynamic loads (N, 3) each.

    internal_momentum          P_p = ∫ φ_p (ρu* + F) dV at the previous step, after its forcing (u* the
                               velocity with the body force's half shift, F the immersed-boundary
                               force: the momentum the populations carry after the collision)
    internal_angular_momentum  L_p = ∫ φ_p (x − x_p) × (ρu* + F) dV, likewise
    force, torque              hydrodynamic force and torque applied in the last step (output; after the
                               virtual-mass filter when `ParticleConfig.virtual_mass` > 0, which reads them)
    """

    internal_momentum: Array
    internal_angular_momentum: Array
    force: Array
    torque: Array


def marker_reaction(marker_force, arm, owner, n_particles: int):
    """(−Σ f_l ΔV_l, −Σ r_l × f_l ΔV_l) per particle, (N, 3) each."""
    force = -jax.ops.segment_sum(marker_force, owner, n_particles)
    torque = -jax.ops.segment_sum(jnp.cross(arm, marker_force), owner, n_particles)
    return force, torque


def internal_momentum(momentum, position, quaternion, props, shape, box: int, periodic, n_sub: int = 4,
                      has_cylinders: bool = True, shell: int | None = None):
    """Momentum and angular momentum of the fluid inside each particle, (N, 3) each.

    `momentum` is ρu (3, nx, ny, nz); cell centres are taken relative to the particle centre with the
    minimum image on periodic axes. `shell` is the solid fractions' sub-sampled cell capacity
    (`solid_fraction_stencil`).
    """
    index, phi = solid_fraction_stencil(position, quaternion, props, shape, box, n_sub, periodic,
                                        has_cylinders=has_cylinders, shell=shell)
    weighted = jnp.take(momentum.reshape(3, -1), index, axis=1) * phi[None]  # φ ρu per cell, (3, N, B)
    _, ny, nz = shape
    cells = (index // (ny * nz), (index // nz) % ny, index % nz)
    arm = []  # cell centre − particle centre per axis (N, B), minimum image on periodic axes
    for a, (n, per) in enumerate(zip(shape, periodic)):
        r = cells[a].astype(position.dtype) + 0.5 - position[:, a, None]
        arm.append(r - n * jnp.round(r / n) if per else r)
    p_int = jnp.sum(weighted, axis=2).T
    l_int = jnp.stack([jnp.sum(arm[(c + 1) % 3] * weighted[(c + 2) % 3] - arm[(c + 2) % 3] * weighted[(c + 1) % 3],
                               axis=1) for c in range(3)], axis=-1)  # Σ φ (x − x_p) × ρu
    return p_int, l_int


def internal_momenta(momentum, particles, props, groups, n_particles: int, shape, periodic):
    """`internal_momentum` of every particle, (N, 3) each, evaluated group by group.

    `groups` are the static `solid_fraction.SolidGroup`s (`ParticleConfig.groups()`): each evaluates its
    members with its own box, sub-sampling and shell; particles in no group (fixed ones) get zeros.
    """
    p_int = jnp.zeros_like(particles.position)
    l_int = jnp.zeros_like(particles.position)
    for g in groups:
        if g.indices is not None and not g.indices:  # every particle fixed
            continue
        whole = g.indices is None or g.indices == tuple(range(n_particles))
        idx = slice(None) if whole else np.asarray(g.indices, np.int32)
        members = props if whole else jax.tree.map(lambda a: a[idx], props)
        p_g, l_g = internal_momentum(momentum, particles.position[idx], particles.quaternion[idx], members,
                                     shape, g.box, periodic, g.n_sub, g.has_cylinders, g.shell)
        if whole:
            return p_g, l_g
        p_int, l_int = p_int.at[idx].set(p_g), l_int.at[idx].set(l_g)
    return p_int, l_int


def stabilised_loads(force, torque, coupling: Coupling, density, virtual_mass: float):
    """Hydrodynamic force and torque (N, 3) after the virtual-mass stabilisation, with c = C_V ρ/ρ_p (N,).

    Schwarz, Kempe & Fröhlich (2015, J. Comput. Phys. 281) add a virtual mass c·m to both sides of the
    equation of motion with the right-hand acceleration taken explicitly. Here it acts on the part a_h
    that the hydrodynamic load drives (m a = m a_h + F_contact + F_gravity): (1 + c) m a_hⁿ = F_hⁿ + c m a_hⁿ⁻¹.
    With m a_hⁿ⁻¹ = F̃ⁿ⁻¹, the hydrodynamic load applied in the last step, the applied load is
    F̃ⁿ = (F_hⁿ + c F̃ⁿ⁻¹)/(1 + c), and for the rotation T̃ⁿ = (T_hⁿ + c T̃ⁿ⁻¹)/(1 + c) (c I added to the
    inertia; T̃ⁿ⁻¹ is the hydrodynamic share of Lⁿ − Lⁿ⁻¹ in `rigid.integrate`). A steady load is
    applied unchanged; the explicit internal-fluid term ≈ −(ρ/ρ_p) m a_hⁿ⁻¹ that destabilises light
    particles is offset by c m a_hⁿ⁻¹, fully at C_V = 1. Contact loads and gravity are not filtered.
    `coupling.force`/`.torque` hold F̃, T̃ of the last step.
    """
    c = (virtual_mass / density)[:, None]
    return (force + c * coupling.force) / (1.0 + c), (torque + c * coupling.torque) / (1.0 + c)
