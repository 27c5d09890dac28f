"""The composed time step. Only this module knows the order of the algorithm.

One step, from post-collision populations f* (State.f) to the next ones:

    stream      pull f* to neighbours, walls applied on the fly        (fluid/stream.py)
    fields      ρ, j from the streamed populations                      (fluid/equilibrium.py)
    forcing     body-force density F (later: + immersed-boundary force)  (step.fluid_force)
    collide     f* ← Ω(f, ρ, u, F)                                       (fluid/collision.py)

This is collide → stream → boundaries → forces read from the streamed end: the immersed-boundary,
particle and contact stages of DESIGN.md §3 slot in between `fields` and `collide`, where the
streamed velocity field is available and the force they produce enters the same step's collision.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .config import Config
from .fluid.equilibrium import density_momentum, velocity
from .fluid.stream import stream
from .params import Params
from .state import State


def fluid_force(rho, params: Params, config: Config):
    """Body-force density F = ρ g_b (3, nx, ny, nz), or None when the scene has no body force."""
    if not config.body_force:
        return None
    g = params.body_force.astype(rho.dtype)
    return g[:, None, None, None] * rho[None]


def streamed_fields(state: State, params: Params, config: Config):
    """Streamed populations and the fields on them: (f, ρ, u, F) at time `state.step`."""
    f = jax.named_call(stream, name="stream")(state.f, config.lattice, config.boundaries)
    rho, j = jax.named_call(density_momentum, name="moments")(f, config.lattice)
    force = fluid_force(rho, params, config)
    return f, rho, velocity(rho, j, force), force


def step(state: State, params: Params, config: Config) -> State:
    """Advance one lattice time step Δt."""
    f, rho, u, force = streamed_fields(state, params, config)
    collide = jax.named_call(config.collision, name=f"collide_{config.collision.name}")
    f_post = collide(f, rho, u, force, params.omega.astype(f.dtype), config.lattice)
    return State(f=f_post, step=state.step + 1)


def macroscopic(state: State, params: Params, config: Config):
    """Density (nx, ny, nz) and velocity (3, nx, ny, nz) at the state's time, lattice units."""
    _, rho, u, _ = streamed_fields(state, params, config)
    return rho, u


def kinetic_energy(state: State, params: Params, config: Config):
    """Total kinetic energy ½ Σ ρ|u|² over the lattice (lattice units)."""
    rho, u = macroscopic(state, params, config)
    return 0.5 * jnp.sum(rho * jnp.sum(u * u, axis=0))
