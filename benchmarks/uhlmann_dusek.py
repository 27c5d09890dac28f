"""Validation run: heavy sphere settling, Uhlmann & Dušek (2014) Ga = 144, ρ_p/ρ = 1.5.

    python benchmarks/uhlmann_dusek.py --diameter 12 [--diameter 16] [--steps N] [--height H] [--json out.json]

Reference: steady vertical regime, Re = 185.08 (VALIDATION.md, secondary). Domain 5.34D × 5.34D × 16D
(`--height` in D changes the last), periodic laterally; here periodic in z as well with the net weight
balanced on the fluid (the sphere settles through its own wake once it has fallen one box height — the
run length should stop before that; each chunk prints Re and the distance fallen). Reports the
settling Reynolds number Re = |w| D/ν averaged over the last 10 % of the run, its error and the wall
time. Lattice units throughout: ν from τ, g from Ga = √((ρ_p/ρ − 1) g D³)/ν.
"""

import argparse
import json
import time

import numpy as np

from jaxbed.fluid import Regularized
from jaxbed.reference import UHLMANN_DUSEK_RE as RE_REFERENCE
from jaxbed.rollout import run_steps
from jaxbed.system import one_sphere


def run(diameter, tau, ga=144.0, density=1.5, travel=12.0, max_steps=None, chunk=500, height=16.0):
    nu = (tau - 0.5) / 3
    g = (ga * nu) ** 2 / ((density - 1) * diameter**3)
    lateral = int(round(5.34 * diameter))
    shape = (lateral, lateral, int(round(height * diameter)))
    config, params, state = one_sphere(shape, diameter, (lateral / 2, lateral / 2, shape[2] - 2.0 * diameter), tau=tau,
                                       density=density, gravity=(0, 0, -g), collision=Regularized(),
                                       precision="float32")
    w_expected = RE_REFERENCE * nu / diameter
    n_steps = max_steps or int(travel * diameter / w_expected)
    t0, history, fallen = time.perf_counter(), [], []
    for _ in range(max(1, n_steps // chunk)):
        state = run_steps(state, params, config, chunk)
        history.append(-float(state.particles.velocity[0, 2]))
        fallen.append(float(np.sum(history)) * chunk)  # distance fallen ≈ Σ w · chunk (cells)
        print(f"  D = {diameter:g}: step {len(history) * chunk}, Re = {history[-1] * diameter / nu:.2f}, "
              f"fallen {fallen[-1] / shape[2]:.2f} box heights, {time.perf_counter() - t0:.0f} s", flush=True)
    wall = time.perf_counter() - t0
    tail = np.asarray(history[-max(1, len(history) // 10):])
    re = float(np.mean(tail) * diameter / nu)
    return {"diameter": diameter, "tau": tau, "shape": shape, "steps": len(history) * chunk, "Re": re,
            "Re_reference": RE_REFERENCE, "error": re / RE_REFERENCE - 1, "wall_s": wall,
            "velocity_history": history, "fallen_cells": fallen}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--diameter", type=float, action="append")
    p.add_argument("--tau", type=float, default=0.52)
    p.add_argument("--steps", type=int, help="override the run length (smoke tests)")
    p.add_argument("--height", type=float, default=16.0, help="box height in D (default 16, the reference's)")
    p.add_argument("--json", default="uhlmann_dusek.json")
    args = p.parse_args(argv)
    rows = [run(d, args.tau, max_steps=args.steps, height=args.height) for d in (args.diameter or [12.0, 16.0])]
    for r in rows:
        print(f"D = {r['diameter']:g}: Re = {r['Re']:.2f} (reference {RE_REFERENCE}, error {100 * r['error']:+.1f} %), "
              f"{r['steps']} steps on {r['shape']}, {r['wall_s']:.0f} s")
    with open(args.json, "w") as fh:
        json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
