"""Contact loads on all bodies: pair geometry, the laws per pair (vmapped), segment-sum assembly.

One call of `contact_loads` evaluates every listed pair and every body–wall contact once, updates
the tangential springs and returns the force and torque on each body (lattice units). The kernel is
written for one pair and vmapped; the sums over pairs are segment sums with the opposite load added
to the second body at the same contact point, so total force and total torque about any origin
vanish to round-off (Newton's third law). `update_neighbours` rebuilds the pair list after the
bodies moved more than skin/2 and carries the springs over by key.

Two models of a body pair (`ContactConfig.mode`):
    "analytic"     one contact per pair at the exact closest points (`geometry`), the laws of `laws`;
    "marker_pair"  the paper's own formulation, Eqs. 1–3 between the surface markers of the two
                   bodies, each pair weighted by its lateral distance (`marker_pairs`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..particles import quaternion as quat
from ..particles.rigid import CYLINDER, ParticleProperties, ParticleState, angular_momentum
from . import geometry
from . import marker_pairs as mp
from .laws import (SMOOTH_REACH, ContactParams, lubrication_coefficient, lubrication_force, lubrication_radius,
                   normal_damping_force, spring_force, tangential_spring, wall_lubrication_radius)
from .neighbours import NeighbourGrid, PairList, build_pairs, minimum_image, needs_rebuild, remap

MODES = ("analytic", "marker_pair")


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
                    `ContactParams.cylinder_markers` (`geometry.cylinder_templates`); () or one: a single template
    mode            "analytic" | "marker_pair" (module docstring)
    markers         `marker_pairs.MarkerPairConfig` of the marker-pair mode, else None
    damped          compile the normal dashpot of a restitution coefficient e < 1 (`ContactParams.damping_ratio`)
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
    mode: str = "analytic"
    markers: mp.MarkerPairConfig | None = None
    damped: bool = False

    def closed(self, gap, cp: ContactParams):
        """Where a contact is closed (springs and friction act): δ < δ₀, or δ < δ₀ + 8w when smoothed."""
        if self.smooth_contact:
            return gap < cp.contact_range + SMOOTH_REACH * cp.contact_width
        return gap < cp.contact_range

    @staticmethod
    def create(props: ParticleProperties, lengths, periodic, walls=None, skin: float = 1.0, reach: float = 1.0,
               lubrication: bool = True, friction: bool = True, capacity=None, cell_capacity=None,
               smooth_friction: bool = False, smooth_contact: bool = False, support_width: float = 0.0,
               mode: str = "analytic", markers: mp.MarkerPairConfig | None = None, damped: bool = False):
        """Derive the static flags and the grid from the bodies; walls default to the non-periodic axes.
        `markers` (marker-pair mode): its `big` is filled in here from the grid's big bodies."""
        if mode not in MODES:
            raise ValueError(f"contact.mode = {mode!r}; valid: {list(MODES)}")
        if damped and mode != "analytic":
            raise ValueError("contact.restitution < 1 (a normal dashpot) is implemented for contact.mode = 'analytic' "
                             "only; the paper's marker pairs have e = 1")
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
        n_free = int(np.sum(~np.asarray(props.fixed, bool)))
        if capacity is None and len(big):  # a big body lists many small ones: its share of the default
            r_max, r_min = float(radius[small].max()), float(radius.min())
            capacity = max(16, 10 * n_free) + sum(
                min(len(radius) - 1, math.ceil(0.74 * ((radius[b] + 2.0 * r_max + reach + skin) / r_min) ** 3))
                for b in big)
        grid = NeighbourGrid.create(lengths, periodic, float(radius[small].max()), len(kinds), skin, reach,
                                    capacity, cell_capacity, min_radius=float(radius.min()), big=tuple(big.tolist()),
                                    n_free=n_free)
        if mode == "marker_pair":
            if len(big) > 1:
                raise ValueError(f"contact.mode = 'marker_pair': {len(big)} bodies more than twice the smallest "
                                 "bounding radius; at most one is supported (pairs of two such bodies are not)")
            markers = dataclasses.replace(markers or mp.MarkerPairConfig(), big=grid.big)
        else:
            markers = None
        return ContactConfig(grid, tuple(walls), lubrication, friction, smooth_friction, n_cyl > 0, n_cyl > 1,
                             smooth_contact, float(support_width) if n_cyl > 0 else 0.0, (), mode, markers, damped)


