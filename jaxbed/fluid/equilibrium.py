"""Moments and the second-order Maxwell–Boltzmann equilibrium (lattice units).

Populations are one array of shape (Q, nx, ny, nz). Sums over the velocity set are unrolled over
the static velocities and skip zero components, so XLA sees plain adds (no gathers, no matmuls).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..lattice import CS2, VelocitySet


def density_momentum(f, lattice: VelocitySet):
    """ρ = Σ_q f_q and j = Σ_q c_q f_q; returns (rho (nx,ny,nz), j (3,nx,ny,nz))."""
    rho = sum(f[q] for q in range(lattice.q))
    j = []
    for a in range(3):
        terms = [(int(lattice.c[q, a]), f[q]) for q in range(lattice.q) if lattice.c[q, a] != 0]
        j.append(sum(fq if s > 0 else -fq for s, fq in terms))
    return rho, jnp.stack(j)


def velocity(rho, j, force=None):
    """Fluid velocity with Guo's half-force shift, u = (j + F/2)/ρ (Guo, Zheng & Shi 2002)."""
    if force is None:
        return j / rho
    return (j + 0.5 * force) / rho


def c_dot(lattice: VelocitySet, q: int, v):
    """c_q · v for a (3, ...) field v, unrolled over non-zero components."""
    out = 0.0
    for a in range(3):
        ca = int(lattice.c[q, a])
        if ca:
            out = out + (v[a] if ca > 0 else -v[a])
    return out


def equilibrium_q(lattice: VelocitySet, q: int, rho, u, usq):
    """f^eq_q = w_q ρ [1 + c·u/c_s² + (c·u)²/(2c_s⁴) − u²/(2c_s²)] for one direction q."""
    cu = c_dot(lattice, q, u)
    return lattice.w[q] * rho * (1.0 + cu / CS2 + 0.5 * cu * cu / (CS2 * CS2) - 0.5 * usq / CS2)


def equilibrium(rho, u, lattice: VelocitySet):
    """Equilibrium populations (Q, ...) for density (...) and velocity (3, ...)."""
    usq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    return jnp.stack([equilibrium_q(lattice, q, rho, u, usq) for q in range(lattice.q)])
