"""Stability map (docs/design.md §5): where each collision operator, coupling and
contact setting stays bounded, and how accurate it is where it does.

    jaxbed bench stability [--parts fluid particle contact] [--operators bgk trt regularized]
                           [--quick] [--virtual-mass C_V] [--out out.json] [--markdown out.md]
                           [--plot map.png]

Lattice units (Δx = Δt = ρ₀ = 1) throughout; float32 (the production precision). Three parts, each at
two resolutions; a case is `stable` unless it produced a NaN/Inf, blew up, or drifted without bound
(criteria per part below). Where stable, an error is reported.

fluid      τ ∈ TAUS × Mach ∈ MACHS × operator, on n³ periodic boxes n = 16 and 32 (`--quick`: 16).
           Stability: the 3D Taylor–Green vortex (Brachet et al. 1983) with U = Ma c_s run for
           T·U k = 10 convective times at the smallest Mach (the same step count for every Mach).
           Unstable: non-finite, max|u| > 0.5 (blow-up), or kinetic energy above 1.2 E₀ (the
           incompressible vortex's energy can only decay, dE/dt = −2ν ∫|ω|² dV; a few per cent of
           exchange with acoustic energy is seen at τ → ½ and is not counted).
           Error: the 2D Taylor–Green vortex on an n×n×1 box, an exact solution decaying as
           u = u₀ exp(−2νk²t) (k = 2π/n), same operator, τ and Mach;
           error = ‖u − u_exact‖₂ / ‖u_exact‖₂ one viscous time t = 1/(2νk²) in (or at the end of the
           run if that comes first).
particle   one free sphere settling in a periodic (4d)²×8d box (its net weight balanced on the fluid),
           ρ_p/ρ ∈ DENSITIES, d = 4 and 6 cells, τ = 0.53 (the paper's), Galileo number
           Ga = √((ρ_p/ρ − 1) g d³)/ν = 30 for every ratio (so the terminal Re is the same in every
           case, g from Ga). ρ_p/ρ = 1 has no net weight: the sphere starts at w₀ = 0.25 Ga ν/d in
           quiescent fluid and must slow down. Run for 6 Stokes response times of ρ_p/ρ = 10,
           t = 6 (ρ_p/ρ + ½) d²/(18ν) capped at 100 d² steps.
           Unstable: non-finite, or a sphere speed above 10 Ga ν/d (ten times the terminal scale), or
           still speeding up past 1.5 × the reference Re at the end (a slow runaway), or (ρ_p/ρ = 1)
           a final speed above w₀.
           Error: terminal Re (mean of the last 10 % of the run) against the reference run of the same
           operator and resolution: the lightest stable ratio ≥ 1.5 that reached its terminal speed
           (at fixed Ga the terminal Re does not depend on ρ_p/ρ; heavy spheres need the longest
           runs); `terminal` = False where w still changed by > 1 % over that last 10 %.
           `--virtual-mass C_V` maps the same cases with the light-particle stabilisation on.
contact    a dry bed of 64 spheres (ρ_b/ρ = 1.1, d = 4 and 8 cells, a jittered 4×4×4 lattice with
           gaps of ≈ 0.1 d dropped onto a wall in a periodic ≈ 4.4d × 4.4d box), μ ∈ FRICTIONS × stiffness
           k = s·k_paper with s ∈ STIFFNESS_SCALES (k_paper: 0.6 δ₀ compression under one sphere's
           weight, docs/design.md §1), lubrication on (ν = 0.01), δ₀ = 0.1. Gravity as in the paper
           scaled to the resolution, g = 3.357·10⁻⁴ (16/d)³ (fixed Ar and τ: g Δt²/Δx ∝ d⁻³), and a
           velocity damping of 10 % per t_g = √(d/g') (g' = (ρ_b/ρ − 1) g/(ρ_b/ρ)), as in dry bed
           preparation (the tangential spring has no dashpot), for 300 t_g.
           Unstable: non-finite, not at rest at the end (kinetic energy > 10⁻⁶ of its peak), the
           centroid still drifting laterally (> 10⁻³ d over the last fifth of the run), or an overlap
           deeper than 0.5 d (tunnelling).
           Error: the deepest spring compression δ₀ − gap at rest in units of δ₀ (the stiffness rule
           aims at 0.6 δ₀ per supported weight) and the steps per binary contact π√(m*/k) (m* = m/2).

The scene validator (`jaxbed.scene`) refuses or warns about settings in the measured unstable region;
its limits are in `jaxbed/stability_limits.py` with this benchmark's figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..contacts import ContactParams, paper_stiffness
from ..fluid import initial
from ..fluid.collision import make_collision
from ..params import Params
from ..particles import SPHERE, ParticleProperties, ParticleState
from ..particles.rigid import kinetic_energy as body_kinetic_energy
from ..rollout import rollout
from ..stability_limits import steps_per_contact
from ..state import initial_state
from ..step import kinetic_energy, macroscopic
from ..system import dry_simulation, one_sphere
from .output import publish

TAUS = (0.5005, 0.501, 0.505, 0.51, 0.52, 0.53, 0.6, 0.8, 1.0)
MACHS = (0.05, 0.1, 0.2, 0.35)
OPERATORS = ("bgk", "trt", "regularized")
FLUID_SIZES = (16, 32)
DENSITIES = (1.0, 1.01, 1.05, 1.1, 1.5, 2.0, 3.0, 5.0, 10.0)
PARTICLE_DIAMETERS = (4, 6)
PARTICLE_TAU = 0.53
GALILEO = 30.0
RUNAWAY = 1.5  # a non-terminal Re above this × the reference is a slow instability
FRICTIONS = (0.0, 0.15, 0.5, 1.0)
STIFFNESS_SCALES = (0.1, 1.0, 3.0, 10.0)
BED_DIAMETERS = (4, 8)
BED_DENSITY = 1.1
PAPER_GRAVITY = 3.357e-4  # Derksen's base case at d_b = 16 (lattice units)
CONTACT_RANGE = 0.1
DAMPING = 0.1  # velocity damping per t_g = √(d/g') in the dry bed (bed preparation's kind)
CS = 1.0 / math.sqrt(3.0)
ENERGY_GROWTH = 1.2  # E/E₀ above this is growth, not the few-% acoustic exchange of a compressible start


def _progress(part, label, rows, t0):
    """One line per finished group of cases (the map takes tens of minutes)."""
    bad = sum(not r["stable"] for r in rows)
    print(f"  {part:8s} {label:24s} {len(rows):3d} cases, {bad:3d} unstable, {time.perf_counter() - t0:6.1f} s",
          flush=True)


def _finite(*arrays) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(a)))) for a in arrays)


# ---- fluid: τ × Mach × operator -------------------------------------------------------------------------


def _fluid_runner(config, n_records, every, fields=False):
    """Jitted (state, params) → (energy, max|u|) every `every` steps, with the velocity field too if
    `fields`."""
    def save(s, p, c):
        _, u = macroscopic(s, p, c)
        return (kinetic_energy(s, p, c), jnp.max(jnp.abs(u))) + ((u,) if fields else ())

    return jax.jit(lambda state, params: rollout(state, params, config, n_records, every, save)[1])


def fluid_steps(n: int) -> int:
    """Steps for 10 convective times T U k at the smallest Mach: T = 10 / (Ma_min c_s 2π/n)."""
    return int(math.ceil(10.0 / (min(MACHS) * CS * 2 * math.pi / n) / 100.0)) * 100


def fluid_map(operators, sizes, taus=TAUS, machs=MACHS, steps=None) -> list[dict]:
    """One row per (operator, n, τ, Mach): stable, reason, error (2D TG), energy ratio (3D TG).
    `steps` overrides `fluid_steps(n)` (tests)."""
    rows = []
    for name in operators:
        for n in sizes:
            n_steps = steps or fluid_steps(n)
            every = n_steps // 20
            c3 = Config((n, n, n), collision=make_collision(name))
            c2 = Config((n, n, 1), collision=make_collision(name))
            run3, run2 = _fluid_runner(c3, 20, every), _fluid_runner(c2, 20, every, fields=True)
            t_group, first = time.perf_counter(), len(rows)
            k2 = 2 * (2 * math.pi / n) ** 2
            times = every * np.arange(1, 21)
            for tau in taus:
                nu = (tau - 0.5) / 3
                # the error is read one viscous e-folding time 1/(ν k²) in, or at the end if that is later
                at = int(np.argmin(np.abs(times - min(times[-1], 1.0 / (nu * k2)))))
                for mach in machs:
                    t0 = time.perf_counter()
                    amp = mach * CS
                    params = Params.create(tau)
                    start = initial_state(c3, *initial.taylor_green_3d(n, amp))
                    e0 = float(kinetic_energy(start, params, c3))
                    energy, umax = (np.asarray(a, float) for a in run3(start, params))
                    rho2, u2 = initial.taylor_green((n, n, 1), amp)
                    u_at = np.asarray(run2(initial_state(c2, rho2, u2), params)[2][at], float)
                    exact = u2[:2] * math.exp(-nu * k2 * times[at])
                    if not _finite(energy, umax):
                        stable, reason = False, "NaN"
                    elif umax.max() > 0.5:
                        stable, reason = False, f"blow-up (max|u| = {umax.max():.3g})"
                    elif energy.max() > ENERGY_GROWTH * e0:
                        stable, reason = False, f"energy grew to {energy.max() / e0:.3g} E0"
                    else:
                        stable, reason = True, ""
                    error = (float(np.linalg.norm(u_at[:2] - exact) / np.linalg.norm(exact))
                             if stable and _finite(u_at) else None)
                    rows.append(dict(operator=name, n=n, tau=tau, mach=mach, steps=n_steps, stable=stable,
                                     reason=reason, error=error, error_step=int(times[at]),
                                     energy_max=float(energy.max() / e0) if _finite(energy) else None,
                                     energy_end=float(energy[-1] / e0) if _finite(energy) else None,
                                     seconds=time.perf_counter() - t0))
            _progress("fluid", f"{name} {n}^3", rows[first:], t_group)
    return rows


# ---- particle: density ratio × resolution × operator ------------------------------------------------------


def particle_steps(d: float, nu: float = (PARTICLE_TAU - 0.5) / 3) -> int:
    """Six Stokes response times of the heaviest sphere, 6 (ρ_p/ρ + ½) d²/(18ν), capped at 100 d²."""
    t = 6 * (max(DENSITIES) + 0.5) * d * d / (18 * nu)
    return int(math.ceil(min(t, 100 * d * d) / 100.0)) * 100


def _particle_runner(config, n_records, every):
    """Jitted (state, params) → the sphere's vertical velocity and speed every `every` steps."""
    def save(s, p, c):
        v = s.particles.velocity[0]
        return v[2], jnp.sqrt(jnp.sum(v * v))

    return jax.jit(lambda state, params: rollout(state, params, config, n_records, every, save)[1])