class ContactState(eqx.Module):
    """Contact memory carried between steps.

    pairs        current `PairList`
    spring       (P, 3) tangential springs of the listed pairs, or None without friction (or in marker mode)
    wall_spring  (N, W, 3) tangential springs against each wall, or None
    rebuilds     int32 count of pair-list rebuilds so far
    markers      `marker_pairs.MarkerPairState` of the marker-pair mode, else None
    """

    pairs: PairList
    spring: Array | None
    wall_spring: Array | None
    rebuilds: Array
    markers: mp.MarkerPairState | None = None


def bounding_radius(props: ParticleProperties):
    """R (N,): r for spheres, √(r² + (ℓ/2)²) for cylinders."""
    r = 0.5 * props.diameter
    return jnp.where(props.is_cylinder, jnp.sqrt(r * r + 0.25 * props.length**2), r)


def initial_contacts(particles: ParticleState, props: ParticleProperties, config: ContactConfig) -> ContactState:
    """Pair list built at the current positions and zero springs."""
    pairs = build_pairs(particles.position, bounding_radius(props), config.grid, props.fixed)
    dtype = particles.position.dtype
    if config.mode == "marker_pair":
        markers = mp.initial_marker_state(config.grid.capacity, props.n, len(config.walls), config.markers,
                                          config.friction, dtype)
        return ContactState(pairs, None, None, jnp.zeros((), jnp.int32), markers)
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
    if config.damped:
        m_a, m_b = props.mass[a], props.mass[b]
        m_star = jnp.where(props.fixed[a], m_b, jnp.where(props.fixed[b], m_a, m_a * m_b / (m_a + m_b)))
        dashpot = normal_damping_force(normal, jnp.dot(du, normal), m_star, cp)
        force = force + jnp.where(config.closed(gap, cp), 1.0, 0.0) * dashpot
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


def _wall_loads(x, q, v, w, kind, r, h, group, mass, spring, wall, cp: ContactParams, nu, config: ContactConfig):
    """Force on one body (of mass `mass`) from one wall (body 1 = particle, body 2 = the resting wall)."""
    axis, side, position = wall
    gap, normal, point = geometry.sphere_plane(x, r, axis, side, position)
    if config.has_cylinders:
        g_c, n_c, p_c = geometry.cylinder_plane(x, q, r, h, axis, side, position, config.support_width)
        cyl = kind == CYLINDER
        gap, normal, point = jnp.where(cyl, g_c, gap), jnp.where(cyl, n_c, normal), jnp.where(cyl, p_c, point)
    du = -_surface_velocity(v, w, x, point)
    force, fn_mag = spring_force(gap, normal, cp, smooth=config.smooth_contact)
    if config.damped:
        dashpot = normal_damping_force(normal, jnp.dot(du, normal), mass, cp)
        force = force + jnp.where(config.closed(gap, cp), 1.0, 0.0) * dashpot
    if config.lubrication:
        k_lub = lubrication_coefficient(wall_lubrication_radius(r, kind == CYLINDER if config.has_cylinders else None),
                                        nu)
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
    if config.mode == "marker_pair":
        return marker_contact_loads(p, props, cp, state, config, nu)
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
                lambda x, q, v, w, kind, ri, hi, g, m, s: _wall_loads(x, q, v, w, kind, ri, hi, g, m, s, wall, cp, nu,
                                                                      config)
            )(p.position, p.quaternion, p.velocity, p.omega, props.kind, r, h, props.group, props.mass, sk)
            total_force = total_force + f_w
            total_torque = total_torque + jnp.cross(pt_w - p.position, f_w)
            new_walls.append(s_w)
        if wall_springs is not None:
            wall_springs = jnp.stack(new_walls, axis=1)
    new_state = ContactState(pairs, springs if config.friction else None, wall_springs, state.rebuilds)
    return total_force, total_torque, new_state


