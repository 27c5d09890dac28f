"""Discrete velocity sets D3Q19 and D3Q27 (lattice units: Δx = Δt = 1).

A velocity set is a frozen, hashable description (it lives in the static `Config`); its numpy
views `c`, `w`, `opposite` are compile-time constants. Weights are the standard Gauss–Hermite
ones with lattice speed of sound c_s² = 1/3 (Qian, d'Humières & Lallemand 1992).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

CS2 = 1.0 / 3.0
"""Lattice speed of sound squared, c_s² (lattice units)."""


@dataclass(frozen=True)
class VelocitySet:
    """A DdQq velocity set: integer velocities `c` (Q, 3) and weights `w` (Q,)."""

    name: str
    velocities: tuple[tuple[int, int, int], ...]
    weights: tuple[float, ...]

    @property
    def q(self) -> int:
        return len(self.velocities)

    @cached_property
    def c(self) -> np.ndarray:
        """Integer velocities, shape (Q, 3)."""
        return np.asarray(self.velocities, dtype=np.int64)

    @cached_property
    def w(self) -> np.ndarray:
        """Weights, shape (Q,), summing to one."""
        return np.asarray(self.weights, dtype=np.float64)

    @cached_property
    def opposite(self) -> np.ndarray:
        """Index of −c_q for each q, shape (Q,)."""
        index = {v: i for i, v in enumerate(self.velocities)}
        return np.array([index[tuple(-x for x in v)] for v in self.velocities])

    def mirror(self, axis: int) -> np.ndarray:
        """Index of c_q with its `axis` component negated (specular reflection), shape (Q,)."""
        index = {v: i for i, v in enumerate(self.velocities)}
        out = []
        for v in self.velocities:
            m = list(v)
            m[axis] = -m[axis]
            out.append(index[tuple(m)])
        return np.array(out)


def _build(name: str, max_norm2: int) -> VelocitySet:
    weight_by_norm2 = {
        "D3Q19": {0: 1 / 3, 1: 1 / 18, 2: 1 / 36},
        "D3Q27": {0: 8 / 27, 1: 2 / 27, 2: 1 / 54, 3: 1 / 216},
    }[name]
    vel = [v for v in itertools.product((0, 1, -1), repeat=3) if sum(x * x for x in v) <= max_norm2]
    # Order: rest first, then by |c|², a stable and readable layout.
    vel.sort(key=lambda v: (sum(x * x for x in v), [(-x) for x in v]))
    weights = tuple(weight_by_norm2[sum(x * x for x in v)] for v in vel)
    return VelocitySet(name, tuple(tuple(v) for v in vel), weights)


D3Q19 = _build("D3Q19", 2)
D3Q27 = _build("D3Q27", 3)

LATTICES = {"D3Q19": D3Q19, "D3Q27": D3Q27}


def get_lattice(name: str) -> VelocitySet:
    """Return the velocity set called `name` ('D3Q19' or 'D3Q27')."""
    try:
        return LATTICES[name.upper()]
    except KeyError:
        raise ValueError(f"numerics.lattice = {name!r} is not known; valid: {sorted(LATTICES)}") from None
