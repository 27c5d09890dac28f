"""From a validated `Scene` (SI) to the three trees the solver runs on: Config, Params, State."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .config import Config
from .fluid.boundary import make_boundary
from .fluid.collision import make_collision
from .fluid.initial import INITIAL_FLOWS
from .lattice import get_lattice
from .params import Params
from .scene import Scene, SceneError
from .state import State, initial_state
from .units import LatticeUnits


class Simulation(NamedTuple):
    """A ready-to-run simulation: static config, traced params and state, and the unit system."""

    config: Config
    params: Params
    state: State
    units: LatticeUnits


def build_config(scene: Scene) -> Config:
    """Static configuration of a scene: lattice, collision object, walls (lattice-unit wall speeds)."""
    n, units = scene.numerics, scene.units
    boundaries = []
    for axis in "xyz":
        kind = scene.boundaries[axis]
        low = scene.wall_velocity.get(f"{axis}_low", (0.0, 0.0, 0.0))
        high = scene.wall_velocity.get(f"{axis}_high", (0.0, 0.0, 0.0))
        boundaries.append(make_boundary(kind, units.velocity_to_lattice(low), units.velocity_to_lattice(high)))
    return Config(
        shape=tuple(scene.shape),
        lattice=get_lattice(n.lattice),
        collision=make_collision(n.collision, n.trt_magic),
        boundaries=tuple(boundaries),
        precision=n.precision,
        body_force=any(scene.fluid.body_force),
    )


def build(scene: Scene) -> Simulation:
    """Build Config, Params and the initial State of a fluid scene."""
    if not scene.fluid.enabled:
        raise SceneError("fluid.enabled = false: dry particle-only runs arrive with the contact model; "
                         "this version runs the fluid")
    if scene.particles:
        raise SceneError(f"particle: {len(scene.particles)} particle table(s) were validated, but particles are "
                         "not simulated yet in this version (fluid only); remove them to run the fluid")
    config = build_config(scene)
    units = scene.units
    params = Params.create(
        scene.tau,
        body_force=units.acceleration_to_lattice(scene.fluid.body_force),
        gravity=units.acceleration_to_lattice(scene.fluid.gravity),
        dtype=config.dtype,
    )
    init = scene.fluid.initial
    u_background = units.velocity_to_lattice(init.velocity)
    flow = INITIAL_FLOWS[init.kind]
    if init.kind in ("rest", "uniform"):
        rho, u = flow(config.shape, u_background)
    else:
        rho, u = flow(config.shape, units.velocity_to_lattice(init.amplitude), u_background)
    state = initial_state(config, jnp.asarray(rho, config.dtype), jnp.asarray(u, config.dtype))
    return Simulation(config, params, state, units)