def nearest_gaps(p: ParticleState, props: ParticleProperties, cp: ContactParams, state: ContactState,
                 config: ContactConfig, bodies: tuple[int, ...], capacity: int):
    """(K,) smallest exact surface gap δ from each of `bodies` to any other body (walls excluded), over the
    listed neighbour pairs, by the analytic pair geometry in either contact mode; +inf if none is listed.

    Only the first `capacity` listed pairs that involve one of `bodies` are evaluated
    (`tracked_pair_capacity` bounds how many there can be). A pair closer than the grid's reach is always
    listed (the rebuild rule keeps every pair within R_i + R_j + reach), so no gap below the contact range
    δ₀ is missed."""
    markers = (cp.cylinder_markers, cp.cylinder_marker_weights)
    r, h = 0.5 * props.diameter, 0.5 * props.length
    pairs = state.pairs
    body = jnp.asarray(bodies, jnp.int32)
    involved = pairs.valid & jnp.any((pairs.i[None, :] == body[:, None]) | (pairs.j[None, :] == body[:, None]), 0)
    (slot,) = jnp.nonzero(involved, size=min(int(capacity), pairs.i.shape[0]), fill_value=0)
    use = involved[slot]
    a, b = jnp.where(use, pairs.i[slot], 0), jnp.where(use, pairs.j[slot], 0)
    xb = p.position[a] + minimum_image(p.position[b] - p.position[a], config.grid)
    gap = jax.vmap(lambda i, j, xj: _pair_geometry(p.position[i], p.quaternion[i], props.kind[i], r[i], h[i], xj,
                                                   p.quaternion[j], props.kind[j], r[j], h[j], markers, config)[0]
                   )(a, b, xb)
    gap = jnp.where(use, gap, jnp.inf)
    mine = use[None, :] & ((a[None, :] == body[:, None]) | (b[None, :] == body[:, None]))
    return jnp.min(jnp.where(mine, gap[None, :], jnp.inf), axis=1)


def tracked_pair_capacity(props: ParticleProperties, bodies: tuple[int, ...], config: ContactConfig) -> int:
    """An upper bound (host side) on the listed pairs that involve one of `bodies`. Body j is listed with k
    when its centre lies within R_k + R_j + reach + skin (R the bounding radius), so the bodies listed with
    k lie inside the ball of radius R_k + 2R_max + reach + skin; barely overlapping, they number at most its
    volume over the smallest body volume V_min (sphere (π/6)d³, cylinder (π/4)d²ℓ), and at most N − 1."""
    radius = np.asarray(bounding_radius(props), np.float64)
    d, ell = np.asarray(props.diameter, np.float64), np.asarray(props.length, np.float64)
    volume = np.where(np.asarray(props.kind) == CYLINDER, 0.25 * np.pi * d * d * ell, np.pi / 6.0 * d**3)
    reach = config.grid.reach + config.grid.skin
    ball = [4.0 / 3.0 * np.pi * (radius[k] + 2.0 * radius.max() + reach) ** 3 for k in bodies]
    return max(1, int(sum(min(len(radius) - 1, math.ceil(v / volume.min())) for v in ball)))


def update_neighbours(p: ParticleState, props: ParticleProperties, state: ContactState,
                      config: ContactConfig) -> ContactState:
    """Rebuild the pair list when a body moved more than skin/2 (lax.cond), remapping the springs."""

    def rebuild(s: ContactState):
        new = build_pairs(p.position, bounding_radius(props), config.grid, props.fixed)
        new = eqx.tree_at(lambda pl: pl.overflow, new, new.overflow | s.pairs.overflow)
        return carry_over(s, new, config)

    return jax.lax.cond(needs_rebuild(p.position, state.pairs, config.grid), rebuild, lambda s: s, state)


def damping_loads(p: ParticleState, props: ParticleProperties, cp: ContactParams):
    """Velocity damping −γ m u and −γ L for dry settling (zero when γ = 0)."""
    return -cp.damping * props.mass[:, None] * p.velocity, -cp.damping * angular_momentum(p, props)




def carry_over(state: ContactState, new: PairList, config: ContactConfig) -> ContactState:
    """The ContactState on a new pair list: per-pair memory (springs, marker selections) moved by key."""
    spring = remap(state.spring, state.pairs, new) if state.spring is not None else None
    markers = state.markers
    if markers is not None:
        markers = dataclasses.replace(markers, index=remap(markers.index, state.pairs, new, fill=-1),
                                      spring=None if markers.spring is None else remap(markers.spring, state.pairs, new))
    return ContactState(new, spring, state.wall_spring, state.rebuilds + 1, markers)


