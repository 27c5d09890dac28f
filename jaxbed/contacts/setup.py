"""Adding contacts to a simulation, and the dry (fluid-free) simulation used for bed preparation."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from ..config import Config, ParticleConfig
from ..fluid.boundary import FreeSlip, Periodic
from ..params import Params
from ..particles.rigid import CYLINDER, ParticleProperties, ParticleState
from ..state import State
from .assemble import ContactConfig, initial_contacts
from .geometry import cylinder_contact_markers, cylinder_rim_markers
from .laws import SMOOTH_REACH, ContactParams
from .marker_pairs import MarkerPairConfig, MarkerTemplates, default_capacities


def cylinder_templates(props: ParticleProperties, spacing: float):
    """Contact marker templates of the cylinder shapes: (markers (K, M, 3), weights (K, M), shapes ((r, h), …)).

    One template per distinct (diameter, length). The most numerous shape (a bed's) and any shape with no
    more markers than it get their full surface (`geometry.cylinder_contact_markers`); a larger one — the
    alien cylinder over a bed of short cylinders — gets its two rims only (`geometry.cylinder_rim_markers`):
    its faces are found by the smaller body's markers inside it, so the pair costs what two bed cylinders
    cost. Two such large bodies could touch face to face unseen: more than one is an error. Templates are
    padded to one length M with copies of their first marker, weight 0.
    """
    cyl = np.asarray(props.kind) == CYLINDER
    d, ell = np.asarray(props.diameter, np.float64)[cyl], np.asarray(props.length, np.float64)[cyl]
    shapes, counts = np.unique(np.round(np.stack([d, ell], axis=1), 9), axis=0, return_counts=True)
    full = [cylinder_contact_markers(0.5 * s[0], 0.5 * s[1], spacing) for s in shapes]
    cap = len(full[int(np.argmax(counts))])
    large = [k for k in range(len(shapes)) if len(full[k]) > cap]
    if sum(int(counts[k]) for k in large) > 1:
        raise ValueError("cylinder–cylinder contacts: more than one cylinder larger than the most numerous shape "
                         f"(d, l) = {tuple(shapes[int(np.argmax(counts))])}: "
                         f"{ {tuple(shapes[k]): int(counts[k]) for k in large} }; contacts between two large "
                         "cylinders are not implemented")
    templates = [cylinder_rim_markers(0.5 * s[0], 0.5 * s[1], spacing) if k in large else full[k]
                 for k, s in enumerate(shapes)]
    m = max(len(t) for t in templates)
    markers = np.stack([np.concatenate([t, np.repeat(t[:1], m - len(t), axis=0)]) for t in templates])
    weights = np.stack([np.arange(m) < len(t) for t in templates]).astype(np.float64)
    return markers, weights, tuple((0.5 * float(s[0]), 0.5 * float(s[1])) for s in shapes)


def add_contacts(config: Config, params: Params, state: State, contact_params: ContactParams, *, skin: float = 1.0,
                 lubrication: bool = True, friction: bool = True, walls=None, capacity=None, cell_capacity=None,
                 marker_spacing: float = 0.6, support_width=None, mode: str = "analytic",
                 markers_per_pair=None, pairing: str = "all", lateral_range: float = 1.0):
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

    `mode` "marker_pair" replaces the one analytic contact per pair by the paper's Eqs. 1–3 between surface
    markers `marker_spacing` apart (`marker_pairs`): `markers_per_pair` markers of each body kept per pair
    (default: `marker_pairs.default_capacities`, grown by the driver on overflow),
    `pairing` "all" or "nearest", `lateral_range` λ [Δx]. The neighbour grid then reaches r_c = √(δ_d² + λ²),
    the farthest two markers in range can be.
    """
    if config.particles is None or params.particles is None:
        raise ValueError("add_contacts: the simulation has no particles; add them first")
    props = params.particles
    # a smoothed onset makes springs and friction act out to δ₀ + 8w (`ContactConfig.closed`)
    spring_reach = float(contact_params.contact_range) + SMOOTH_REACH * float(contact_params.contact_width)
    reach = max(float(contact_params.lubrication_range), spring_reach) if lubrication else spring_reach
    markers = None
    if mode == "marker_pair":
        reach = math.hypot(reach, float(lateral_range))
        markers = MarkerPairConfig(markers_per_pair=int(markers_per_pair or 1), lateral_range=float(lateral_range),
                                   pairing=pairing, spacing=float(marker_spacing), selection_radius=reach)
    cc = ContactConfig.create(props, tuple(float(n) for n in config.shape), config.periodic, walls, skin,
                              reach, lubrication, friction, capacity, cell_capacity,
                              smooth_friction=float(contact_params.friction_width) > 0,
                              smooth_contact=float(contact_params.contact_width) > 0,
                              support_width=marker_spacing if support_width is None else support_width,
                              mode=mode, markers=markers,
                              damped=contact_params.damping_ratio is not None and float(contact_params.damping_ratio) > 0)
    if cc.cylinder_pairs:  # templates and the shapes that index them are built together, here only
        markers, weights, shapes = cylinder_templates(props, marker_spacing)
        cc = dataclasses.replace(cc, cylinder_shapes=shapes)
        contact_params = dataclasses.replace(contact_params, cylinder_markers=np.asarray(markers, config.dtype),
                                             cylinder_marker_weights=np.asarray(weights, config.dtype))
    if cc.mode == "marker_pair":
        k, k_big, k_wall, limits = default_capacities(props, cc.markers.big, marker_spacing, reach)
        n_free = int(np.sum(~np.asarray(props.fixed, bool)))
        cc = dataclasses.replace(cc, markers=dataclasses.replace(
            cc.markers, markers_per_pair=int(min(markers_per_pair, limits[0]) if markers_per_pair else k),
            big_markers=k_big, wall_markers=k_wall, limits=limits,
            active_capacity=min(cc.grid.capacity, 6 * n_free + 16)))
        templates = MarkerTemplates.create(props, cc.markers.big, marker_spacing, config.dtype)
        contact_params = dataclasses.replace(contact_params, marker_templates=templates)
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
