"""Traced, differentiable parameters (lattice units). `jax.grad` and `jax.jvp` reach every field."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import Array

from .contacts.laws import ContactParams
from .ibm.forcing import Markers
from .particles.rigid import ParticleProperties


class Params(eqx.Module):
    """Physical parameters of the step, all in lattice units (Δx = Δt = ρ₀ = 1).

    omega       shear relaxation rate ω = 1/τ; lattice viscosity ν = (1/ω − 1/2)/3
    body_force  (3,) acceleration applied to the fluid (force density F = ρ g_b)
    gravity     (3,) gravitational acceleration; acts on particles as net gravity (ρ_p − ρ)V g
    particles   per-particle properties (diameter, length, density ρ_p/ρ, ...) or None
    markers     immersed-boundary marker templates of all particles, or None
    contacts    `contacts.ContactParams` (stiffness, friction, lubrication ranges), or None
    """

    omega: Array
    body_force: Array
    gravity: Array
    particles: ParticleProperties | None = None
    markers: Markers | None = None
    contacts: ContactParams | None = None

    @staticmethod
    def create(tau: float, body_force=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, 0.0), dtype=jnp.float32,
               particles=None, markers=None, contacts=None):
        return Params(
            omega=jnp.asarray(1.0 / tau, dtype),
            body_force=jnp.asarray(body_force, dtype),
            gravity=jnp.asarray(gravity, dtype),
            particles=particles,
            markers=markers,
            contacts=contacts,
        )

    @property
    def tau(self):
        return 1.0 / self.omega

    @property
    def nu_lattice(self):
        return (1.0 / self.omega - 0.5) / 3.0