# ------------------------------------------------------------------------------- marker-pair mode
def _body(p: ParticleState, props: ParticleProperties, i, x=None):
    """(x, q, v, ω, kind, r, h) of body i; `x` overrides the position (a minimum image)."""
    return (p.position[i] if x is None else x, p.quaternion[i], p.velocity[i], p.omega[i], props.kind[i],
            0.5 * props.diameter[i], 0.5 * props.length[i])


def _marker_pair(ta, body_a, tb, body_b, old_index, old_spring, use, k_lub, mu, cp, config: ContactConfig,
                 ka: int, kb: int, friction_scale=1.0, inertia=(1.0, 1.0)):
    """One body pair by markers: ((force on a, torque on a, torque on b (about their centres)) of the springs
    and friction, the same of the lubrication, the pair's summed damping coefficient Σ c, new index (a's
    (ka,), b's (kb,)), new spring (ka, kb, 3) or None, overflow, markers of a and of b within r_c of the
    other body (0 where `use` is False), the stiffness rates (Ω_a², Ω_b²) its closed pairs give a and b
    (`marker_pairs.tangential_rate`)). ta, tb = (points, normals, mask) body-frame templates; `old_index`,
    `old_spring` as returned last step; `friction_scale` on the tangential stiffness; `inertia` = ((m_a,
    I_a), (m_b, I_b)) with I the smallest principal moment.

    The ka markers of a nearest to b's surface and the kb of b nearest to a's are kept, and all ka×kb pairs
    among them evaluated.
    """
    mc = config.markers
    xa, qa, va, wa, kinda, ra, ha = body_a
    xb, qb, vb, wb, kindb, rb, hb = body_b
    cyl = config.has_cylinders
    rc = mc.selection_radius
    ia, sa, na_in = mp._select(ta[0], ta[1], ta[2], (xa, qa), (xb, qb, kindb, rb, hb), ka, cyl, rc)
    ib, sb, nb_in = mp._select(tb[0], tb[1], tb[2], (xb, qb), (xa, qa, kinda, ra, ha), kb, cyl, rc)
    used_a, used_b = use & (sa < rc), use & (sb < rc)  # markers that can be in range of the other body
    rot_a, rot_b = quat.to_matrix(qa), quat.to_matrix(qb)
    pa, pb = xa + ta[0][ia] @ rot_a.T, xb + tb[0][ib] @ rot_b.T
    na, nb = ta[1][ia] @ rot_a.T, tb[1][ib] @ rot_b.T
    ua, ub = _surface_velocity(va, wa, xa, pa), _surface_velocity(vb, wb, xb, pb)
    index = (jnp.where(used_a, ia, -1), jnp.where(used_b, ib, -1))
    valid = used_a[:, None] & used_b[None, :]
    if mc.pairing == "nearest":  # a pair acts if one marker is the other's nearest
        dist2 = jax.lax.stop_gradient(jnp.sum((pb[None, :, :] - pa[:, None, :]) ** 2, axis=-1))
        dist2 = jnp.where(valid, dist2, jnp.inf)
        valid = valid & ((jnp.argmin(dist2, axis=1)[:, None] == jnp.arange(kb)[None, :])
                         | (jnp.argmin(dist2, axis=0)[None, :] == jnp.arange(ka)[:, None]))
    spring = mp._carry(old_index, index, old_spring) if config.friction else None
    law = lambda d, e: spring_force(d, e, cp, smooth=config.smooth_contact)  # noqa: E731
    force, f_lub, point, spring, is_closed, c = mp.marker_pair_loads(
        pa[:, None, :], na[:, None, :], ua[:, None, :], pb[None, :, :], nb[None, :, :], ub[None, :, :], valid, spring,
        k_lub, mu, cp, mc, lambda d: config.closed(d, cp), config.smooth_friction, config.lubrication,
        config.friction, law, friction_scale)
    is_closed = is_closed & use
    rates = tuple(mp.tangential_rate(is_closed, point, x, cp.tangential_stiffness, m, i)
                  for x, (m, i) in zip((xa, xb), inertia))

    def moments(f):
        return (jnp.sum(f, axis=(0, 1)), jnp.sum(jnp.cross(point - xa, f), axis=(0, 1)),
                -jnp.sum(jnp.cross(point - xb, f), axis=(0, 1)))

    overflow = use & ((sa[-1] < rc) | (sb[-1] < rc))  # complete when each side's last kept marker lies beyond r_c
    return (moments(force), moments(f_lub), jnp.where(use, c, 0.0), index, spring, overflow,
            jnp.where(use, na_in, 0), jnp.where(use, nb_in, 0), rates)


