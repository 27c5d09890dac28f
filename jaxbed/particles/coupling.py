"""The fluid–particle stage of the step: direct forcing, hydrodynamic loads, contacts, Newton–Euler.

Order within a step (explicit, Δt = 1): markers from the pose at t; IBM force from the streamed
velocity at t; hydrodynamic force and torque from the marker reactions and the change of the
internal-fluid momentum since t − 1 (optionally through the virtual-mass filter of light particles,
`stabilised_loads`); contact loads at the pose at t; the bodies advance to t + 1
under these loads plus net gravity (ρ_p − ρ)V g; the pair list is rebuilt if they moved more than
half the skin. The IBM force enters the same step's collision through Guo's scheme. A dry run
(`Config.fluid = False`) takes the same body update with zero hydrodynamic loads.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..config import SOLID_FRACTION_SAMPLES, ParticleConfig, SolidGroup
from ..ibm.forcing import Markers, direct_forcing, marker_kinematics
from ..ibm.kernels import Roma3
from ..ibm.markers import MARKER_RETRACTION
from .hydro import Coupling, internal_momentum, marker_reaction
from .rigid import CYLINDER, integrate, net_gravity_force
from .solid_fraction import particle_box, shell_or_box, stencil_box


def _internal(rho, u, particles, params, config):
    """Internal-fluid momentum and angular momentum (N, 3), group by group (static index sets)."""
    pc = config.particles
    momentum = rho[None] * u
    p_int = jnp.zeros_like(particles.position)
    l_int = jnp.zeros_like(particles.position)
    for g in pc.groups():
        if g.indices is not None and not g.indices:  # every particle fixed
            continue
        whole = g.indices is None or g.indices == tuple(range(pc.n_particles))
        idx = slice(None) if whole else np.asarray(g.indices, np.int32)
        props = params.particles if whole else jax.tree.map(lambda a: a[idx], params.particles)
        p_g, l_g = internal_momentum(momentum, particles.position[idx], particles.quaternion[idx], props,
                                     config.shape, g.box, config.periodic, g.n_sub, g.has_cylinders, g.shell)
        if whole:
            return p_g, l_g
        p_int, l_int = p_int.at[idx].set(p_g), l_int.at[idx].set(l_g)
    return p_int, l_int


def solid_groups(props, n_sub=SOLID_FRACTION_SAMPLES) -> tuple:
    """Static solid-fraction groups (`SolidGroup`, ...) of ParticleProperties: free particles of one
    kind, one box size and one sub-sampling `n_sub` (one number, or one per particle), each with the
    shell capacity of its largest member where sub-sampling only the cells near the surface pays
    (`solid_fraction.shell_or_box`: long cylinders, not small spheres).

    Fixed particles belong to no group: they never move, so their internal-fluid momentum (which
    only enters their own, unused, Newton–Euler update) is not evaluated; their `Coupling.force` is
    the marker reaction alone. With every particle fixed the result is one empty group.
    """
    kinds = np.asarray(props.kind)
    free = ~np.asarray(props.fixed, bool)
    samples = np.broadcast_to(np.asarray(n_sub, int), kinds.shape)
    d, ell = np.asarray(props.diameter, np.float64), np.asarray(props.length, np.float64)
    boxes = np.array([particle_box(k, di, li) for k, di, li in zip(kinds.tolist(), d, ell)], int)
    keys = sorted(set(zip(kinds[free].tolist(), boxes[free].tolist(), samples[free].tolist())))
    groups = []
    for k, b, n in keys:
        members = np.nonzero(free & (kinds == k) & (boxes == b) & (samples == n))[0]
        shells = [shell_or_box(k, d[i], ell[i], n, b) for i in members]
        shell = None if None in shells else max(shells)
        groups.append(SolidGroup(tuple(int(i) for i in members), int(b), bool(k == CYLINDER), int(n), shell))
    return tuple(groups) or (SolidGroup((), 1, False, int(samples.max(initial=SOLID_FRACTION_SAMPLES))),)


def initial_coupling(drho, u, particles, params, config) -> Coupling:
    """Coupling memory for a state whose fluid fields are (δρ, u): internal momenta, zero loads."""
    p_int, l_int = _internal(1.0 + drho, u, particles, params, config)
    zeros = jnp.zeros_like(p_int)
    return Coupling(p_int, l_int, zeros, zeros)


def add_particles(config, params, state, props, particles, *, kernel=None, iterations: int = 1,
                  spacing=0.6, retraction: float = MARKER_RETRACTION, virtual_mass: float = 0.0,
                  overlap_limit: float = 0.0, n_sub=SOLID_FRACTION_SAMPLES):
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


def attach_particles(state, particles, params, config):
    """The fluid State with particles added (and the coupling memory initialised from its fields)."""
    from ..step import streamed_fields  # the step module imports this one

    if not config.particles.has_cylinders and bool(np.any(np.asarray(params.particles.kind) == CYLINDER)):
        raise ValueError("ParticleConfig.has_cylinders = False, but the particles include cylinders; set it True")
    _, drho, u, _ = streamed_fields(state, params, config)
    return type(state)(state.f, state.step, particles, initial_coupling(drho, u, particles, params, config))


def particle_stage(drho, u, state, params, config):
    """(IBM force density (3, nx, ny, nz), corrected velocity u, ParticleState, Coupling, ContactState)."""
    pc = config.particles
    rho = 1.0 + drho
    p = state.particles
    x_m, arm, u_m = marker_kinematics(p.position, p.quaternion, p.velocity, p.omega, params.markers)
    field, marker_force = direct_forcing(u, rho, x_m, u_m, params.markers, pc.kernel, config.shape,
                                         config.boundaries, pc.iterations, pc.overlap_limit)
    weight = net_gravity_force(params.particles, params.gravity)
    if pc.balance_weight:  # −Σ(ρ_p − ρ)V g spread uniformly over the box, periodic axes only
        periodic = jnp.asarray(config.periodic, field.dtype)
        free = jnp.where(params.particles.fixed[:, None], 0.0, weight)  # supports carry the fixed ones
        field = field - (periodic * jnp.sum(free, axis=0) / config.n_cells)[:, None, None, None]
    # Internal momentum after this step's forcing, ∫φ(ρu* + F_ibm): with Guo's scheme the populations
    # carry the full impulse F after collision. Using the half-shifted ρu here instead would lag half of F
    # by a step and leave the two-step (added-mass) mode of light particles undamped. u* carries half of
    # a fluid body force F_b = ρ g_b (none in the Derksen scenes); its other half, ½ g_b Δ(∫φρ) in the difference
    # between steps, is left out.
    p_int, l_int = _internal(rho, u + field / rho, p, params, config)
    u = u + field / (2.0 * rho)
    force, torque = marker_reaction(marker_force, arm, params.markers.owner, pc.n_particles)
    force = force + (p_int - state.coupling.internal_momentum)
    torque = torque + (l_int - state.coupling.internal_angular_momentum)
    if pc.virtual_mass:
        force, torque = stabilised_loads(force, torque, state.coupling, params.particles.density, pc.virtual_mass)
    moved, contacts = body_update(p, force + weight, torque, state.contacts, params, config)
    return field, u, moved, Coupling(p_int, l_int, force, torque), contacts


def stabilised_loads(force, torque, coupling, density, virtual_mass: float):
    """Hydrodynamic force and torque (N, 3) after the virtual-mass stabilisation, with c = C_V ρ/ρ_p (N,).

    Schwarz, Kempe & Fröhlich (2015, J. Comput. Phys. 281) add a virtual mass c·m to both sides of the
    equation of motion with the right-hand acceleration taken explicitly. Here it acts on the part a_h
    that the hydrodynamic load drives (m a = m a_h + F_contact + F_gravity): (1 + c) m a_hⁿ = F_hⁿ + c m a_hⁿ⁻¹.
    With m a_hⁿ⁻¹ = F̃ⁿ⁻¹, the hydrodynamic load applied in the last step, the applied load is
    F̃ⁿ = (F_hⁿ + c F̃ⁿ⁻¹)/(1 + c), and for the rotation T̃ⁿ = (T_hⁿ + c T̃ⁿ⁻¹)/(1 + c) (c I added to the
    inertia; T̃ⁿ⁻¹ is the hydrodynamic share of Lⁿ − Lⁿ⁻¹ in `rigid.integrate`). A steady load is
    applied unchanged; the explicit internal-fluid term ≈ −(ρ/ρ_p) m a_hⁿ⁻¹ that destabilises light
    particles is offset by c m a_hⁿ⁻¹, fully at C_V = 1. Contact loads and gravity are not filtered.
    `coupling.force`/`.torque` hold F̃, T̃ of the last step.
    """
    c = (virtual_mass / density)[:, None]
    return (force + c * coupling.force) / (1.0 + c), (torque + c * coupling.torque) / (1.0 + c)


def body_update(p, force, torque, contacts, params, config):
    """(ParticleState at t + 1, ContactState): contact loads (and dry damping) added, then integrate."""
    cc = config.contacts
    if cc is not None:
        from ..contacts.assemble import contact_loads, damping_loads, update_neighbours

        nu = params.nu_lattice if config.fluid else None
        f_c, t_c, contacts = contact_loads(p, params.particles, params.contacts, contacts, cc, nu)
        force, torque = force + f_c, torque + t_c
        if not config.fluid:
            f_d, t_d = damping_loads(p, params.particles, params.contacts)
            force, torque = force + f_d, torque + t_d
    lengths = tuple(float(n) if per else None for n, per in zip(config.shape, config.periodic))
    moved = integrate(p, params.particles, force, torque, 1.0, lengths)
    if cc is not None:
        contacts = update_neighbours(moved, params.particles, contacts, cc)
    return moved, contacts


def dry_stage(state, params, config):
    """(ParticleState, ContactState) at t + 1 of a run without fluid: net gravity and contacts only."""
    p = state.particles
    weight = net_gravity_force(params.particles, params.gravity)
    return body_update(p, weight, jnp.zeros_like(weight), state.contacts, params, config)
