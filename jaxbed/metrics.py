"""Outcome metrics of a Derksen run (docs/design.md §2 "Outcome metrics"), from the particle series.

All inputs in one consistent unit system (SI from a run file, or lattice units):

    z_a(t), u_za(t)     centre height and vertical velocity of the alien cylinder
    ψ(t)                angle of its axis with the vertical, degrees (0 = vertical)
    first contact       first step where its surface gap to any bed particle is below δ₀ (from the every-step
                        series of [run] track; without it, the first record, up to a record interval late)
    Re_i                |u_za| at first contact × d_a/ν (and, for comparison, at the first record past it)
    time to rest        first time after which |u_a| stays below rest_fraction·|u_za,i| (default 1 %)
    s                   final depth (z_bs − z_a∞)/d_b; Ψ∞ the final angle
    lowest point        depth of the cylinder's lowest point, s + ((ℓ_a/2)|cos Ψ∞| + (d_a/2) sin Ψ∞)/d_b:
                        unlike s it does not change when a cylinder topples without sinking
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .bed.metrics import surface_height
from .contacts.geometry import sphere_cylinder


@dataclass(frozen=True)
class Outcome:
    """Scalar outcomes of one run (see the module docstring); NaN where not reached."""

    first_contact_time: float
    impact_reynolds: float
    rest_time: float
    penetration_depth: float
    final_angle_deg: float
    bed_surface: float
    impact_reynolds_record: float = float("nan")

    def as_dict(self) -> dict:
        return dict(vars(self))


def lowest_point_depth(depth_db, angle_deg, d_a, length_a, d_b):
    """Depth below the bed surface of the lowest point of a finite cylinder (in d_b; negative above it).

    A cylinder of diameter d_a and length ℓ_a whose axis makes the angle Ψ with the vertical reaches
    (ℓ_a/2)|cos Ψ| + (d_a/2) sin Ψ below its centre, so the depth is s + that/d_b with s = (z_bs − z_a)/d_b.
    """
    psi = np.radians(np.asarray(angle_deg, float))
    return np.asarray(depth_db, float) + (0.5 * length_a * np.abs(np.cos(psi)) + 0.5 * d_a * np.sin(psi)) / d_b


def equal_volume_diameter(shape, diameter, length):
    """d_be: the diameter of the sphere of a particle's volume — d for a sphere, (3 d² ℓ/2)^⅓ for a cylinder of
    diameter d and length ℓ ((π/6) d_be³ = (π/4) d² ℓ). Derksen gives depths over a bed of cylinders in units
    of it (for his short cylinders d_be = d_b, the spheres' diameter)."""
    shape, d, ell = np.asarray(shape).astype(str), np.asarray(diameter, float), np.asarray(length, float)
    return np.where(shape == "cylinder", np.cbrt(1.5 * d**2 * ell), d)


def tilt_angle_deg(quaternions) -> np.ndarray:
    """ψ (T,): angle between the body z axis R e_z and the vertical, degrees, for (T, 4) quaternions."""
    q = np.asarray(quaternions, np.float64)
    x, y = q[..., 1], q[..., 2]
    axis_z = 1.0 - 2.0 * (x * x + y * y)  # (R e_z)·e_z
    return np.degrees(np.arccos(np.clip(np.abs(axis_z), 0.0, 1.0)))


def first_contact_index(gaps, contact_range) -> int | None:
    """First record whose smallest alien–bed gap is below `contact_range` (None if never)."""
    hit = np.nonzero(np.asarray(gaps) < contact_range)[0]
    return int(hit[0]) if hit.size else None


def rest_index(speeds, reference_speed, fraction: float = 0.01, start: int = 0) -> int | None:
    """First record ≥ start after which every speed stays below fraction·reference_speed."""
    speeds = np.asarray(speeds)
    moving = np.nonzero(speeds[start:] >= fraction * reference_speed)[0]
    if moving.size == 0:
        return start
    last = start + int(moving[-1]) + 1
    return last if last < len(speeds) else None


def outcome(times, z, velocity, quaternions, gaps, *, d_a, d_b, nu, z_bs, contact_range,
            rest_fraction: float = 0.01, dense=None) -> Outcome:
    """Outcome of one alien trajectory: times (T,), z (T,), velocity (T, 3), quaternions (T, 4),
    gaps (T,) its smallest surface gap to the bed, per record; sizes d_a, d_b, viscosity ν, bed surface z_bs.
    `dense` = (times (T',), velocity (T', 3), gaps (T',)) of every step, if recorded: first contact and Re_i
    are then taken at the step itself, the time to rest from the records that follow it."""
    times, z, velocity = np.asarray(times), np.asarray(z), np.asarray(velocity)
    i = first_contact_index(gaps, contact_range)
    nan = float("nan")
    re_record = nan if i is None else abs(float(velocity[i, 2])) * d_a / nu
    contact_time, u_i = (nan, nan) if i is None else (float(times[i]), abs(float(velocity[i, 2])))
    if dense is not None:
        t_d, v_d, g_d = (np.asarray(x) for x in dense)
        k = first_contact_index(g_d, contact_range)
        contact_time, u_i = (nan, nan) if k is None else (float(t_d[k]), abs(float(v_d[k, 2])))
        i = None if k is None else int(np.searchsorted(times, contact_time))
    if i is None or i >= len(times):
        return Outcome(contact_time, u_i * d_a / nu, nan, nan, float(tilt_angle_deg(quaternions)[-1]),
                       float(z_bs), re_record)
    r = rest_index(np.linalg.norm(velocity, axis=-1), u_i, rest_fraction, start=i)
    return Outcome(contact_time, u_i * d_a / nu, nan if r is None else float(times[r]),
                   float((z_bs - z[-1]) / d_b), float(tilt_angle_deg(quaternions)[-1]), float(z_bs), re_record)


def bed_gaps(alien_positions, alien_quaternions, radius, half_length, bed_positions, bed_radius, lateral=None):
    """Smallest surface gap (T,) between the alien cylinder (T, 3), (T, 4) and bed spheres (T, N, 3),
    per record (exact geometry); `lateral` (L_x, L_y) applies the minimum image on periodic x, y."""
    period = None if lateral is None else jnp.asarray([lateral[0], lateral[1], np.inf])

    def one(xc, qc, xb):
        d = xb - xc
        if period is not None:
            d = d - jnp.where(jnp.isinf(period), 0.0, period * jnp.round(d / jnp.where(jnp.isinf(period), 1.0, period)))
        g, _, _ = jax.vmap(lambda xs: sphere_cylinder(xs, bed_radius, xc, qc, radius, half_length))(xc + d)
        return jnp.min(g)

    f = jax.jit(jax.vmap(one))
    return np.asarray(f(jnp.asarray(alien_positions), jnp.asarray(alien_quaternions), jnp.asarray(bed_positions)))


def from_run(run: dict, contact_range_cells: float | None = None) -> Outcome | None:
    """Outcome of a run file read by `jaxbed.read_run`, if it has groups "alien" and "bed" (SI). First contact is
    a gap below `contact_range_cells` (cells; default: the run scene's spring range δ₀, `contact.spring_range`)."""
    parts, series = run.get("particles"), run.get("series_particles")
    if parts is None or series is None:
        return None
    group = np.asarray(parts["group"]).astype(str)
    if "alien" not in group or "bed" not in group:
        return None
    a = int(np.nonzero(group == "alien")[0][0])
    bed = group == "bed"
    dx = float(run["attrs"]["dx"])
    d_a, ell = float(parts["diameter"][a]), float(parts["length"][a])
    d_bed = float(np.mean(np.asarray(parts["diameter"])[bed]))  # the gaps: bed particles as spheres of it
    # depths in d_b: the bed particles' equal-volume diameter (for spheres their diameter; Derksen's d_be)
    d_b = float(np.mean(equal_volume_diameter(parts["shape"], parts["diameter"], parts["length"])[bed]))
    pos, vel, quat = series["position"], series["velocity"], series["quaternion"]
    free_bed = bed & ~np.asarray(parts["fixed"]).astype(bool)
    z_bs = surface_height(pos[0][bed], free_bed[bed])  # jaxbed.bed.metrics
    size = np.asarray(run["attrs"]["shape"], float) * dx
    gaps = bed_gaps(pos[:, a], quat[:, a], 0.5 * d_a, 0.5 * ell, pos[:, bed], 0.5 * d_bed, lateral=size[:2])
    attrs = run["attrs"]
    if contact_range_cells is None:
        scene = tomllib.loads(str(attrs["scene"])) if "scene" in attrs else {}
        contact_range_cells = float(scene.get("contact", {}).get("spring_range", 0.1))
    if "lattice_viscosity" in attrs:
        nu = float(attrs["lattice_viscosity"]) * dx**2 / float(attrs["dt"])
    else:  # a dry run: no lattice fluid, Re_i with the scene's (nominal) liquid viscosity

        nu = float(tomllib.loads(str(attrs["scene"]))["fluid"]["viscosity"])
    dense, tracked = None, run.get("tracked")
    if tracked is not None and a in np.asarray(tracked["index"]).tolist():
        k = np.asarray(tracked["index"]).tolist().index(a)
        dense = (tracked["time"], tracked["velocity"][:, k], tracked["gap"][:, k])
    return outcome(run["time"], pos[:, a, 2], vel[:, a], quat[:, a], gaps, d_a=d_a, d_b=d_b, nu=nu, z_bs=z_bs,
                   contact_range=contact_range_cells * dx, dense=dense)


def observed_order(values: list[float], cells: list[float]):
    """(p, Richardson limit) of f(n) = f∞ + C n⁻ᵖ through the three finest of a series at n_a < n_b < n_c:
    p solves (f_a − f_b)/(f_b − f_c) = (n_a⁻ᵖ − n_b⁻ᵖ)/(n_b⁻ᵖ − n_c⁻ᵖ) (unequal refinement ratios; by
    bisection on 0.05 ≤ p ≤ 12), f∞ = f_c − (f_b − f_c) n_c⁻ᵖ/(n_b⁻ᵖ − n_c⁻ᵖ). (None, None) when the
    differences do not shrink monotonically or no p in that range fits."""
    if len(values) < 3:
        return None, None
    (na, fa), (nb, fb), (nc, fc) = sorted(zip(cells, values))[-3:]
    if fb == fc or (fa - fb) / (fb - fc) <= 0.0:
        return None, None
    ratio = (fa - fb) / (fb - fc)
    g = lambda p: (na**-p - nb**-p) / (nb**-p - nc**-p) - ratio  # noqa: E731 - increasing in p
    lo, hi = 0.05, 12.0
    if g(lo) > 0 or g(hi) < 0:
        return None, None
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) < 0 else (lo, mid)
    p = 0.5 * (lo + hi)
    return p, fc - (fb - fc) * nc**-p / (nb**-p - nc**-p)


def describe_intrusion(res: dict) -> str:
    """The Derksen outcome in words: first contact and Re_i, where the intruder's centre sits against the
    bed surface (s = (z_bs − z_a)/d_b: positive below it), and whether it is at rest (else the depth and
    angle are the last recorded values, still changing)."""
    contact, s, angle, rest = (res.get(k, math.nan) for k in
                               ("first_contact_time", "penetration_depth", "final_angle_deg", "rest_time"))
    if not math.isfinite(contact):
        return "no contact with the bed during the run (depth and Re_i undefined)"
    where = (f"{s:.3g} d_b below the bed surface z_bs" if s >= 0 else f"{-s:.3g} d_b above the bed surface z_bs")
    state = (f"at rest from t = {rest:.4g} s; angle at rest {angle:.3g} deg" if math.isfinite(rest) else
             f"not at rest by the end of the run: the last depth and angle ({angle:.3g} deg) are still changing")
    return (f"first contact t = {contact:.4g} s, Re_i = {res['impact_reynolds']:.3g}; depth s = {s:.3g} d_b "
            f"(the intruder's centre {where}); {state}")
