"""Streaming (pull form) with the domain boundaries applied on the fly (lattice units).

    f_q(x, t+1) = f*_q(x − c_q, t)

where x − c_q lies outside a walled axis, the value comes from the wall instead:
- no-slip (half-way bounce-back): f_q(x) = f*_q̄(x) + 2 w_q (c_q·u_w)/c_s², q̄ the opposite of q;
- free-slip (specular reflection): f_q(x) = f*_q'(x − c'), q' = q with the wall-normal component
  negated and c' = c_q with that component set to zero.
At edges and corners a no-slip axis wins; two free-slip axes reflect both components. Every branch
is a shifted read of the post-collision populations, so the whole stream fuses into one pass; the
boundary masks are built from iota inside the trace (no mask arrays in memory).
"""

from __future__ import annotations

import itertools

import jax.numpy as jnp
from jax import lax

from ..lattice import CS2, VelocitySet
from .boundary import Boundary, NoSlip


def _shift(g, shift):
    """Periodic shift of a (nx, ny, nz) field: out(x) = g(x − shift)."""
    for a, s in enumerate(shift):
        if s:
            g = jnp.roll(g, int(s), axis=a)
    return g


def _slab(shape, axis, index):
    """Boolean (nx, ny, nz) mask of the slab `index` along `axis`, from iota (fused, no storage)."""
    return lax.broadcasted_iota(jnp.int32, shape, axis) == index


def stream(f_post, lattice: VelocitySet, boundaries: tuple[Boundary, Boundary, Boundary]):
    """Pull-stream post-collision populations (a tuple of Q arrays (nx, ny, nz)) through the boundaries."""
    shape = f_post[0].shape
    walls = [a for a in range(3) if boundaries[a].is_wall]
    opp = lattice.opposite
    out = []
    for q in range(lattice.q):
        c = lattice.c[q]
        fq = _shift(f_post[q], c)
        hit_axes = [a for a in walls if c[a] != 0]
        # Subsets of wall axes whose source lies outside; larger subsets (edges, corners) last.
        for size in range(1, len(hit_axes) + 1):
            for violated in itertools.combinations(hit_axes, size):
                mask = None
                for a in violated:
                    m = _slab(shape, a, 0 if c[a] > 0 else shape[a] - 1)
                    mask = m if mask is None else mask & m
                fq = jnp.where(mask, _wall_value(f_post, lattice, boundaries, q, violated, opp), fq)
        out.append(fq)
    return tuple(out)


def _wall_value(f_post, lattice, boundaries, q, violated, opp):
    """Population q arriving at nodes whose source lies outside the walls of the `violated` axes."""
    c = lattice.c[q]
    no_slip = [a for a in violated if isinstance(boundaries[a], NoSlip)]
    if no_slip:
        a = no_slip[0]
        wall = boundaries[a]
        value = f_post[int(opp[q])]
        u_w = wall.velocity_low if c[a] > 0 else wall.velocity_high
        cu = sum(float(c[b]) * u_w[b] for b in range(3))
        if cu:
            value = value + 2.0 * float(lattice.w[q]) * cu / CS2
        return value
    mirrored = list(c)
    shift = list(c)
    for a in violated:
        mirrored[a] = -c[a]
        shift[a] = 0
    q_src = lattice.velocities.index(tuple(int(x) for x in mirrored))
    return _shift(f_post[q_src], shift)