def particle_map(operators, diameters, densities=DENSITIES, steps=None, virtual_mass: float = 0.0) -> list[dict]:
    """One row per (operator, d, ρ_p/ρ): stable, reason, terminal Re, error vs the reference ratio.
    `steps` overrides `particle_steps(d)` (tests); `virtual_mass` is C_V of the light-particle
    stabilisation (`ParticleConfig.virtual_mass`, 0 = off)."""
    nu = (PARTICLE_TAU - 0.5) / 3
    rows = []
    for name in operators:
        for d in diameters:
            shape = (4 * d, 4 * d, 8 * d)
            n_steps = steps or particle_steps(d)
            n_records = 50
            every = n_steps // n_records
            scale = GALILEO * nu / d  # √((ρ_p/ρ − 1) g d): the gravitational velocity scale
            config, base, state0 = one_sphere(shape, d, (2.0 * d, 2.0 * d, 6.0 * d), tau=PARTICLE_TAU, density=2.0,
                                              collision=make_collision(name), precision="float32",
                                              virtual_mass=virtual_mass)
            run = _particle_runner(config, n_records, every)
            group, t_group = [], time.perf_counter()
            for density in densities:
                t0 = time.perf_counter()
                buoyant = density == 1.0
                g = 0.0 if buoyant else scale**2 / ((density - 1.0) * d)
                w0 = 0.25 * scale if buoyant else 0.0
                params = dataclasses.replace(
                    base, gravity=jnp.asarray([0.0, 0.0, -g], base.gravity.dtype),
                    particles=dataclasses.replace(base.particles,
                                                  density=jnp.full_like(base.particles.density, density)))
                state = dataclasses.replace(state0, particles=dataclasses.replace(
                    state0.particles, velocity=state0.particles.velocity.at[0, 2].set(-w0)))
                w, speed = (np.asarray(a, float) for a in run(state, params))
                tail = w[-max(2, n_records // 10):]
                row = dict(operator=name, d=d, density_ratio=density, steps=n_steps, galileo=GALILEO, tau=PARTICLE_TAU,
                           virtual_mass=virtual_mass)
                if not _finite(w, speed):
                    row.update(stable=False, reason="NaN")
                elif speed.max() > 10 * scale:
                    row.update(stable=False, reason=f"blow-up (speed {speed.max() / scale:.3g} Ga nu/d)")
                elif buoyant and speed[-1] > w0:
                    row.update(stable=False, reason=f"neutral sphere sped up to {speed[-1] / w0:.3g} w0")
                else:
                    row.update(stable=True, reason="")
                if row["stable"] and not buoyant:
                    row.update(reynolds=float(-tail.mean() * d / nu),
                               terminal=bool(abs(tail[-1] - tail[0]) <= 0.01 * abs(tail.mean())))
                elif row["stable"]:
                    row.update(final_speed_over_w0=float(speed[-1] / w0))
                row["seconds"] = time.perf_counter() - t0
                group.append(row)
            _compare_with_reference(group)
            _progress("particle", f"{name} d={d}", group, t_group)
            rows += group
    return rows


def _compare_with_reference(group):
    """Errors against the reference run of a (operator, d) group, in place; a sphere still speeding up
    past RUNAWAY × the reference Re (a slow instability: the added-mass mode growing) is unstable."""
    reference = next((r["reynolds"] for r in group if r["density_ratio"] >= 1.5 and r.get("terminal")), None)
    for row in group:
        if reference is None or row.get("reynolds") is None:
            continue
        row.update(error=abs(row["reynolds"] / reference - 1.0), reference_re=reference)
        if row["reynolds"] > RUNAWAY * reference and not row["terminal"]:
            row.update(stable=False, reason=f"runaway (Re {row['reynolds']:.3g} vs {reference:.3g}, still rising)")


# ---- contact: friction × stiffness × resolution (dry bed) ------------------------------------------------


def bed_gravity(d: float) -> float:
    """|g| of the paper's base case (3.357·10⁻⁴ at d_b = 16, τ = 0.53) at d_b = d cells: ∝ d⁻³."""
    return PAPER_GRAVITY * (16.0 / d) ** 3


def _bed_start(d: float, seed: int = 0):
    """64 sphere centres on a jittered 4×4×4 lattice with gaps ≈ 0.1 d above the wall z = 0, and the box
    (4 p, 4 p, 7 d) with the lateral pitch p = ⌈4.4 d⌉/4 (periodic x, y)."""
    rng = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(*(np.arange(4),) * 3, indexing="ij"), -1).reshape(-1, 3).astype(float)
    lateral = int(math.ceil(4.4 * d))
    pitch = np.array([lateral / 4, lateral / 4, 1.1 * d])
    x = (grid + 0.5) * pitch + np.array([0.0, 0.0, 0.1 * d])
    x[:, :2] += rng.uniform(-0.02, 0.02, (64, 2)) * d
    x[:, 2] += rng.uniform(0.0, 0.05, 64) * d
    return x, (lateral, lateral, 7 * int(d))


def contact_map(diameters, frictions=FRICTIONS, scales=STIFFNESS_SCALES, duration=300.0) -> list[dict]:
    """One row per (d, μ, k/k_paper): stable, reason, deepest overlap/δ₀, steps per contact.
    `duration`: run length in t_g."""
    rows = []
    for d in diameters:
        g = bed_gravity(d)
        g_net = (BED_DENSITY - 1.0) / BED_DENSITY * g
        t_g = math.sqrt(d / g_net)
        steps = int(math.ceil(duration * t_g / 100.0)) * 100
        n_records = 100
        x0, shape = _bed_start(float(d))
        props = ParticleProperties.create([SPHERE] * len(x0), float(d), density=BED_DENSITY)
        k_paper = paper_stiffness(float(d), BED_DENSITY, g)
        mass = float(props.mass[0])
        t_group, first = time.perf_counter(), len(rows)
        for mu in frictions:
            runner = None
            for scale in scales:
                t0 = time.perf_counter()
                cp = ContactParams.create(scale * k_paper, friction=mu, viscosity=0.01, damping=DAMPING / t_g,
                                          contact_range=CONTACT_RANGE)
                config, params, state = dry_simulation(shape, props, ParticleState.create(x0), cp,
                                                       gravity=(0.0, 0.0, -g), friction=mu > 0)
                if runner is None:  # one compilation per friction setting: k is a traced parameter
                    def save(s, p, c):
                        trans, rot = body_kinetic_energy(s.particles, p.particles)
                        return jnp.sum(trans + rot), s.particles.position
                    runner = jax.jit(lambda s, p, c=config: rollout(s, p, c, n_records, steps // n_records, save))
                final, (energy, x) = runner(state, params)
                energy, x = np.asarray(energy, float), np.asarray(x, float)
                row = dict(d=d, friction=mu, stiffness_scale=scale, stiffness=float(k_paper * scale), steps=steps,
                           steps_per_contact=steps_per_contact(mass, scale * k_paper), gravity=g)
                shift = x[-1, :, :2] - x[-n_records // 5, :, :2]  # over the last fifth: at rest, nothing moves
                shift -= shape[0] * np.round(shift / shape[0])
                drift = float(np.abs(shift.mean(0)).max() / d)
                compression = _deepest_compression(x[-1], d, shape) if _finite(x) else None
                if not _finite(energy, x):
                    row.update(stable=False, reason="NaN")
                elif compression - CONTACT_RANGE > 0.5 * d:
                    row.update(stable=False, reason=f"tunnelling (overlap {(compression - CONTACT_RANGE) / d:.3g} d)")
                elif energy[-1] > 1e-6 * energy.max():
                    row.update(stable=False, reason=f"not at rest (E = {energy[-1] / energy.max():.2g} E_peak)")
                elif drift > 1e-3:
                    row.update(stable=False, reason=f"lateral drift {drift:.3g} d")
                else:
                    row.update(stable=True, reason="")
                row.update(compression_over_delta0=None if compression is None else compression / CONTACT_RANGE,
                           drift_over_d=drift, energy_end=float(energy[-1] / energy.max()) if _finite(energy) else None,
                           seconds=time.perf_counter() - t0)
                rows.append(row)
        _progress("contact", f"d={d}", rows[first:], t_group)
    return rows


def _deepest_compression(x, d, shape) -> float:
    """Deepest spring compression δ₀ − gap (lattice units) between spheres (periodic x, y) or with the wall
    z = 0; the spring acts for gaps below δ₀, so 0 means no spring is loaded."""
    diff = x[:, None] - x[None]
    diff[..., :2] -= np.asarray(shape[:2]) * np.round(diff[..., :2] / np.asarray(shape[:2]))
    dist = np.linalg.norm(diff, axis=-1) + np.eye(len(x)) * 1e9
    gap = min(dist.min() - d, x[:, 2].min() - 0.5 * d)
    return float(max(CONTACT_RANGE - gap, 0.0))


# ---- report ----------------------------------------------------------------------------------------------


def _cell(row, error_key="error", fmt="{:.2g}"):
    if not row["stable"]:
        return "✗ " + row["reason"].split(" (")[0]
    value = row.get(error_key)
    return "✓" if value is None else "✓ " + fmt.format(value)


def markdown(report) -> str:
    lines = [f"Stability map, {report['machine']}, jax {report['jax']}, float32; ✓ stable (with its error), "
             f"✗ unstable (with the reason). Total {report['seconds']:.0f} s.", ""]
    fluid = report.get("fluid", [])
    for name in dict.fromkeys(r["operator"] for r in fluid):
        for n in dict.fromkeys(r["n"] for r in fluid if r["operator"] == name):
            rows = [r for r in fluid if r["operator"] == name and r["n"] == n]
            machs = sorted({r["mach"] for r in rows})
            lines += [f"**fluid, {name}, {n}³** (3D Taylor–Green stability, {rows[0]['steps']} steps; error: "
                      f"2D Taylor–Green L2 velocity error after one viscous time)", "",
                      "| τ | " + " | ".join(f"Ma {m:g}" for m in machs) + " |",
                      "|---|" + "---|" * len(machs)]
            for tau in sorted({r["tau"] for r in rows}):
                by = {r["mach"]: r for r in rows if r["tau"] == tau}
                lines.append(f"| {tau:g} | " + " | ".join(_cell(by[m]) for m in machs) + " |")
            lines.append("")
    particle = report.get("particle", [])
    if particle:
        keys = sorted({(r["operator"], r["d"]) for r in particle}, key=lambda k: (OPERATORS.index(k[0]), k[1]))
        ratios = sorted({r["density_ratio"] for r in particle})
        c_v = particle[0].get("virtual_mass", 0.0)
        lines += [f"**particle** (one settling sphere, Ga = {GALILEO:g}, τ = {PARTICLE_TAU}, "
                  f"{f'virtual mass C_V = {c_v:g}' if c_v else 'no virtual mass'}; error: terminal Re vs "
                  "the reference ratio; ρ_p/ρ = 1: a moving neutral sphere must slow down; * not yet terminal)", "",
                  "| operator, d | " + " | ".join(f"ρ_p/ρ {r:g}" for r in ratios) + " |",
                  "|---|" + "---|" * len(ratios)]
        for name, d in keys:
            by = {r["density_ratio"]: r for r in particle if r["operator"] == name and r["d"] == d}
            cells = []
            for ratio in ratios:
                r = by.get(ratio)
                if r is None:
                    cells.append("–")
                    continue
                text = _cell(r, fmt="{:.1%}")
                if r["stable"] and r.get("reynolds") is not None:
                    text += f" (Re {r['reynolds']:.3g}{'' if r.get('terminal') else '*'})"
                cells.append(text)
            lines.append(f"| {name}, {d} | " + " | ".join(cells) + " |")
        lines.append("")
    contact = report.get("contact", [])
    if contact:
        scales = sorted({r["stiffness_scale"] for r in contact})
        d_min = min(r["d"] for r in contact)

        def steps(d, scale):
            return next((r["steps_per_contact"] for r in contact if r["d"] == d and r["stiffness_scale"] == scale),
                        float("nan"))

        lines += ["**contact** (dry bed of 64 spheres, ρ_b/ρ = 1.1; error: deepest spring compression at rest / "
                  f"δ₀; steps per contact π√(m*/k) at d = {d_min} in the header)", "",
                  "| d, μ | " + " | ".join(f"k × {s:g} ({steps(d_min, s):.3g} steps)" for s in scales) + " |",
                  "|---|" + "---|" * len(scales)]
        for d in sorted({r["d"] for r in contact}):
            for mu in sorted({r["friction"] for r in contact}):
                by = {r["stiffness_scale"]: r for r in contact if r["d"] == d and r["friction"] == mu}
                lines.append(f"| {d}, {mu:g} | " + " | ".join(
                    _cell(by[s], "compression_over_delta0", "{:.2f} δ₀") for s in scales) + " |")
        lines += ["", "(steps per contact grow as d^(3/2) at fixed Ar: " + ", ".join(
            f"d = {d}: k × 1 {steps(d, 1.0):.3g} steps" for d in sorted({r["d"] for r in contact})) + ")", ""]
    return "\n".join(lines)


def plot(report, path):
    """Fluid stability maps (τ − ½ against Mach; a row per resolution, a column per operator; colour =
    2D Taylor–Green error, × = unstable) and, in the last column, the particle map (ρ_p/ρ per operator
    and d)."""
    import matplotlib  # lazy: pyplot with the Agg backend, for this benchmark's PNG only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fluid, particle = report.get("fluid", []), report.get("particle", [])
    ops = list(dict.fromkeys(r["operator"] for r in fluid))
    sizes = sorted({r["n"] for r in fluid})
    n_rows, n_cols = max(len(sizes), 1), len(ops) + (1 if particle else 0)
    fig = plt.figure(figsize=(3.0 * max(n_cols, 1) + 1.0, 2.8 * n_rows), constrained_layout=True)
    grid = fig.add_gridspec(n_rows, max(n_cols, 1))
    errors = [r["error"] for r in fluid if r["stable"] and r["error"]]
    norm = LogNorm(min(errors), max(errors)) if errors else None
    scatter, axes = None, []
    for i, n in enumerate(sizes):
        for j, name in enumerate(ops):
            ax = fig.add_subplot(grid[i, j], sharey=axes[0] if axes else None)
            axes.append(ax)
            rows = [r for r in fluid if r["operator"] == name and r["n"] == n]
            ok = [r for r in rows if r["stable"] and r["error"]]
            bad = [r for r in rows if not r["stable"]]
            scatter = ax.scatter([r["mach"] for r in ok], [r["tau"] - 0.5 for r in ok],
                                 c=[r["error"] for r in ok], norm=norm, cmap="viridis", s=50)
            ax.scatter([r["mach"] for r in bad], [r["tau"] - 0.5 for r in bad], marker="x", c="red", s=50)
            machs = sorted({r["mach"] for r in rows})
            ax.set(xscale="log", yscale="log", title=f"{name}, {n}³", xticks=machs,
                   xticklabels=[f"{m:g}" for m in machs])
            ax.minorticks_off()
            if i == len(sizes) - 1:
                ax.set_xlabel("Mach")
            if j == 0:
                ax.set_ylabel("τ − 1/2")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes, label="2D Taylor–Green velocity error", shrink=0.8)
    if particle:
        ax = fig.add_subplot(grid[:, -1])
        keys = sorted({(r["operator"], r["d"]) for r in particle}, key=lambda k: (OPERATORS.index(k[0]), k[1]))
        for i, key in enumerate(keys):
            rows = [r for r in particle if (r["operator"], r["d"]) == key]
            ok = [r["density_ratio"] for r in rows if r["stable"]]
            bad = [r["density_ratio"] for r in rows if not r["stable"]]
            ax.scatter(ok, [i] * len(ok), c="tab:green", s=40, label="stable" if i == 0 else None)
            ax.scatter(bad, [i] * len(bad), marker="x", c="red", s=50, label="unstable" if i == 0 else None)
        ax.set(xscale="log", xlabel="ρ_p/ρ", title=f"free settling sphere, Ga {GALILEO:g}",
               yticks=range(len(keys)), yticklabels=[f"{k[0]}, d = {k[1]}" for k in keys])
        ax.legend(loc="lower right", fontsize="small")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"written {path}")


def _benign_corners(points, better):
    """The unstable points not covered by a more benign unstable point (`better(a, b)`: a is at least as
    benign as b in every coordinate), sorted."""
    points = sorted(set(points))
    return tuple(p for p in points if not any(q != p and better(q, p) for q in points))


def limits(report) -> dict:
    """The compact tables of `jaxbed/stability_limits.py` from a report: per operator the unstable
    (τ, Mach) and (ρ_p/ρ, d) corners, and the steps-per-contact bounds of the frictional beds."""
    out = {"fluid_unstable": {}, "particle_unstable": {}}
    if report.get("particle"):
        out["particle_virtual_mass"] = report["particle"][0].get("virtual_mass", 0.0)
    for name in OPERATORS:
        bad = [(r["tau"], r["mach"]) for r in report.get("fluid", []) if r["operator"] == name and not r["stable"]]
        if bad:  # higher τ and lower Mach are more benign
            out["fluid_unstable"][name] = _benign_corners(bad, lambda a, b: a[0] >= b[0] and a[1] <= b[1])
        bad = [(r["density_ratio"], float(r["d"])) for r in report.get("particle", [])
               if r["operator"] == name and not r["stable"]]
        if bad:  # heavier and finer are more benign
            out["particle_unstable"][name] = _benign_corners(bad, lambda a, b: a[0] >= b[0] and a[1] >= b[1])
    frictional = [r for r in report.get("contact", []) if r["friction"] > 0]
    unstable = [r["steps_per_contact"] for r in frictional if not r["stable"] and not r["reason"].startswith("tunnel")]
    stable = [r["steps_per_contact"] for r in frictional if r["stable"]]
    out["contact_steps_unstable"] = max(unstable) if unstable else None
    out["contact_steps_stable"] = min(stable) if stable else None
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(prog="jaxbed bench stability", description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["fluid", "particle", "contact"],
                    choices=["fluid", "particle", "contact"])
    ap.add_argument("--operators", nargs="+", default=list(OPERATORS), choices=list(OPERATORS))
    ap.add_argument("--quick", action="store_true",
                    help="the small resolution only (fluid 16³, sphere d = 4, bed d = 4): a few minutes")
    ap.add_argument("--out", "--json", dest="out", help="JSON report file")
    ap.add_argument("--markdown", help="Markdown table file")
    ap.add_argument("--plot", help="PNG of the fluid and particle maps")
    ap.add_argument("--virtual-mass", type=float, default=0.0, metavar="C_V",
                    help="particle part: the light-particle stabilisation C_V (ParticleConfig.virtual_mass; 0 = off)")
    args = ap.parse_args(argv)

    pick = (lambda sizes: sizes[:1]) if args.quick else (lambda sizes: sizes)
    t0 = time.perf_counter()
    report = dict(machine=f"{platform.processor() or platform.machine()}, {jax.devices()[0].device_kind}",
                  jax=jax.__version__, command="jaxbed bench stability " + " ".join(argv or []))
    if "fluid" in args.parts:
        report["fluid"] = fluid_map(args.operators, pick(FLUID_SIZES))
    if "particle" in args.parts:
        report["particle"] = particle_map(args.operators, pick(PARTICLE_DIAMETERS),
                                          virtual_mass=args.virtual_mass)
    if "contact" in args.parts:
        report["contact"] = contact_map(pick(BED_DIAMETERS))
    report["seconds"] = time.perf_counter() - t0
    report["limits"] = limits(report)
    publish(report, markdown(report) + "\nLimits for jaxbed/stability_limits.py: " + repr(report["limits"]),
            args.out, args.markdown)
    if args.plot:
        plot(report, args.plot)
    return report