def _pair_coefficients(props: ParticleProperties, cp: ContactParams, nu, i, j, config: ContactConfig):
    """(kⁿ, μ) of the body pair (i, j)."""
    r = 0.5 * props.diameter
    cylinders = (props.kind[i] == CYLINDER, props.kind[j] == CYLINDER) if config.has_cylinders else None
    return (lubrication_coefficient(lubrication_radius(r[i], r[j], cylinders), nu),
            cp.friction[props.group[i], props.group[j]])


def marker_contact_loads(p: ParticleState, props: ParticleProperties, cp: ContactParams, state: ContactState,
                         config: ContactConfig, nu):
    """`contact_loads` of the marker-pair mode: Eqs. 1–3 between the markers of every listed pair, the walls
    as marker continua (`marker_pairs`)."""
    mc, tm, ms = config.markers, cp.marker_templates, state.markers
    n, dtype = props.n, p.position.dtype
    k = mc.markers_per_pair
    pairs = state.pairs
    a, b = jnp.where(pairs.valid, pairs.i, 0), jnp.where(pairs.valid, pairs.j, 0)
    xb = p.position[a] + minimum_image(p.position[b] - p.position[a], config.grid)
    ordinary = pairs.valid
    for bb in mc.big:
        ordinary = ordinary & (a != bb) & (b != bb)
    old_spring = ms.spring if config.friction else jnp.zeros((a.shape[0], 1, 1, 3), dtype)

    def template(t):
        return tm.points[t], tm.normals[t], tm.mask[t]

    # the tangential stiffness of each body pair limited by the bodies' stiffness rates of the last step
    free_rate = jnp.where(props.fixed, 0.0, ms.tangential_rate)
    inertia = jnp.min(props.inertia_body, axis=-1)

    def scale(i, j):
        return mp.stiffness_cap(free_rate[i], free_rate[j]) if mc.capped_friction else 1.0

    def ordinary_pair(ai, bi, xbi, idx, spr, use):
        k_lub, mu = _pair_coefficients(props, cp, nu, ai, bi, config)
        return _marker_pair(template(tm.shape_of[ai]), _body(p, props, ai), template(tm.shape_of[bi]),
                            _body(p, props, bi, xbi), (idx[0], idx[1]), spr, use, k_lub, mu, cp, config, k, k,
                            scale(ai, bi), ((props.mass[ai], inertia[ai]), (props.mass[bi], inertia[bi])))

    # only the pairs whose bounding spheres come within r_c can have marker pairs in range
    bound = bounding_radius(props)
    reach = jnp.sqrt(jnp.sum((xb - p.position[a]) ** 2, axis=-1)) - bound[a] - bound[b]
    active = ordinary & (jax.lax.stop_gradient(reach) < mc.selection_radius)
    n_pairs = a.shape[0]
    capacity = mc.active_capacity or n_pairs
    (slots,) = jnp.nonzero(active, size=min(capacity, n_pairs), fill_value=n_pairs)
    live = slots < n_pairs
    s_ = jnp.minimum(slots, n_pairs - 1)
    loads, lub, c, (ia, ib), spr, over, need_a, need_b, (ra, rb) = jax.vmap(ordinary_pair)(
        a[s_], b[s_], xb[s_], ms.index[s_], old_spring[s_], live)
    loads, lub = (tuple(jnp.where(live[:, None], v, 0.0) for v in part) for part in (loads, lub))
    index = (-jnp.ones_like(ms.index)).at[slots].set(jnp.stack([ia, ib], axis=1), mode="drop")
    spring = jnp.zeros_like(old_spring).at[slots].set(spr, mode="drop") if config.friction else None
    body_a, body_b = a[s_], b[s_]  # the evaluated pairs' bodies
    damping = jax.ops.segment_sum(c, body_a, n) + jax.ops.segment_sum(c, body_b, n)  # Σ c per body
    stiffness_rate = jax.ops.segment_sum(ra, body_a, n) + jax.ops.segment_sum(rb, body_b, n)  # Ω² per body
    overflow = (ms.overflow | jnp.where(jnp.any(over), mp.SELECTION, 0)
                | jnp.where(jnp.sum(active) > slots.shape[0], mp.ACTIVE, 0))
    needed = (ms.needed.at[mp.NEED_K].max(jnp.max(jnp.maximum(need_a, need_b), initial=0))
              .at[mp.NEED_ACTIVE].max(jnp.sum(active).astype(jnp.int32)))

    partner, big_index, big_spring = ms.big_partner, ms.big_index, ms.big_spring
    if mc.big:  # the big body's pairs, with its own template (A = the big body), memory keyed by partner
        bb = mc.big[0]
        kb, ko = mc.big_markers
        mine = pairs.valid & ((a == bb) | (b == bb))
        # only partners within r_c of the big body's exact surface (their bounding spheres) can be in range
        partner_all = jnp.where(a == bb, b, a)
        x_all = p.position[bb] + minimum_image(p.position[partner_all] - p.position[bb], config.grid)
        surface = mp.body_distance(jax.lax.stop_gradient(x_all), *jax.tree.map(jax.lax.stop_gradient, (
            p.position[bb], p.quaternion[bb], props.kind[bb], 0.5 * props.diameter[bb], 0.5 * props.length[bb])),
            config.has_cylinders)
        mine = mine & (surface - jax.lax.stop_gradient(bound[partner_all]) < mc.selection_radius)
        (slots,) = jnp.nonzero(mine, size=mc.big_capacity, fill_value=a.shape[0])
        s_ = jnp.minimum(slots, a.shape[0] - 1)
        live = slots < a.shape[0]
        new_partner = jnp.where(live, jnp.where(a[s_] == bb, b[s_], a[s_]), n).astype(partner.dtype)  # ascending
        pos = jnp.clip(jnp.searchsorted(partner, new_partner), 0, partner.shape[0] - 1)
        found = (partner[pos] == new_partner) & live
        old_idx = tuple(jnp.where(found[:, None], ix[pos], -1) for ix in big_index)
        old_big = (jnp.where(found[:, None, None, None], big_spring[pos], 0.0) if config.friction
                   else jnp.zeros((slots.shape[0], 1, 1, 3), dtype))
        other = jnp.minimum(new_partner, n - 1)
        x_other = p.position[bb] + minimum_image(p.position[other] - p.position[bb], config.grid)
        big_t = (tm.big_points[0], tm.big_normals[0], jnp.ones(tm.big_points[0].shape[0], dtype))

        def big_pair(oi, xo, idx, spr, use):
            k_lub, mu = _pair_coefficients(props, cp, nu, bb, oi, config)
            return _marker_pair(big_t, _body(p, props, bb), template(tm.shape_of[oi]), _body(p, props, oi, xo),
                                idx, spr, use, k_lub, mu, cp, config, kb, ko, scale(bb, oi),
                                ((props.mass[bb], inertia[bb]), (props.mass[oi], inertia[oi])))

        loads_big, lub_big, c_big, big_index, big_spring, ob, need_big, need_other, (r_big, r_other) = jax.vmap(
            big_pair)(other, x_other, old_idx, old_big, live)
        loads_big, lub_big = (tuple(jnp.where(live[:, None], v, 0.0) for v in part) for part in (loads_big, lub_big))
        damping = damping.at[bb].add(jnp.sum(c_big)).at[other].add(c_big)
        stiffness_rate = stiffness_rate.at[bb].add(jnp.sum(r_big)).at[other].add(r_other)
        partner = new_partner
        overflow = (overflow | jnp.where(jnp.any(ob), mp.BIG_MARKERS, 0)
                    | jnp.where(jnp.sum(mine) > mc.big_capacity, mp.BIG_PARTNERS, 0))
        needed = (needed.at[mp.NEED_BIG_PARTNERS].max(jnp.sum(mine).astype(jnp.int32))
                  .at[mp.NEED_K_BIG].max(jnp.max(need_big, initial=0))
                  .at[mp.NEED_K_OTHER].max(jnp.max(need_other, initial=0)))

    wall_index, wall_spring = ms.wall_index, ms.wall_spring
    if config.walls:
        (f_w, t_w), (lf_w, lt_w), c_w, wall_index, wall_spring, over_w, need_w, r_w = _marker_wall_loads(
            p, props, cp, ms, config, nu, free_rate if mc.capped_friction else None)
        damping = damping + c_w
        stiffness_rate = stiffness_rate + r_w
        overflow = overflow | jnp.where(over_w, mp.WALL, 0)
        needed = needed.at[mp.NEED_WALL].max(need_w)

    # sum the loads per body, the lubrication limited by the bodies' damping rates (`implicit_limit`)
    rate = jnp.where(props.fixed, 0.0, damping / props.mass) if mc.implicit_lubrication else jnp.zeros(n, dtype)
    s_pair = mp.implicit_limit(rate[body_a], rate[body_b])[:, None]
    f, t_a, t_b = (v + s_pair * w for v, w in zip(loads, lub))
    total_force = jax.ops.segment_sum(f, body_a, n) - jax.ops.segment_sum(f, body_b, n)
    total_torque = jax.ops.segment_sum(t_a, body_a, n) + jax.ops.segment_sum(t_b, body_b, n)
    if mc.big:
        s_big = mp.implicit_limit(rate[bb], rate[other])[:, None]
        fb, tab, tob = (v + s_big * w for v, w in zip(loads_big, lub_big))
        total_force = total_force.at[bb].add(jnp.sum(fb, axis=0)).at[other].add(-fb)
        total_torque = total_torque.at[bb].add(jnp.sum(tab, axis=0)).at[other].add(tob)
    if config.walls:
        s_wall = mp.implicit_limit(rate, rate)[:, None]
        total_force, total_torque = total_force + f_w + s_wall * lf_w, total_torque + t_w + s_wall * lt_w
    markers = mp.MarkerPairState(index, spring if config.friction else None, wall_index, wall_spring, partner,
                                 big_index, big_spring if config.friction else None, overflow, needed,
                                 stiffness_rate if config.friction else ms.tangential_rate)
    return total_force, total_torque, ContactState(pairs, None, None, state.rebuilds, markers)


