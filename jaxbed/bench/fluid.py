"""Fluid benchmark: MLUPS of the jaxbed step against this machine's memory-bandwidth roofline.

    jaxbed bench fluid [--sizes 64 96 128] [--collisions bgk regularized]
                       [--precisions float32 float64] [--repeats 5] [--json out.json]

Each precision runs in its own subprocess (float64 needs JAX_ENABLE_X64 before jax is imported; the
library itself never sets it). Per case: compile time apart, then ≥ 5 timed repeats of a jitted
`lax.scan` of n steps forced with `block_until_ready`; the median is quoted. In the same run: the
memory bandwidth (a large numpy copy, read + write bytes) and a baseline — a plain collide-then-roll
BGK on a (19, n, n, n) array — so ratios stay meaningful on a noisy machine.

Roofline: one update reads and writes Q populations, 2·Q·(4 or 8) bytes per node.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..config import Config
from ..fluid.collision import make_collision
from ..lattice import D3Q19 as L
from ..params import Params
from ..state import initial_state
from ..step import step


def memory_bandwidth(gib: float = 1.0, repeats: int = 7) -> dict:
    """GB/s of np.copyto on `gib` GiB arrays (bytes read + bytes written), median and max."""
    n = int(gib * 2**30 // 8)
    a, b = np.ones(n), np.empty(n)
    np.copyto(b, a)
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        np.copyto(b, a)
        rates.append(2 * a.nbytes / (time.perf_counter() - t) / 1e9)
    return {"median_GBps": float(np.median(rates)), "max_GBps": float(np.max(rates)), "array_GiB": gib}


def _plain_bgk_step(f, omega):
    """Baseline: collide (BGK, unrolled moments) then stream with jnp.roll, raw populations."""
    c, w = L.c, L.w
    rho = sum(f[q] for q in range(L.q))
    u = [sum(int(c[q, a]) * f[q] for q in range(L.q) if c[q, a]) / rho for a in range(3)]
    usq = u[0] ** 2 + u[1] ** 2 + u[2] ** 2
    out = []
    for q in range(L.q):
        cu = sum(int(c[q, a]) * u[a] for a in range(3) if c[q, a])
        feq = w[q] * rho * (1 + 3 * cu + 4.5 * cu * cu - 1.5 * usq)
        post = f[q] - omega * (f[q] - feq)
        for a in range(3):
            if c[q, a]:
                post = jnp.roll(post, int(c[q, a]), axis=a)
        out.append(post)
    return jnp.stack(out)


def _time_case(fn, args, n_cells, repeats, target_s=1.0):
    """(compile_s, median MLUPS, all MLUPS, steps) of `fn(*args, n_steps)`, n_steps chosen for ≈ target_s."""
    compiled = jax.jit(fn, static_argnums=2).lower(*args, 1).compile()
    jax.block_until_ready(compiled(*args))
    t1 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    one = time.perf_counter() - t1
    steps = int(max(5, min(2000, target_s / max(one, 1e-6))))
    t = time.perf_counter()
    compiled = jax.jit(fn, static_argnums=2).lower(*args, steps).compile()
    compile_s = time.perf_counter() - t
    out = jax.block_until_ready(compiled(*args))
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(compiled(*args))
        rates.append(n_cells * steps / (time.perf_counter() - t) / 1e6)
    del out
    return compile_s, float(np.median(rates)), rates, steps


def measure_cases(sizes, precision: str, collisions, repeats: int = 5, baseline: bool = True) -> list[dict]:
    """MLUPS of the jaxbed fluid step (and of the plain-roll baseline) on periodic n³ lattices, one dict per
    (size, collision). float64 needs JAX_ENABLE_X64 set before jax is imported."""
    results = []
    for n in sizes:
        shape = (n, n, n)
        dtype = jnp.float32 if precision == "float32" else jnp.float64
        bytes_per_node = 2 * 19 * jnp.dtype(dtype).itemsize
        cases = [("jaxbed", name) for name in collisions]
        if baseline:
            cases.append(("baseline_plain_roll", "bgk"))
        for impl, coll in cases:
            if impl == "jaxbed":
                config = Config(shape, collision=make_collision(coll), precision=precision)
                params = Params.create(0.6, dtype=dtype)
                state0 = initial_state(config)

                def run(s, p, n_steps, config=config):
                    return lax.scan(lambda s, _: (step(s, p, config), None), s, None, length=n_steps)[0].f

                fn_args = (state0, params)
            else:
                f0 = jnp.broadcast_to(jnp.asarray(np.array([1 / 3] + [1 / 18] * 6 + [1 / 36] * 12), dtype)
                                      [:, None, None, None], (19, *shape)) + 0
                omega = jnp.asarray(1 / 0.6, dtype)

                def run(f, om, n_steps):
                    return lax.scan(lambda f, _: (_plain_bgk_step(f, om), None), f, None, length=n_steps)[0]

                fn_args = (f0, omega)
            compile_s, median, rates, steps = _time_case(run, fn_args, n**3, repeats)
            results.append({"implementation": impl, "collision": coll, "precision": precision, "size": n,
                            "mlups_median": median, "mlups_min": min(rates), "mlups_max": max(rates),
                            "compile_s": compile_s, "steps": steps, "repeats": repeats,
                            "bytes_per_node": bytes_per_node, "device": str(jax.devices()[0]),
                            "jax": jax.__version__})
            print(f"  {impl:20s} {coll:12s} {precision} {n}^3: {median:7.2f} MLUPS "
                  f"(compile {compile_s:.1f} s, {steps} steps x {repeats})", flush=True)
    return results


def _machine() -> dict:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench fluid", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[64, 96, 128])
    p.add_argument("--collisions", nargs="+", default=["bgk", "regularized"])
    p.add_argument("--precisions", nargs="+", default=["float32", "float64"])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-baseline", dest="baseline", action="store_false")
    p.add_argument("--json", help="write the results here")
    p.add_argument("--worker", dest="precision", help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.precision:  # subprocess: one precision
        res = measure_cases(args.sizes, args.precision, args.collisions, args.repeats, args.baseline)
        with open(args.worker_out, "w") as fh:
            json.dump(res, fh)
        return {}
    bw = memory_bandwidth()
    print(f"memory bandwidth (numpy copy, read + write): median {bw['median_GBps']:.1f} GB/s", flush=True)
    cases = []
    for precision in args.precisions:
        out = f"/tmp/jaxbed_bench_{os.getpid()}_{precision}.json"
        env = dict(os.environ, JAX_ENABLE_X64="1" if precision == "float64" else "0")
        cmd = [sys.executable, "-m", "jaxbed.bench.fluid", "--worker", precision, "--worker-out", out,
               "--sizes", *map(str, args.sizes), "--collisions", *args.collisions, "--repeats", str(args.repeats)]
        if not args.baseline:
            cmd.append("--no-baseline")
        subprocess.run(cmd, env=env, check=True)
        with open(out) as fh:
            cases += json.load(fh)
        os.remove(out)
    for c in cases:
        c["roofline_fraction"] = c["mlups_median"] * 1e6 * c["bytes_per_node"] / (bw["median_GBps"] * 1e9)
    report = {"benchmark": "fluid", "machine": _machine(), "bandwidth": bw, "cases": cases}
    print("\n| impl | collision | precision | size | MLUPS (median) | compile s | roofline |")
    print("|---|---|---|---|---|---|---|")
    for c in cases:
        print(f"| {c['implementation']} | {c['collision']} | {c['precision']} | {c['size']}³ | "
              f"{c['mlups_median']:.2f} | {c['compile_s']:.1f} | {100 * c['roofline_fraction']:.0f} % |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"\nwritten {args.json}")
    return report


if __name__ == "__main__":
    main()
