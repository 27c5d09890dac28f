"""Hand-written reverse-mode adjoint of the regularized collision (lattice units).

Reverse mode through a checkpointed step recomputes the step, then transposes its linearization.
With JAX's own differentiation of the regularized collision that backward pass holds 16 States' worth
of temporaries on the wet twin's 24 × 24 × 60 lattice (fluid only; the stream's alone: 3.7) — the
per-direction intermediates of the collision and their cotangents, each (nx, ny, nz), before the sums
over directions. With the adjoint below it holds 4.2 (benchmarks/RESULTS.md). The adjoint needs only the
fields the collision is a function of — Π^neq (6), δρ, u, F (7) — and forms every cotangent from ten
weighted moments of the incoming cotangent ḡ,

    A₀ = Σ_q w_q ḡ_q,   A_a = Σ_q w_q c_qa ḡ_q,   B_ab = Σ_q w_q c_qa c_qb ḡ_q,

sums over the Q arrays (no per-direction array is kept). With ρ = 1 + δρ, K = (1 − ω)/(2c_s⁴) (B − c_s² A₀ I)
(the cotangent of Π^neq) and the collision of `collision.Regularized`,

    f̄_q = c_q · K · c_q
    δρ̄  = A₀ + u·A/c_s² + u·B·u/(2c_s⁴) − |u|² A₀/(2c_s²) − u·K·u − c_s² tr K
    ū    = ρ (A/c_s² + B u/c_s⁴ − u A₀/c_s²) − 2ρ K u + (1 − ω/2) (B F/c_s⁴ − F A₀/c_s²)
    F̄    = (1 − ω/2) ((A − u A₀)/c_s² + B u/c_s⁴) − (1 − ω) A/(2c_s²)
    ω̄    = Σ_x [ −(B − c_s² A₀ I) : Π^neq/(2c_s⁴) − ½ ((F·A − u·F A₀)/c_s² + u·B·F/c_s⁴) + F·A/(2c_s²) ]

(the force terms only with a force). A `jax.custom_vjp` cannot be differentiated in forward mode,
so the operator is used by the reverse-mode rollout policies only (`reverse_mode_operator`);
the forward run and forward mode keep `Regularized`. The test suite holds the two gradients equal.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp

from ..lattice import CS2, VelocitySet
from .collision import (
    STRESS_PAIRS,
    Regularized,
    nonequilibrium_stress,
    regularized_post,
)
from .forcing import dot3


def _weighted_moments(g, lattice: VelocitySet):
    """A₀ (...), A (3 × ...), B as a dict {(a, b): ...} over `STRESS_PAIRS`, of Q cotangent arrays g."""
    c, w = lattice.c, lattice.w
    a0 = sum(float(w[q]) * g[q] for q in range(lattice.q))
    first = [sum(float(w[q] * c[q, a]) * g[q] for q in range(lattice.q) if c[q, a]) for a in range(3)]
    second = {(a, b): sum(float(w[q] * c[q, a] * c[q, b]) * g[q] for q in range(lattice.q) if c[q, a] * c[q, b])
              for a, b in STRESS_PAIRS}
    return a0, first, second


def _sym(pairs):
    """Full 3 × 3 nested list of a symmetric tensor given on `STRESS_PAIRS`."""
    return [[pairs[(min(a, b), max(a, b))] for b in range(3)] for a in range(3)]


def _matvec(m, v):
    return [sum(m[a][b] * v[b] for b in range(3)) for a in range(3)]


def _post_and_stress(lattice, f, drho, u, force, omega):
    """(post-collision populations, Π^neq) as `Regularized` computes them (Π^neq materialised once)."""
    pi = jax.lax.optimization_barrier(nonequilibrium_stress(f, drho, u, lattice))
    return regularized_post(pi, drho, u, force, omega, lattice), pi


@partial(jax.custom_vjp, nondiff_argnums=(0,))
def _collide(lattice, f, drho, u, force, omega):
    return _post_and_stress(lattice, f, drho, u, force, omega)[0]


def _collide_fwd(lattice, f, drho, u, force, omega):
    post, pi = _post_and_stress(lattice, f, drho, u, force, omega)
    return post, (pi, drho, u, force, omega)


def _collide_bwd(lattice, residuals, g):
    pi, drho, u, force, omega = residuals
    rho = 1.0 + drho
    uu = [u[a] for a in range(3)]
    a0, av, b_pairs = _weighted_moments(g, lattice)
    b = _sym(b_pairs)
    relax = 1.0 - omega
    k_pairs = {ab: (relax / (2.0 * CS2 * CS2)) * (v - (CS2 * a0 if ab[0] == ab[1] else 0.0))
               for ab, v in b_pairs.items()}
    k = _sym(k_pairs)
    bu, ku = _matvec(b, uu), _matvec(k, uu)
    usq, ua = dot3(uu, uu), dot3(uu, av)
    trace_k = k[0][0] + k[1][1] + k[2][2]

    c = lattice.c
    f_bar = []
    for q in range(lattice.q):  # f̄_q = c_q · K · c_q: zero for the rest population
        acc = jnp.zeros_like(g[q])
        for a, bb in STRESS_PAIRS:
            cc = int(c[q, a] * c[q, bb]) * (1 if a == bb else 2)
            if cc:
                acc = acc + cc * k_pairs[(a, bb)]
        f_bar.append(acc)
    drho_bar = (a0 + ua / CS2 + dot3(uu, bu) / (2.0 * CS2 * CS2) - usq * a0 / (2.0 * CS2)
                - dot3(uu, ku) - CS2 * trace_k)
    u_bar = [rho * (av[a] / CS2 + bu[a] / (CS2 * CS2) - uu[a] * a0 / CS2) - 2.0 * rho * ku[a] for a in range(3)]
    # ω̄ from the projection: −(B − c_s² A₀ I) : Π^neq/(2c_s⁴), summed over all 9 entries of the symmetric pair
    pi_d = {ab: pi[i] for i, ab in enumerate(STRESS_PAIRS)}
    bpi = sum((1 if a == bb else 2) * (b_pairs[(a, bb)] - (CS2 * a0 if a == bb else 0.0)) * pi_d[(a, bb)]
              for a, bb in STRESS_PAIRS)
    omega_density = -bpi / (2.0 * CS2 * CS2)
    force_bar = None
    if force is not None:
        ff = [force[a] for a in range(3)]
        half = 1.0 - 0.5 * omega
        bf = _matvec(b, ff)
        fa, uf = dot3(ff, av), dot3(uu, ff)
        u_bar = [u_bar[a] + half * (bf[a] / (CS2 * CS2) - ff[a] * a0 / CS2) for a in range(3)]
        force_bar = jnp.stack([half * ((av[a] - uu[a] * a0) / CS2 + bu[a] / (CS2 * CS2)) - relax * av[a] / (2.0 * CS2)
                               for a in range(3)])
        omega_density = omega_density - 0.5 * ((fa - uf * a0) / CS2 + dot3(uu, bf) / (CS2 * CS2)) + fa / (2.0 * CS2)
    omega_bar = jnp.sum(omega_density).astype(jnp.result_type(omega)).reshape(jnp.shape(omega))
    return tuple(f_bar), drho_bar, jnp.stack(u_bar), force_bar, omega_bar


_collide.defvjp(_collide_fwd, _collide_bwd)


@dataclass(frozen=True)
class RegularizedAdjoint(Regularized):
    """`Regularized` with the hand-written adjoint above: the same forward expression (values equal to
    round-off); reverse mode only (a `jax.custom_vjp` has no forward-mode derivative)."""

    def __call__(self, f, drho, u, force, omega, lattice):
        return _collide(lattice, f, drho, u, force, omega)


def reverse_mode_operator(collision):
    """The collision operator with a memory-lean hand-written reverse-mode adjoint where one exists
    (`Regularized` → `RegularizedAdjoint`), the operator itself otherwise. Used by the checkpointed
    rollout policies."""
    if isinstance(collision, Regularized) and not isinstance(collision, RegularizedAdjoint):
        return RegularizedAdjoint()
    return collision