def _marker_wall_loads(p: ParticleState, props: ParticleProperties, cp: ContactParams, ms, config: ContactConfig, nu,
                       free_rate=None):
    """Loads of every body's markers against every wall (walls as marker continua): ((force (N, 3), torque
    (N, 3)) of the springs and friction, the same of the lubrication, Σ c per body (N,), wall_index (N, W,
    K_wall), wall_spring (N, W, K_wall, 3) or None, overflow, the largest number of a body's markers within
    reach of a wall, the stiffness rate Ω² per body (N,) of its closed wall pairs). Fixed bodies are left out
    (their loads are never used). `free_rate` (N,): last step's Ω² that limits the tangential stiffness
    (`marker_pairs.stiffness_cap`), or None."""
    mc, tm = config.markers, cp.marker_templates
    k = mc.wall_markers
    n, dtype = props.n, p.position.dtype
    r = 0.5 * props.diameter
    cyl = (props.kind == CYLINDER) if config.has_cylinders else None
    k_lub = lubrication_coefficient(wall_lubrication_radius(r, cyl), nu)
    reach = cp.contact_range + (SMOOTH_REACH * cp.contact_width if config.smooth_contact else 0.0)
    if config.lubrication:
        reach = jnp.maximum(reach, cp.lubrication_range)
    law = lambda d, e: spring_force(d, e, cp, smooth=config.smooth_contact)  # noqa: E731
    olds = ms.wall_spring if config.friction else jnp.zeros(ms.wall_index.shape + (3,), dtype)
    inertia = jnp.min(props.inertia_body, axis=-1)

    def one(points, normals, mask, density, i, wall, idx_old, spr_old):
        axis, side, position = wall
        sgn = 1.0 if side == 1 else -1.0
        n_wall = jnp.zeros(3, dtype).at[axis].set(sgn)
        x, q, v, w = p.position[i], p.quaternion[i], p.velocity[i], p.omega[i]
        world = x + points @ quat.to_matrix(q).T
        height = sgn * (position - world[:, axis])
        k_eff = min(k, points.shape[0])  # K_wall is shared by the ordinary templates and the big body's
        _, sel = jax.lax.top_k(-jnp.where(mask > 0, jax.lax.stop_gradient(height), jnp.inf), k_eff)
        sel = jnp.concatenate([sel, jnp.zeros(k - k_eff, sel.dtype)])
        used = ((mask[sel] > 0) & (jax.lax.stop_gradient(height[sel]) < reach) & ~props.fixed[i]
                & (jnp.arange(k) < k_eff))
        new_idx = jnp.where(used, sel, -1)
        spring = None
        if config.friction:
            hit = idx_old[None, :] == new_idx[:, None]
            spring = jnp.where((jnp.any(hit, axis=1) & used)[:, None], spr_old[jnp.argmax(hit, axis=1)], 0.0)
        xm = world[sel]
        f_scale = 1.0 if free_rate is None else mp.stiffness_cap(free_rate[i], free_rate[i])
        force, f_lub, point, spring, is_closed, c = mp.wall_marker_loads(
            xm, _surface_velocity(v, w, x, xm), used, height[sel], n_wall, spring, k_lub[i],
            cp.wall_friction[props.group[i]], density, cp, mc, lambda d: config.closed(d, cp),
            config.smooth_friction, config.lubrication, config.friction, law, f_scale)
        rate = mp.tangential_rate(is_closed, point, x, cp.tangential_stiffness * density * math.pi
                                  * mc.lateral_range**2, props.mass[i], inertia[i])
        loads = (jnp.sum(force, axis=0), jnp.sum(jnp.cross(point - x, force), axis=0))
        lub = (jnp.sum(f_lub, axis=0), jnp.sum(jnp.cross(point - x, f_lub), axis=0))
        over = (jax.lax.stop_gradient(jnp.max(jnp.where(mask[sel] > 0, height[sel], -jnp.inf))) < reach) & ~props.fixed[i]
        over = over & (k_eff < points.shape[0])  # every marker selected: nothing can be missed
        need = jnp.where(props.fixed[i], 0, jnp.sum((mask > 0) & (jax.lax.stop_gradient(height) < reach)))
        return loads, lub, c, new_idx, spring, over, need.astype(jnp.int32), rate

    zero = jnp.zeros((n, 3), dtype)
    loads, lub, damping, stiffness_rate = (zero, zero), (zero, zero), jnp.zeros(n, dtype), jnp.zeros(n, dtype)
    idx_out, spr_out, overflow, needed = [], [], jnp.zeros((), bool), jnp.zeros((), jnp.int32)
    big = tuple(config.markers.big)
    for kw, wall in enumerate(config.walls):
        bodies = jnp.arange(n)
        l_k, u_k, c_k, i_k, s_k, o_k, n_k, r_k = jax.vmap(
            lambda i, t, io, so: one(tm.points[t], tm.normals[t], tm.mask[t], tm.density[t], i, wall, io, so)
        )(bodies, tm.shape_of, ms.wall_index[:, kw], olds[:, kw])
        for which, bb in enumerate(big):
            ones = jnp.ones(tm.big_points[which].shape[0], dtype)
            lb, ub, cb, ib, sb, ob, nb, rb = one(tm.big_points[which], tm.big_normals[which], ones,
                                             tm.big_density[which], bb, wall, ms.wall_index[bb, kw], olds[bb, kw])
            l_k = tuple(v.at[bb].set(w) for v, w in zip(l_k, lb))
            u_k = tuple(v.at[bb].set(w) for v, w in zip(u_k, ub))
            c_k, i_k, o_k, n_k = c_k.at[bb].set(cb), i_k.at[bb].set(ib), o_k.at[bb].set(ob), n_k.at[bb].set(nb)
            r_k = r_k.at[bb].set(rb)
            if config.friction:
                s_k = s_k.at[bb].set(sb)
        loads = tuple(v + w for v, w in zip(loads, l_k))
        lub = tuple(v + w for v, w in zip(lub, u_k))
        damping = damping + c_k
        stiffness_rate = stiffness_rate + r_k
        idx_out.append(i_k)
        spr_out.append(s_k)
        overflow = overflow | jnp.any(o_k)
        needed = jnp.maximum(needed, jnp.max(n_k))
    wall_spring = jnp.stack(spr_out, axis=1) if config.friction else None
    return loads, lub, damping, jnp.stack(idx_out, axis=1), wall_spring, overflow, needed, stiffness_rate
