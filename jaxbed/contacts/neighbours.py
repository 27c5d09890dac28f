"""Cell-list neighbour pairs with a skin, fixed capacity and an overflow flag (lattice units).

A pair (i, j), i < j, is listed when the centres are closer than R_i + R_j + reach + skin, where R
is the bounding radius of each body (r for a sphere, √(r² + (ℓ/2)²) for a cylinder) and `reach` the
largest surface gap at which any law acts (the lubrication range δ_d). Between rebuilds no pair can
come within `reach` unless a body has moved more than skin/2 since the build, which is the rebuild
rule (`needs_rebuild`). Everything has a static shape: the grid of cells, at most
`cell_capacity` bodies per cell and `capacity` pairs; counts beyond either raise `overflow`, which
the host driver reads between chunks to reallocate and re-run (Allen & Tildesley, *Computer
Simulation of Liquids*, 2nd ed. 2017, §5.3).

Bodies much larger than the rest (`big`, e.g. the alien cylinder above a bed of small spheres) are
left out of the cells, which are sized for the small bodies, and paired with every body by a direct
test: B·N candidates for B big bodies instead of cells as wide as the largest body.

Pairs are stored sorted by the key i·N + j with padding (N, N) at the end, so that the tangential
springs of a previous list are carried to a new one by a binary search (`remap`), never an N² table.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

MAX_PARTICLES = 46340  # keys i·N + j must fit in int32


@dataclass(frozen=True)
class NeighbourGrid:
    """Static cell grid over the domain.

    lengths        domain edge lengths (Lx, Ly, Lz)
    periodic       periodicity per axis (minimum-image distances on periodic axes)
    cells          cells per axis, each at least the interaction cutoff wide
    cell_capacity  bodies one cell may hold
    capacity       pairs the list may hold
    skin           margin beyond the interaction range; rebuild after a displacement of skin/2
    reach          largest surface gap at which a contact law acts (lattice units)
    """

    lengths: tuple[float, float, float]
    periodic: tuple[bool, bool, bool]
    cells: tuple[int, int, int]
    cell_capacity: int
    capacity: int
    skin: float
    reach: float = 0.0
    big: tuple = ()

    @staticmethod
    def create(lengths, periodic, max_radius: float, n_particles: int, skin: float = 1.0, reach: float = 0.0,
               capacity=None, cell_capacity=None, min_radius=None, big=(), n_free=None):
        """Grid with cells ≥ 2 R_max + reach + skin (R_max over the bodies not in `big`); default
        capacities from the densest packing of the smallest bodies (`min_radius`, default R_max).
        `n_free` (default all) is the number of bodies that move: pairs of two fixed bodies are never
        listed (`build_pairs(..., fixed)`), so the default pair capacity counts the free ones only."""
        if n_particles > MAX_PARTICLES:
            raise ValueError(f"neighbour list: n_particles = {n_particles}; at most {MAX_PARTICLES} supported")
        if skin <= 0:
            raise ValueError(f"neighbour list: skin = {skin}; must be > 0")
        if reach < 0:
            raise ValueError(f"neighbour list: reach = {reach}; must be >= 0")
        cutoff = 2.0 * max_radius + reach + skin
        cells = tuple(max(1, int(length // cutoff)) for length in lengths)
        if cell_capacity is None:  # the smallest spheres closely packed in one cell, plus margin
            r_min = max_radius if min_radius is None else min_radius
            cell_volume = math.prod(length / c for length, c in zip(lengths, cells))
            cell_capacity = int(math.ceil(0.74 * cell_volume / (4.0 / 3.0 * math.pi * r_min**3))) + 4
            cell_capacity = min(cell_capacity, n_particles)
        if capacity is None:  # ≈ 7 listed pairs per free body at φ ≈ 0.6 (reach + skin = d/2); grown on overflow
            capacity = max(16, 10 * (n_particles if n_free is None else n_free))
        return NeighbourGrid(tuple(float(v) for v in lengths), tuple(bool(p) for p in periodic), cells,
                             int(cell_capacity), int(capacity), float(skin), float(reach),
                             tuple(int(b) for b in big))

    def grown(self, factor: float = 2.0) -> NeighbourGrid:
        """The same grid with both capacities enlarged (after an overflow)."""
        return NeighbourGrid(self.lengths, self.periodic, self.cells, int(math.ceil(self.cell_capacity * factor)),
                             int(math.ceil(self.capacity * factor)), self.skin, self.reach, self.big)

    def offsets(self):
        """Neighbour-cell offsets per axis, each distinct cell visited once (static)."""
        per_axis = []
        for n, per in zip(self.cells, self.periodic):
            per_axis.append(tuple(range(n)) if (per and n < 3) else (-1, 0, 1) if n > 1 else (0,))
        return np.array(list(itertools.product(*per_axis)), np.int32)


class PairList(eqx.Module):
    """Candidate pairs of one build.

    i, j       (P,) int32 body indices, i < j, sorted by i·N + j; padding is (N, N)
    count      int32 number of pairs found (can exceed P: then `overflow`)
    reference  (N, 3) positions at the build, for the rebuild rule
    overflow   bool, a cell or the pair list ran out of capacity (sticky until the host rebuilds)
    """

    i: Array
    j: Array
    count: Array
    reference: Array
    overflow: Array

    @property
    def valid(self):
        return self.i < self.reference.shape[0]


def minimum_image(d, grid: NeighbourGrid):
    """Displacements d (..., 3) wrapped to the nearest periodic image on periodic axes."""
    cols = []
    for a, (length, per) in enumerate(zip(grid.lengths, grid.periodic)):
        da = d[..., a]
        cols.append(da - length * jnp.round(da / length) if per else da)
    return jnp.stack(cols, axis=-1)


def _cell_coords(position, grid: NeighbourGrid):
    cells = jnp.asarray(grid.cells, jnp.int32)
    size = jnp.asarray(grid.lengths, position.dtype) / cells
    c = jnp.floor(position / size).astype(jnp.int32)
    wrapped = jnp.mod(c, cells)
    clipped = jnp.clip(c, 0, cells - 1)
    return jnp.where(jnp.asarray(grid.periodic), wrapped, clipped)


@partial(jax.jit, static_argnums=2)
def build_pairs(position, radius, grid: NeighbourGrid, fixed=None) -> PairList:
    """Pairs with |x_j − x_i| < R_i + R_j + reach + skin (minimum image), by a cell list; jit-able.
    `fixed` (N,) bool: pairs of two fixed bodies are left out (neither moves, so their loads are
    never used)."""
    position = jax.lax.stop_gradient(position)
    radius = jax.lax.stop_gradient(radius)
    n = position.shape[0]
    cells = np.asarray(grid.cells)
    n_cells = int(np.prod(cells))
    coords = _cell_coords(position, grid)
    flat = (coords[:, 0] * cells[1] + coords[:, 1]) * cells[2] + coords[:, 2]
    small = np.ones(n, bool)
    small[list(grid.big)] = False
    flat = jnp.where(jnp.asarray(small), flat, n_cells)  # big bodies sit in no cell

    order = jnp.argsort(flat)
    sorted_cells = flat[order]
    start = jnp.searchsorted(sorted_cells, jnp.arange(n_cells), side="left")
    occupancy = jnp.searchsorted(sorted_cells, jnp.arange(n_cells), side="right") - start
    slot = start[:, None] + jnp.arange(grid.cell_capacity)[None, :]
    table = jnp.where(jnp.arange(grid.cell_capacity)[None, :] < occupancy[:, None],
                      order[jnp.clip(slot, 0, n - 1)], n)  # (n_cells, C), padded with n

    offsets = jnp.asarray(grid.offsets())  # (K, 3)
    nb = coords[:, None, :] + offsets[None, :, :]  # (N, K, 3)
    nb_wrapped = jnp.where(jnp.asarray(grid.periodic), jnp.mod(nb, cells), nb)
    in_range = jnp.all(jnp.where(jnp.asarray(grid.periodic), True, (nb >= 0) & (nb < cells)), axis=-1)
    nb_flat = (nb_wrapped[..., 0] * cells[1] + nb_wrapped[..., 1]) * cells[2] + nb_wrapped[..., 2]
    cand = table[jnp.clip(nb_flat, 0, n_cells - 1)]  # (N, K, C)
    cand = jnp.where(in_range[..., None], cand, n).reshape(n, -1)  # (N, K·C)

    i_idx = jnp.broadcast_to(jnp.arange(n)[:, None], cand.shape)
    cj = jnp.clip(cand, 0, n - 1)
    d = minimum_image(position[cj] - position[:, None, :], grid)
    cutoff = radius[:, None] + radius[cj] + grid.reach + grid.skin
    keep = (cand < n) & (i_idx < cand) & (jnp.sum(d * d, axis=-1) < cutoff * cutoff) & jnp.asarray(small)[:, None]
    keys_all, keep_all = [(i_idx * n + cand).reshape(-1)], [keep.reshape(-1)]
    for b in grid.big:  # direct test of each big body against all others (each pair once)
        j = jnp.arange(n)
        d_b = minimum_image(position - position[b], grid)
        cut_b = radius[b] + radius + grid.reach + grid.skin
        keep_b = (j != b) & (jnp.asarray(small) | (j > b)) & (jnp.sum(d_b * d_b, axis=-1) < cut_b * cut_b)
        keys_all.append(jnp.minimum(j, b) * n + jnp.maximum(j, b))
        keep_all.append(keep_b)
    keep = jnp.concatenate(keep_all)
    if fixed is not None:
        fixed = jnp.asarray(fixed, bool)
        key = jnp.concatenate(keys_all)  # padding candidates (j = N) may give i + 1 = N: clipped, not kept
        keep = keep & ~(fixed[jnp.minimum(key // n, n - 1)] & fixed[key % n])

    count = jnp.sum(keep, dtype=jnp.int32)
    (hit,) = jnp.nonzero(keep, size=grid.capacity, fill_value=keep.size)
    flat_keys = jnp.concatenate(keys_all + [jnp.array([n * n + n], jnp.int32)])
    key = jnp.sort(flat_keys[hit])  # ascending; padding N² + N sorts last
    overflow = (count > grid.capacity) | jnp.any(occupancy > grid.cell_capacity)
    return PairList(i=key // n, j=key % n, count=count, reference=position, overflow=overflow)


def keys(pairs: PairList):
    """Sort keys i·N + j of a pair list (padding keys N² + N, larger than any real key)."""
    return pairs.i * pairs.reference.shape[0] + pairs.j


def remap(values, old: PairList, new: PairList, fill=0):
    """Per-pair `values` (P_old, ...) of the old list carried to the new list's slots, `fill` for new pairs."""
    old_keys, new_keys = keys(old), keys(new)
    pos = jnp.clip(jnp.searchsorted(old_keys, new_keys), 0, old_keys.shape[0] - 1)
    found = (old_keys[pos] == new_keys) & new.valid
    shape = (-1,) + (1,) * (values.ndim - 1)
    return jnp.where(found.reshape(shape), values[pos], jnp.asarray(fill, values.dtype))


def max_displacement(position, pairs: PairList, grid: NeighbourGrid):
    """Largest distance any body moved since the build (minimum image)."""
    d = minimum_image(jax.lax.stop_gradient(position) - pairs.reference, grid)
    return jnp.sqrt(jnp.max(jnp.sum(d * d, axis=-1)))


def needs_rebuild(position, pairs: PairList, grid: NeighbourGrid):
    """True when some body has moved more than skin/2 since the build."""
    return max_displacement(position, pairs, grid) > 0.5 * grid.skin
