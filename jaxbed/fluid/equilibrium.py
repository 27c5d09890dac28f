"""Moments and the second-order Maxwell–Boltzmann equilibrium (lattice units).

Populations are a tuple of Q arrays of shape (nx, ny, nz) — one buffer per direction, which lets XLA
fuse each direction's stream and collision without concatenating a (Q, ...) block (measured 1.3–1.9×
faster on the CPU, benchmarks/RESULTS.md) — holding the *deviations* f̃_q = f_q − w_q from
the rest state ρ₀ = 1 (Skordos 1993; Lehmann et al. 2022): every stored value is small, so float32
round-off stays relative to the flow rather than to ρ₀, and mass is conserved far better (the
density deviation δρ = Σ f̃_q is summed directly). The dynamics are unchanged because Σ w_q = 1,
Σ w_q c_q = 0 and w_q̄ = w_q make every operator linear in the shift.

Sums over the velocity set are unrolled over the static velocities and skip zero components, so XLA
sees plain adds (no gathers, no matmuls).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..lattice import CS2, VelocitySet


def density_momentum(f, lattice: VelocitySet):
    """δρ = Σ_q f̃_q = ρ − 1 and j = Σ_q c_q f̃_q; returns (drho (nx,ny,nz), j (3,nx,ny,nz))."""
    drho = sum(f[q] for q in range(lattice.q))
    j = []
    for a in range(3):
        terms = [(int(lattice.c[q, a]), f[q]) for q in range(lattice.q) if lattice.c[q, a] != 0]
        j.append(sum(fq if s > 0 else -fq for s, fq in terms))
    return drho, jnp.stack(j)


def velocity(drho, j, force=None):
    """Fluid velocity with Guo's half-force shift, u = (j + F/2)/ρ, ρ = 1 + δρ (Guo, Zheng & Shi 2002)."""
    rho = 1.0 + drho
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


def equilibrium_q(lattice: VelocitySet, q: int, drho, u, usq):
    """Deviation f̃^eq_q = f^eq_q − w_q of the equilibrium for one direction q, where
    f^eq_q = w_q ρ [1 + c·u/c_s² + (c·u)²/(2c_s⁴) − u²/(2c_s²)] and ρ = 1 + δρ."""
    cu = c_dot(lattice, q, u)
    return float(lattice.w[q]) * (drho + (1.0 + drho) * (cu / CS2 + 0.5 * cu * cu / (CS2 * CS2) - 0.5 * usq / CS2))


def equilibrium(drho, u, lattice: VelocitySet):
    """Equilibrium deviations f̃^eq (a tuple of Q arrays) for δρ (...) and velocity u (3, ...)."""
    usq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    return tuple(equilibrium_q(lattice, q, drho, u, usq) for q in range(lattice.q))
