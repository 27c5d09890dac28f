"""Interpolation and spreading between the lattice and the markers (Peskin 2002; Uhlmann 2005).

With nodes at cell centres x_n = n + 1/2 (lattice units, Δx = 1) and the tensor-product kernel
δ_h(r) = φ(r_x) φ(r_y) φ(r_z) of a `DeltaKernel`,

    U(X_l) = Σ_n u(x_n) δ_h(x_n − X_l)                (interpolate)
    f(x_n) = Σ_l F_l δ_h(x_n − X_l)                    (spread)

with the *same* weights, so the two are exact adjoints: ⟨interpolate(u), F⟩ = ⟨u, spread(F)⟩.
Here F_l is whatever per-marker quantity is transferred; to spread a force density f_l (per unit
area) onto a force density per unit volume pass F_l = f_l ΔA_l (Δx³ = 1).

The weights are gathered once per step into a `Stencil`: for each marker the S³ nodes of its kernel
support, with flat cell indices into nx·ny·nz (C order, n = (i·ny + j)·nz + k). The lower corner
of the support along an axis is

    i₀ = ⌊X − S/2 + 1/2⌋,   nodes i₀ … i₀ + S − 1,

which are exactly the nodes with |X − (i + 1/2)| < S/2 for even and odd S (a node at exactly S/2
has φ = 0 for all three kernels, so the tie does not matter).

Boundaries, per axis: on a periodic axis the indices wrap modulo n (markers may lie anywhere, even
outside [0, n)). On a wall axis (free-slip or no-slip) nodes outside [0, n) are absent: their
weights are set to 0 and their indices clamped to a valid cell. The kernel is thus truncated at the
wall — for a marker within S/2 of a wall the weights sum to less than one (no mirror images, no
renormalisation), which keeps interpolation and spreading exactly adjoint and the force spread
into the fluid equal to the force the interpolation "sees"; markers should stay ≳ S/2 from walls
where exact partition of unity matters.

Everything is fixed-shape and vectorised over markers (only static loops over the 3 axes); the
transfers sum the support one x-plane at a time in a `lax.scan`, which keeps the gathered (or
scattered) block per marker at S² values instead of S³ — a third of the temporary memory for the
3-point kernel, and of its tangent in forward mode, and measured faster on the CPU
(benchmarks/RESULTS.md). The weights are differentiable in the marker positions (the integer
corner carries no gradient).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..fluid.boundary import Boundary
from .kernels import DeltaKernel


class Stencil(NamedTuple):
    """Kernel support of every marker: flat cell indices `index` (M, S³) int32 and weights (M, S³)."""

    index: jax.Array
    weight: jax.Array


def _axis_nodes(x, kernel: DeltaKernel, n: int, boundary: Boundary):
    """Node indices (M, S) and 1-D weights (M, S) along one axis for marker coordinates x (M,)."""
    s = kernel.support
    corner = jnp.floor(jax.lax.stop_gradient(x) - 0.5 * s + 0.5).astype(jnp.int32)
    idx = corner[:, None] + jnp.arange(s, dtype=jnp.int32)[None, :]
    w = kernel.phi(x[:, None] - (idx.astype(x.dtype) + 0.5))
    if boundary.is_wall:
        inside = (idx >= 0) & (idx < n)
        w = jnp.where(inside, w, jnp.zeros_like(w))
        idx = jnp.clip(idx, 0, n - 1)
    else:
        idx = jnp.mod(idx, n)
    return idx, w


def build_stencil(
    positions, kernel: DeltaKernel, shape: tuple[int, int, int], boundaries: tuple[Boundary, ...], mask=None
) -> Stencil:
    """Stencil of markers at `positions` (M, 3), lattice units in the domain frame.

    `kernel`, `shape` (nx, ny, nz) and `boundaries` (one per axis) are static. `mask` (M,) bool,
    optional, zeroes the weights of padding markers (fixed marker capacity).
    """
    positions = jnp.asarray(positions)
    s = kernel.support
    (ix, wx), (iy, wy), (iz, wz) = (
        _axis_nodes(positions[:, a], kernel, shape[a], boundaries[a]) for a in range(3)
    )
    _, ny, nz = shape
    index = (ix[:, :, None, None] * ny + iy[:, None, :, None]) * nz + iz[:, None, None, :]
    weight = wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]
    m = positions.shape[0]
    index, weight = index.reshape(m, s**3), weight.reshape(m, s**3)
    if mask is not None:
        weight = jnp.where(mask[:, None], weight, jnp.zeros_like(weight))
    return Stencil(index.astype(jnp.int32), weight)


def _planes(stencil: Stencil):
    """(index, weight) split into the S planes of constant x offset of the support: (S, M, S²) each,
    the scan axis first (the x offset is the slowest in the flattened S³ order)."""
    m, s3 = stencil.index.shape
    s = round(s3 ** (1 / 3))
    return tuple(jnp.moveaxis(a.reshape(m, s, s3 // s), 1, 0) for a in stencil)


def interpolate(field, stencil: Stencil):
    """Marker values U_l = Σ_n w_ln u_n (M, C) of a lattice field (C, nx, ny, nz).

    The S³ support nodes are summed one x-plane (S² nodes) at a time in a scan, so the gathered
    values of only one plane, (C, M, S²), are alive at a time (and their tangent in forward mode)."""
    c = field.shape[0]
    flat = field.reshape(c, -1)

    def plane(acc, xs):
        index, weight = xs
        return acc + jnp.einsum("cms,ms->mc", jnp.take(flat, index, axis=1), weight), None

    init = jnp.zeros((stencil.index.shape[0], c), jnp.result_type(field, stencil.weight))
    return jax.lax.scan(plane, init, _planes(stencil))[0]


def spread(values, stencil: Stencil, shape: tuple[int, int, int]):
    """Lattice field f_n = Σ_l w_ln F_l (C, nx, ny, nz) of marker values (M, C); scatter-adds, one x-plane
    of the support at a time (as in `interpolate`)."""
    m, c = values.shape
    n_cells = shape[0] * shape[1] * shape[2]

    def plane(flat, xs):
        index, weight = xs
        contrib = weight[:, :, None] * values[:, None, :]  # (M, S², C)
        return flat.at[index.reshape(-1)].add(contrib.reshape(-1, c)), None

    flat = jnp.zeros((n_cells, c), jnp.result_type(values, stencil.weight))
    flat = jax.lax.scan(plane, flat, _planes(stencil))[0]
    return flat.T.reshape((c,) + tuple(shape))
