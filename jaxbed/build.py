"""From a validated `Scene` (SI) to the three trees the solver runs on: Config, Params, State."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .config import Config
from .contacts import ContactParams
from .fluid.boundary import make_boundary
from .fluid.collision import make_collision
from .fluid.initial import INITIAL_FLOWS
from .ibm.kernels import make_kernel
from .lattice import get_lattice
from .params import Params
from .particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from .scene import Scene, SceneError
from .state import State, initial_state
from .system import add_contacts, add_particles, check_compatible, dry_system
from .units import LatticeUnits


class Simulation(NamedTuple):
    """A ready-to-run simulation: static config, traced params and state, and the unit system."""

    config: Config
    params: Params
    state: State
    units: LatticeUnits


def particle_groups(scene: Scene) -> list[str]:
    """Group names in order of first appearance; a particle's group index points into this list."""
    return scene.particle_groups()


def build_particles(scene: Scene, dtype):
    """(ParticleProperties, ParticleState) of the scene's [[particle]] tables, lattice units."""
    u, groups = scene.units, particle_groups(scene)
    ps = scene.particles
    props = ParticleProperties.create(
        [CYLINDER if p.shape == "cylinder" else SPHERE for p in ps],
        [u.length_to_lattice(p.diameter) for p in ps],
        [u.length_to_lattice(p.length) if p.length else 0.0 for p in ps],
        [p.density / scene.fluid.density for p in ps],
        [p.fixed for p in ps], [groups.index(p.group) for p in ps], dtype=dtype)
    state = ParticleState.create(
        np.array([u.length_to_lattice(p.position) for p in ps]), np.array([p.orientation for p in ps]),
        np.array([u.velocity_to_lattice(p.velocity) for p in ps]),
        np.array([np.asarray(p.omega) * u.dt for p in ps]), dtype=dtype)
    return props, state


def build_config(scene: Scene) -> Config:
    """Static fluid configuration of a scene: lattice, collision object, walls (lattice-unit wall speeds).
    Particles are added by `build` (`system.add_particles`)."""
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


def contact_params(scene: Scene, props: ParticleProperties, dtype) -> ContactParams:
    """Lattice-unit contact coefficients of a scene: μ per group pair and with the walls, stiffness
    (explicit, or the weight rule of docs/design.md §1 applied to a particle of the most numerous group)."""
    c, units = scene.contact, scene.units
    groups = particle_groups(scene)
    mu = [[c.friction_between(a, b) for b in groups] for a in groups]
    mu_wall = [c.friction_between(a, "wall") for a in groups]
    stiffness = scene.contact_stiffness()
    return ContactParams.create(stiffness, mu, mu_wall, n_groups=len(groups), contact_range=c.spring_range,
                                lubrication_range=c.lubrication_range,
                                viscosity=units.viscosity_to_lattice(scene.fluid.viscosity),
                                damping=c.damping * units.dt, friction_width=c.friction_width,
                                contact_width=c.contact_width, restitution=c.restitution, dtype=dtype)


def _with_contacts(scene: Scene, config, params, state):
    if not (scene.contact.enabled and scene.particles):
        return config, params, state
    c = scene.contact
    return add_contacts(config, params, state, contact_params(scene, params.particles, config.dtype), skin=c.skin,
                        lubrication=c.lubrication, friction=_any_friction(scene), mode=c.mode, pairing=c.pairing,
                        lateral_range=c.lateral_range, markers_per_pair=c.markers_per_pair or None)


def _any_friction(scene: Scene) -> bool:
    """Whether any μ of the scene is non-zero (frictionless scenes carry no tangential springs)."""
    c = scene.contact
    return c.friction > 0 or any(v > 0 for v in c.friction_pairs.values())


def build_dry(scene: Scene) -> Simulation:
    """A dry run (fluid.enabled = false): bodies under net gravity (ρ_p − ρ)V g, walls and contacts."""
    if not scene.particles:
        raise SceneError("fluid.enabled = false (a dry run) needs at least one [[particle]]")
    fluid_config = build_config(scene)
    props, pstate = build_particles(scene, fluid_config.dtype)
    config, params, state = dry_system(fluid_config.shape, props, pstate,
                                       scene.units.acceleration_to_lattice(scene.fluid.gravity),
                                       fluid_config.boundaries, fluid_config.precision)
    config, params, state = _with_contacts(scene, config, params, state)
    check_compatible(config, params)
    return Simulation(config, params, state, scene.units)


def build(scene: Scene) -> Simulation:
    """Build Config, Params and the initial State of a scene (fluid, particles, contacts as it requires)."""
    if not scene.fluid.enabled:
        return build_dry(scene)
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
    if scene.particles:
        n = scene.numerics
        props, pstate = build_particles(scene, config.dtype)
        groups = [p.group for p in scene.particles]
        config, params, state = add_particles(config, params, state, props, pstate, kernel=make_kernel(n.ibm_kernel),
                                              iterations=n.ibm_iterations,
                                              spacing=[n.marker_spacing_of(g) for g in groups],
                                              retraction=n.marker_retraction, virtual_mass=n.virtual_mass,
                                              overlap_limit=n.ibm_overlap_limit if len(scene.particles) > 1 else 0.0,
                                              n_sub=[n.solid_fraction_samples_of(g) for g in groups])
        config, params, state = _with_contacts(scene, config, params, state)
    check_compatible(config, params)
    return Simulation(config, params, state, units)
