"""Regularized delta kernels of the immersed-boundary method (lattice units, Δx = 1).

A kernel is a 1-D function φ(r) of the distance r between a marker and a node, with compact support
|r| < S/2 on S nodes per axis; the 3-D weight is the tensor product δ_h(x) = φ(r_x) φ(r_y) φ(r_z).
All three kernels below satisfy, for every offset x,

    Σ_i φ(x − i) = 1            (zeroth moment: a uniform field is interpolated exactly),
    Σ_i (x − i) φ(x − i) = 0    (first moment: linear fields are interpolated exactly),

so interpolation is second-order accurate for smooth fields. They are frozen dataclasses: hashable,
so a kernel can sit in the static `Config` or be passed as a static argument of `jax.jit`.

Gradient safety: `phi` evaluates every branch everywhere (jnp.where), so the square roots take a
clamped argument inside the double-where pattern; derivatives are finite at every breakpoint and
outside the support (where they are zero).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import jax.numpy as jnp


def _safe_sqrt(arg, mask):
    """√arg where `mask`, 0 elsewhere, with finite gradients everywhere (double-where)."""
    safe = jnp.where(mask, arg, 1.0)
    return jnp.where(mask, jnp.sqrt(safe), 0.0)


class DeltaKernel(abc.ABC):
    """Abstract 1-D regularized delta kernel; concrete ones are frozen dataclasses."""

    name: str = "abstract"
    support: int = 0
    """Number of nodes per axis with non-zero weight (φ = 0 for |r| ≥ support/2)."""

    @abc.abstractmethod
    def phi(self, r):
        """Kernel value φ(r) for marker–node distances r (lattice units), any array shape."""

    def weight(self, r):
        """3-D weight φ(r_x) φ(r_y) φ(r_z) for displacements r (..., 3)."""
        return self.phi(r[..., 0]) * self.phi(r[..., 1]) * self.phi(r[..., 2])


@dataclass(frozen=True)
class TwoPoint(DeltaKernel):
    """Linear hat φ(r) = max(0, 1 − |r|) (trilinear interpolation); support 2. Cheapest, but only
    C⁰, and Σ φ² varies from 1/2 to 1 with the marker's offset from the nodes, which shows up as
    grid-locked force noise on moving bodies."""

    name: str = "2point"
    support: int = 2

    def phi(self, r):
        a = jnp.abs(r)
        return jnp.where(a < 1.0, 1.0 - a, 0.0)


@dataclass(frozen=True)
class Roma3(DeltaKernel):
    """Three-point kernel of Roma, Pesavento & Pantano (1999, J. Comput. Phys. 153, 509); support 3:

        φ(r) = (1 + √(1 − 3r²)) / 3                      |r| ≤ 1/2
        φ(r) = (5 − 3|r| − √(1 − 3(1 − |r|)²)) / 6        1/2 ≤ |r| ≤ 3/2
        φ(r) = 0                                          otherwise.

    Satisfies the zeroth, first and Σ φ² = 1/2 conditions and is C¹; the usual choice of
    Uhlmann (2005) and Breugem (2012)."""

    name: str = "roma3"
    support: int = 3

    def phi(self, r):
        a = jnp.abs(r)
        inner = a <= 0.5
        outer = (a > 0.5) & (a < 1.5)
        v_in = (1.0 + _safe_sqrt(1.0 - 3.0 * r * r, inner)) / 3.0
        v_out = (5.0 - 3.0 * a - _safe_sqrt(1.0 - 3.0 * (1.0 - a) ** 2, outer)) / 6.0
        return jnp.where(inner, v_in, jnp.where(outer, v_out, 0.0))


@dataclass(frozen=True)
class Peskin4(DeltaKernel):
    """Cosine-free four-point kernel of Peskin (2002, Acta Numerica 11, 479, §6); support 4:

        φ(r) = (3 − 2|r| + √(1 + 4|r| − 4r²)) / 8          |r| ≤ 1
        φ(r) = (5 − 2|r| − √(−7 + 12|r| − 4r²)) / 8        1 ≤ |r| ≤ 2
        φ(r) = 0                                          otherwise.

    Satisfies the zeroth and first moments, the even–odd condition and Σ φ² = 3/8; C¹, like Roma3,
    but wider (64 nodes per marker instead of 27), hence smoother in space and costlier."""

    name: str = "peskin4"
    support: int = 4

    def phi(self, r):
        a = jnp.abs(r)
        inner = a <= 1.0
        outer = (a > 1.0) & (a < 2.0)
        v_in = (3.0 - 2.0 * a + _safe_sqrt(1.0 + 4.0 * a - 4.0 * a * a, inner)) / 8.0
        v_out = (5.0 - 2.0 * a - _safe_sqrt(-7.0 + 12.0 * a - 4.0 * a * a, outer)) / 8.0
        return jnp.where(inner, v_in, jnp.where(outer, v_out, 0.0))


KERNELS = {"2point": TwoPoint, "roma3": Roma3, "peskin4": Peskin4}


def make_kernel(name: str) -> DeltaKernel:
    """Resolve a scene-file kernel name once, at build time."""
    key = name.lower()
    if key not in KERNELS:
        raise ValueError(f"delta kernel {name!r} is not known; valid: {sorted(KERNELS)}")
    return KERNELS[key]()
