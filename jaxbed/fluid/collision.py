"""Collision operators: BGK, TRT and regularized, each a small hashable object (lattice units).

All three share the interface

    operator(f, drho, u, force, omega, lattice) -> f_post

with f the Q pre-collision population deviations f̃ = f − w, each (nx, ny, nz) (see `equilibrium`),
drho = ρ − 1 (nx, ny, nz), u (3, nx, ny, nz) the
Guo-shifted velocity, force (3, nx, ny, nz) a body-force density or None, and omega = 1/τ the
shear relaxation rate (lattice viscosity ν = (1/ω − 1/2)/3). They agree on the hydrodynamic moments
(ρ, j, Π) and differ only in what they do with the non-hydrodynamic ("ghost") moments.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from ..lattice import CS2, VelocitySet
from .equilibrium import c_dot, equilibrium_q
from .forcing import dot3, guo_source_q


class CollisionOperator(abc.ABC):
    """Abstract collision operator; concrete ones are frozen dataclasses (hashable → static)."""

    name: str = "abstract"

    @abc.abstractmethod
    def __call__(self, f, drho, u, force, omega, lattice: VelocitySet):
        """Post-collision populations, a tuple of Q arrays (nx, ny, nz)."""


def _common(u, force):
    usq = dot3(u, u)
    uf = None if force is None else dot3(u, force)
    return usq, uf


@dataclass(frozen=True)
class BGK(CollisionOperator):
    """Single relaxation time: f*_q = f_q − ω (f_q − f^eq_q) + (1 − ω/2) S_q (Bhatnagar, Gross & Krook
    1954; Qian et al. 1992). Cheapest; becomes unstable as τ → 1/2."""

    name: str = "bgk"

    def __call__(self, f, drho, u, force, omega, lattice):
        usq, uf = _common(u, force)
        out = []
        for q in range(lattice.q):
            fq = f[q]
            post = fq - omega * (fq - equilibrium_q(lattice, q, drho, u, usq))
            if force is not None:
                post = post + (1.0 - 0.5 * omega) * guo_source_q(lattice, q, u, force, uf)
            out.append(post)
        return tuple(out)


@dataclass(frozen=True)
class TRT(CollisionOperator):
    """Two relaxation times (Ginzburg, Verhaeghe & d'Humières 2008).

    Symmetric parts relax with ω⁺ = ω (sets ν), antisymmetric parts with ω⁻ fixed by the magic
    parameter Λ = (1/ω⁺ − 1/2)(1/ω⁻ − 1/2). Λ = 3/16 puts half-way bounce-back walls exactly
    half-way for Poiseuille flow (parabola exact); Λ = 1/4 is the most stable.
    """

    magic: float = 3.0 / 16.0
    name: str = "trt"

    def omega_minus(self, omega):
        """ω⁻ from ω⁺ and Λ: 1/ω⁻ = Λ/(1/ω⁺ − 1/2) + 1/2."""
        return 1.0 / (self.magic / (1.0 / omega - 0.5) + 0.5)

    def __call__(self, f, drho, u, force, omega, lattice):
        usq, uf = _common(u, force)
        om_p, om_m = omega, self.omega_minus(omega)
        opp = lattice.opposite
        feq = [equilibrium_q(lattice, q, drho, u, usq) for q in range(lattice.q)]
        src = None
        if force is not None:
            src = [guo_source_q(lattice, q, u, force, uf) for q in range(lattice.q)]
        out = []
        for q in range(lattice.q):
            p = int(opp[q])
            neq_p = 0.5 * ((f[q] - feq[q]) + (f[p] - feq[p]))
            neq_m = 0.5 * ((f[q] - feq[q]) - (f[p] - feq[p]))
            post = f[q] - om_p * neq_p - om_m * neq_m
            if src is not None:
                s_p, s_m = 0.5 * (src[q] + src[p]), 0.5 * (src[q] - src[p])
                post = post + (1.0 - 0.5 * om_p) * s_p + (1.0 - 0.5 * om_m) * s_m
            out.append(post)
        return tuple(out)


@dataclass(frozen=True)
class Regularized(CollisionOperator):
    """Regularized BGK (Latt & Chopard 2006): the non-equilibrium part is replaced by its projection on
    the second-order Hermite moment before relaxation,

        f*_q = f^eq_q + (1 − ω) w_q/(2 c_s⁴) (c_q c_q − c_s² I) : Π^neq + (1 − ω/2) S_q
               − (1 − ω) w_q (c_q · F)/(2 c_s²),
        Π^neq = Σ_q c_q c_q (f_q − f^eq_q).

    With a force F the last term is the relaxed first-order non-equilibrium moment j − ρu = −F/2
    (u carries Guo's half shift), which the projection would otherwise drop; it keeps the momentum
    gained per step at F for every ω, as in BGK and TRT.

    Ghost moments are reset to equilibrium every step — the practical equivalent of the moment
    scheme of Somers (1993) that Derksen uses, and what keeps τ ≈ 0.53 stable.
    """

    name: str = "regularized"

    def __call__(self, f, drho, u, force, omega, lattice):
        # Materialise Π^neq once: left to itself XLA fuses the six sums over f into each of the Q
        # output fusions and evaluates them Q times (2.8× slower at 64³ on the CPU, benchmarks/RESULTS.md).
        pi = jax.lax.optimization_barrier(nonequilibrium_stress(f, drho, u, lattice))
        return regularized_post(pi, drho, u, force, omega, lattice)



STRESS_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
"""The six independent components (a, b) of a symmetric 3 × 3 tensor, in the order of stacked arrays."""


def nonequilibrium_stress(f, drho, u, lattice: VelocitySet):
    """Π^neq_ab = Σ_q c_a c_b f̃_q − (δρ c_s² δ_ab + ρ u_a u_b), stacked (6, nx, ny, nz) in `STRESS_PAIRS`
    order: the second moment of f^eq is exact on D3Q19/D3Q27, so no per-direction equilibrium is needed."""
    c = lattice.c
    rho = 1.0 + drho
    out = []
    for a, b in STRESS_PAIRS:
        acc = 0.0
        for q in range(lattice.q):
            cc = int(c[q, a] * c[q, b])
            if cc:
                acc = acc + (f[q] if cc > 0 else -f[q])
        out.append(acc - rho * u[a] * u[b] - (CS2 * drho if a == b else 0.0))
    return jnp.stack(out)


def regularized_post(pi_stacked, drho, u, force, omega, lattice: VelocitySet):
    """Post-collision populations of `Regularized` from Π^neq (6, ...) (`nonequilibrium_stress`) and the fields."""
    usq, uf = _common(u, force)
    c = lattice.c
    pi = {ab: pi_stacked[i] for i, ab in enumerate(STRESS_PAIRS)}
    trace = pi[(0, 0)] + pi[(1, 1)] + pi[(2, 2)]
    relax = 1.0 - omega
    # Q_q : Π = Σ_ab c_a c_b Π_ab − c_s² tr Π is even in c_q: computed once per ±c pair.
    projected = {}
    out = []
    for q in range(lattice.q):
        key = min(q, int(lattice.opposite[q]))
        if key not in projected:
            qpi = -CS2 * trace
            for a, b in STRESS_PAIRS:
                cc = int(c[q, a] * c[q, b])
                if cc:
                    term = pi[(a, b)] * (1 if a == b else 2)
                    qpi = qpi + (term if cc > 0 else -term)
            projected[key] = relax * (float(lattice.w[q]) / (2.0 * CS2 * CS2)) * qpi
        post = equilibrium_q(lattice, q, drho, u, usq) + projected[key]
        if force is not None:
            # f̃ − f^eq(u) carries the first moment j − ρu = −F/2 (u is half-shifted); BGK relaxes
            # it by (1 − ω), the projection above drops it: restore it so that the momentum
            # gained per step is F for every ω, not (3 − ω) F/2.
            first = (1.0 - omega) * (float(lattice.w[q]) / (2.0 * CS2)) * c_dot(lattice, q, force)
            post = post + (1.0 - 0.5 * omega) * guo_source_q(lattice, q, u, force, uf) - first
        out.append(post)
    return tuple(out)


COLLISIONS = {"bgk": BGK, "trt": TRT, "regularized": Regularized}


def make_collision(name: str, trt_magic: float = 3.0 / 16.0) -> CollisionOperator:
    """Resolve a scene-file collision name once, at build time."""
    key = name.lower()
    if key not in COLLISIONS:
        raise ValueError(f"numerics.collision = {name!r} is not known; valid: {sorted(COLLISIONS)}")
    return TRT(magic=trt_magic) if key == "trt" else COLLISIONS[key]()
