"""The composed time step. Only this module knows the order of the algorithm.

One step, from post-collision populations f* (State.f) to the next ones:

    stream      pull f* to neighbours, walls applied on the fly        (fluid/stream.py)
    fields      ρ, j from the streamed populations                      (fluid/equilibrium.py)
    forcing     body-force density F = ρ g_b                             (step.fluid_force)
    particles   IBM force, hydrodynamic loads, contacts, Newton–Euler    (particles/coupling.py, contacts/)
    collide     f* ← Ω(f, ρ, u, F)                                       (fluid/collision.py)

This is collide → stream → boundaries → IBM → particles read from the streamed end: the
particle (and later contact) stages of docs/design.md §3 sit between `fields` and `collide`, where the
streamed velocity field is available and the force they produce enters the same step's collision.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .config import Config
from .fluid.equilibrium import density_momentum, velocity
from .fluid.stream import stream
from .params import Params
from .particles.coupling import dry_stage, particle_stage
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


def step(state: State, params: Params, config: Config) -> State:
    """Advance one lattice time step Δt."""
    if not config.fluid:
        particles, contacts = jax.named_call(dry_stage, name="particles")(state, params, config)
        return State(f=(), step=state.step + 1, particles=particles, contacts=contacts)
    f, drho, u, force = streamed_fields(state, params, config)
    particles, coupling, contacts = state.particles, state.coupling, state.contacts
    if config.particles is not None:
        ibm_force, u, particles, coupling, contacts = jax.named_call(particle_stage, name="particles")(
            drho, u, state, params, config)
        force = ibm_force if force is None else force + ibm_force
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
