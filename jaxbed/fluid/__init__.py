"""Lattice-Boltzmann fluid: equilibrium, collision operators, Guo forcing, streaming and walls."""

from .boundary import Boundary, FreeSlip, NoSlip, Periodic, make_boundary
from .collision import BGK, TRT, CollisionOperator, Regularized, make_collision
from .equilibrium import density_momentum, equilibrium, velocity
from .stream import stream

__all__ = [
    "BGK",
    "TRT",
    "Boundary",
    "CollisionOperator",
    "FreeSlip",
    "NoSlip",
    "Periodic",
    "Regularized",
    "density_momentum",
    "equilibrium",
    "make_boundary",
    "make_collision",
    "stream",
    "velocity",
]
