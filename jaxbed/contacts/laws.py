"""Close-range force laws of one contact (Derksen 2015, Eqs. 1–3), lattice units (Δx = Δt = ρ₀ = 1).

Conventions for a pair (1, 2): the gap δ is the signed surface distance (negative when the bodies
overlap), n the unit normal from 1 to 2, Δu = u₂ − u₁ the relative velocity of the surfaces at the
contact point and Δuⁿ = Δu·n (negative when approaching). Every law returns the force ON BODY 1;
body 2 receives the opposite force at the same point (Newton's third law is built into the assembly).

  lubrication  F₁ = kⁿ (1/δ_e − 1/δ_d) Δuⁿ n        for δ < δ_d, δ_e = max(δ, δ_min)
               kⁿ = 6πρν a*², a* = a₁a₂/(a₁ + a₂) for two spheres (a wall: a* = a₁); equal spheres of
               diameter d give the paper's (3/8)πρν d²; a pair with a cylinder takes the paper's
               (3/8)πρν d_c² with the cylinder's diameter (`lubrication_radius`).
  spring       F₁ = −k (δ₀ − δ) n                    for δ < δ₀
               (`contact_width` w > 0: −k w softplus((δ₀ − δ)/w) n, smooth at the onset of contact,
               the hard law as w → 0)
  restitution  F₁ = c Δuⁿ n, c = 2ζ√(m* k)            for δ < δ₀, optional (the paper's e = 1: off)
               ζ = −ln e/√(π² + ln² e) makes a linear spring–dashpot collision rebound at exactly e times
               its approach speed (m* = m₁m₂/(m₁ + m₂), the free body's mass against a fixed one or a wall);
               the dashpot may pull at the very end of a contact, as the linear model does
  friction     s ← P_t(s) + Δu_t Δt,  F₁ = k_t s,  |k_t s| ≤ μ|Fⁿ| (s truncated to the Coulomb limit);
               P_t turns s into the current tangent plane keeping |s|; s = 0 once the contact opens.

The Coulomb switch has a kink at k_t|s| = μ|Fⁿ|; `friction_width` w > 0 replaces the hard truncation by
a smooth saturation of |s| between (1 − w) and 1 times the limit (see `coulomb_limit`; the identity below,
so stuck contacts do not creep), recovering the hard law as w → 0, for gradient-based calibration.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array


class ContactParams(eqx.Module):
    """Traced contact coefficients (lattice units); `jax.grad`/`jax.jvp` reach each of them.

    stiffness             k, normal spring [ρ₀Δx³/Δt²]
    tangential_stiffness  k_t of the tangential spring (the paper uses k_t = k)
    friction              μ per group pair, (G, G), symmetric
    wall_friction         μ between each group and the walls, (G,)
    contact_range         δ₀, gap below which the spring and friction act (paper: 0.1 Δx)
    lubrication_range     δ_d, gap below which lubrication acts (paper: Δx)
    lubrication_min_gap   δ_min, the lubrication force uses max(δ, δ_min) (finite at contact)
    viscosity             ν used by lubrication in runs without fluid (wet runs use the fluid's ν)
    damping               γ, velocity damping force −γ m u (and torque −γ L) for dry settling [1/Δt]
    friction_width        0: hard Coulomb switch; > 0: smoothed saturation of that relative width
    contact_width         0: the spring starts with a kink at δ = δ₀; > 0: smoothed onset over that gap
                          width [Δx] (see `spring_force`)
    damping_ratio         ζ of the normal dashpot from the coefficient of restitution e (`damping_ratio`;
                          0 for the paper's e = 1)
    cylinder_markers      (K, M, 3) body-frame surface points of the K cylinder shapes (cylinder–cylinder
                          pairs only; `ContactConfig.cylinder_shapes` names them), or None
    cylinder_marker_weights (K, M) 1 for a marker, 0 for the padding of a shorter template, or None
    marker_templates      `marker_pairs.MarkerTemplates` of the marker-pair mode (added by `add_contacts`), or None:
                          geometry, not a coefficient (it holds an int32 leaf; differentiate the fields above)
    """

    stiffness: Array
    tangential_stiffness: Array
    friction: Array
    wall_friction: Array
    contact_range: Array
    lubrication_range: Array
    lubrication_min_gap: Array
    viscosity: Array
    damping: Array
    friction_width: Array
    contact_width: Array
    damping_ratio: Array | None = None
    cylinder_markers: Array | None = None
    cylinder_marker_weights: Array | None = None
    marker_templates: eqx.Module | None = None

    @staticmethod
    def create(stiffness, friction=0.25, wall_friction=None, tangential_stiffness=None, n_groups: int = 1,
               contact_range=0.1, lubrication_range=1.0, lubrication_min_gap=None, viscosity=0.0, damping=0.0,
               friction_width=0.0, contact_width=0.0, restitution=1.0, dtype=jnp.float32):
        """Scalars broadcast: `friction` to (G, G), `wall_friction` (default: friction of group 0) to (G,).
        The cylinder marker templates are added by `add_contacts`, with the shapes they belong to."""
        mu = jnp.broadcast_to(jnp.asarray(friction, dtype), (n_groups, n_groups))
        if float(jnp.max(jnp.abs(mu - mu.T))) > 0:
            raise ValueError(f"ContactParams.friction = {mu.tolist()} must be symmetric")
        if float(jnp.min(mu)) < 0:
            raise ValueError(f"ContactParams.friction = {mu.tolist()}; must be >= 0")
        mu_w = mu[0, 0] if wall_friction is None else wall_friction
        if float(stiffness) <= 0:
            raise ValueError(f"ContactParams.stiffness = {stiffness}; must be > 0")
        if not 0 <= float(contact_width) <= 0.5 * float(contact_range):
            raise ValueError(f"ContactParams.contact_width = {contact_width}; must lie in [0, contact_range/2 = "
                             f"{0.5 * float(contact_range)}]")
        if not 0 < float(contact_range) <= float(lubrication_range):
            raise ValueError(f"contact_range = {contact_range} must lie in (0, lubrication_range = {lubrication_range}]")
        min_gap = contact_range if lubrication_min_gap is None else lubrication_min_gap
        if not 0 < float(min_gap) <= float(lubrication_range):
            raise ValueError(f"ContactParams.lubrication_min_gap = {min_gap}; must lie in (0, lubrication_range = "
                             f"{lubrication_range}] (above it the lubrication force would attract approaching bodies)")
        if not 0 <= float(friction_width) <= 1:
            raise ValueError(f"ContactParams.friction_width = {friction_width}; must lie in [0, 1]")
        if not 0 < float(restitution) <= 1:
            raise ValueError(f"ContactParams restitution = {restitution}; must lie in (0, 1]")
        kt = stiffness if tangential_stiffness is None else tangential_stiffness
        f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
        return ContactParams(f(stiffness), f(kt), mu, jnp.broadcast_to(f(mu_w), (n_groups,)), f(contact_range),
                             f(lubrication_range), f(min_gap), f(viscosity), f(damping), f(friction_width), f(contact_width),
                             f(damping_ratio(restitution)))


def damping_ratio(restitution):
    """ζ = −ln e/√(π² + ln² e): the damping ratio of a linear spring–dashpot contact whose rebound speed is
    e times its approach speed (0 at e = 1)."""
    log_e = math.log(float(restitution))
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def normal_damping_force(normal, du_n, reduced_mass, params: ContactParams):
    """The dashpot on body 1, c Δuⁿ n with c = 2ζ√(m* k): it opposes the relative normal motion."""
    c = 2.0 * params.damping_ratio * jnp.sqrt(reduced_mass * params.stiffness)
    return (c * du_n)[..., None] * normal


def paper_stiffness(d_b, density_ratio, gravity, contact_range=0.1, rule: str = "text", length=None):
    """Spring stiffness k that compresses a contact by 0.6 δ₀ under one bed particle's net weight W,
    k = W/(0.6 δ₀) [ρ₀Δx³/Δt²], for a sphere of diameter d_b or (`length` ℓ given) a cylinder of diameter
    d_b and length ℓ (lattice units).

    rule "text":    W = V (ρ_b/ρ − 1) g, the net weight of the particle's volume V (the paper's wording):
                    V = (π/6) d_b³ for a sphere (k ≈ 1.20 at the paper's base case), (π/4) d_b² ℓ for a
                    cylinder
    rule "formula": W = (2/3) d_e³ (ρ_b/ρ − 1) g, the paper's printed formula with d_e the volume-equivalent
                    diameter, d_e³ = 6V/π (d_e = d_b for a sphere: k ≈ 1.53; (3/2) d_b² ℓ for a cylinder)
    A short cylinder d_c = ℓ_c = (2/3)^⅓ d_b has the volume of a d_b sphere and so the same k under
    either rule. docs/design.md §1 keeps both rules as a documented choice.
    """
    if rule not in WEIGHT_RULES:
        raise ValueError(f"stiffness rule = {rule!r}; valid: {sorted(WEIGHT_RULES)}")
    if length is None:  # sphere: V = (π/6) d³, d_e = d
        size = (math.pi / 6.0 if rule == "text" else 2.0 / 3.0) * d_b**3
    else:  # cylinder: V = (π/4) d² ℓ, (2/3) d_e³ = (4/π) V = d² ℓ
        size = (math.pi / 4.0 if rule == "text" else 1.0) * d_b**2 * length
    weight = size * (density_ratio - 1.0) * abs(gravity)
    return weight / (0.6 * contact_range)


WEIGHT_RULES = ("text", "formula")


def _norm(v):
    n2 = jnp.sum(v * v, axis=-1)
    ok = n2 > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def lubrication_radius(a1, a2, cylinders=None):
    """a* of kⁿ = 6πρν a*² for a pair of bodies of radii a₁, a₂; `cylinders` = (is 1 a cylinder, is 2 a
    cylinder), or None when both are spheres (no cylinder code is traced).

    Two spheres: a* = a₁a₂/(a₁ + a₂), Reynolds' sphere–sphere value (equal spheres of diameter d:
    a* = d/4, the paper's kⁿ = (3/8)πρν d²). A pair with a cylinder: the paper's rule (Derksen 2015, Eq. 1),
    kⁿ = (3/8)πρν d_c² with d_c the cylinder's diameter (the larger one of two cylinders), a* = d_c/4. For
    the paper's d_c = 2d_s this equals the Reynolds coefficient of the sphere against a flat end face,
    6πρν a_s², and is ≈ 1.5× the estimate against the curved side, 6πρν a_s·a_s a_c/(a_s + a_c).
    """
    harmonic = a1 * a2 / (a1 + a2)
    if cylinders is None:
        return harmonic
    cylinder = jnp.maximum(jnp.where(cylinders[0], a1, 0.0), jnp.where(cylinders[1], a2, 0.0))
    return jnp.where(cylinder > 0.0, 0.5 * cylinder, harmonic)


def wall_lubrication_radius(r, cylinder=None):
    """a* of kⁿ = 6πρν a*² for a body of radius r against a flat wall; `cylinder` (bool array) or None
    when no body is a cylinder.

    A sphere: a* = r, Reynolds' sphere–plane value 6πρν r². A cylinder: the paper's rule for any
    interaction with a cylinder (Derksen 2015, Eq. 1), kⁿ = (3/8)πρν d_c², a* = d_c/4 = r/2.
    """
    if cylinder is None:
        return r
    return jnp.where(cylinder, 0.5 * r, r)


def lubrication_coefficient(a_star, viscosity):
    """kⁿ = 6πρν a*² [ρ₀Δx³/Δt] (ρ = 1): a* from `lubrication_radius`, or `wall_lubrication_radius`."""
    return 6.0 * math.pi * viscosity * a_star * a_star


def lubrication_force(gap, normal, du_n, k_lub, params: ContactParams):
    """Radial lubrication correction on body 1 (Eq. 1), zero for δ ≥ δ_d, bounded at δ_min."""
    gap_eff = jnp.maximum(gap, params.lubrication_min_gap)
    mag = k_lub * (1.0 / gap_eff - 1.0 / params.lubrication_range) * du_n
    return jnp.where(gap < params.lubrication_range, mag, 0.0)[..., None] * normal


SMOOTH_REACH = 8.0
"""With a smoothed onset, a contact counts as closed (friction acts) below δ₀ + 8w, where the spring
force has fallen to k w e⁻⁸ ≈ 3·10⁻⁴ k w."""


def spring_force(gap, normal, params: ContactParams, smooth: bool = False):
    """Radial linear spring on body 1 (Eq. 2): −k(δ₀ − δ) n below δ₀; returns (force, |Fⁿ|).

    `smooth` (static) with `contact_width` w > 0: the compression is w·softplus((δ₀ − δ)/w), which
    differs from max(δ₀ − δ, 0) by at most w ln 2 (at δ = δ₀) and is smooth in δ, for gradients through
    the onset of contact.
    """
    if smooth:
        w = jnp.maximum(params.contact_width, 1e-12)
        overlap = w * jax.nn.softplus((params.contact_range - gap) / w)
        mag = params.stiffness * overlap
        return -mag[..., None] * normal, mag
    overlap = jnp.maximum(params.contact_range - gap, 0.0)
    mag = params.stiffness * overlap
    return -mag[..., None] * normal, mag


def coulomb_limit(s, limit, width, smooth: bool = True):
    """Spring elongation s (…, 3) truncated to |s| ≤ limit L; smoothed when `width` w > 0.

    Hard: s·min(1, L/|s|). Smooth: |s| → L g(|s|/L) with
        g(x) = x                                   for x ≤ 1 − w,
        g(x) = 1 − w + w tanh((x − 1 + w)/w)        above,
    w in (0, 1]: the identity below (1 − w)L — a stuck contact keeps its spring there, so the law applied
    every step does not make it creep — C² at the junction, saturating at L, and min(x, 1) as w → 0.
    A stuck contact loaded between (1 − w)L and L relaxes towards (1 − w)L (static friction at least
    (1 − w)μ|Fⁿ|); a sliding one carries k_t|s| between (1 − w) and 1 times μ|Fⁿ|.
    With `smooth` False (static) only the hard switch is traced, whatever `width` is.
    """
    mag = _norm(s)
    safe = jnp.where(mag > 0, mag, 1.0)
    hard = jnp.where(mag > limit, limit / safe, 1.0)
    if not smooth:  # static: the hard switch only (no smooth branch traced)
        return s * hard[..., None]
    w = jnp.clip(width, 1e-3, 1.0)
    x = mag / jnp.maximum(limit, 1e-30)
    knee = 1.0 - w
    saturated = knee + w * jnp.tanh(jnp.maximum(x - knee, 0.0) / w)  # g(x) above the knee
    above = x > knee
    scale_above = saturated / jnp.where(above, x, 1.0)  # g(x)/x, x > knee ≥ 0
    smooth_scale = jnp.where(above, scale_above, 1.0)
    scale = jnp.where(width > 0, smooth_scale, hard)
    return s * scale[..., None]


def tangential_spring(spring, normal, du, in_contact, fn_mag, mu, params: ContactParams, dt=1.0,
                      smooth: bool = True):
    """Updated tangential spring s and the friction force on body 1 (Eq. 3).

    The old spring is turned into the new tangent plane (|s| kept), extended by the tangential relative
    velocity Δu_t Δt, truncated to the Coulomb limit μ|Fⁿ|/k_t, and reset where the contact is open.
    `smooth` (static) compiles the smoothed Coulomb saturation (see `coulomb_limit`).
    """
    s_n = jnp.sum(spring * normal, axis=-1, keepdims=True)
    s_t = spring - s_n * normal
    old, new = _norm(spring), _norm(s_t)
    s_t = s_t * jnp.where(new > 0, old / jnp.where(new > 0, new, 1.0), 0.0)[..., None]
    du_t = du - jnp.sum(du * normal, axis=-1, keepdims=True) * normal
    s = s_t + du_t * dt
    limit = mu * fn_mag / params.tangential_stiffness
    s = coulomb_limit(s, limit, params.friction_width, smooth)
    s = jnp.where(in_contact[..., None], s, 0.0)
    return s, params.tangential_stiffness * s
