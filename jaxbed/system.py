"""Building a simulation in code: the (Config, Params, State) of fluid, particles and contacts.

Each function takes the three trees and returns them extended, deriving the static structure (solid-
fraction groups, marker templates, contact capacities) from the particles once, here, so no caller
re-derives it: `add_particles` immerses rigid bodies in a fluid, `add_contacts` adds the close-range
interactions, `dry_system`/`dry_simulation` set up bodies without fluid (bed preparation, contact
tests), `one_sphere` the single-sphere validations. Scene files go through `build.build`, which calls
these. Lattice units throughout (Δx = Δt = 1, ρ = 1).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config, ParticleConfig
from .contacts.assemble import ContactConfig, initial_contacts
from .contacts.geometry import cylinder_templates
from .contacts.laws import SMOOTH_REACH, ContactParams
from .contacts.marker_pairs import MarkerPairConfig, MarkerTemplates, default_capacities
from .fluid.boundary import FreeSlip, Periodic
from .ibm.forcing import Markers
from .ibm.kernels import Roma3
from .ibm.markers import MARKER_RETRACTION
from .params import Params
from .particles.hydro import Coupling, internal_momenta
from .particles.rigid import CYLINDER, ParticleProperties, ParticleState
from .particles.solid_fraction import SOLID_FRACTION_SAMPLES, solid_groups, stencil_box
from .state import State, initial_state
from .step import streamed_fields


def add_particles(config: Config, params: Params, state: State, props: ParticleProperties, particles: ParticleState,
                  *, kernel=None, iterations: int = 1, spacing=0.6, retraction: float = MARKER_RETRACTION,
                  virtual_mass: float = 0.0, overlap_limit: float = 0.0,
                  n_sub=SOLID_FRACTION_SAMPLES) -> tuple[Config, Params, State]:
    """(Config, Params, State) of a fluid simulation with rigid particles added (lattice units).

    `props` (ParticleProperties) and `particles` (ParticleState) describe the bodies; the static
    ParticleConfig (solid-fraction box and groups, whether cylinders occur) and the marker templates
    are derived from them here, so no caller re-derives them. `spacing` (marker spacing, cells) and
    `n_sub` (solid-fraction sub-samples per cell axis) are one value for all particles or one per
    particle.
    """
    kinds = np.asarray(props.kind)
    has_cylinders = bool(np.any(kinds == CYLINDER))
    groups = solid_groups(props, n_sub)
    pc = ParticleConfig(n_particles=int(kinds.shape[0]), kernel=kernel or Roma3(), iterations=iterations,
                        overlap_limit=float(overlap_limit), box=stencil_box(props), n_sub=groups[0].n_sub,
                        has_cylinders=has_cylinders, solid_groups=groups, virtual_mass=float(virtual_mass))
    config = dataclasses.replace(config, particles=pc)
    shapes = ["cylinder" if k == CYLINDER else "sphere" for k in kinds]
    markers = Markers.from_shapes(shapes, np.asarray(props.diameter), np.asarray(props.length), spacing, retraction,
                                  config.dtype)
    params = dataclasses.replace(params, particles=props, markers=markers)
    return config, params, attach_particles(state, particles, params, config)


def attach_particles(state: State, particles: ParticleState, params: Params, config: Config) -> State:
    """The fluid State with particles added (and the coupling memory initialised from its fields)."""
    if not config.particles.has_cylinders and bool(np.any(np.asarray(params.particles.kind) == CYLINDER)):
        raise ValueError("ParticleConfig.has_cylinders = False, but the particles include cylinders; set it True")
    _, drho, u, _ = streamed_fields(state, params, config)
    return type(state)(state.f, state.step, particles, initial_coupling(drho, u, particles, params, config))


def initial_coupling(drho, u, particles: ParticleState, params: Params, config: Config) -> Coupling:
    """Coupling memory for a state whose fluid fields are (δρ, u): internal momenta, zero loads."""
    pc = config.particles
    p_int, l_int = internal_momenta((1.0 + drho)[None] * u, particles, params.particles, pc.groups(),
                                    pc.n_particles, config.shape, config.periodic)
    zeros = jnp.zeros_like(p_int)
    return Coupling(p_int, l_int, zeros, zeros)


def interaction_reach(cp: ContactParams, lubrication: bool = True, lateral_range=None) -> float:
    """The largest surface gap at which a contact law acts [Δx] (host float): δ_d with lubrication, else
    the spring range δ₀ (δ₀ + 8w with a smoothed onset of width w if that is farther); in the
    marker-pair mode the farthest two markers in range, r_c = √(reach² + λ²) with λ = `lateral_range`."""
    spring = float(cp.contact_range) + SMOOTH_REACH * float(cp.contact_width)
    reach = max(float(cp.lubrication_range), spring) if lubrication else spring
    return reach if lateral_range is None else math.hypot(reach, float(lateral_range))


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
    reach = interaction_reach(contact_params, lubrication, lateral_range if mode == "marker_pair" else None)
    markers = None
    if mode == "marker_pair":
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


def one_sphere(shape, diameter: float, position, *, tau: float, density: float = 1.0, fixed: bool = False,
               gravity=(0.0, 0.0, 0.0), body_force=None, collision=None, kernel=None, boundaries=None,
               precision: str = "float64", u0=None, iterations: int = 1, spacing: float = 0.6,
               virtual_mass: float = 0.0, n_sub: int = 4):
    """(Config, Params, State) of a fluid at rest (or at velocity `u0`, (3, nx, ny, nz)) with one sphere.

    shape       lattice nodes (nx, ny, nz)
    diameter    sphere diameter d (cells); `position` its centre (cells)
    tau         BGK-equivalent relaxation time, ν = (τ − ½)/3
    density     ρ_p/ρ; `fixed` holds the sphere in place
    gravity     g (lattice units); the net weight (ρ_p − ρ)V g of a free sphere is balanced on the fluid
                (`ParticleConfig.balance_weight`) along periodic axes
    body_force  uniform fluid body force (compiles the Guo forcing term) or None
    collision, kernel, boundaries   operator, IBM delta kernel and per-axis boundaries (defaults:
                `Config`'s collision, Roma 3-point, periodic box)
    virtual_mass  C_V of the light-particle stabilisation (`ParticleConfig.virtual_mass`; 0 = off)
    spacing, n_sub  marker spacing (cells) and solid-fraction sub-samples per cell axis
    """
    extra = {} if collision is None else {"collision": collision}
    config = Config(tuple(int(n) for n in shape), precision=precision, body_force=body_force is not None,
                    boundaries=boundaries or (Periodic(),) * 3, **extra)
    dtype = config.dtype
    params = Params.create(tau, body_force=body_force or (0.0, 0.0, 0.0), gravity=gravity, dtype=dtype)
    props = ParticleProperties.create(0, float(diameter), density=density, fixed=fixed, dtype=dtype)
    bodies = ParticleState.create(jnp.asarray([position], dtype), dtype=dtype)
    return add_particles(config, params, initial_state(config, u=u0), props, bodies, kernel=kernel,
                         iterations=iterations, spacing=spacing, virtual_mass=virtual_mass, n_sub=n_sub)


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_compatible(config: Config, params: Params) -> None:
    """Raise ValueError if `params` no longer fits the static structure `config` was derived from.

    Config holds what decides shapes and code paths (particle count, whether cylinders occur, the
    solid-fraction groups of the free particles, the compiled contact laws, the neighbour grid's
    reach); it is derived from the particle and contact parameters once (`add_particles`,
    `add_contacts`). A Params edited afterwards (`eqx.tree_at`, a fit) may leave it stale, which would
    run silently wrong: a cylinder through sphere-only code, a freed particle without internal-fluid
    momentum, a lubrication range beyond the pair list's reach. Traced leaves are not checked.
    """
    pc, props = config.particles, params.particles
    if (pc is None) != (props is None):
        raise ValueError("Config.particles and Params.particles disagree: one describes particles, the other none; "
                         "build both with add_particles / dry_system")
    if props is not None and _concrete(props.kind):
        kinds, fixed = np.asarray(props.kind), np.asarray(props.fixed, bool)
        if pc.n_particles != kinds.shape[0]:
            raise ValueError(f"Config.particles.n_particles = {pc.n_particles}, but Params.particles holds "
                             f"{kinds.shape[0]} particles")
        if bool(np.any(kinds == CYLINDER)) and not pc.has_cylinders:
            raise ValueError("Params.particles include cylinders, but Config.particles.has_cylinders = False "
                             "(sphere-only code); rebuild the Config with add_particles")
        if config.fluid and pc.solid_groups:
            grouped = sorted(i for g in pc.solid_groups for i in (g.indices or ()))
            free = np.nonzero(~fixed)[0].tolist()
            if grouped != free:
                raise ValueError(f"the solid-fraction groups of Config cover particles {grouped[:8]}…, but the free "
                                 f"particles of Params are {free[:8]}… (was `fixed` changed after add_particles?); "
                                 "rebuild the Config with add_particles")
            for g in pc.solid_groups:
                if g.indices and bool(np.any(kinds[list(g.indices)] == CYLINDER)) and not g.has_cylinders:
                    raise ValueError(f"solid-fraction group {g.indices[:4]}… holds cylinders in Params but was "
                                     "compiled for spheres; rebuild the Config with add_particles")
        if config.fluid and params.markers is not None and _concrete(params.markers.owner):
            owners = np.unique(np.asarray(params.markers.owner))
            if owners.size and owners.max() >= kinds.shape[0]:
                raise ValueError(f"Params.markers belong to particle {int(owners.max())}, but there are "
                                 f"{kinds.shape[0]} particles")
    cc, cp = config.contacts, params.contacts
    if (cc is None) != (cp is None):
        raise ValueError("Config.contacts and Params.contacts disagree: one has contacts, the other none; "
                         "add them with add_contacts")
    if cc is None or not all(_concrete(x) for x in (cp.lubrication_range, cp.contact_range, cp.contact_width)):
        return
    lateral = cc.markers.lateral_range if cc.mode == "marker_pair" else None
    needed = interaction_reach(cp, cc.lubrication, lateral)
    if needed > cc.grid.reach * (1.0 + 1e-6) + 1e-12:
        raise ValueError(f"the contact laws of Params act out to a gap of {needed:.4g} Δx (lubrication range "
                         f"{float(cp.lubrication_range):.4g}, spring range {float(cp.contact_range):.4g}), beyond the "
                         f"neighbour grid's reach {cc.grid.reach:.4g} Δx in Config: pairs would be missed; rebuild "
                         "the contacts with add_contacts")
    for leaf, flag, what in ((cp.friction_width, cc.smooth_friction, "friction_width > 0 (smoothed Coulomb law)"),
                             (cp.contact_width, cc.smooth_contact, "contact_width > 0 (smoothed spring onset)")):
        if _concrete(leaf) and float(leaf) > 0 and not flag:
            raise ValueError(f"Params.contacts has {what}, which Config.contacts does not compile; rebuild the "
                             "contacts with add_contacts")
