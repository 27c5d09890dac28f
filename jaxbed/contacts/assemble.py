"""Contact loads on all bodies: pair geometry, the laws per pair (vmapped), segment-sum assembly.

One call of `contact_loads` evaluates every listed pair and every body–wall contact once, updates
the tangential springs and returns the force and torque on each body (lattice units). The kernel is
written for one pair and vmapped; the sums over pairs are segment sums with the opposite load added
to the second body at the same contact point, so total force and total torque about any origin
vanish to round-off (Newton's third law). `update_neighbours` rebuilds the pair list after the
bodies moved more than skin/2 and carries the springs over by key.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..particles.rigid import CYLINDER, ParticleProperties, ParticleState, angular_momentum
from . import geometry
from .laws import (SMOOTH_REACH, ContactParams, lubrication_coefficient, lubrication_force, lubrication_radius,
                   spring_force, tangential_spring)
from .neighbours import NeighbourGrid, PairList, build_pairs, minimum_image, needs_rebuild, remap


@dataclass(frozen=True)
class ContactConfig:
    """Static description of the contact model (no contacts: `Config.contacts = None`).

    grid            neighbour grid (capacities, skin, reach = lubrication range)
    walls           ((axis, side, position), ...) planes bounding the domain; side 0 = low, 1 = high
    lubrication     compile the lubrication law
    friction        compile tangential springs (False: frictionless, no spring state at all)
    smooth_friction compile the smoothed Coulomb saturation (`ContactParams.friction_width` > 0)
    has_cylinders   any body is a cylinder (else only sphere–sphere and sphere–wall code is traced)
    cylinder_pairs  two or more cylinders (compiles the marker-based cylinder–cylinder geometry)
    smooth_contact  compile the smoothed spring onset (`ContactParams.contact_width` > 0)
    support_width   λ over which a cylinder's contact point is spread over its near-deepest surface
                    (`geometry.cylinder_cylinder`, `geometry.cylinder_plane`); 0: the deepest point alone
    cylinder_shapes ((radius, half-length), …) of the K cylinder marker templates in
                    `ContactParams.cylinder_markers` (`setup.cylinder_templates`); () or one: a single template
    """

    grid: NeighbourGrid
    walls: tuple = ()
    lubrication: bool = True
    friction: bool = True
    smooth_friction: bool = False
    has_cylinders: bool = False
    cylinder_pairs: bool = False
    smooth_contact: bool = False
    support_width: float = 0.0
    cylinder_shapes: tuple = ()

    def closed(self, gap, cp: ContactParams):
        """Where a contact is closed (springs and friction act): δ < δ₀, or δ < δ₀ + 8w when smoothed."""
        if self.smooth_contact:
            return gap < cp.contact_range + SMOOTH_REACH * cp.contact_width
        return gap < cp.contact_range

    @staticmethod
    def create(props: ParticleProperties, lengths, periodic, walls=None, skin: float = 1.0, reach: float = 1.0,
               lubrication: bool = True, friction: bool = True, capacity=None, cell_capacity=None,
               smooth_friction: bool = False, smooth_contact: bool = False, support_width: float = 0.0):
        """Derive the static flags and the grid from the bodies; walls default to the non-periodic axes."""
        kinds = np.asarray(props.kind)
        n_cyl = int(np.sum(kinds == CYLINDER))
        if walls is None:
            walls = tuple((a, side, 0.0 if side == 0 else float(lengths[a]))
                          for a in range(3) if not periodic[a] for side in (0, 1))
        radius = np.asarray(bounding_radius(props), np.float64)
        big = np.nonzero(radius > 2.0 * radius.min())[0]  # e.g. an alien cylinder above a bed of small spheres
        if len(big) > 64 or len(big) == len(radius):
            big = np.zeros(0, int)
        small = np.setdiff1d(np.arange(len(radius)), big)
        grid = NeighbourGrid.create(lengths, periodic, float(radius[small].max()), len(kinds), skin, reach,
                                    capacity, cell_capacity, min_radius=float(radius.min()), big=tuple(big.tolist()),
                                    n_free=int(np.sum(~np.asarray(props.fixed, bool))))
        return ContactConfig(grid, tuple(walls), lubrication, friction, smooth_friction, n_cyl > 0, n_cyl > 1,
                             smooth_contact, float(support_width) if n_cyl > 0 else 0.0)


class ContactState(eqx.Module):
    """Contact memory carried between steps.

    pairs        current `PairList`
    spring       (P, 3) tangential springs of the listed pairs, or None without friction
    wall_spring  (N, W, 3) tangential springs against each wall, or None
    rebuilds     int32 count of pair-list rebuilds so far
    """

    pairs: PairList
    spring: Array | None
    wall_spring: Array | None
    rebuilds: Array


def bounding_radius(props: ParticleProperties):
    """R (N,): r for spheres, √(r² + (ℓ/2)²) for cylinders."""
    r = 0.5 * props.diameter
    return jnp.where(props.is_cylinder, jnp.sqrt(r * r + 0.25 * props.length**2), r)


def initial_contacts(particles: ParticleState, props: ParticleProperties, config: ContactConfig) -> ContactState:
    """Pair list built at the current positions and zero springs."""
    pairs = build_pairs(particles.position, bounding_radius(props), config.grid, props.fixed)
    dtype = particles.position.dtype
    spring = jnp.zeros((config.grid.capacity, 3), dtype) if config.friction else None
    wall = jnp.zeros((props.n, len(config.walls), 3), dtype) if (config.friction and config.walls) else None
    return ContactState(pairs, spring, wall, jnp.zeros((), jnp.int32))


def _template(r, h, markers, config: ContactConfig):
    """(body-frame markers (M, 3), weights (M,) or None) of the cylinder of radius r, half-length h: the
    template of the nearest shape in `config.cylinder_shapes`; `markers` = (points (K, M, 3), weights)."""
    points, weights = markers
    if len(config.cylinder_shapes) <= 1:
        return points[0], None
    shapes = jnp.asarray(config.cylinder_shapes, points.dtype)
    k = jnp.argmin(jnp.abs(shapes[:, 0] - r) + jnp.abs(shapes[:, 1] - h))
    return points[k], weights[k]


def _pair_geometry(xa, qa, ka, ra, ha, xb, qb, kb, rb, hb, markers, config: ContactConfig):
    """(gap, normal a→b, point) of one pair; xb is the minimum image of b seen from a."""
    gap, normal, point = geometry.sphere_sphere(xa, ra, xb, rb)
    if not config.has_cylinders:
        return gap, normal, point
    a_cyl, b_cyl = ka == CYLINDER, kb == CYLINDER
    sel = lambda c, x, y: jnp.where(c, x, y)  # noqa: E731
    # one sphere–cylinder evaluation per pair, with the sphere as body 1 (normal flipped if a is the cylinder)
    swap = a_cyl & ~b_cyl
    g_sc, n_sc, p_sc = geometry.sphere_cylinder(sel(swap, xb, xa), sel(swap, rb, ra), sel(swap, xa, xb),
                                                sel(swap, qa, qb), sel(swap, ra, rb), sel(swap, ha, hb))
    mixed = a_cyl ^ b_cyl
    gap = sel(mixed, g_sc, gap)
    normal = sel(mixed, sel(swap, -n_sc, n_sc), normal)
    point = sel(mixed, p_sc, point)
    if config.cylinder_pairs:
        m_a, w_a = _template(ra, ha, markers, config)
        m_b, w_b = _template(rb, hb, markers, config)
        g_cc, n_cc, p_cc = geometry.cylinder_cylinder(xa, qa, ra, ha, xb, qb, rb, hb, m_a, m_b,
                                                    config.support_width, w_a, w_b)
        both = a_cyl & b_cyl
        gap, normal, point = sel(both, g_cc, gap), sel(both, n_cc, normal), sel(both, p_cc, point)
    return gap, normal, point


def _surface_velocity(v, w, x, point):
    return v + jnp.cross(w, point - x)


def _pair_loads(a, b, xb, spring, p: ParticleState, props: ParticleProperties, cp: ContactParams, nu, markers,
                config: ContactConfig):
    """Force on a, contact point and new spring of one pair (a, b); xb is b's minimum image."""
    r, h = 0.5 * props.diameter, 0.5 * props.length
    xa = p.position[a]
    gap, normal, point = _pair_geometry(xa, p.quaternion[a], props.kind[a], r[a], h[a],
                                        xb, p.quaternion[b], props.kind[b], r[b], h[b], markers, config)
    du = _surface_velocity(p.velocity[b], p.omega[b], xb, point) - _surface_velocity(p.velocity[a], p.omega[a], xa,
                                                                                       point)
    force, fn_mag = spring_force(gap, normal, cp, smooth=config.smooth_contact)
    if config.lubrication:
        cylinders = (props.kind[a] == CYLINDER, props.kind[b] == CYLINDER) if config.has_cylinders else None
        k_lub = lubrication_coefficient(lubrication_radius(r[a], r[b], cylinders), nu)
        force = force + lubrication_force(gap, normal, jnp.dot(du, normal), k_lub, cp)
    if config.friction:
        mu = cp.friction[props.group[a], props.group[b]]
        spring, friction = tangential_spring(spring, normal, du, config.closed(gap, cp), fn_mag, mu, cp,
                                             smooth=config.smooth_friction)
        force = force + friction
    return force, point, spring


