"""Interpolation and spreading between the lattice and the markers (Peskin 2002; Uhlmann 2005).

With nodes at cell centres x_n = n + 1/2 (lattice units, Δx = 1) and the tensor-product kernel
δ_h(r) = φ(r_x) φ(r_y) φ(r_z) of a `DeltaKernel`,

    U(X_l) = Σ_n u(x_n) δ_h(x_n − X_l)                (interpolate)
    f(x_n) = Σ_l F_l δ_h(x_n − X_l)                    (spread)

with the *same* weights, so the two are exact adjoints: ⟨interpolate(u), F⟩ = ⟨u, spread(F)⟩.
Here F_l is whatever per-marker quantity is transferred; to spread a marker force density f_l (per
unit volume, `jaxbed.ibm.forcing`) onto the lattice's force density pass F_l = f_l ΔV_l, ΔV_l = ΔA_l Δx
(lattice units, Δx³ = 1).

The weights are built once per step into a `Stencil`, kept in tensor-product form: for each marker
and axis the S node indices and 1-D weights of its kernel support; the flat cell index into
nx·ny·nz is C order, n = (i·ny + j)·nz + k. The lower corner of the support along an axis is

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
transfers sum the support one x-plane at a time in a `lax.scan`, forming each plane's S² indices
and weights from the per-axis factors, so the gathered (or scattered) block per marker holds S²
values instead of S³ and no (M, S³) weight array (nor, in forward mode, its tangent) is stored — a
third of the temporary memory for the 3-point kernel, and measured faster on the CPU
(benchmarks/RESULTS.md). The scan body is checkpointed: reverse mode keeps only each plane's (M,)
inputs and recomputes its indices, weights and gathered block in the backward pass, instead of
storing S blocks of (M, S², C) values per transfer. The weights are differentiable in the marker
positions (the integer corner carries no gradient).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..fluid.boundary import Boundary
from .kernels import DeltaKernel


class Stencil(NamedTuple):
    """Kernel support of every marker in tensor-product form: per axis a, the S node offsets into the
    flat C-order index, `axis_index` (3, M, S) int32 (i·ny·nz, j·nz and k), and the 1-D weights
    `axis_weight` (3, M, S) (a padding mask already folded into the x weights). Node (a, b, c) of
    marker l has flat index i_a + j_b + k_c and weight φ_x,a φ_y,b φ_z,c; `index` and `weight` give
    the dense (M, S³) form, which the transfers never build."""

    axis_index: jax.Array
    axis_weight: jax.Array

    @property
    def index(self):
        """Flat cell indices (M, S³) int32, x offset slowest."""
        ix, iy, iz = self.axis_index
        m = ix.shape[0]
        return (ix[:, :, None, None] + iy[:, None, :, None] + iz[:, None, None, :]).reshape(m, -1)

    @property
    def weight(self):
        """Weights δ_h(x_n − X_l) (M, S³), in the order of `index`."""
        wx, wy, wz = self.axis_weight
        m = wx.shape[0]
        return (wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]).reshape(m, -1)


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
    (ix, wx), (iy, wy), (iz, wz) = (
        _axis_nodes(positions[:, a], kernel, shape[a], boundaries[a]) for a in range(3)
    )
    _, ny, nz = shape
    if mask is not None:
        wx = jnp.where(mask[:, None], wx, jnp.zeros_like(wx))
    index = jnp.stack([ix * (ny * nz), iy * nz, iz]).astype(jnp.int32)
    return Stencil(index, jnp.stack([wx, wy, wz]))


def _planes(stencil: Stencil):
    """The support as S planes of constant x offset: scan inputs (S, M) of the x offsets and weights,
    and a function giving one plane's flat indices and weights (M, S²) from them and the (M, S²)
    y–z products, built once per transfer (no (M, S³) array, nor its tangent in forward mode)."""
    ix, iy, iz = stencil.axis_index
    wx, wy, wz = stencil.axis_weight
    m = ix.shape[0]
    index_yz = (iy[:, :, None] + iz[:, None, :]).reshape(m, -1)
    weight_yz = (wy[:, :, None] * wz[:, None, :]).reshape(m, -1)

    def plane(ix_a, wx_a):
        return ix_a[:, None] + index_yz, wx_a[:, None] * weight_yz

    return (ix.T, wx.T), plane


def interpolate(field, stencil: Stencil):
    """Marker values U_l = Σ_n w_ln u_n (M, C) of a lattice field (C, nx, ny, nz).

    The S³ support nodes are summed one x-plane (S² nodes) at a time in a scan, so the gathered
    values of only one plane, (C, M, S²), are alive at a time (and their tangent in forward mode)."""
    c = field.shape[0]
    flat = field.reshape(c, -1)

    xs, nodes = _planes(stencil)

    def plane(acc, x):
        index, weight = nodes(*x)
        return acc + jnp.einsum("cms,ms->mc", jnp.take(flat, index, axis=1), weight), None

    init = jnp.zeros((stencil.axis_index.shape[1], c), jnp.result_type(field, stencil.axis_weight))
    return jax.lax.scan(jax.checkpoint(plane), init, xs)[0]


def _scatter_channels(c: int) -> int:
    """Channels of the scatter-add buffer for C marker channels: 4 for C = 3 on the CPU (one zero
    channel appended: XLA's CPU scatter adds rows of 4 faster than rows of 3, while padding one
    channel to 4 was slower; benchmarks/RESULTS.md, "The coupling cost of a bed"); otherwise C."""
    return 4 if c == 3 and jax.default_backend() == "cpu" else c


def spread(values, stencil: Stencil, shape: tuple[int, int, int]):
    """Lattice field f_n = Σ_l w_ln F_l (C, nx, ny, nz) of marker values (M, C); scatter-adds, one x-plane
    of the support at a time (as in `interpolate`)."""
    m, c = values.shape
    n_cells = shape[0] * shape[1] * shape[2]
    padded = _scatter_channels(c)
    if padded != c:
        return spread(jnp.pad(values, ((0, 0), (0, padded - c))), stencil, shape)[:c]

    xs, nodes = _planes(stencil)

    def plane(flat, x):
        index, weight = nodes(*x)
        contrib = weight[:, :, None] * values[:, None, :]  # (M, S², C)
        return flat.at[index.reshape(-1)].add(contrib.reshape(-1, c)), None

    flat = jnp.zeros((n_cells, c), jnp.result_type(values, stencil.axis_weight))
    flat = jax.lax.scan(jax.checkpoint(plane), flat, xs)[0]
    return flat.T.reshape((c,) + tuple(shape))
