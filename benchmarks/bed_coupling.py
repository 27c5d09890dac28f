"""The coupled step of a Derksen scene against its fluid-only step, at several bed coupling settings.

    python benchmarks/bed_coupling.py [--scene reduced_base_case] [--settings 0.6/4 1.0/4 0.6/2 1.0/2]
                                      [--steps 10] [--repeats 7] [--bed-cache DIR] [--json out.json]

Each setting "h/n" gives the bed group marker spacing h (cells) and n solid-fraction sub-samples per cell
axis (`[numerics.groups.bed]`); the intruder keeps the scene's own. Every setting and the fluid-only step
of the same lattice (no particles, no contacts) are compiled first as jitted scans of `--steps` steps and
then timed in turn, `--repeats` times, so a drift of the machine's speed hits them alike; the ratio is the
median over repeats of step / fluid-only step. Compile time is excluded. Prints a Markdown table and
writes JSON (ms per step, medians).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np


def main(argv=None) -> dict:
    import jax
    from jax import lax

    from jaxbed.bench.coupled import interleaved_ms
    from jaxbed.bench.tradeoff import bed_marker_overrides
    from jaxbed.build import build
    from jaxbed.scene import load_scene
    from jaxbed.state import initial_state
    from jaxbed.step import step

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="reduced_base_case")
    p.add_argument("--settings", nargs="+", default=["0.6/4", "1.0/4", "0.6/2", "1.0/2"])
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--bed-cache", help="folder of the cached beds (default: the scenes' cache)")
    p.add_argument("--json")
    args = p.parse_args(argv)

    def scan(config):
        return jax.jit(lambda s, q: lax.scan(lambda s, _: (step(s, q, config), None), s, None, length=args.steps)[0])

    cache = [f"run.bed_cache='{args.bed_cache}'"] if args.bed_cache else []
    calls, rows = {}, {}
    for setting in args.settings:
        sim = build(load_scene(args.scene, bed_marker_overrides(setting) + cache))
        if "fluid" not in calls:
            fluid = dataclasses.replace(sim.config, particles=None, contacts=None)
            calls["fluid"] = (scan(fluid), (initial_state(fluid), sim.params))
        calls[setting] = (scan(sim.config), (sim.state, sim.params))
        rows[setting] = {"setting": setting, "markers": int(sim.params.markers.owner.shape[0]),
                         "particles": sim.config.particles.n_particles}
    ms = interleaved_ms(list(calls.values()), args.steps, args.repeats)  # (repeats, calls), compiled first
    times = dict(zip(calls, ms.T))
    fluid_ms = times["fluid"]
    for setting, row in rows.items():
        row.update(step_ms=float(np.median(times[setting])), ratio=float(np.median(times[setting] / fluid_ms)))
    report = {"benchmark": "bed_coupling", "scene": args.scene, "fluid_ms": float(np.median(fluid_ms)),
              "steps": args.steps, "repeats": args.repeats, "device": str(jax.devices()[0]), "jax": jax.__version__,
              "rows": list(rows.values())}
    print(f"{args.scene}: fluid-only step {report['fluid_ms']:.2f} ms (median), {report['device']}")
    print("| bed spacing/sub-samples | markers | step ms | step / fluid step |\n|---|---|---|---|")
    for r in report["rows"]:
        print(f"| {r['setting']} | {r['markers']} | {r['step_ms']:.2f} | {r['ratio']:.2f} |")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