def _wall_loads(x, q, v, w, kind, r, h, group, spring, wall, cp: ContactParams, nu, config: ContactConfig):
    """Force on one body from one wall (body 1 = particle, body 2 = the resting wall)."""
    axis, side, position = wall
    gap, normal, point = geometry.sphere_plane(x, r, axis, side, position)
    if config.has_cylinders:
        g_c, n_c, p_c = geometry.cylinder_plane(x, q, r, h, axis, side, position, config.support_width)
        cyl = kind == CYLINDER
        gap, normal, point = jnp.where(cyl, g_c, gap), jnp.where(cyl, n_c, normal), jnp.where(cyl, p_c, point)
    du = -_surface_velocity(v, w, x, point)
    force, fn_mag = spring_force(gap, normal, cp, smooth=config.smooth_contact)
    if config.lubrication:
        k_lub = lubrication_coefficient(r, nu)
        force = force + lubrication_force(gap, normal, jnp.dot(du, normal), k_lub, cp)
    if config.friction:
        spring, friction = tangential_spring(spring, normal, du, config.closed(gap, cp), fn_mag,
                                             cp.wall_friction[group], cp, smooth=config.smooth_friction)
        force = force + friction
    return force, point, spring


def contact_loads(p: ParticleState, props: ParticleProperties, cp: ContactParams, state: ContactState,
                  config: ContactConfig, nu=None):
    """(force (N, 3), torque (N, 3), new ContactState) of all contacts at the current pose.

    `nu`: the lubrication viscosity (default `cp.viscosity`). With `config.cylinder_pairs` the
    body-frame surface points of the cylinders come from `cp.cylinder_markers` (one template per shape).
    """
    nu = cp.viscosity if nu is None else nu
    markers = (cp.cylinder_markers, cp.cylinder_marker_weights)
    n = props.n
    pairs = state.pairs
    valid = pairs.valid
    a, b = jnp.where(valid, pairs.i, 0), jnp.where(valid, pairs.j, 0)
    xb = p.position[a] + minimum_image(p.position[b] - p.position[a], config.grid)
    springs = state.spring if config.friction else jnp.zeros((a.shape[0], 3), p.position.dtype)
    force, point, springs = jax.vmap(
        lambda ai, bi, xbi, si: _pair_loads(ai, bi, xbi, si, p, props, cp, nu, markers, config)
    )(a, b, xb, springs)
    force = jnp.where(valid[:, None], force, 0.0)
    springs = jnp.where(valid[:, None], springs, 0.0)
    torque_a = jnp.cross(point - p.position[a], force)
    torque_b = jnp.cross(point - xb, -force)
    total_force = jax.ops.segment_sum(force, a, n) - jax.ops.segment_sum(force, b, n)
    total_torque = jax.ops.segment_sum(torque_a, a, n) + jax.ops.segment_sum(torque_b, b, n)

    wall_springs = state.wall_spring
    if config.walls:
        r, h = 0.5 * props.diameter, 0.5 * props.length
        new_walls = []
        for k, wall in enumerate(config.walls):
            sk = wall_springs[:, k] if wall_springs is not None else jnp.zeros_like(p.position)
            f_w, pt_w, s_w = jax.vmap(
                lambda x, q, v, w, kind, ri, hi, g, s: _wall_loads(x, q, v, w, kind, ri, hi, g, s, wall, cp, nu,
                                                                   config)
            )(p.position, p.quaternion, p.velocity, p.omega, props.kind, r, h, props.group, sk)
            total_force = total_force + f_w
            total_torque = total_torque + jnp.cross(pt_w - p.position, f_w)
            new_walls.append(s_w)
        if wall_springs is not None:
            wall_springs = jnp.stack(new_walls, axis=1)
    new_state = ContactState(pairs, springs if config.friction else None, wall_springs, state.rebuilds)
    return total_force, total_torque, new_state


def update_neighbours(p: ParticleState, props: ParticleProperties, state: ContactState,
                      config: ContactConfig) -> ContactState:
    """Rebuild the pair list when a body moved more than skin/2 (lax.cond), remapping the springs."""

    def rebuild(s: ContactState):
        new = build_pairs(p.position, bounding_radius(props), config.grid, props.fixed)
        new = eqx.tree_at(lambda pl: pl.overflow, new, new.overflow | s.pairs.overflow)
        spring = remap(s.spring, s.pairs, new) if config.friction else None
        return ContactState(new, spring, s.wall_spring, s.rebuilds + 1)

    return jax.lax.cond(needs_rebuild(p.position, state.pairs, config.grid), rebuild, lambda s: s, state)


def damping_loads(p: ParticleState, props: ParticleProperties, cp: ContactParams):
    """Velocity damping −γ m u and −γ L for dry settling (zero when γ = 0)."""
    return -cp.damping * props.mass[:, None] * p.velocity, -cp.damping * angular_momentum(p, props)


