"""The composed time step. Only this module knows the order of the algorithm.

One step, from post-collision populations f* (State.f) at time t to the next ones:

    stream          pull f* to neighbours, walls applied on the fly           fluid/stream.py
    fields          ρ, j from the streamed populations; u                      fluid/equilibrium.py
    body force      F = ρ g_b                                                   fluid_force
    IBM forcing     markers at the pose at t, direct forcing of the streamed    ibm/forcing.py
                    velocity: the force density F_ibm and the marker forces
    hydro loads     marker reactions + change of the internal-fluid momentum    particles/hydro.py
    contacts        lubrication, springs, friction at the pose at t            contacts/assemble.py
    Newton–Euler    the bodies advance to t + 1 under hydrodynamic, contact     particles/rigid.py
                    and net-gravity loads (ρ_p − ρ)V g
    neighbours      the pair list is rebuilt if a body moved past half the skin contacts/assemble.py
    collide         f* ← Ω(f, ρ, u, F + F_ibm)                                  fluid/collision.py

The particle stages sit between `fields` and `collide`, where the streamed velocity field is
available and the force they produce enters the same step's collision through Guo's scheme
(explicit coupling, Δt = 1). A dry run (`Config.fluid = False`) takes the same contacts and
Newton–Euler stages with zero hydrodynamic loads. docs/design.md §3 derives the order.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .config import Config
from .contacts.assemble import contact_loads, damping_loads, update_neighbours
from .fluid.equilibrium import density_momentum, velocity
from .fluid.stream import stream
from .ibm.forcing import direct_forcing, marker_kinematics
from .params import Params
from .particles.hydro import (
    Coupling,
    internal_momenta,
    marker_reaction,
    stabilised_loads,
)
from .particles.rigid import integrate, net_gravity_force
from .state import State


def fluid_force(drho, params: Params, config: Config):
    """Body-force density F = ρ g_b (3, nx, ny, nz), ρ = 1 + δρ, or None without a body force."""
    if not config.body_force:
        return None
    g = params.body_force.astype(drho.dtype)
    return g[:, None, None, None] * (1.0 + drho)[None]


def streamed_fields(state: State, params: Params, config: Config):
    """Streamed populations and the fields on them: (f̃, δρ = ρ − 1, u, F) at time `state.step`."""
    f = jax.named_call(stream, name="stream")(state.f, config.lattice, config.boundaries)
    drho, j = jax.named_call(density_momentum, name="moments")(f, config.lattice)
    force = fluid_force(drho, params, config)
    return f, drho, velocity(drho, j, force), force


def immersed_boundary_force(drho, u, state: State, params: Params, config: Config):
    """(F_ibm (3, nx, ny, nz), marker forces (M, 3), marker arms x_l − x_p (M, 3)) of direct forcing.

    The markers take the pose at t and the rigid-body velocity u_p + ω_p × r_l; the force density
    drives the streamed velocity u towards it (`ibm.forcing.direct_forcing`). With
    `ParticleConfig.balance_weight` the free bodies' net weight −Σ(ρ_p − ρ)V g is spread uniformly over
    the box along periodic axes, so a periodic box does not accelerate as a whole.
    """
    pc = config.particles
    p = state.particles
    x_m, arm, u_m = marker_kinematics(p.position, p.quaternion, p.velocity, p.omega, params.markers)
    field, marker_force = direct_forcing(u, 1.0 + drho, x_m, u_m, params.markers, pc.kernel, config.shape,
                                         config.boundaries, pc.iterations, pc.overlap_limit)
    if pc.balance_weight:
        weight = net_gravity_force(params.particles, params.gravity)
        periodic = jnp.asarray(config.periodic, field.dtype)
        free = jnp.where(params.particles.fixed[:, None], 0.0, weight)  # supports carry the fixed ones
        field = field - (periodic * jnp.sum(free, axis=0) / config.n_cells)[:, None, None, None]
    return field, marker_force, arm


def hydrodynamic_loads(drho, u, field, marker_force, arm, state: State, params: Params, config: Config) -> Coupling:
    """Hydrodynamic force and torque on each body, and the internal-fluid momenta they came from.

        F_p = −Σ_l f_l ΔV_l + (P_pⁿ − P_pⁿ⁻¹),   T_p = −Σ_l r_l × f_l ΔV_l + (L_pⁿ − L_pⁿ⁻¹)

    with P_p = ∫ φ_p (ρu + F_ibm) dV after this step's forcing: with Guo's scheme the populations carry
    the full impulse F_ibm after collision (the half-shifted ρu alone would lag half of it by a step and
    leave the two-step added-mass mode of light particles undamped). u carries half of a fluid body
    force ρ g_b (none in the Derksen scenes); its other half, ½ g_b Δ(∫φρ), is left out. Light
    particles take the virtual-mass filter (`particles.hydro.stabilised_loads`).
    """
    pc = config.particles
    rho = 1.0 + drho
    p = state.particles
    p_int, l_int = internal_momenta(rho[None] * (u + field / rho), p, params.particles, pc.groups(), pc.n_particles,
                                    config.shape, config.periodic)
    force, torque = marker_reaction(marker_force, arm, params.markers.owner, pc.n_particles)
    force = force + (p_int - state.coupling.internal_momentum)
    torque = torque + (l_int - state.coupling.internal_angular_momentum)
    if pc.virtual_mass:
        force, torque = stabilised_loads(force, torque, state.coupling, params.particles.density, pc.virtual_mass)
    return Coupling(p_int, l_int, force, torque)


def move_bodies(state: State, force, torque, params: Params, config: Config):
    """(ParticleState at t + 1, ContactState) from the hydrodynamic loads (N, 3) at t.

    Contact loads at the pose at t (and, without fluid, the dry settling damping) are added to the
    hydrodynamic loads and the net gravity (ρ_p − ρ)V g; Newton–Euler advances the bodies by Δt = 1
    (`particles.rigid.integrate`, minimum image on periodic axes); the pair list follows the move.
    """
    p, contacts, cc = state.particles, state.contacts, config.contacts
    force = force + net_gravity_force(params.particles, params.gravity)
    if cc is not None:
        nu = params.nu_lattice if config.fluid else None
        f_c, t_c, contacts = jax.named_call(contact_loads, name="contacts")(
            p, params.particles, params.contacts, contacts, cc, nu)
        force, torque = force + f_c, torque + t_c
        if not config.fluid:
            f_d, t_d = damping_loads(p, params.particles, params.contacts)
            force, torque = force + f_d, torque + t_d
    lengths = tuple(float(n) if per else None for n, per in zip(config.shape, config.periodic))
    moved = integrate(p, params.particles, force, torque, 1.0, lengths)
    if cc is not None:
        contacts = jax.named_call(update_neighbours, name="neighbours")(moved, params.particles, contacts, cc)
    return moved, contacts


def step(state: State, params: Params, config: Config) -> State:
    """Advance one lattice time step Δt."""
    if not config.fluid:
        zeros = jnp.zeros_like(state.particles.position)
        particles, contacts = move_bodies(state, zeros, zeros, params, config)
        return State(f=(), step=state.step + 1, particles=particles, contacts=contacts)
    f, drho, u, force = streamed_fields(state, params, config)
    particles, coupling, contacts = state.particles, state.coupling, state.contacts
    if config.particles is not None:
        field, marker_force, arm = jax.named_call(immersed_boundary_force, name="ibm")(drho, u, state, params, config)
        coupling = jax.named_call(hydrodynamic_loads, name="hydro")(drho, u, field, marker_force, arm, state,
                                                                      params, config)
        particles, contacts = move_bodies(state, coupling.force, coupling.torque, params, config)
        u = u + field / (2.0 * (1.0 + drho))
        force = field if force is None else force + field
    collide = jax.named_call(config.collision, name=f"collide_{config.collision.name}")
    f_post = collide(f, drho, u, force, params.omega.astype(drho.dtype), config.lattice)
    return State(f=f_post, step=state.step + 1, particles=particles, coupling=coupling, contacts=contacts)


def macroscopic(state: State, params: Params, config: Config):
    """Density (nx, ny, nz) and velocity (3, nx, ny, nz) at the state's time, lattice units.

    The velocity carries the body force's half shift but not the immersed-boundary one (which needs
    the particle stage); near particle surfaces it differs from the collision velocity by F_ibm/2ρ.
    """
    _, drho, u, _ = streamed_fields(state, params, config)
    return 1.0 + drho, u


def mass_excess(state: State, params: Params, config: Config):
    """Σ(ρ − 1) over the lattice: the total mass minus that of the rest state (lattice units)."""
    return sum(jnp.sum(fq) for fq in state.f)


def kinetic_energy(state: State, params: Params, config: Config):
    """Total kinetic energy ½ Σ ρ|u|² over the lattice (lattice units)."""
    rho, u = macroscopic(state, params, config)
    return 0.5 * jnp.sum(rho * jnp.sum(u * u, axis=0))
