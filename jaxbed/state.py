"""Traced simulation state: the only memory carried from one step to the next."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from .config import Config
from .contacts.assemble import ContactState
from .fluid.equilibrium import equilibrium
from .particles.hydro import Coupling
from .particles.rigid import ParticleState


class State(eqx.Module):
    """State after `step` completed steps.

    f          post-collision populations, a tuple of Q arrays (nx, ny, nz), stored as deviations
               f̃_q = f_q − w_q from the rest state (see `fluid.equilibrium`); `populations(state)`
               stacks them into one (Q, nx, ny, nz) array. Each step streams them, evaluates the fields
          (and, with particles, the immersed-boundary forces) on the streamed populations, then
          collides; storing f after collision lets streaming, moments and collision fuse into
          one pass over memory. Density and velocity are always derived from f, never stored.
    step       int32 scalar, number of completed steps (time = step Δt)
    particles  `ParticleState` (pose, velocities) or None
    coupling   `Coupling` (internal fluid momentum of the previous step, last loads) or None
    contacts   `contacts.ContactState` (pair list, tangential springs) or None
    """

    f: tuple
    step: Array
    particles: ParticleState | None = None
    coupling: Coupling | None = None
    contacts: ContactState | None = None


def populations(state: State):
    """The population deviations f̃ as one (Q, nx, ny, nz) array (a copy)."""
    return jnp.stack(state.f)


def initial_state(config: Config, rho=None, u=None) -> State:
    """Equilibrium populations for density `rho` (nx, ny, nz) and velocity `u` (3, nx, ny, nz).

    Defaults: ρ = 1 and u = 0 everywhere (lattice units).
    """
    dtype = config.dtype
    shape = config.shape
    rho = jnp.ones(shape, dtype) if rho is None else jnp.asarray(rho, dtype)
    u = jnp.zeros((3, *shape), dtype) if u is None else jnp.asarray(u, dtype)
    if rho.shape != shape or u.shape != (3, *shape):
        raise ValueError(f"initial fields must have shapes {shape} and {(3, *shape)}, got {rho.shape}, {u.shape}")
    return State(f=equilibrium(rho - 1.0, u, config.lattice), step=jnp.zeros((), jnp.int32))
