"""Rigid particles: quaternion algebra, properties and inertia, the Newton–Euler step, solid fractions."""

from . import quaternion
from .rigid import (
    CYLINDER,
    SPHERE,
    ParticleProperties,
    ParticleState,
    angular_momentum,
    inertia_world,
    integrate,
    kinetic_energy,
    net_gravity_force,
)
from .solid_fraction import (
    signed_distance,
    signed_distance_body,
    smooth_heaviside,
    solid_fraction_field,
    solid_fraction_stencil,
    stencil_box,
)

__all__ = [
    "CYLINDER",
    "SPHERE",
    "ParticleProperties",
    "ParticleState",
    "angular_momentum",
    "inertia_world",
    "integrate",
    "kinetic_energy",
    "net_gravity_force",
    "quaternion",
    "signed_distance",
    "signed_distance_body",
    "smooth_heaviside",
    "solid_fraction_field",
    "solid_fraction_stencil",
    "stencil_box",
]
