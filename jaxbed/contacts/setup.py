"""Adding contacts to a simulation, and the dry (fluid-free) simulation used for bed preparation."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..config import Config, ParticleConfig
from ..fluid.boundary import FreeSlip, Periodic
from ..params import Params
from ..particles.rigid import CYLINDER, ParticleProperties, ParticleState
from ..state import State
from .assemble import ContactConfig, initial_contacts
from .geometry import cylinder_contact_markers
from .laws import SMOOTH_REACH, ContactParams


def _cylinder_markers(props: ParticleProperties, spacing: float):
    cyl = np.asarray(props.kind) == CYLINDER
    d, ell = np.asarray(props.diameter)[cyl], np.asarray(props.length)[cyl]
    if np.ptp(d) > 1e-9 * d.max() or np.ptp(ell) > 1e-9 * ell.max():
        raise ValueError("cylinder–cylinder contacts need equal cylinders (one marker template); got diameters "
                         f"{sorted(set(d.tolist()))} and lengths {sorted(set(ell.tolist()))}")
    return cylinder_contact_markers(0.5 * float(d[0]), 0.5 * float(ell[0]), spacing)


def add_contacts(config: Config, params: Params, state: State, contact_params: ContactParams, *, skin: float = 1.0,
                 lubrication: bool = True, friction: bool = True, walls=None, capacity=None, cell_capacity=None,
                 marker_spacing: float = 0.6, support_width=None):
    """(Config, Params, State) with contacts between the particles (and with the domain's walls).

    The neighbour grid reaches the lubrication range δ_d (the spring range δ₀ without lubrication; δ₀ + 8w
    with a smoothed onset of width w if that is farther) plus `skin`; `capacity` (pairs) and
    `cell_capacity` default to generous bounds and are enlarged by the driver on overflow. Walls default
    to the planes bounding each non-periodic axis. Lubrication and friction can be compiled out; the
    smoothed Coulomb law is compiled only if `contact_params.friction_width` > 0, the smoothed spring onset
    only if `contact_params.contact_width` > 0 (host values here). Cylinder–cylinder contacts use surface
    markers `marker_spacing` apart; a cylinder's contact point (against a cylinder or a wall) is spread
    over the surface within `support_width` of the deepest point (default: the marker spacing; 0: the
    deepest point alone; `geometry.cylinder_cylinder`, `geometry.cylinder_plane`).
    """
    if config.particles is None or params.particles is None:
        raise ValueError("add_contacts: the simulation has no particles; add them first")
    props = params.particles
    # a smoothed onset makes springs and friction act out to δ₀ + 8w (`ContactConfig.closed`)
    spring_reach = float(contact_params.contact_range) + SMOOTH_REACH * float(contact_params.contact_width)
    reach = max(float(contact_params.lubrication_range), spring_reach) if lubrication else spring_reach
    cc = ContactConfig.create(props, tuple(float(n) for n in config.shape), config.periodic, walls, skin,
                              reach, lubrication, friction, capacity, cell_capacity,
                              smooth_friction=float(contact_params.friction_width) > 0,
                              smooth_contact=float(contact_params.contact_width) > 0,
                              support_width=marker_spacing if support_width is None else support_width)
    if cc.cylinder_pairs and contact_params.cylinder_markers is None:
        markers = _cylinder_markers(props, marker_spacing)
        contact_params = dataclasses.replace(contact_params, cylinder_markers=np.asarray(markers, config.dtype))
    config = dataclasses.replace(config, contacts=cc)
    params = dataclasses.replace(params, contacts=contact_params)
    state = dataclasses.replace(state, contacts=initial_contacts(state.particles, props, cc))
    return config, params, state


def dry_system(shape, props: ParticleProperties, particles: ParticleState, gravity=(0.0, 0.0, 0.0),
               boundaries=None, precision: str = "float32"):
    """(Config, Params, State) of bodies under net gravity (ρ_p − ρ)V g and nothing else: no fluid, no
    contacts yet (`add_contacts`). `boundaries` default to periodic x, y and walls at z = 0, n_z."""
    boundaries = boundaries or (Periodic(), Periodic(), FreeSlip())
    has_cyl = bool(np.any(np.asarray(props.kind) == CYLINDER))
    config = Config(shape=tuple(shape), boundaries=tuple(boundaries), precision=precision, fluid=False,
                    particles=ParticleConfig(n_particles=props.n, has_cylinders=has_cyl))
    params = Params.create(tau=1.0, gravity=gravity, dtype=config.dtype, particles=props)
    return config, params, State(f=(), step=jnp.zeros((), jnp.int32), particles=particles)


def dry_simulation(shape, props: ParticleProperties, particles: ParticleState, contact_params: ContactParams,
                   gravity=(0.0, 0.0, 0.0), boundaries=None, precision: str = "float32", **contact_options):
    """(Config, Params, State) of bodies moving under net gravity (ρ_p − ρ)V g and contacts, no fluid.

    `shape`: the domain (lattice units); `boundaries` default to periodic x, y and walls at z = 0, n_z.
    Used for bed preparation (with `contact_params.damping` > 0 for fast dry settling) and for the
    contact tests. Options as for `add_contacts`.
    """
    config, params, state = dry_system(shape, props, particles, gravity, boundaries, precision)
    return add_contacts(config, params, state, contact_params, **contact_options)
