"""Contact benchmark: dry step time and contact throughput, and the contact share of the coupled step.

    jaxbed bench contacts [--sizes 1000 5000 20000] [--steps 5] [--repeats 3] [--skip-coupled]
                          [--skip-dry] [--skip-variant] [--bed-spheres 4850] [--packing grow|lattice]
                          [--out out.json] [--markdown out.md]

Dry part, per size N: equal spheres d = 4 Δx packed at φ ≈ 0.6 (`grow_packing`, box about cubic,
periodic x, y, walls in z), net gravity on, friction and lubrication on. Each timed function is
jitted and compiled ahead of time (compile time reported apart), called once to warm up, then timed
`--repeats` times (cases interleaved, each call forced with `block_until_ready`), median quoted:

  step           one dry step (contact loads + Newton–Euler + rebuild check), a `lax.scan` of `--steps`
  no contacts    the same dry step without contacts (gravity + integration only): the baseline
  contact stage  `contact_loads` + the rebuild check alone (pair geometry, laws, assembly, walls)
  rebuild        `build_pairs` alone (cell list, pair search, sort): the cost of one neighbour rebuild
                 (`rebuild_remap_ms` in the JSON adds the spring remap of `update_neighbours`)

Pairs: `listed` = pairs in the list (centres closer than R_i + R_j + δ_d + skin), `slots` = the
static capacity every step evaluates, `active` = listed sphere pairs with gap < δ₀ (springs and
friction act), `lubricated` = gap < δ_d; counted at the timed (initial) state. Throughput = pairs
per step / step time. For the smallest size the frictionless, lubrication-free variant is timed too
(both laws compiled out).

Coupled part (`--skip-coupled` leaves it out): a bed of `--bed-spheres` spheres d_b = 4 Δx (≈ 16.5
d_b high) in a 64×64×112 domain (16·16·28 d_b), D3Q19 regularized, float32, periodic x, y, free-slip
walls in z: the fluid-only step (the baseline), fluid + IBM (particles without contacts), the full
step (with contacts) and the contact stage alone on the bed. Contact share = contact stage / fluid
step (target ≤ 0.5); (full − fluid+IBM) / fluid is reported too, but on a shared CPU it is
the difference of two large, noisy numbers.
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
from jax import lax

from ..bed.packing import GrowthControls, box_for, grow_packing
from ..config import Config
from ..contacts import (
    ContactParams,
    bounding_radius,
    build_pairs,
    contact_loads,
    overflowed,
    paper_stiffness,
    reallocate,
    remap,
    update_neighbours,
)
from ..contacts.neighbours import minimum_image
from ..fluid import Regularized
from ..fluid.boundary import FreeSlip, Periodic
from ..params import Params
from ..particles import ParticleProperties, ParticleState
from ..rollout import advance
from ..state import initial_state
from ..step import step
from ..system import add_contacts, add_particles, dry_simulation
from .output import publish

D_BED = 4.0  # sphere diameter, lattice units
PHI = 0.6
DENSITY = 2.5  # ρ_p/ρ
GRAVITY = 5e-5  # |g|, lattice units
TAU = 0.6  # fluid relaxation time; ν = (τ − ½)/3 is also the dry runs' lubrication viscosity
FRICTION = 0.25
COUPLED_SHAPE = (64, 64, 112)


def _compile(fn, args):
    """(AOT-compiled jit of fn for these arguments, compile seconds)."""
    t = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t


def _measure(cases, repeats) -> dict:
    """Median ms per step of each case {name: (compiled, args, steps)}: one warm-up call each, then
    `repeats` rounds in which every case is timed once (interleaved, so drifts of a shared machine's
    speed hit all cases alike); each call forced with `block_until_ready`."""
    for fn, args, _ in cases.values():
        jax.block_until_ready(fn(*args))
    times = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (fn, args, steps) in cases.items():
            t = time.perf_counter()
            jax.block_until_ready(fn(*args))
            times[name].append((time.perf_counter() - t) / steps * 1e3)
    return {name: float(np.median(v)) for name, v in times.items()}


def _contact_stage(cc, steps, fluid: bool):
    """(State, Params) -> a scan of `steps` contact stages alone (contact loads + rebuild check).

    The positions are nudged by 10⁻¹² × the contact force each iteration (far below float32
    resolution) so that the loop body depends on its carry and nothing is hoisted out of the scan.
    """
    def run(s, p):
        nu = p.nu_lattice if fluid else None

        def body(carry, _):
            x, c = carry
            bodies = dataclasses.replace(s.particles, position=x)
            force, torque, c = contact_loads(bodies, p.particles, p.contacts, c, cc, nu)
            c = update_neighbours(bodies, p.particles, c, cc)
            return (x + 1e-12 * force, c), jnp.sum(torque)

        return lax.scan(body, (s.particles.position, s.contacts), None, length=steps)

    return run


def _rebuild(cc):
    """(positions, radii, ContactState) -> the rebuild branch of `update_neighbours`: pairs + spring remap."""
    def run(x, r, c):
        pairs = build_pairs(x, r, cc.grid)
        return pairs, (remap(c.spring, c.pairs, pairs) if cc.friction else None)

    return run


def packing(n, diameter=D_BED, phi=PHI, lateral=None, kind="grow", seed=0, max_seconds=300.0):
    """(positions (n, 3), domain shape (ints), info dict): spheres at φ in a box periodic in x, y.

    `lateral` defaults to the multiple of d that makes the box about cubic (at least 4 d). "grow" is
    `grow_packing` (a random packing); "lattice" an FCC lattice dilated to φ, jittered by a tenth of
    the gap (ordered, so its contact counts differ), also the fallback when growth does not converge
    within `max_seconds` (recorded in the info).
    """
    if lateral is None:
        side = (n * math.pi * diameter**3 / 6.0 / phi) ** (1 / 3)
        lateral = max(4.0, round(side / diameter)) * diameter
    lx = ly = float(lateral)
    t = time.perf_counter()
    if kind not in ("grow", "lattice"):
        raise ValueError(f"packing kind = {kind!r}; valid: 'grow', 'lattice'")
    info = {}
    if kind == "grow":
        res = grow_packing(n, diameter, target_phi=phi, lateral=(lx, ly), seed=seed,
                           controls=GrowthControls(max_seconds=max_seconds))
        if res.converged:
            pos, box = np.asarray(res.positions), np.asarray(res.box)
            info = {"packing": "grow_packing", "phi": res.phi, "max_overlap_over_d": res.max_overlap}
        else:  # stopped early with a smaller diameter: at d the spheres would overlap
            info = {"grow_packing_failed": f"not converged after {res.seconds:.0f} s (d reached {res.diameter:.3f})"}
            kind = "lattice"
    if kind == "lattice":
        lz = box_for(n, diameter, phi, (lx, ly))
        pos, box = _fcc(n, diameter, (lx, ly, lz), phi, np.random.default_rng(seed))
        info.update(packing="fcc-jittered", phi=n * math.pi * diameter**3 / 6.0 / float(np.prod(box)))
    info["seconds"] = time.perf_counter() - t
    shape = (int(round(box[0])), int(round(box[1])), int(math.ceil(box[2] - 1e-9)))
    info["shape"] = shape
    return pos, shape, info


def _fcc(n, d, box, phi, rng):
    """n sites of an FCC lattice with nearest-neighbour distance ≈ d (0.74/φ)^⅓, jittered; walls in z.

    The cell count per periodic axis is rounded to fit the box, so φ comes out near, not at, the target.
    """
    lx, ly, lz = box
    a = math.sqrt(2.0) * d * (0.7405 / phi) ** (1 / 3)  # cubic cell edge
    nx, ny = max(1, round(lx / a)), max(1, round(ly / a))
    ax, ay = lx / nx, ly / ny  # fit the periodic axes exactly
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    sites = []
    k = 0
    while len(sites) < n:
        for i in range(nx):
            for j in range(ny):
                for b in basis:
                    sites.append([(i + b[0]) * ax, (j + b[1]) * ay, 0.5 * d + (k + b[2]) * a])
        k += 1
    pos = np.asarray(sites[:n], float)
    gap = min(ax, ay, a) / math.sqrt(2.0) - d
    pos += rng.uniform(-0.1, 0.1, pos.shape) * max(gap, 0.0)
    pos[:, 2] = np.maximum(pos[:, 2], 0.5 * d)  # no overlap with the bottom wall
    lz = max(lz, pos[:, 2].max() + 0.5 * d)
    return pos, np.array([lx, ly, lz])


def _contact_params(dtype):
    k = paper_stiffness(D_BED, DENSITY, GRAVITY)
    return ContactParams.create(k, friction=FRICTION, viscosity=(TAU - 0.5) / 3.0, dtype=dtype)


def _fit_capacity(state, params, config):
    """Grow the neighbour capacities until the initial pair list fits; returns (config, state, growths)."""
    grown = 0
    while overflowed(state):
        config, state = reallocate(state, params, config)
        grown += 1
    return config, state, grown


def pair_counts(state, params, config) -> dict:
    """Listed pairs, pair slots, and sphere pairs with gap < δ₀ / < δ_d, plus sphere–wall gaps < δ₀."""
    cc, cp, p = config.contacts, params.contacts, state.particles
    pairs = state.contacts.pairs
    valid = np.asarray(pairs.valid)
    i, j = np.asarray(pairs.i)[valid], np.asarray(pairs.j)[valid]
    x = p.position
    r = 0.5 * params.particles.diameter
    gap = np.asarray(jnp.linalg.norm(minimum_image(x[j] - x[i], cc.grid), axis=-1) - r[i] - r[j])
    wall = []
    for axis, side, position in cc.walls:
        wall.append(np.asarray((x[:, axis] - position) * (1 if side == 0 else -1) - r))
    wall_gap = np.concatenate(wall) if wall else np.zeros(0)
    d0, dd = float(cp.contact_range), float(cp.lubrication_range)
    return {"listed": int(pairs.count), "slots": int(pairs.i.shape[0]), "active": int(np.sum(gap < d0)),
            "lubricated": int(np.sum(gap < dd)), "wall_active": int(np.sum(wall_gap < d0)),
            "min_gap": float(gap.min()) if gap.size else float("nan")}


def dry_case(n, steps, repeats, friction=True, lubrication=True, kind="grow", bed=None) -> dict:
    """Timings and pair counts of the dry step of n packed spheres (module docstring)."""
    pos, shape, info = bed if bed is not None else packing(n, kind=kind)
    props = ParticleProperties.create([0] * n, D_BED, density=DENSITY)
    ps = ParticleState.create(jnp.asarray(pos, jnp.float32))
    cp = _contact_params(jnp.float32)
    config, params, state = dry_simulation(shape, props, ps, cp, gravity=(0.0, 0.0, -GRAVITY),
                                           lubrication=lubrication, friction=friction)
    default_capacity = config.contacts.grid.capacity
    config, state, grown = _fit_capacity(state, params, config)
    row = {"n": n, "friction": friction, "lubrication": lubrication, "diameter": D_BED, **info,
           "default_capacity": default_capacity, "capacity_growths": grown,
           "cell_capacity": config.contacts.grid.cell_capacity, "cells": list(config.contacts.grid.cells),
           **pair_counts(state, params, config)}

    def scan(cfg):
        return lambda s, p: advance(s, p, cfg, steps)

    cc = config.contacts
    bare_cfg, bare = dataclasses.replace(config, contacts=None), dataclasses.replace(state, contacts=None)
    radius = bounding_radius(props)
    fns = {"step": (scan(config), (state, params), steps),
           "no_contacts": (scan(bare_cfg), (bare, params), steps),
           "contact_stage": (_contact_stage(cc, steps, False), (state, params), steps),
           "rebuild": (lambda x, r: build_pairs(x, r, cc.grid), (state.particles.position, radius), 1),
           "rebuild_remap": (_rebuild(cc), (state.particles.position, radius, state.contacts), 1)}
    cases = {}
    for name, (fn, args, k) in fns.items():
        compiled, row[f"{name}_compile_s"] = _compile(fn, args)
        cases[name] = (compiled, args, k)
    row["compile_s"] = row["step_compile_s"]
    row.update({f"{name}_ms": ms for name, ms in _measure(cases, repeats).items()})
    out = cases["step"][0](state, params)
    row["overflow_after"] = bool(out.contacts.pairs.overflow)
    row["rebuilds_in_run"] = int(out.contacts.rebuilds - state.contacts.rebuilds)
    row["max_speed_after"] = float(jnp.max(jnp.linalg.norm(out.particles.velocity, axis=-1)))
    per_s = 1e3 / row["step_ms"]
    row.update(listed_per_s=row["listed"] * per_s, active_per_s=row["active"] * per_s,
               slots_per_s=row["slots"] * per_s,
               ns_per_listed_pair=(row["step_ms"] - row["no_contacts_ms"]) * 1e6 / max(row["listed"], 1))
    return row


def coupled_case(n, steps, repeats, kind="grow") -> dict:
    """Fluid-only, fluid + IBM and full (with contacts) step of a bed of n spheres in 64×64×112."""
    pos, _, info = packing(n, lateral=COUPLED_SHAPE[0], kind=kind)
    if pos[:, 2].max() + 0.5 * D_BED > COUPLED_SHAPE[2]:
        raise ValueError(f"a bed of {n} spheres is taller than the {COUPLED_SHAPE} domain")
    base = Config(COUPLED_SHAPE, collision=Regularized(), boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(TAU, gravity=(0.0, 0.0, -GRAVITY))
    state = initial_state(base)

    def scan(config):
        return lambda s, p: lax.scan(lambda s, _: (step(s, p, config), None), s, None, length=steps)[0]

    row = {"n": n, "shape": list(COUPLED_SHAPE), "diameter": D_BED, "bed_height": float(pos[:, 2].max() + 0.5 * D_BED),
           **{k: v for k, v in info.items() if k != "shape"}}
    fluid_case = (scan(base), (state, params))
    props = ParticleProperties.create([0] * n, D_BED, density=DENSITY)
    bodies = ParticleState.create(jnp.asarray(pos, jnp.float32))
    config, params, state = add_particles(base, params, state, props, bodies)
    row["markers"] = int(params.markers.owner.shape[0])
    ibm_case = (scan(config), (state, params))
    config, params, state = add_contacts(config, params, state, _contact_params(jnp.float32))
    config, state, row["capacity_growths"] = _fit_capacity(state, params, config)
    row.update(pair_counts(state, params, config))
    fns = {"fluid": fluid_case, "ibm": ibm_case, "full": (scan(config), (state, params)),
           "contact_stage": (_contact_stage(config.contacts, steps, True), (state, params))}
    cases = {}
    for name, (fn, args) in fns.items():
        compiled, row[f"{name}_compile_s"] = _compile(fn, args)
        cases[name] = (compiled, args, steps)
    row.update({f"{name}_ms": ms for name, ms in _measure(cases, repeats).items()})
    row["overflow_after"] = bool(cases["full"][0](state, params).contacts.pairs.overflow)
    fluid = row["fluid_ms"]
    row.update(ibm_share=(row["ibm_ms"] - fluid) / fluid, contact_share=row["contact_stage_ms"] / fluid,
               contact_share_by_difference=(row["full_ms"] - row["ibm_ms"]) / fluid,
               full_over_fluid=row["full_ms"] / fluid, mlups_fluid=math.prod(COUPLED_SHAPE) / fluid / 1e3,
               target_met=row["contact_stage_ms"] <= 0.5 * fluid)
    return row


def markdown(report) -> str:
    """The report as Markdown tables."""
    lines = []
    if report["dry"]:
        lines += [f"\nDry contact step, spheres d = {D_BED:g} Δx at φ ≈ {PHI}, periodic x, y, walls z, gravity on; "
                  f"ms per step (median of {report['repeats']} × {report['steps']} steps), {report['device']}", "",
                  "| N | friction + lub. | listed pairs | slots | active (δ < δ₀) | lubricated (δ < δ_d) | step |"
                  " no-contact step | contact stage | rebuild | listed pairs/s | active contacts/s | compile s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["dry"]:
        lines.append(f"| {r['n']} | {'on' if r['friction'] else 'off'} | {r['listed']} | {r['slots']} | "
                     f"{r['active']} | {r['lubricated']} | {r['step_ms']:.2f} | {r['no_contacts_ms']:.3f} | "
                     f"{r['contact_stage_ms']:.2f} | {r['rebuild_ms']:.2f} | {r['listed_per_s']:.3g} | "
                     f"{r['active_per_s']:.3g} | {r['compile_s']:.1f} |")
    if report.get("physics_off_saving") is not None:
        lines.append(f"\nFriction + lubrication off at N = {report['dry'][0]['n']}: the step takes "
                     f"{report['physics_off_saving']:.2f} × the full-physics step")
    c = report.get("coupled")
    if c:
        lines += [f"\nCoupled step, {c['n']} spheres d_b = {D_BED:g} Δx ({c['markers']} markers, {c['listed']} "
                  f"listed pairs, {c['active']} active), {'×'.join(map(str, c['shape']))} D3Q19 regularized float32; "
                  f"ms per step (median of {report['repeats']} × {report['steps']} steps)", "",
                  "| fluid only | fluid + IBM | full (with contacts) | contact stage alone | IBM share of fluid "
                  "| contact share of fluid | (full − IBM) / fluid | target ≤ 0.5 |",
                  "|---|---|---|---|---|---|---|---|",
                  f"| {c['fluid_ms']:.1f} | {c['ibm_ms']:.1f} | {c['full_ms']:.1f} | {c['contact_stage_ms']:.2f} | "
                  f"{c['ibm_share']:.2f} | {c['contact_share']:.3f} | {c['contact_share_by_difference']:.2f} | "
                  f"{'met' if c['target_met'] else 'missed'} |"]
    return "\n".join(lines)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench contacts", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[1000, 5000, 20000], help="dry-run sphere counts")
    p.add_argument("--steps", type=int, default=5, help="steps per timed call")
    p.add_argument("--repeats", type=int, default=3, help="timed calls; the median is quoted")
    p.add_argument("--skip-coupled", action="store_true", help="leave out the coupled 64×64×112 bed")
    p.add_argument("--skip-dry", action="store_true", help="only the coupled bed")
    p.add_argument("--skip-variant", action="store_true", help="leave out the frictionless, lubrication-free run")
    p.add_argument("--bed-spheres", type=int, default=4850, help="spheres of the coupled bed")
    p.add_argument("--packing", choices=("grow", "lattice"), default="grow")
    p.add_argument("--out", "--json", dest="out", help="write the JSON report here")
    p.add_argument("--markdown", help="also write the Markdown tables here")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    report = {"benchmark": "contacts", "device": str(jax.devices()[0]), "jax": jax.__version__,
              "python": platform.python_version(), "dtype": "float32", "steps": args.steps, "repeats": args.repeats,
              "parameters": {"diameter": D_BED, "phi": PHI, "density_ratio": DENSITY, "gravity": GRAVITY,
                             "tau": TAU, "friction": FRICTION}}
    sizes = [] if args.skip_dry else sorted(args.sizes)
    beds = {n: packing(n, kind=args.packing) for n in sizes}
    report["dry"] = [dry_case(n, args.steps, args.repeats, bed=beds[n]) for n in sizes]
    report["physics_off_saving"] = None
    if sizes and not args.skip_variant:
        bare = dry_case(sizes[0], args.steps, args.repeats, friction=False, lubrication=False, bed=beds[sizes[0]])
        report["dry"].insert(1, bare)
        report["physics_off_saving"] = bare["step_ms"] / report["dry"][0]["step_ms"]
    report["coupled"] = None if args.skip_coupled else coupled_case(args.bed_spheres, args.steps, args.repeats,
                                                                    args.packing)
    report["wall_s"] = time.perf_counter() - t0
    return publish(report, markdown(report), args.out, args.markdown)


if __name__ == "__main__":
    main()
