"""Close-range interactions: neighbour lists, exact contact geometry, the paper's laws, assembly."""

from . import geometry
from .assemble import (
    ContactConfig,
    ContactState,
    bounding_radius,
    contact_loads,
    damping_loads,
    initial_contacts,
    nearest_gaps,
    tracked_pair_capacity,
    update_neighbours,
)
from .laws import ContactParams, paper_stiffness
from .neighbours import NeighbourGrid, PairList, build_pairs, remap
from .realloc import CapacityOverflow, ChunkAbandoned, overflowed, reallocate, run_chunk

__all__ = [
    "CapacityOverflow",
    "ChunkAbandoned",
    "ContactConfig",
    "ContactParams",
    "ContactState",
    "NeighbourGrid",
    "PairList",
    "bounding_radius",
    "build_pairs",
    "contact_loads",
    "damping_loads",
    "geometry",
    "initial_contacts",
    "nearest_gaps",
    "overflowed",
    "reallocate",
    "paper_stiffness",
    "remap",
    "run_chunk",
    "tracked_pair_capacity",
    "update_neighbours",
]
