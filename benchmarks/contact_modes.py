"""The two contact modes side by side: force against overlap, lubrication against the analytic Nguyen–Ladd
law, the force at a fixed gap against a lateral offset, the static compression under one bed particle's net
weight, and the cost of one contact evaluation.

    python benchmarks/contact_modes.py [--d 6] [--out contact_modes.json] [--quick] [--lateral-only]
    python benchmarks/contact_modes.py --coupled reduced_base_case --bed-cache DIR [--out f.json]

Lattice units, float64, no fluid (the contact kernels alone). The stiffness is the paper's weight rule
for a sphere of diameter d, ρ_b/ρ = 1.1 and the base case's gravity scaled to d (k compresses ONE spring
by 0.6 δ₀ under the net weight W); `--quick` uses fewer gaps and a smaller bed for the cost.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxbed.contacts import ContactParams, paper_stiffness
from jaxbed.contacts.assemble import contact_loads  # noqa: E402
from jaxbed.fluid.boundary import Periodic  # noqa: E402
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState  # noqa: E402
from jaxbed.particles import quaternion as quat  # noqa: E402
from jaxbed.state import State  # noqa: E402
from jaxbed.step import step  # noqa: E402
from jaxbed.system import dry_simulation  # noqa: E402

F64 = jnp.float64
MODES = ("analytic", "marker_pair")
LATERAL_FRACTIONS = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 1.0)  # lateral offsets of `lateral_offsets`


def _loads(kinds, d, ell, x, q, v, cp, mode, walls=()):
    props = ParticleProperties.create(kinds, d, ell, density=1.1, dtype=F64)
    ps = ParticleState.create(x, quaternion=q, velocity=v, dtype=F64)
    bounds = (Periodic(), Periodic(), Periodic()) if not walls else None
    c, p, s = dry_simulation((40.0, 40.0, 60.0), props, ps, cp, boundaries=bounds, precision="float64",
                             walls=None if walls else (), mode=mode)
    return np.asarray(contact_loads(s.particles, props, p.contacts, s.contacts, c.contacts)[0])


def pair_configurations(d):
    """name -> (kinds, diameters, lengths, positions(gap), orientation quaternions, body that is pushed): the
    second body's surface `gap` above the first's along z (for the cylinder: side or end face down)."""
    r = 0.5 * d
    up = np.array([1.0, 0.0, 0.0, 0.0])
    lying = np.asarray(quat.from_axis_angle(jnp.array([1.0, 0.0, 0.0]), math.pi / 2))
    c_d, c_l = 2 * d, 4 * d  # an alien-like cylinder (d_a = 2 d_b, ℓ = 4 d_a / 2)
    return {
        "sphere-sphere": ([SPHERE, SPHERE], [d, d], [0, 0], lambda g: [[20, 20, 20], [20, 20, 20 + d + g]], [up, up]),
        "sphere-wall": ([SPHERE], [d], [0], lambda g: [[20, 20, r + g]], [up]),
        "sphere-cylinder side": ([CYLINDER, SPHERE], [c_d, d], [c_l, 0],
                                 lambda g: [[20, 20, 20], [20, 20, 20 + 0.5 * c_d + r + g]], [lying, up]),
        "sphere-cylinder end": ([CYLINDER, SPHERE], [c_d, d], [c_l, 0],
                                lambda g: [[20, 20, 20], [20, 20, 20 + 0.5 * c_l + r + g]], [up, up]),
        "cylinder-cylinder (bed, cap on cap)": ([CYLINDER, CYLINDER], [(2 / 3) ** (1 / 3) * d] * 2,
                                               [(2 / 3) ** (1 / 3) * d] * 2,
                                               lambda g: [[20, 20, 20], [20, 20, 20 + (2 / 3) ** (1 / 3) * d + g]],
                                               [up, up]),
    }


def force_curves(d, k, gaps):
    cp = ContactParams.create(stiffness=k, friction=0.0, viscosity=0.0, dtype=F64)
    out = {}
    for name, (kinds, dia, ell, pos, q) in pair_configurations(d).items():
        wall = name.endswith("wall")
        rows = []
        for g in gaps:
            x = np.asarray(pos(g), float)
            f = {m: float(_loads(kinds, dia, ell, x, np.stack(q), np.zeros_like(x), cp, m, walls=wall)[-1, 2])
                 for m in MODES}
            rows.append({"gap": g, **f})
        out[name] = rows
    return out


def lateral_offsets(d, k, gap, fractions):
    """Force at a fixed surface gap as the upper body moves sideways, per mode: the sphere on a sphere moved
    around it (its centre at lateral offset x = f·d from the lower one's axis, centre distance d + gap kept),
    and the sphere over the alien-like cylinder's side moved along the cylinder's axis (y = f·ℓ/2, the
    end at f = 1). Returns the force along the centre line (the normal), its magnitude and the angle between
    the force and the normal, in degrees."""
    cp = ContactParams.create(stiffness=k, friction=0.0, viscosity=0.0, dtype=F64)
    configs = pair_configurations(d)
    out = {}
    for name, axis_len in (("sphere-sphere", None), ("sphere-cylinder side", 4 * d)):
        kinds, dia, ell, pos, q = configs[name]
        rows = []
        for frac in fractions:
            x = np.asarray(pos(gap), float)
            if axis_len is None:
                dist = d + gap
                off = frac * d
                x[1] = x[0] + [off, 0.0, math.sqrt(dist**2 - off**2)]
                normal = (x[1] - x[0]) / dist
            else:
                x[1, 1] += frac * 0.5 * axis_len  # the lying cylinder's axis is along y
                normal = np.array([0.0, 0.0, 1.0])
            row = {"fraction": frac}
            for m in MODES:
                f = _loads(kinds, dia, ell, x, np.stack(q), np.zeros_like(x), cp, m)[-1]
                mag = float(np.linalg.norm(f))
                along = float(f @ normal)
                angle = math.degrees(math.acos(max(-1.0, min(1.0, along / mag)))) if mag > 0 else float("nan")
                row[m] = {"normal": along, "magnitude": mag, "angle_deg": angle}
            rows.append(row)
        out[name] = rows
    return out


def lubrication_ratio(d, gaps, nu=0.01, speed=1e-3):
    """Lubrication force on the upper sphere approaching at `speed`, marker-pair over analytic, spring off
    (gaps above δ₀)."""
    cp = ContactParams.create(stiffness=1e-12, friction=0.0, viscosity=nu, dtype=F64)
    rows = []
    for name in ("sphere-sphere", "sphere-wall"):
        kinds, dia, ell, pos, q = pair_configurations(d)[name]
        for g in gaps:
            x = np.asarray(pos(g), float)
            v = np.zeros_like(x)
            v[-1, 2] = -speed
            f = {m: float(_loads(kinds, dia, ell, x, np.stack(q), v, cp, m, walls=name.endswith("wall"))[-1, 2])
                 for m in MODES}
            rows.append({"pair": name, "gap": g, **f, "ratio": f["marker_pair"] / f["analytic"]})
    return rows


def resting_compression(d, k, weight, n_orient=8, seed=0):
    """Compression δ₀ − δ of a sphere's surface resting on a wall under its net weight W: the analytic mode
    has one spring (W/k); the marker mode, the deepest marker's, over random orientations of the sphere."""
    cp = ContactParams.create(stiffness=k, friction=0.0, viscosity=0.0, dtype=F64)
    rng = np.random.default_rng(seed)
    out = {"analytic": weight / k, "marker_pair": []}
    for _ in range(n_orient):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        lo, hi = 0.5 * d - 0.5, 0.5 * d + 0.1
        for _ in range(40):  # bisection of the wall force = W in the centre height (orientation held)
            mid = 0.5 * (lo + hi)
            f = _loads([SPHERE], [d], [0], np.array([[20, 20, mid]]), q[None], np.zeros((1, 3)), cp, "marker_pair",
                       walls=True)[0, 2]
            lo, hi = (mid, hi) if f > weight else (lo, mid)
        from jaxbed.contacts.marker_pairs import contact_template

        pts = contact_template(SPHERE, d, 0.0, 0.6)[0] @ np.asarray(quat.to_matrix(jnp.asarray(q))).T
        out["marker_pair"].append(0.1 - (0.5 * (lo + hi) + pts[:, 2].min()))
    return out


def contact_cost(d, n_side, repeats=5, steps=5):
    """Median time of `steps` dry steps of a cubic lattice of n_side³ touching spheres (gap 0.05) in each mode."""
    k = 1.0
    cp = ContactParams.create(stiffness=k, friction=0.25, viscosity=0.01, dtype=jnp.float32)
    pitch = d + 0.05
    g = np.arange(n_side) * pitch + 0.5 * pitch
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    n = len(x)
    out = {}
    for mode in MODES:
        props = ParticleProperties.create([SPHERE] * n, d, density=1.1)
        ps = ParticleState.create(x)
        L = n_side * pitch
        c, p, s = dry_simulation((L, L, L), props, ps, cp, boundaries=(Periodic(),) * 3, walls=(), mode=mode)
        run = jax.jit(lambda s: jax.lax.fori_loop(0, steps, lambda _, s: step(s, p, c), s))
        jax.block_until_ready(run(s))
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(run(s))
            times.append((time.perf_counter() - t) / steps)
        out[mode] = {"spheres": n, "pairs": int(s.contacts.pairs.count), "median_s_per_step": float(np.median(times)),
                     "markers_per_pair": None if c.contacts.markers is None else c.contacts.markers.markers_per_pair}
    return out


def coupled_cost(scene_name, cache, steps=20, repeats=3):
    """Median seconds per coupled step of a built-in scene in each contact mode (float32, the scene's own
    settings; the bed from `cache`), and the fluid-only step of the same lattice for scale."""
    from jaxbed.build import build
    from jaxbed.rollout import advance
    from jaxbed.scene import load_scene

    out = {}
    for mode in MODES + ("fluid only",):
        sets = [f"run.bed_cache='{cache}'", f"numerics.contact_mode='{'analytic' if mode == 'fluid only' else mode}'"]
        sim = build(load_scene(scene_name, sets))
        config, params, state = sim.config, sim.params, sim.state
        if mode == "fluid only":
            config = dataclasses.replace(config, particles=None, contacts=None)
            state = State(f=state.f, step=state.step)
        run = jax.jit(lambda s, p: advance(s, p, config, steps))
        jax.block_until_ready(run(state, params))
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(run(state, params))
            times.append((time.perf_counter() - t) / steps)
        out[mode] = {"median_s_per_step": float(np.median(times)), "repeats": repeats, "steps": steps}
        if config.contacts is not None and config.contacts.markers is not None:
            m = config.contacts.markers
            out[mode].update(markers_per_pair=m.markers_per_pair, big_markers=list(m.big_markers),
                             active_capacity=m.active_capacity)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--d", type=float, default=6.0, help="bed sphere diameter [cells] (default 6)")
    ap.add_argument("--out", default="contact_modes.json")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--lateral-only", action="store_true", help="only the force against a lateral offset")
    ap.add_argument("--coupled", metavar="SCENE", help="only the coupled step cost of this built-in scene per mode")
    ap.add_argument("--bed-cache", default="bed-cache", help="bed cache folder for --coupled")
    a = ap.parse_args(argv)
    if a.coupled:
        result = {"scene": a.coupled, "coupled": coupled_cost(a.coupled, a.bed_cache, 5 if a.quick else 20),
                  "machine": "2-core CPU (jax CPU backend)", "jax": jax.__version__}
        with open(a.out, "w") as fh:
            json.dump(result, fh, indent=1)
        print(json.dumps(result["coupled"], indent=1))
        return
    d = a.d
    g = 3.36e-4 * 6.0 / d  # the base case's g at 6 cells per d_b, scaled so that W ∝ d³ g keeps Ar
    k = paper_stiffness(d, 1.1, g)
    weight = (1.1 - 1.0) * math.pi / 6 * d**3 * g
    gaps = [0.08, 0.05, 0.0] if a.quick else [0.09, 0.08, 0.06, 0.04, 0.02, 0.0, -0.02, -0.05]
    t0 = time.perf_counter()
    if a.lateral_only:
        result = {"d_cells": d, "stiffness": k, "lateral": lateral_offsets(d, k, 0.05, LATERAL_FRACTIONS),
                  "machine": "2-core CPU (jax CPU backend)", "jax": jax.__version__,
                  "wall_s": time.perf_counter() - t0}
        with open(a.out, "w") as fh:
            json.dump(result, fh, indent=1)
        print(json.dumps(result["lateral"], indent=1))
        return
    result = {"d_cells": d, "stiffness": k, "weight": weight,
              "force_curves": force_curves(d, k, gaps),
              "lateral": lateral_offsets(d, k, 0.05, (0.0, 0.5, 1.0) if a.quick else LATERAL_FRACTIONS),
              "lubrication": lubrication_ratio(d, [0.8, 0.5, 0.2] if a.quick else [0.9, 0.7, 0.5, 0.3, 0.2, 0.15]),
              "resting_compression": resting_compression(d, k, weight, 2 if a.quick else 8),
              "cost": contact_cost(d, 3 if a.quick else 5, 3 if a.quick else 5),
              "machine": "2-core CPU (jax CPU backend)", "jax": jax.__version__}
    result["wall_s"] = time.perf_counter() - t0
    with open(a.out, "w") as fh:
        json.dump(result, fh, indent=1)
    for name, rows in result["force_curves"].items():
        print(name)
        for r in rows:
            ratio = r["marker_pair"] / r["analytic"] if r["analytic"] else float("nan")
            print(f"  gap {r['gap']:+.3f}: analytic {r['analytic']:.4g}  marker_pair {r['marker_pair']:.4g}  ({ratio:.3g}x)")
    for name, rows in result["lateral"].items():
        print(f"{name}, gap 0.05, lateral offset (fraction):")
        for r in rows:
            mp, an = r["marker_pair"], r["analytic"]
            print(f"  {r['fraction']:.2f}: analytic {an['normal']:.4g}  marker_pair {mp['normal']:.4g} "
                  f"({mp['normal'] / an['normal'] if an['normal'] else float('nan'):.3g}x), "
                  f"force {mp['angle_deg']:.1f} deg off the normal")
    print("lubrication (marker_pair / analytic):", [(r["pair"], r["gap"], round(r["ratio"], 2))
                                                 for r in result["lubrication"]])
    rc = result["resting_compression"]
    print(f"resting compression / δ₀: analytic {rc['analytic'] / 0.1:.3g}; marker_pair "
          f"{np.min(rc['marker_pair']) / 0.1:.3g}–{np.max(rc['marker_pair']) / 0.1:.3g} over orientations")
    print("cost:", result["cost"])
    print(f"wrote {a.out} ({result['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
