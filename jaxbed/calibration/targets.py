"""Calibration targets: one simulated realization with its measured outcomes, and the differentiable
observables compared with them (Derksen 2015: depth s, final angle Ψ∞, the curve z_a(t)).

Observables of the alien cylinder (lattice units inside, outcomes in the paper's units):

    s   = (z_bs − z_a(T))/d_b              depth of its centre below the bed surface at the horizon T
    Ψ   = atan2(|P_xy R e_z|, |R e_z · e_z|)  tilt of its axis from the vertical, degrees (0 = vertical)
    z_a(t_k)/d_b relative to z_bs          at the record times t_k of a measured curve

z_bs (the mean centre height of the 10 highest free bed particles) and d_b are taken from the initial
bed and held fixed, so s depends on the parameters only through z_a(T). The neighbour lists are
integer data rebuilt inside the step: derivatives pass through the contact geometry, never through
the pair list (integer data kept outside differentiation).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..bed.metrics import surface_height
from ..build import Simulation, build, particle_groups
from ..config import Config
from ..params import Params
from ..rollout import GradientPolicy, PlainScan, advance, rollout
from ..state import State


def tilt_degrees(quaternion):
    """Ψ of one unit quaternion (w, x, y, z), degrees; smooth (finite gradient) also at Ψ = 0."""
    w, x, y, z = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    axis = jnp.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])  # R e_z
    h2 = axis[0] ** 2 + axis[1] ** 2
    ok = h2 > 0
    horizontal = jnp.where(ok, jnp.sqrt(jnp.where(ok, h2, 1.0)), 0.0)
    return jnp.degrees(jnp.arctan2(horizontal, jnp.abs(axis[2])))


class Target(eqx.Module):
    """One realization to fit: its simulation, horizon and measured outcomes (NaN: not measured).

    depth, depth_sigma      measured s and its uncertainty (d_b)
    angle, angle_sigma      measured Ψ∞ and its uncertainty (degrees)
    curve, curve_sigma      measured (z_a − z_bs)/d_b at every `record_every` steps (R,), uncertainty (d_b)
    z_bs, d_b               bed surface and bed-particle diameter (lattice units), from the initial state
    """

    config: Config = eqx.field(static=True)
    params: Params
    state: State
    n_steps: int = eqx.field(static=True)
    alien: int = eqx.field(static=True)
    groups: tuple = eqx.field(static=True)
    observed: tuple = eqx.field(static=True)  # which of "depth", "angle", "curve" are measured
    record_every: int = eqx.field(static=True)
    name: str = eqx.field(static=True)
    z_bs: object
    d_b: object
    depth: object
    depth_sigma: object
    angle: object
    angle_sigma: object
    curve: object
    curve_sigma: object

    @property
    def n_residuals(self) -> int:
        return sum(len(self.curve) if o == "curve" else 1 for o in self.observed)


def make_target(sim: Simulation | tuple, groups, n_steps: int, *, depth=None, depth_sigma=0.05, angle=None,
                angle_sigma=2.0, curve=None, curve_sigma=0.05, record_every: int = 0, name: str = "target") -> Target:
    """A Target from (Config, Params, State) of a scene with groups "alien" and "bed".

    `n_steps`: the horizon; `curve`: measured (z_a − z_bs)/d_b every `record_every` steps, length
    n_steps // record_every. At least one of depth, angle, curve must be given.
    """
    config, params, state = sim[0], sim[1], sim[2]
    groups = tuple(groups)
    for g in ("alien", "bed"):
        if g not in groups:
            raise ValueError(f"target {name!r}: a calibration target needs particle groups 'alien' and 'bed'; "
                             f"this one has {list(groups)}")
    if not int(n_steps) > 0:
        raise ValueError(f"target {name!r}: n_steps = {n_steps}; must be > 0")
    group = np.asarray(params.particles.group)
    alien = int(np.nonzero(group == groups.index("alien"))[0][0])
    bed = group == groups.index("bed")
    free = bed & ~np.asarray(params.particles.fixed, bool)
    pos = np.asarray(state.particles.position)
    z_bs = surface_height(pos[bed], free[bed])
    d_b = float(np.mean(np.asarray(params.particles.diameter)[bed]))
    observed = tuple(k for k, v in (("depth", depth), ("angle", angle), ("curve", curve)) if v is not None)
    if not observed:
        raise ValueError(f"target {name!r}: give a measured depth, angle or curve")
    if curve is not None:
        curve = np.asarray(curve, float)
        if record_every <= 0 or len(curve) != n_steps // record_every:
            raise ValueError(f"target {name!r}: curve has {len(curve)} values; with record_every = {record_every} "
                             f"and n_steps = {n_steps} it needs n_steps // record_every values")
    for field, sigma in (("depth_sigma", depth_sigma), ("angle_sigma", angle_sigma), ("curve_sigma", curve_sigma)):
        if not sigma > 0:
            raise ValueError(f"target {name!r}: {field} = {sigma}; must be > 0")
    dtype = config.dtype
    f = lambda v: jnp.asarray(math.nan if v is None else v, dtype)  # noqa: E731
    return Target(config, params, state, int(n_steps), alien, groups, observed, int(record_every), name,
                  f(z_bs), f(d_b), f(depth), f(depth_sigma), f(angle), f(angle_sigma),
                  jnp.zeros(0, dtype) if curve is None else jnp.asarray(curve, dtype), f(curve_sigma))


def target_from_scene(scene, **measured) -> Target:
    """A Target from a resolved `Scene` (built here), horizon = the scene's run duration."""
    sim = build(scene)
    return make_target(sim, particle_groups(scene), scene.n_steps, name=scene.name, **measured)


def simulated(target: Target, params: Params, policy: GradientPolicy = PlainScan()) -> dict:
    """The observables of `target` after its horizon, with `params` (traced): depth, angle, curve, and
    `overflow` (bool: the neighbour list ran out of capacity during the rollout, so pairs were missed)."""
    a, out = target.alien, {}
    if "curve" in target.observed:
        every = target.record_every
        n_rec = target.n_steps // every

        def save(s, p, c):
            return (s.particles.position[a, 2] - target.z_bs) / target.d_b

        final, out["curve"] = rollout(target.state, params, target.config, n_rec, every, save, policy)
        final = advance(final, params, target.config, target.n_steps - n_rec * every, policy)
    else:
        final = advance(target.state, params, target.config, target.n_steps, policy)
    out["depth"] = (target.z_bs - final.particles.position[a, 2]) / target.d_b
    out["angle"] = tilt_degrees(final.particles.quaternion[a])
    # the pair list has a static capacity and nothing reallocates inside a differentiated rollout:
    # an overflow (pairs missed) is reported, and `fit` refuses to go on with it
    out["overflow"] = jnp.asarray(False)
    if final.contacts is not None:
        out["overflow"] = final.contacts.pairs.overflow
        if final.contacts.markers is not None:  # a marker-pair capacity ran short (marker pairs missed)
            out["overflow"] = out["overflow"] | (final.contacts.markers.overflow != 0)
    return out


def residuals(target: Target, params: Params, policy: GradientPolicy = PlainScan()):
    """Normalised misfits (simulated − measured)/σ of the measured observables, a vector (R,)."""
    sim = simulated(target, params, policy)
    parts = []
    for o in target.observed:
        if o == "curve":
            parts.append((sim["curve"] - target.curve) / target.curve_sigma)
        else:
            parts.append(jnp.atleast_1d((sim[o] - getattr(target, o)) / getattr(target, f"{o}_sigma")))
    return jnp.concatenate(parts)
