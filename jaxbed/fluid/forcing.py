"""Guo forcing: the discrete source term for a body-force density F (lattice units).

S_q = w_q [ (c_q − u)/c_s² + (c_q·u) c_q / c_s⁴ ] · F        (Guo, Zheng & Shi 2002, Eq. 20)

Collision operators add (1 − ω/2) S_q; the velocity that enters the equilibrium is shifted by F/2ρ
(see `equilibrium.velocity`). Second-order accurate for steady and unsteady body forces.
"""

from __future__ import annotations

from ..lattice import CS2, VelocitySet
from .equilibrium import c_dot


def guo_source_q(lattice: VelocitySet, q: int, u, force, uf):
    """S_q for one direction; `uf` = u·F is passed in so it is computed once per node."""
    cu = c_dot(lattice, q, u)
    cf = c_dot(lattice, q, force)
    return float(lattice.w[q]) * ((cf - uf) / CS2 + cu * cf / (CS2 * CS2))


def dot3(a, b):
    """Pointwise a·b for (3, ...) fields."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
