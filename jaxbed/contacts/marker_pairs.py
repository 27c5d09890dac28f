"""The paper's close-range model between surface marker points (Derksen 2015, §3, Eqs. 1–3), lattice units.

Every body carries a contact template: points on its surface (no retraction) about `spacing` apart,
with their outward unit normals. For two markers 1 (on body A, position X₁, normal n₁) and 2 (on body
B, X₂, n₂) the paper's average normal is n = (n₂ − n₁)/|n₂ − n₁|; here e = −n = (n₁ − n₂)/|n₁ − n₂|
points from A to B (the convention of `laws`: normal from body 1 to body 2, force on body 1).

Reading of Fig. 2 (the text defines δ and δ_λ by the figure only):
    δ   = (X₂ − X₁)·e          the radial distance, the marker separation along the average normal
                               (negative once marker 1 has passed marker 2: overlap);
    δ_λ = |(X₂ − X₁) − δ e|    the lateral distance, perpendicular to it.
A marker pair is in range when the distance between its markers is below r_c = √(δ_d² + λ²) ("when the
distance between two marker points on two different particles falls below a threshold"; r_c is the largest
|X₂ − X₁| with δ < δ_d and δ_λ < λ, and it keeps out pairs of markers on opposite sides of two bodies, whose
δ is large and negative). It acts with the lateral weight w = |δ_λ − λ|/λ for δ_λ < λ (w = 1 − δ_λ/λ), and
    lubrication  F₁ = kⁿ (1/max(δ, δ_min) − 1/δ_d) w Δuⁿ e     for δ < δ_d          (Eq. 1)
    spring       F₁ = −k (δ₀ − δ) w e                            for δ < δ₀           (Eq. 2)
    friction     s ← P_t(s) + Δu_t Δt, F₁ = k s, k|s| ≤ μ|F₁ⁿ|   while δ < δ₀         (Eq. 3)
with Δu = u_B(X₂) − u_A(X₁), Δuⁿ = Δu·e, one tangential spring s per marker pair, kept while the pair
stays closed (δ < δ₀) and carried across steps and neighbour rebuilds by the markers' indices. kⁿ is
`laws.lubrication_coefficient(laws.lubrication_radius(...))`: (3/8)πρν d² for equal spheres, the
cylinder's diameter for pairs with a cylinder. Each pair's load acts at the midpoint ½(X₁ + X₂) on A and
the opposite load at the same point on B, so force and angular momentum are conserved to round-off.

Pairing (the text leaves it open; `pairing`):
    "all"      every marker pair within range acts (the default): "When the distance between two marker
               points on two different particles falls below a threshold, … the contact and lubrication
               forces are summed up per particle". The lateral weight then works as a smoothing kernel:
               a marker facing a surface of areal marker density n_s sees Σw ≈ n_s πλ²/3 partners.
    "nearest"  only pairs in which one marker is the other's nearest marker on the other body.

A wall is a plane carrying a continuum of markers with the body's own areal marker density n_s: a body
marker at height δ above the plane (along the wall normal) acts as one pair with δ_λ = 0 weighted by the
integral of the lateral weight over the plane, W = n_s πλ²/3, for Eqs. 1–2; its tangential spring stands for
the n_s πλ² wall markers within λ, each with its own unweighted spring k s (Eq. 3) moving with the wall, so
its stiffness is n_s πλ² k and its Coulomb limit μ|Fⁿ| with Fⁿ the weighted normal force. e is the wall normal
(from the body into the wall) and the load acts at the marker's foot point on the plane's midway level, X₁ + ½δ e.

Stability of Eqs. 1 and 3 summed over marker pairs. A body's lubrication damping rate R = Σ c Δt/m (c the
coefficient of each of its marker pairs, `damping_coefficient`) exceeds 2 in a settled bed at the paper's
kⁿ once every pair in range acts, and the explicit update then amplifies relative velocities by ≈ |1 − R|
per step (the reduced base case blew up within 10 steps). Each body pair's lubrication loads are therefore
scaled by 1/(1 + max(R_i, R_j)) (`implicit_limit`, `MarkerPairConfig.implicit_lubrication`), which keeps
the step stable at any R and changes the loads by ≈ R where R ≪ 1. The tangential springs of Eq. 3 sum
likewise: a bed sphere has 80–170 closed marker pairs, each an unweighted spring k, and its stiffness rate
Ω² = Σ k Δt² (1/m + ℓ²/I) (ℓ the lever arm of each pair's load point, I the smallest principal moment)
reaches 1.3–2.7, beyond the explicit bound 4 of the two-body system; the reduced base case blew up at step
220. Each body pair's tangential stiffness is therefore k/√(1 + Ω⁴), Ω² = max(Ω_i², Ω_j²) of the previous
step (`stiffness_cap`, `tangential_rate`, `MarkerPairConfig.capped_friction`), which keeps every body's
rate below 1. It lowers the stiffness of sticking contacts only (by < 5 % where Ω² < 0.32); the Coulomb
limit μ|Fⁿ| of a sliding one is the paper's.

Selection. For each listed body pair whose bounding spheres come within r_c, the K markers of A nearest to B's exact surface (either side of it)
and the K of B nearest to A's are kept (`lax.top_k`), and the K×K pairs among them evaluated. A marker farther than
r_c = √(δ_d² + λ²) from the other body's surface cannot be in range of any marker of it, so a pair is
complete when its K-th selected marker lies beyond r_c; `MarkerPairState.overflow` records when one
did not (the host then grows K). Bodies far larger than the rest (`big`, the alien cylinder over a bed)
keep their own, larger template and are evaluated in a separate pass over their own pairs.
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

from ..ibm.markers import cylinder_markers, sphere_markers
from ..particles import quaternion as quat
from ..particles.rigid import CYLINDER, ParticleProperties
from ..particles.solid_fraction import _safe_sqrt, signed_distance_body
from .laws import ContactParams, lubrication_force, tangential_spring

PAIRINGS = ("all", "nearest")

# bits of `MarkerPairState.overflow`: which capacity ran short
SELECTION = 1  # markers kept per ordinary pair (K)
ACTIVE = 2  # body pairs evaluated (active_capacity)
BIG_PARTNERS = 4  # partners of the big body (big_capacity)
BIG_MARKERS = 8  # markers kept per pair of the big body (big_markers)
WALL = 16  # markers kept against a wall (wall_markers)

# entries of `MarkerPairState.needed`: the largest count each capacity had to hold since the last host rebuild
NEED_K, NEED_ACTIVE, NEED_BIG_PARTNERS, NEED_K_BIG, NEED_K_OTHER, NEED_WALL = range(6)


# ------------------------------------------------------------------------------------------ templates
def contact_template(kind: int, diameter: float, length: float, spacing: float):
    """(points (M, 3), outward normals (M, 3), markers per unit area n_s) of one body shape, body frame.

    The IBM templates without retraction (`ibm.markers`); a cylinder's rim markers take the bisector of
    the side and cap normals, (ê_ρ ± ê_z)/√2.
    """
    if kind == CYLINDER:
        pts = cylinder_markers(diameter, length, spacing, retraction=0.0).points
        r, h = 0.5 * diameter, 0.5 * length
        rho = np.hypot(pts[:, 0], pts[:, 1])
        radial = np.where(rho[:, None] > 1e-9 * r, np.stack([pts[:, 0], pts[:, 1], 0 * rho], 1) /
                          np.maximum(rho, 1e-30)[:, None], 0.0)
        side = np.abs(rho - r) < 1e-9 * r
        cap = np.abs(np.abs(pts[:, 2]) - h) < 1e-9 * h
        axial = np.stack([0 * rho, 0 * rho, np.sign(pts[:, 2])], 1)
        normals = side[:, None] * radial + cap[:, None] * axial
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        area = math.pi * diameter * length + 0.5 * math.pi * diameter**2
    else:
        pts = sphere_markers(diameter, spacing, retraction=0.0).points
        normals = pts / np.linalg.norm(pts, axis=1, keepdims=True)
        area = math.pi * diameter**2
    return pts, normals, len(pts) / area


class MarkerTemplates(eqx.Module):
    """Contact templates of the bodies (traced arrays; not parameters anyone differentiates).

    points, normals  (T, M, 3) body-frame markers of the T shapes of the ordinary bodies, padded to M
    mask             (T, M) 1 for a marker, 0 for padding
    density          (T,) markers per unit area n_s
    shape_of         (N,) int32 template of each body (a big body points at template 0, never used)
    big_points, big_normals  tuple over the big bodies of (M_b, 3) templates
    big_density      (B,) n_s of the big bodies
    """

    points: Array
    normals: Array
    mask: Array
    density: Array
    shape_of: Array
    big_points: tuple
    big_normals: tuple
    big_density: Array

    @staticmethod
    def create(props: ParticleProperties, big: tuple, spacing: float, dtype):
        kind = np.asarray(props.kind)
        d, ell = np.asarray(props.diameter, np.float64), np.asarray(props.length, np.float64)
        ordinary = np.setdiff1d(np.arange(len(kind)), np.asarray(big, int))
        keys = sorted(set((int(kind[i]), round(float(d[i]), 9), round(float(ell[i]), 9)) for i in ordinary))
        keys = keys or [(int(kind[0]), float(d[0]), float(ell[0]))]
        made = [contact_template(k, di, li, spacing) for k, di, li in keys]
        m = max(len(t[0]) for t in made)
        pad = lambda a: np.concatenate([a, np.repeat(a[:1], m - len(a), axis=0)])  # noqa: E731
        index = {key: t for t, key in enumerate(keys)}
        shape_of = np.array([index.get((int(kind[i]), round(float(d[i]), 9), round(float(ell[i]), 9)), 0)
                             for i in range(len(kind))], np.int32)
        big_made = [contact_template(int(kind[b]), float(d[b]), float(ell[b]), spacing) for b in big]
        f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
        return MarkerTemplates(f(np.stack([pad(t[0]) for t in made])), f(np.stack([pad(t[1]) for t in made])),
                               f(np.stack([np.arange(m) < len(t[0]) for t in made])),
                               f([t[2] for t in made]), jnp.asarray(shape_of),
                               tuple(f(t[0]) for t in big_made), tuple(f(t[1]) for t in big_made),
                               f([t[2] for t in big_made]) if big_made else f(np.zeros(0)))


@dataclass(frozen=True)
class MarkerPairConfig:
    """Static settings of the marker-pair model.

    markers_per_pair  K, markers of each body kept per pair of ordinary bodies
    active_capacity   body pairs evaluated per step: the listed pairs whose bounding spheres come within r_c
                      (0: every listed pair)
    lateral_range     λ of the lateral weight [Δx] (paper: Δx)
    pairing           "all" | "nearest" (module docstring)
    spacing           marker spacing of the contact templates [Δx]
    big               indices of the bodies with their own template (`NeighbourGrid.big`), at most one
    big_markers       (K_big, K_other): markers kept of the big body and of its partner per pair
    big_capacity      partners within r_c of the big body's surface it may have (more raise `overflow`)
    wall_markers      markers of a body kept against each wall
    limits            (markers of the largest ordinary template, of the big body's): K and K_other never
                      grow beyond the first, K_big beyond the second
    selection_radius  r_c [Δx]: √(δ_d² + λ²) with lubrication, √(δ₀'² + λ²) without (δ₀' the spring's reach);
                      no marker farther than r_c from a body's surface can be in range of its markers
    implicit_lubrication  the lubrication loads limited by `implicit_limit` (stable at any damping rate);
                      False: explicit, as Eq. 1 reads (unstable once a body's Σ c Δt/m exceeds ≈ 2)
    capped_friction   the tangential stiffness limited by `stiffness_cap` of the bodies' stiffness rates
                      (`tangential_rate`); False: every marker pair's spring k, as Eq. 3 reads (unstable once
                      the rates of two touching bodies sum past ≈ 4)
    """

    markers_per_pair: int = 48
    active_capacity: int = 0
    lateral_range: float = 1.0
    pairing: str = "all"
    spacing: float = 0.6
    big: tuple = ()
    big_markers: tuple = (96, 64)
    big_capacity: int = 64
    selection_radius: float = math.sqrt(2.0)
    wall_markers: int = 64
    limits: tuple = (1 << 30, 1 << 30)
    implicit_lubrication: bool = True
    capped_friction: bool = True

    def __post_init__(self):
        if self.pairing not in PAIRINGS:
            raise ValueError(f"contact.pairing = {self.pairing!r}; valid: {list(PAIRINGS)}")
        if not self.markers_per_pair >= 1:
            raise ValueError(f"contact.markers_per_pair = {self.markers_per_pair}; must be >= 1")
        if not self.lateral_range > 0:
            raise ValueError(f"contact.lateral_range = {self.lateral_range}; must be > 0 cells")

    def grown(self, overflow: int, needed=None, factor: float = 1.5, margin: float = 1.25) -> MarkerPairConfig:
        """The capacities whose bits are set in `overflow` enlarged to at least `factor` × their size and
        `margin` × the count `needed` records for them (`MarkerPairState.needed`; marker counts at most the
        template's). Growing to what the overflowed run needed makes one re-run of a chunk enough unless the
        contacts keep spreading after it."""
        need = [0] * 6 if needed is None else [int(v) for v in needed]

        def up(v, bit, slot, cap=1 << 30):
            if not overflow & bit:
                return v
            return min(max(int(math.ceil(v * factor)), int(math.ceil(margin * need[slot]))), cap)

        m_ord, m_big = self.limits
        kb, ko = self.big_markers
        return dataclasses.replace(self, markers_per_pair=up(self.markers_per_pair, SELECTION, NEED_K, m_ord),
                                   active_capacity=up(self.active_capacity, ACTIVE, NEED_ACTIVE),
                                   big_markers=(up(kb, BIG_MARKERS, NEED_K_BIG, m_big),
                                                up(ko, BIG_MARKERS, NEED_K_OTHER, m_ord)),
                                   big_capacity=up(self.big_capacity, BIG_PARTNERS, NEED_BIG_PARTNERS),
                                   wall_markers=up(self.wall_markers, WALL, NEED_WALL, max(m_ord, m_big)))


def _count_near(points, centre, radius, reach):
    return int(np.sum(np.linalg.norm(points - centre, axis=1) - radius < reach))


def default_capacities(props: ParticleProperties, big: tuple, spacing: float, reach: float, margin: float = 1.25):
    """(K, (K_big, K_other), K_wall, limits): markers of a template within `reach` of a touching partner, times
    `margin`; K_wall: of the ordinary templates within `reach` of a plane; limits: the templates' marker counts.

    Ordinary spheres: against an equal touching sphere; with cylinders among the ordinary bodies: against a
    plane touching a cap (flat faces meet flat faces). The big body: its markers near the largest ordinary
    body touching its side or its cap; its partner's: against a plane. The host grows them on overflow.
    """
    kind = np.asarray(props.kind)
    d, ell = np.asarray(props.diameter, np.float64), np.asarray(props.length, np.float64)
    ordinary = np.setdiff1d(np.arange(len(kind)), np.asarray(big, int))
    plane, own, m_ord, m_big = 0, 0, 1, 1
    picks = sorted(ordinary.tolist(), key=lambda i: -d[i])[:1] + [i for i in ordinary if kind[i] == CYLINDER][:1]
    for i in picks:
        pts, _, _ = contact_template(int(kind[i]), float(d[i]), float(ell[i]), spacing)
        flat = int(np.sum(pts[:, 2].max() - pts[:, 2] < reach))
        m_ord = max(m_ord, len(pts))
        plane = max(plane, flat)
        own = max(own, flat if kind[i] == CYLINDER else _count_near(pts, np.array([0.0, 0.0, d[i]]), 0.5 * d[i], reach))
    k = int(math.ceil(margin * own))
    k_big = (k, k)
    if big:
        b = big[0]
        pts, _, _ = contact_template(int(kind[b]), float(d[b]), float(ell[b]), spacing)
        m_big = len(pts)
        r_o = 0.5 * float(np.max(np.hypot(d[ordinary], ell[ordinary]))) if len(ordinary) else 0.5 * spacing
        r_b = 0.5 * float(d[b])
        h_b = 0.5 * float(ell[b]) if kind[b] == CYLINDER else r_b
        near = max(_count_near(pts, np.array([r_b + r_o, 0.0, 0.0]), r_o, reach),
                   _count_near(pts, np.array([0.0, 0.0, h_b + r_o]), r_o, reach))
        k_big = (int(math.ceil(margin * near)), int(math.ceil(margin * plane)))
    k_wall = int(math.ceil(margin * plane))
    return min(k, m_ord), (min(k_big[0], m_big if big else m_ord), min(k_big[1], m_ord)), min(k_wall, m_ord), (m_ord, m_big)


class MarkerPairState(eqx.Module):
    """Marker-pair memory carried between steps (P listed body pairs, N bodies, W walls, C pairs of the big body).

    index        (P, 2, K) int32 template indices of the markers of body i and body j kept last step (−1: none)
    spring       (P, K, K, 3) tangential springs of those marker pairs, or None without friction
    wall_index   (N, W, K_wall) int32 markers kept against each wall, or None without walls
    wall_spring  (N, W, K_wall, 3), or None
    big_partner  (C,) int32 partners of the big body last step, ascending, N for an empty slot; or None
    big_index    ((C, K_big), (C, K_other)) int32 markers of the big body and of its partner kept
    big_spring   (C, K_big, K_other, 3), or None
    overflow     int32 bits (SELECTION, ACTIVE, BIG_PARTNERS, BIG_MARKERS, WALL) of the capacities that ran short,
                 so that markers or pairs within range were missed (sticky until the host grows those)
    needed       (6,) int32, the largest count each capacity had to hold since the last host rebuild (entries
                 NEED_K … NEED_WALL: markers of a body within r_c of its partner, active body pairs, partners
                 of the big body, markers of the big body and of its partner within r_c, markers within reach
                 of a wall), whether or not it fitted: what the host grows an overflowed capacity to
    tangential_rate  (N,) each body's stiffness rate Ω² = Σ k Δt² (1/m + ℓ²/I) over its closed marker pairs
                 at the last step (`tangential_rate`), which limits this step's tangential stiffness
    """

    index: Array
    spring: Array | None
    wall_index: Array | None
    wall_spring: Array | None
    big_partner: Array | None
    big_index: tuple | None
    big_spring: Array | None
    overflow: Array
    needed: Array
    tangential_rate: Array


def initial_marker_state(n_pairs: int, n_bodies: int, n_walls: int, mc: MarkerPairConfig, friction: bool,
                         dtype) -> MarkerPairState:
    k = mc.markers_per_pair
    index = -jnp.ones((n_pairs, 2, k), jnp.int32)
    spring = jnp.zeros((n_pairs, k, k, 3), dtype) if friction else None
    kw = mc.wall_markers
    w_index = -jnp.ones((n_bodies, n_walls, kw), jnp.int32) if n_walls else None
    w_spring = jnp.zeros((n_bodies, n_walls, kw, 3), dtype) if (friction and n_walls) else None
    partner = big_index = big_spring = None
    if mc.big:
        c, (kb, ko) = mc.big_capacity, mc.big_markers
        partner = jnp.full((c,), n_bodies, jnp.int32)
        big_index = (-jnp.ones((c, kb), jnp.int32), -jnp.ones((c, ko), jnp.int32))
        big_spring = jnp.zeros((c, kb, ko, 3), dtype) if friction else None
    return MarkerPairState(index, spring, w_index, w_spring, partner, big_index, big_spring, jnp.zeros((), jnp.int32),
                           jnp.zeros((6,), jnp.int32), jnp.zeros((n_bodies,), dtype))


def resized(state: MarkerPairState, n_pairs: int, n_bodies: int, n_walls: int, mc: MarkerPairConfig,
            friction: bool, dtype) -> MarkerPairState:
    """`state` in the (larger) capacities of `mc` and a pair list of `n_pairs` slots whose first slots are the
    old ones: kept selections and springs, −1 / 0 in new slots."""
    new = initial_marker_state(n_pairs, n_bodies, n_walls, mc, friction, dtype)

    def put(big, small):
        if big is None or small is None:
            return big
        return big.at[tuple(slice(0, min(m, M)) for m, M in zip(small.shape, big.shape))].set(
            small[tuple(slice(0, min(m, M)) for m, M in zip(small.shape, big.shape))])

    big_index = None
    if new.big_index is not None:
        big_index = tuple(put(a, b) for a, b in zip(new.big_index, state.big_index))
    return MarkerPairState(put(new.index, state.index), put(new.spring, state.spring),
                           put(new.wall_index, state.wall_index), put(new.wall_spring, state.wall_spring),
                           put(new.big_partner, state.big_partner), big_index, put(new.big_spring, state.big_spring),
                           jnp.zeros((), jnp.int32), jnp.zeros((6,), jnp.int32),
                           put(new.tangential_rate, state.tangential_rate))


# ------------------------------------------------------------------------------------------- geometry
def _unit(v, fallback):
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = n2 > 1e-24
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, n2, 1.0)), fallback), ok[..., 0]


def body_distance(points, x, q, kind, r, h, has_cylinders: bool):
    """Signed distance of world points (M, 3) to a body's exact surface (`solid_fraction.signed_distance_body`);
    without cylinders (static) no rotation is traced."""
    p = points - x
    if has_cylinders:
        p = p @ quat.to_matrix(q)  # rows: Rᵀ(X − x), body frame
    return signed_distance_body(p[..., 0], p[..., 1], p[..., 2], kind, 2.0 * r, 2.0 * h, has_cylinders)


def _select(points, normals, mask, own, other, k: int, has_cylinders: bool, radius):
    """The k markers of a body nearest to the other body's surface, outside or inside it: (indices (k,), their
    distance |s| (k,), ascending, the number of its markers with |s| < `radius`).

    `own` = (x, q) of the body whose markers (body frame) these are; `other` = (x, q, kind, r, h).
    """
    x, q = own
    world = x + points @ quat.to_matrix(q).T
    s = body_distance(jax.lax.stop_gradient(world), *jax.tree.map(jax.lax.stop_gradient, other), has_cylinders)
    s = jnp.where(mask > 0, jnp.abs(s), jnp.inf)
    neg, idx = jax.lax.top_k(-s, k)
    return idx, -neg, jnp.sum(s < radius).astype(jnp.int32)


def _carry(old_index, new_index, old_spring):
    """Springs (Ka, Kb, 3) of the old selection carried to the new one by marker index (0 for new pairs);
    indices are pairs (A's (Ka,), B's (Kb,)), −1 for an unused slot."""
    hit_a = old_index[0][None, :] == new_index[0][:, None]  # (K new, K old)
    hit_b = old_index[1][None, :] == new_index[1][:, None]
    pa, pb = jnp.argmax(hit_a, axis=1), jnp.argmax(hit_b, axis=1)
    found = (jnp.any(hit_a, axis=1) & (new_index[0] >= 0))[:, None] & (jnp.any(hit_b, axis=1) & (new_index[1] >= 0))[None]
    return jnp.where(found[..., None], old_spring[pa[:, None], pb[None, :]], 0.0)


def damping_coefficient(delta, weight, k_lub, cp: ContactParams):
    """c = w kⁿ (1/max(δ, δ_min) − 1/δ_d) below δ_d, else 0: the lubrication force of a marker pair per unit
    normal approach speed (Eq. 1), summed by the caller per body for the implicit limit (`implicit_limit`)."""
    gap_eff = jnp.maximum(delta, cp.lubrication_min_gap)
    return jnp.where(delta < cp.lubrication_range, weight * k_lub * (1.0 / gap_eff - 1.0 / cp.lubrication_range), 0.0)


def implicit_limit(rate_i, rate_j):
    """Factor s_ij = 1/(1 + max(R_i, R_j)) on the lubrication loads of the body pair (i, j), R_i = Σ c Δt/m_i
    the summed damping rate of body i over all its marker pairs and walls (Δt = 1; R = 0 for a fixed body).

    Summed over every marker pair in range, R exceeds 2 in a settled bed at the paper's kⁿ, and the explicit
    update of Eq. 1 then amplifies relative velocities by ≈ |1 − R| per step (measured: ×5 per step, the
    reduced base case blown up within 10 steps). With the factor, Σ_j s_ij c_ij Δt/m_i ≤ R_i/(1 + R_i) < 1 for
    every body, so the damping's eigenvalues stay below 2 (Gershgorin) and the explicit step is stable; it is
    the backward-Euler value −c Δuⁿ/(1 + c Δt/m) of one damper on one body, and leaves the loads unchanged
    where R ≪ 1."""
    return 1.0 / (1.0 + jnp.maximum(rate_i, rate_j))


def stiffness_cap(rate_i, rate_j):
    """Factor 1/√(1 + Ω⁴) on the tangential stiffness of the body pair (i, j), Ω² = max(Ω_i², Ω_j²) the
    bodies' stiffness rates (`tangential_rate`; 0 for a fixed body).

    The leapfrog is stable while Δt² times the largest eigenvalue of M⁻¹K stays below 4. With the factor a
    body's limited rate Ω²/√(1 + Ω⁴) stays below 1, and the eigenvalue below 2 (Gershgorin: the body's own
    rate and its partners' couplings); the stiffness is changed by less than 5 % where Ω² < 0.32. Applied
    to the spring constant, not to the force, so that a sliding contact keeps the Coulomb limit μ|Fⁿ|."""
    rate = jnp.maximum(rate_i, rate_j)
    return 1.0 / jnp.sqrt(1.0 + rate * rate)


def tangential_rate(closed, point, centre, stiffness, mass, inertia):
    """Ω² = Σ_closed k_t Δt² (1/m + |ℓ|²/I) (Δt = 1) of one body over marker pairs `closed` (S) with load
    points `point` (S + (3,)), ℓ = point − centre, k_t each pair's unlimited tangential stiffness, m the mass
    and I the smallest principal moment of the body: the Gershgorin bound of the leapfrog's stiffness
    eigenvalue of a body held by those springs (translation plus rotation about the worst axis)."""
    arm2 = jnp.sum((point - centre) ** 2, axis=-1)
    return stiffness * jnp.sum(jnp.where(closed, 1.0 / mass + arm2 / inertia, 0.0))


def marker_pair_loads(xa, na, ua, xb, nb, ub, valid, spring, k_lub, mu, cp: ContactParams, mc: MarkerPairConfig,
                      closed, smooth_friction: bool, lubrication: bool, friction: bool, spring_law,
                      friction_scale=1.0):
    """Loads of marker pairs (Eqs. 1–3): (force on A, load point, new spring, lateral weight w), each of the
    pairs' shape S.

    xa, na, ua: world positions, outward normals and surface velocities (..., 3) of A's markers, and likewise
    xb, nb, ub of their partners on B, broadcast to S + (3,); `valid` (S) which pairs may act; `spring` (S + (3,))
    or None. `closed(δ)` says where the spring acts, `spring_law(δ, e)` returns (spring force on A, |Fⁿ|) per unit
    weight (`laws.spring_force`). The lubrication loads are returned apart: (spring and friction force on A,
    lubrication force on A, load point, new spring, lateral weight w, Σ c over S (`damping_coefficient`)).
    """
    dx = xb - xa
    e, ok = _unit(na - nb, _unit(dx, jnp.asarray([0.0, 0.0, 1.0], dx.dtype))[0])
    delta = jnp.sum(dx * e, axis=-1)
    lateral = dx - delta[..., None] * e
    delta_lat = _safe_sqrt(jnp.sum(lateral * lateral, axis=-1))
    weight = jnp.maximum(0.0, 1.0 - delta_lat / mc.lateral_range)
    near = jnp.sum(dx * dx, axis=-1) < mc.selection_radius**2  # the markers' distance below the threshold r_c
    weight = jnp.where(valid & ok & near & (delta_lat < mc.lateral_range), weight, 0.0)
    du = ub - ua
    f_spring, fn = spring_law(delta, e)
    is_closed = closed(delta) & (weight > 0)
    fn = jnp.where(is_closed, fn * weight, 0.0)
    force = jnp.where(is_closed[..., None], f_spring * weight[..., None], 0.0)
    f_lub, c = jnp.zeros_like(force), jnp.zeros((), force.dtype)
    if lubrication:
        f_lub = weight[..., None] * lubrication_force(delta, e, jnp.sum(du * e, axis=-1), k_lub, cp)
        c = jnp.sum(damping_coefficient(delta, weight, k_lub, cp))
    if friction:
        cp_t = dataclasses.replace(cp, tangential_stiffness=cp.tangential_stiffness * friction_scale)
        spring, f_t = tangential_spring(spring, e, du, is_closed, fn, mu, cp_t, smooth=smooth_friction)
        force = force + f_t
    return force, f_lub, 0.5 * (xa + xb), spring, is_closed, c


def wall_marker_loads(xm, um, valid, height, n_wall, spring, k_lub, mu, density, cp: ContactParams,
                      mc: MarkerPairConfig, closed, smooth_friction: bool, lubrication: bool, friction: bool,
                      spring_law, friction_scale=1.0):
    """Loads of K body markers (positions xm (K, 3), velocities um) against a wall as a marker continuum.

    `height` (K,) distance of each marker from the plane (positive in the fluid), `n_wall` (3,) from the
    body into the wall, `density` the body's n_s: each marker acts as one pair with δ = height, δ_λ = 0 and
    weight W = n_s πλ²/3, its tangential spring n_s πλ² k stiff (module docstring), times `friction_scale`.
    Returns (spring and friction force on the body (K, 3), lubrication force (K, 3), load point (K, 3), new
    spring (K, 3), closed (K,), Σ c).
    """
    e = jnp.broadcast_to(n_wall, xm.shape)
    weight = jnp.where(valid, density * math.pi * mc.lateral_range**2 / 3.0, 0.0)
    partners = density * math.pi * mc.lateral_range**2  # wall markers within λ, one unweighted spring each
    cp_t = dataclasses.replace(cp, tangential_stiffness=cp.tangential_stiffness * partners * friction_scale)
    du = -um
    f_spring, fn = spring_law(height, e)
    is_closed = closed(height) & valid
    fn = jnp.where(is_closed, fn * weight, 0.0)
    force = jnp.where(is_closed[:, None], f_spring * weight[:, None], 0.0)
    f_lub, c = jnp.zeros_like(force), jnp.zeros((), force.dtype)
    if lubrication:
        f_lub = weight[:, None] * lubrication_force(height, e, jnp.sum(du * e, axis=-1), k_lub, cp)
        c = jnp.sum(damping_coefficient(height, weight, k_lub, cp))
    if friction:
        spring, f_t = tangential_spring(spring, e, du, is_closed, fn, mu, cp_t, smooth=smooth_friction)
        force = force + f_t
    return force, f_lub, xm + 0.5 * height[:, None] * e, spring, is_closed, c
