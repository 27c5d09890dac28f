"""Per-axis boundary kinds of the rectangular domain (static, hashable objects).

Nodes sit at cell centres x_i = (i + 1/2) Δ, so the walls of a bounded axis lie half-way between the
first/last node and its (absent) outside neighbour: at 0 and n Δ, as docs/design.md §1 places them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

AXES = "xyz"


@dataclass(frozen=True)
class Boundary:
    """Base of the per-axis boundary kinds (`name` is a class constant, not a constructor argument)."""

    name: ClassVar[str] = "abstract"

    @property
    def is_wall(self) -> bool:
        return False


@dataclass(frozen=True)
class Periodic(Boundary):
    """Populations leaving through one face re-enter through the opposite one."""

    name: ClassVar[str] = "periodic"


@dataclass(frozen=True)
class FreeSlip(Boundary):
    """Specular reflection at both walls of the axis: no penetration, no tangential stress."""

    name: ClassVar[str] = "free_slip"

    @property
    def is_wall(self) -> bool:
        return True


@dataclass(frozen=True)
class NoSlip(Boundary):
    """Half-way bounce-back (Ladd 1994) at both walls of the axis, optionally moving.

    For a wall moving with u_w the bounced population gains 2 w_q ρ₀ (c_q·u_w)/c_s² (ρ₀ = 1).
    `velocity_low`/`velocity_high` are the wall velocities (lattice units) of the walls at 0 and n.
    """

    velocity_low: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_high: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: ClassVar[str] = "no_slip"

    @property
    def is_wall(self) -> bool:
        return True

    @property
    def moving(self) -> bool:
        return any(self.velocity_low) or any(self.velocity_high)


BOUNDARIES = {"periodic": Periodic, "free_slip": FreeSlip, "no_slip": NoSlip}


def make_boundary(name: str, velocity_low=(0.0, 0.0, 0.0), velocity_high=(0.0, 0.0, 0.0)) -> Boundary:
    """Resolve a scene-file boundary name; wall velocities (lattice units) only for no-slip walls."""
    if name not in BOUNDARIES:
        raise ValueError(f"boundary {name!r} is not known; valid: {sorted(BOUNDARIES)}")
    if name == "no_slip":
        return NoSlip(velocity_low=tuple(map(float, velocity_low)), velocity_high=tuple(map(float, velocity_high)))
    return BOUNDARIES[name]()
