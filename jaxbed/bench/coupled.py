"""Coupled-step benchmark: cost of the immersed particles on top of the fluid step.

    jaxbed bench coupled [--size 64] [--counts 0 1 10 100 1000] [--diameter 6] [--marker-spacing 0.6]
                         [--overlap-limit 0.9] [--solid-fraction-samples 4] [--json out.json]

For each particle count: the whole step, the fluid-only step of the same lattice (the baseline)
and the particle stage alone (IBM forcing + hydrodynamic loads + rigid-body update), in ms per step,
plus the cost per marker and the exponent of the particle-stage cost against the marker count. The
three are timed in turn within each repeat (compile time apart), so a drift of the machine's speed
hits them alike; the ratio step / fluid step is the median of the per-repeat ratios. Spheres sit on
a regular lattice (non-overlapping), D3Q19 regularized, float32, periodic; `--cylinder` adds a
one-cylinder case.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..config import Config
from ..fluid import Regularized
from ..params import Params
from ..particles import ParticleProperties, ParticleState
from ..state import initial_state
from ..step import (
    hydrodynamic_loads,
    immersed_boundary_force,
    move_bodies,
    step,
    streamed_fields,
)
from ..system import add_particles


def interleaved_ms(calls, steps, repeats):
    """ms per step of each (fn, args) in `calls`, timed in turn within every repeat: (repeats, len(calls))."""
    for fn, args in calls:
        jax.block_until_ready(fn(*args))
    times = np.empty((repeats, len(calls)))
    for r in range(repeats):
        for i, (fn, args) in enumerate(calls):
            t = time.perf_counter()
            jax.block_until_ready(fn(*args))
            times[r, i] = (time.perf_counter() - t) / steps * 1e3
    return times


def measure_case(n_cells, count, diameter, shape_kind, steps, repeats, marker_spacing=0.6, overlap_limit=0.0,
                 n_sub=4) -> dict:
    """One row: `count` spheres (or cylinders, ℓ = 4d) of diameter `diameter` cells on a regular lattice in a
    periodic n_cells³ box; ms per step of the whole step, the fluid-only step and the particle stage, and
    their ratio (median of the per-repeat ratios)."""
    shape = (n_cells,) * 3
    base = Config(shape, collision=Regularized())
    params = Params.create(0.6, gravity=(0.0, 0.0, -1e-5))
    state = initial_state(base)

    def scan(config):
        return jax.jit(lambda s, p: lax.scan(lambda s, _: (step(s, p, config), None), s, None, length=steps)[0])

    t = time.perf_counter()
    fluid = (scan(base), (state, params))
    row = {"particles": count, "shape": shape_kind, "markers": 0}
    if count == 0:
        fluid_ms = float(np.median(interleaved_ms([fluid], steps, repeats)))
        row.update(fluid_ms=fluid_ms, step_ms=fluid_ms, particle_stage_ms=0.0, ratio=1.0)
        return row
    per_axis = int(np.ceil(count ** (1 / 3)))
    spacing = n_cells / per_axis
    grid = (np.arange(per_axis) + 0.5) * spacing
    pos = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), -1).reshape(-1, 3)[:count]
    length = 4 * diameter if shape_kind == "cylinder" else 0.0
    kind = 1 if shape_kind == "cylinder" else 0
    props = ParticleProperties.create([kind] * count, diameter, length, 1.5)
    config, params, state = add_particles(base, params, state, props,
                                          ParticleState.create(jnp.asarray(pos, jnp.float32)), spacing=marker_spacing,
                                          overlap_limit=overlap_limit, n_sub=n_sub)
    row["markers"] = int(params.markers.owner.shape[0])
    _, drho, u, _ = streamed_fields(state, params, config)

    def stage(s, p):
        def body(carry, _):  # the carry changes every iteration, so nothing is hoisted out of the loop
            field, marker_force, arm = immersed_boundary_force(drho, u, carry, p, config)
            coupling = hydrodynamic_loads(drho, u, field, marker_force, arm, carry, p, config)
            moved, _ = move_bodies(carry, coupling.force, coupling.torque, p, config)
            return type(carry)(carry.f, carry.step, moved, coupling), jnp.sum(field)

        return lax.scan(body, s, None, length=steps)[1]

    times = interleaved_ms([fluid, (scan(config), (state, params)), (jax.jit(stage), (state, params))], steps,
                            repeats)
    row.update(fluid_ms=float(np.median(times[:, 0])), step_ms=float(np.median(times[:, 1])),
               particle_stage_ms=float(np.median(times[:, 2])), ratio=float(np.median(times[:, 1] / times[:, 0])))
    row["wall_s"] = time.perf_counter() - t
    return row


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench coupled", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--counts", type=int, nargs="+", default=[0, 1, 10, 100, 1000])
    p.add_argument("--diameter", type=float, default=6.0)
    p.add_argument("--cylinder", action="store_true", help="also one cylinder (d, ℓ = 4d)")
    p.add_argument("--marker-spacing", type=float, default=0.6, help="IBM marker spacing (Δx; default 0.6)")
    p.add_argument("--overlap-limit", type=float, default=0.0,
                   help="IBM overlap limit θ (ParticleConfig.overlap_limit; default 0 = off)")
    p.add_argument("--solid-fraction-samples", type=int, default=4,
                   help="solid-fraction sub-samples per cell axis (ParticleConfig.n_sub; default 4)")
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json")
    args = p.parse_args(argv)
    opts = (args.steps, args.repeats, args.marker_spacing, args.overlap_limit, args.solid_fraction_samples)
    rows = [measure_case(args.size, n, args.diameter, "sphere", *opts) for n in args.counts]
    if args.cylinder:
        rows.append(measure_case(args.size, 1, args.diameter, "cylinder", *opts))
    print(f"\n{args.size}³ lattice, D3Q19 regularized, float32, d = {args.diameter:g}, marker spacing "
          f"{args.marker_spacing:g}, overlap limit {args.overlap_limit:g}, solid-fraction samples "
          f"{args.solid_fraction_samples}; ms per step (median)")
    print("| particles | shape | markers | step | fluid-only step | particle stage | ratio | µs per marker |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        extra = (r["step_ms"] - r["fluid_ms"]) * 1e3 / r["markers"] if r["markers"] else float("nan")
        print(f"| {r['particles']} | {r['shape']} | {r['markers']} | {r['step_ms']:.2f} | {r['fluid_ms']:.2f} | "
              f"{r['particle_stage_ms']:.2f} | {r['ratio']:.2f} | {extra:.3f} |")
    spheres = [r for r in rows if r["shape"] == "sphere" and r["markers"] > 0]
    exponent = None
    if len(spheres) >= 2:
        m = np.array([r["markers"] for r in spheres], float)
        cost = np.array([max(r["particle_stage_ms"], 1e-6) for r in spheres])
        exponent = float(np.polyfit(np.log(m), np.log(cost), 1)[0])
        print(f"particle-stage cost ∝ markers^{exponent:.2f}")
    report = {"benchmark": "coupled", "size": args.size, "diameter": args.diameter,
              "marker_spacing": args.marker_spacing, "overlap_limit": args.overlap_limit,
              "solid_fraction_samples": args.solid_fraction_samples, "device": str(jax.devices()[0]),
              "jax": jax.__version__, "rows": rows, "stage_exponent": exponent}
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    return report


if __name__ == "__main__":
    main()
