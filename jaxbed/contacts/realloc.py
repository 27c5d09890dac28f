"""Host-side handling of neighbour-list overflow: enlarge the capacities and re-run the chunk.

Jitted code cannot resize arrays, so a chunk that overflowed a cell or the pair list is discarded:
the host enlarges the grid's capacities, rebuilds the pair list of the chunk's initial state with
the new shapes (its tangential springs carried over by key) and runs the chunk again. Recompiles
once per enlargement.
"""

from __future__ import annotations

import dataclasses

import jax

from . import marker_pairs as mp
from .assemble import bounding_radius, carry_over
from .neighbours import build_pairs


def reallocate(state, params, config, factor: float = 1.5, pairs_needed: int = 0, overflowed_state=None):
    """(Config, State) with the neighbour capacities grown by `factor` (the pair capacity to at least
    1.25 `pairs_needed`) and the pairs rebuilt. `overflowed_state` (default `state`) is the state that
    overflowed: where a marker-pair capacity ran short there, that capacity grows instead, to at least
    1.25 × the count the overflowed state records it needed — unless the pair list overflowed too: then
    only the pair list grows (bodies it missed overlapped, and their marker counts are not what a run
    with every pair needs)."""
    cc = config.contacts
    old = state.contacts
    seen = (overflowed_state or state).contacts
    markers_over = int(jax.device_get(seen.markers.overflow)) if seen.markers is not None else 0
    pairs_over = bool(jax.device_get(seen.pairs.overflow)) or not markers_over
    if pairs_over:  # bodies missed by an overflowed pair list overlap freely: their marker counts mean nothing
        markers_over = 0
    grid = cc.grid.grown(factor) if pairs_over else cc.grid
    if pairs_needed * 1.25 > grid.capacity:
        grid = dataclasses.replace(grid, capacity=int(pairs_needed * 1.25) + 1)
    cc = dataclasses.replace(cc, grid=grid)
    if markers_over:  # a marker-pair capacity ran short: grow that one to what the overflowed run needed
        cc = dataclasses.replace(cc, markers=cc.markers.grown(markers_over, jax.device_get(seen.markers.needed), factor))
    if old.markers is not None:  # per-pair marker memory in the new capacities (slots remapped below by key)
        old = dataclasses.replace(old, markers=mp.resized(old.markers, old.pairs.i.shape[0], params.particles.n,
                                                          len(cc.walls), cc.markers, cc.friction,
                                                          state.particles.position.dtype))
    # keep the old build's springs: remapped by key via the old list (keys are capacity-independent)
    pairs = build_pairs(state.particles.position, bounding_radius(params.particles), grid, params.particles.fixed)
    contacts = carry_over(old, pairs, cc)
    return dataclasses.replace(config, contacts=cc), dataclasses.replace(state, contacts=contacts)


def overflowed(state) -> bool:
    """True if the state's pair list, or a marker selection of the marker-pair mode, has overflowed since its
    last host rebuild (host bool)."""
    if state.contacts is None:
        return False
    markers = state.contacts.markers
    return bool(jax.device_get(state.contacts.pairs.overflow)) or (
        markers is not None and int(jax.device_get(markers.overflow)) != 0)


class CapacityOverflow(RuntimeError):
    """The neighbour list or a marker-pair capacity still overflowed after the allowed enlargements;
    `step` is the step the chunk started from."""

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


class ChunkAbandoned(Exception):
    """`run_chunk`'s `wait` asked to stop: the chunk in flight was left unread."""


def run_chunk(chunk, state, params, config, max_tries: int = 6, wait=None):
    """`chunk(state, params, config) -> (state, output)`, re-run from `state` with larger capacities on overflow.

    Returns (config, state, output); the returned config carries the capacities that sufficed (so a
    caller that caches compiled chunks by config compiles once per enlargement). `wait(state, output)`,
    if given, blocks until the chunk's results are ready and returns False to abandon it
    (`ChunkAbandoned` is raised; the caller keeps `state`). Raises `CapacityOverflow` after `max_tries`.
    """
    for _ in range(max_tries):
        new_state, output = chunk(state, params, config)
        if wait is not None and not wait(new_state, output):
            raise ChunkAbandoned()
        if not overflowed(new_state):
            return config, new_state, output
        config, state = reallocate(state, params, config, pairs_needed=int(new_state.contacts.pairs.count),
                                   overflowed_state=new_state)
    raise CapacityOverflow(f"step {int(state.step)}: the neighbour list or the marker-pair capacities still "
                           f"overflow after {max_tries} enlargements (capacity {config.contacts.grid.capacity} "
                           f"pairs, {config.contacts.grid.cell_capacity} per cell)", int(state.step))
