"""Host-side handling of neighbour-list overflow: enlarge the capacities and re-run the chunk.

Jitted code cannot resize arrays, so a chunk that overflowed a cell or the pair list is discarded:
the host enlarges the grid's capacities, rebuilds the pair list of the chunk's initial state with
the new shapes (its tangential springs carried over by key) and runs the chunk again. Recompiles
once per enlargement.
"""

from __future__ import annotations

import dataclasses

import jax

from .assemble import ContactState, bounding_radius
from .neighbours import build_pairs, remap


def reallocate(state, params, config, factor: float = 1.5, pairs_needed: int = 0):
    """(Config, State) with the neighbour capacities grown by `factor` (the pair capacity to at least
    1.25 `pairs_needed`) and the pairs rebuilt."""
    cc = config.contacts
    grid = cc.grid.grown(factor)
    if pairs_needed * 1.25 > grid.capacity:
        grid = dataclasses.replace(grid, capacity=int(pairs_needed * 1.25) + 1)
    cc = dataclasses.replace(cc, grid=grid)
    old = state.contacts
    pairs = build_pairs(state.particles.position, bounding_radius(params.particles), grid, params.particles.fixed)
    spring = None
    if cc.friction:
        # keep the old build's springs: remap via a copy of the old list (keys are capacity-independent)
        spring = remap(old.spring, old.pairs, pairs)
    contacts = ContactState(pairs, spring, old.wall_spring, old.rebuilds + 1)
    return dataclasses.replace(config, contacts=cc), dataclasses.replace(state, contacts=contacts)


def overflowed(state) -> bool:
    """True if the state's pair list has overflowed since its last host rebuild (host bool)."""
    return state.contacts is not None and bool(jax.device_get(state.contacts.pairs.overflow))


def run_chunk(chunk, state, params, config, max_tries: int = 6):
    """`chunk(state, params, config) -> (state, output)`, re-run with larger capacities on overflow.

    Returns (config, state, output); the returned config carries the capacities that sufficed.
    """
    for _ in range(max_tries):
        new_state, output = chunk(state, params, config)
        if not overflowed(new_state):
            return config, new_state, output
        config, state = reallocate(state, params, config, pairs_needed=int(new_state.contacts.pairs.count))
    raise RuntimeError(f"neighbour list still overflows after {max_tries} enlargements "
                       f"(capacity {config.contacts.grid.capacity} pairs, {config.contacts.grid.cell_capacity} per cell)")
