#!/usr/bin/env python
"""Reference throughput of third-party lattice-Boltzmann codes on this machine.

Measures MLUPS (million lattice-node updates per second) for a D3Q19 BGK/SRT,
fully periodic cubic box, with

* ``xlb``       -- XLB (JAX backend).  Two variants:
                   ``xlb_loop``  : Python loop calling the stepper once per step
                                   (the way XLB's own examples drive it);
                   ``xlb_fused`` : N steps fused into one ``jax.jit`` +
                                   ``lax.fori_loop`` with donated buffers.
* ``lbmpy``     -- lbmpy/pystencils generated C kernel (explicit x86 vector
                   target, OpenMP).  Two variants:
                   ``lbmpy_full``   : periodic ghost-layer sync + stream-collide kernel
                   ``lbmpy_kernel`` : stream-collide kernel only
* ``bandwidth`` -- large numpy copy (1 and 2 threads); GB/s counts read + write.

Each (code, dtype) runs in its own subprocess (XLB flips ``jax_enable_x64``
globally, and a crash in one code must not take the others down).  A missing
package is recorded as ``"unavailable: <reason>"``.

Example::

    /work/benchvenv/bin/python benchmarks/third_party.py --json /tmp/third_party.json
    ... --sizes 64 96 128 --repeats 5 --steps 20 --codes xlb lbmpy bandwidth

``--steps 0`` (default) picks the number of steps per repeat automatically so
that one repeat takes about ``--repeat-seconds`` (at least ``--min-steps``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import traceback

TAU = 0.6
OMEGA = 1.0 / TAU
U_AMPLITUDE = 1e-3  # amplitude of the random initial velocity (lattice units)
SEED = 1234


# --------------------------------------------------------------------------- helpers
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _cpu_snapshot():
    """(busy ticks of the whole machine, all ticks, own process ticks)."""
    try:
        with open("/proc/stat") as fh:
            vals = [int(v) for v in fh.readline().split()[1:]]
    except OSError:
        return None
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
    t = os.times()
    return sum(vals) - idle, sum(vals), (t.user + t.system) * _TICK


def _foreign_load(s0, s1):
    """Fraction of the machine's CPU time used by *other* processes between snapshots.

    This machine may be shared; a value well above ~0.05 means the timing is contaminated."""
    if s0 is None or s1 is None or s1[1] == s0[1]:
        return None
    foreign = (s1[0] - s0[0]) - (s1[2] - s0[2])
    return max(0.0, foreign / (s1[1] - s0[1]))


def foreign_load_now(seconds=1.0):
    s0 = _cpu_snapshot()
    time.sleep(seconds)
    return _foreign_load(s0, _cpu_snapshot())


def wait_idle(max_wait, threshold):
    """Wait (up to max_wait s) until other processes use <= threshold of the CPUs."""
    t0 = time.perf_counter()
    fl = foreign_load_now(1.0)
    while fl is not None and fl > threshold and time.perf_counter() - t0 < max_wait:
        fl = foreign_load_now(1.0)
    return fl


def _time_repeats(args, one_repeat):
    """Run one_repeat() (returns seconds) args.repeats times.

    If other processes were busy meanwhile (foreign CPU > --busy-threshold), wait for
    idle and redo, at most --busy-retries times.  Returns (times, foreign_frac, retries)."""
    for attempt in range(args.busy_retries + 1):
        s0 = _cpu_snapshot()
        times = [one_repeat() for _ in range(args.repeats)]
        fl = _foreign_load(s0, _cpu_snapshot())
        if fl is None or fl <= args.busy_threshold or attempt == args.busy_retries:
            return times, fl, attempt
        print(f"  (other processes used {fl:.0%} CPU; waiting and retrying)", file=sys.stderr, flush=True)
        wait_idle(args.wait_idle, args.busy_threshold)


def _stats(times, nodes, steps, foreign=None):
    mlups = [nodes * steps / t / 1e6 for t in times]
    return {
        "best_mlups": max(mlups),
        "median_mlups": statistics.median(mlups),
        "min_mlups": min(mlups),
        "max_mlups": max(mlups),
        "times_s": times,
        "steps": steps,
        "repeats": len(times),
        "nodes": nodes,
        "foreign_cpu_frac": foreign,
    }


def _auto_steps(args, sec_per_step, even=False):
    if args.steps > 0:
        n = args.steps
    else:
        n = max(args.min_steps, int(round(args.repeat_seconds / max(sec_per_step, 1e-9))))
        n = min(n, args.max_steps)
    if even and n % 2:
        n += 1
    return n


def _version(dist):
    try:
        from importlib.metadata import version

        return version(dist)
    except Exception as exc:  # noqa: BLE001
        return f"unavailable: {type(exc).__name__}"


def machine_info():
    info = {
        "python": sys.version.split()[0],
        "python_executable": sys.executable,
        "platform": platform.platform(),
        "os_cpu_count": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }
    model, flags = None, set()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name") and model is None:
                    model = line.split(":", 1)[1].strip()
                elif line.startswith("flags") and not flags:
                    flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    info["cpu_model"] = model
    info["avx512_flags"] = sorted(f for f in flags if f.startswith("avx512"))
    info["avx2"] = "avx2" in flags
    try:
        with open("/proc/meminfo") as fh:
            info["mem_total_kib"] = int(fh.readline().split()[1])
    except OSError:
        pass
    try:
        out = subprocess.run(["gcc", "--version"], capture_output=True, text=True, timeout=10)
        info["gcc"] = out.stdout.splitlines()[0] if out.stdout else None
    except Exception:  # noqa: BLE001
        info["gcc"] = None
    info["packages"] = {
        d: _version(d)
        for d in ("xlb", "jax", "jaxlib", "warp-lang", "lbmpy", "pystencils", "numpy", "sympy")
    }
    info["loadavg_start"] = os.getloadavg()
    return info


def pick_vector_target():
    """lbmpy target named explicitly (auto-detection is unreliable here)."""
    with open("/proc/cpuinfo") as fh:
        txt = fh.read()
    if "avx512f" in txt:
        return "X86_AVX512"
    if "avx2" in txt:
        return "X86_AVX"  # pystencils' AVX target covers AVX/AVX2
    return "X86_SSE"


# --------------------------------------------------------------------------- XLB
def bench_xlb(args, dtype):
    try:
        import jax
        import jax.numpy as jnp
        import xlb
        from xlb.compute_backend import ComputeBackend
        from xlb.precision_policy import PrecisionPolicy
    except Exception as exc:  # noqa: BLE001
        return {"status": f"unavailable: {type(exc).__name__}: {exc}"}

    pp = PrecisionPolicy.FP32FP32 if dtype == "float32" else PrecisionPolicy.FP64FP64
    vs = xlb.velocity_set.D3Q19(precision_policy=pp, compute_backend=ComputeBackend.JAX)
    xlb.init(velocity_set=vs, default_backend=ComputeBackend.JAX, default_precision_policy=pp)
    out = {"status": "ok", "precision_policy": pp.name, "jax_devices": [str(d) for d in jax.devices()],
           "jax_x64": bool(jax.config.jax_enable_x64), "results": {}}
    jdt = jnp.float32 if dtype == "float32" else jnp.float64
    for n in args.sizes:
        res = _xlb_one_size(args, n, jdt)
        out["results"][str(n)] = res
        print(f"  xlb {dtype} {n}^3: loop {res['xlb_loop']['median_mlups']:.2f}  "
              f"fused {res['xlb_fused']['median_mlups']:.2f} MLUPS", file=sys.stderr, flush=True)
    return out


def _xlb_one_size(args, n, jdt):
    import jax
    import jax.numpy as jnp
    from xlb.compute_backend import ComputeBackend
    from xlb.grid import grid_factory
    from xlb.operator.equilibrium import QuadraticEquilibrium
    from xlb.operator.stepper import IncompressibleNavierStokesStepper

    nodes = n ** 3
    grid = grid_factory((n, n, n), compute_backend=ComputeBackend.JAX)
    # No boundary conditions: XLB's JAX streaming is jnp.roll  =>  fully periodic box.
    stepper = IncompressibleNavierStokesStepper(grid=grid, boundary_conditions=[], collision_type="BGK")

    def initializer(grid_, velocity_set, precision_policy, compute_backend):
        u = U_AMPLITUDE * jax.random.uniform(jax.random.PRNGKey(SEED), (3, n, n, n), dtype=jdt,
                                             minval=-1, maxval=1)
        return QuadraticEquilibrium()(jnp.ones((1, n, n, n), dtype=jdt), u)

    f0, f1, bc_mask, missing_mask = stepper.prepare_fields(initializer=initializer)
    f0.block_until_ready()
    state = [f0, f1]
    del f0, f1
    res = {}

    # ---- variant 1: python loop, one (jitted) stepper call per step, as in XLB's examples
    def loop(steps):
        a, b = state
        t0 = time.perf_counter()
        for i in range(steps):
            a, b = stepper(a, b, bc_mask, missing_mask, OMEGA, i)
            a, b = b, a
        a.block_until_ready()
        state[:] = [a, b]
        return time.perf_counter() - t0

    compile_s = loop(1)  # trace + XLA compile + 1 step
    t0, w = time.perf_counter(), 0
    while w < args.warmup_steps or time.perf_counter() - t0 < 0.3:
        loop(1)
        w += 1
    steps = _auto_steps(args, (time.perf_counter() - t0) / w)
    times, fl, retries = _time_repeats(args, lambda: loop(steps))
    r = _stats(times, nodes, steps, fl)
    r.update(busy_retries=retries, compile_s=compile_s, warmup_steps=w + 1,
             mean_density=float(jnp.mean(jnp.sum(state[0], axis=0))))
    res["xlb_loop"] = r

    # ---- variant 2: the same N steps fused into one XLA program (fori_loop), donated buffers
    impl = stepper.jax_implementation

    def run_n(a, b, bm, mm):
        def body(i, c):
            x, y = impl(c[0], c[1], bm, mm, OMEGA, i)
            return (y, x)

        return jax.lax.fori_loop(0, steps, body, (a, b))

    t0 = time.perf_counter()
    compiled = jax.jit(run_n, donate_argnums=(0, 1)).lower(*state, bc_mask, missing_mask).compile()
    compile_s = time.perf_counter() - t0

    def fused():
        t0 = time.perf_counter()
        a, b = compiled(state[0], state[1], bc_mask, missing_mask)
        a.block_until_ready()
        state[:] = [a, b]
        return time.perf_counter() - t0

    warm_s = fused()  # one full batch as warm-up
    times, fl, retries = _time_repeats(args, fused)
    r = _stats(times, nodes, steps, fl)
    r.update(busy_retries=retries, compile_s=compile_s, warmup_steps=steps, warmup_s=warm_s,
             mean_density=float(jnp.mean(jnp.sum(state[0], axis=0))))
    res["xlb_fused"] = r
    return res


# --------------------------------------------------------------------------- lbmpy
def bench_lbmpy(args, dtype):
    try:
        import lbmpy  # noqa: F401
        from pystencils import Target
    except Exception as exc:  # noqa: BLE001
        return {"status": f"unavailable: {type(exc).__name__}: {exc}"}

    target_name = args.lbmpy_target or pick_vector_target()
    out = {"status": "ok", "target": target_name, "omp_threads": args.threads,
           "method": "SRT (BGK), compressible, zero-centred pdfs (lbmpy default), fzyx layout, "
                     "stream-pull-collide, 1 ghost layer, periodic sync via data handling",
           "results": {}}
    for n in args.sizes:
        res = _lbmpy_one_size(args, n, dtype, getattr(Target, target_name))
        out["results"][str(n)] = res
        print(f"  lbmpy {dtype} {n}^3: full {res['lbmpy_full']['median_mlups']:.1f}  "
              f"kernel {res['lbmpy_kernel']['median_mlups']:.1f} MLUPS", file=sys.stderr, flush=True)
    return out


def _lbmpy_one_size(args, n, dtype, target):
    import numpy as np
    from lbmpy import LBMConfig, LBMOptimisation, LBStencil, Method, Stencil
    from lbmpy.lbstep import LatticeBoltzmannStep
    from pystencils import CreateKernelConfig, Target
    from pystencils.codegen.config import CpuOptions, OpenMpOptions, VectorizationOptions

    nodes = n ** 3
    cfg = CreateKernelConfig(
        target=target,  # named explicitly, e.g. Target.X86_AVX512
        default_dtype=dtype,
        cpu=CpuOptions(
            openmp=OpenMpOptions(enable=True, num_threads=args.threads),
            vectorize=VectorizationOptions(enable=True, assume_inner_stride_one=True, assume_aligned=True),
        ),
    )
    lbm_config = LBMConfig(stencil=LBStencil(Stencil.D3Q19), method=Method.SRT,
                           relaxation_rate=OMEGA, compressible=True)
    lbm_opt = LBMOptimisation(field_layout="fzyx", cse_global=True)
    t0 = time.perf_counter()
    step = LatticeBoltzmannStep(domain_size=(n, n, n), periodicity=(True, True, True),
                                lbm_config=lbm_config, lbm_optimisation=lbm_opt, config=cfg, name="lbm")
    compile_s = time.perf_counter() - t0  # symbolic derivation + C code generation + gcc
    dh = step.data_handling
    kernel = step._lbmKernels[0]
    try:
        code = step.ast.get_c_code()
    except Exception:  # noqa: BLE001
        code = getattr(kernel, "code", "") or ""

    # small random initial velocity, equilibrium pdfs
    vel = dh.cpu_arrays[step.velocity_data_name]
    vel[...] = U_AMPLITUDE * np.random.default_rng(SEED).uniform(-1, 1, size=vel.shape)
    step.set_pdf_fields_from_macroscopic_values()

    src_name, tmp_name = step._pdf_arr_name, step._tmp_arr_name
    a, b = dh.cpu_arrays[src_name], dh.cpu_arrays[tmp_name]
    sync_a = dh.synchronization_function([src_name], "D3Q19", Target.CPU)  # ghost-layer copy of A
    sync_b = dh.synchronization_function([tmp_name], "D3Q19", Target.CPU)  # ... of B
    kw_ab, kw_ba = {src_name: a, tmp_name: b}, {src_name: b, tmp_name: a}

    def full_pair():  # two complete time steps A -> B -> A (same scheme as lbmpy's own time loop)
        sync_a()
        kernel(**kw_ab)
        sync_b()
        kernel(**kw_ba)

    def kernel_pair():  # the stream-collide kernel alone (ghost layers left stale)
        kernel(**kw_ab)
        kernel(**kw_ba)

    res = {}
    for variant, pair in (("lbmpy_full", full_pair), ("lbmpy_kernel", kernel_pair)):
        def rep(k_steps, pair=pair):
            t0 = time.perf_counter()
            for _ in range(k_steps // 2):
                pair()
            return time.perf_counter() - t0  # the C call returns synchronously

        first_s = rep(2)
        t0, w = time.perf_counter(), 0
        while w < args.warmup_steps or time.perf_counter() - t0 < 0.3:
            rep(2)
            w += 2
        steps = _auto_steps(args, (time.perf_counter() - t0) / w, even=True)
        times, fl, retries = _time_repeats(args, lambda steps=steps, rep=rep: rep(steps))
        r = _stats(times, nodes, steps, fl)
        r.update(busy_retries=retries, compile_s=compile_s if variant == "lbmpy_full" else 0.0,
                 first_call_s=first_s, warmup_steps=w + 2)
        if variant == "lbmpy_full":  # sanity check while the ghost layers are still consistent
            step.post_run()  # macroscopic getter kernel on A
            r["mean_density"] = float(np.mean(dh.gather_array(step.density_data_name, ghost_layers=False)))
            r["simd_intrinsics_in_code"] = {k: code.count(k) for k in ("_mm512", "_mm256", "_mm_")}
        res[variant] = r
    res["lbmpy_full"]["sync_s_per_step_est"] = (nodes / (res["lbmpy_full"]["median_mlups"] * 1e6)
                                               - nodes / (res["lbmpy_kernel"]["median_mlups"] * 1e6))
    return res


# --------------------------------------------------------------------------- bandwidth
def bench_bandwidth(args, _dtype=None):
    try:
        import numpy as np
        from concurrent.futures import ThreadPoolExecutor
    except Exception as exc:  # noqa: BLE001
        return {"status": f"unavailable: {type(exc).__name__}: {exc}"}

    nbytes = int(args.bw_gib * 2 ** 30)
    src = np.ones(nbytes // 8, dtype=np.float64)
    dst = np.zeros_like(src)  # touched -> no page faults during timing
    out = {"status": "ok", "array_bytes": nbytes, "results": {}}
    for threads in sorted({1, args.threads}):
        chunks = np.array_split(np.arange(src.size), threads)
        bounds = [(c[0], c[-1] + 1) for c in chunks]
        pool = ThreadPoolExecutor(threads) if threads > 1 else None

        def copy(pool=pool, bounds=bounds):
            if pool is None:
                np.copyto(dst, src)
            else:  # numpy releases the GIL for plain copies
                list(pool.map(lambda lh: np.copyto(dst[lh[0]:lh[1]], src[lh[0]:lh[1]]), bounds))

        copy()

        def one_copy(copy=copy):
            t0 = time.perf_counter()
            copy()
            return time.perf_counter() - t0

        times, foreign, retries = _time_repeats(args, one_copy)
        gbs = [2 * nbytes / t / 1e9 for t in times]  # read + write (write-allocate not counted)
        out["results"][f"copy_{threads}t"] = {
            "median_gbs": statistics.median(gbs), "min_gbs": min(gbs), "max_gbs": max(gbs),
            "times_s": times, "repeats": len(times), "threads": threads, "foreign_cpu_frac": foreign,
            "busy_retries": retries,
        }
        if pool is not None:
            pool.shutdown()
        print(f"  bandwidth copy {threads}t: {statistics.median(gbs):.2f} GB/s", file=sys.stderr, flush=True)
    return out


BENCH = {"xlb": bench_xlb, "lbmpy": bench_lbmpy, "bandwidth": bench_bandwidth}


# --------------------------------------------------------------------------- driver
def run_worker(args):
    code, dtype = args.worker
    dtype = None if dtype == "none" else dtype
    try:
        res = BENCH[code](args, dtype)
    except Exception as exc:  # noqa: BLE001
        res = {"status": f"error: {type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    res["loadavg_end"] = os.getloadavg()
    with open(args.worker_out, "w") as fh:
        json.dump(res, fh)


def forward_args(args):
    fa = ["--sizes", *map(str, args.sizes), "--repeats", str(args.repeats), "--steps", str(args.steps),
          "--min-steps", str(args.min_steps), "--max-steps", str(args.max_steps),
          "--repeat-seconds", str(args.repeat_seconds), "--warmup-steps", str(args.warmup_steps),
          "--threads", str(args.threads), "--bw-gib", str(args.bw_gib),
          "--wait-idle", str(args.wait_idle), "--busy-threshold", str(args.busy_threshold),
          "--busy-retries", str(args.busy_retries)]
    if args.lbmpy_target:
        fa += ["--lbmpy-target", args.lbmpy_target]
    return fa


def _fmt_frac(x):
    return "n/a" if x is None else f"{x:.0%}"


def print_table(report):
    rows = []
    for code, per_dtype in report["codes"].items():
        for dtype, res in per_dtype.items():
            if res.get("status") != "ok":
                rows.append(f"{code:<10} {dtype:<8} {res.get('status')}")
                continue
            if code == "bandwidth":
                for k, v in res["results"].items():
                    rows.append(f"{'bandwidth':<10} {k:<14} {v['median_gbs']:8.2f} GB/s "
                                f"(min {v['min_gbs']:.2f}, max {v['max_gbs']:.2f})  foreign_cpu={_fmt_frac(v.get('foreign_cpu_frac'))}")
                continue
            for size, variants in res["results"].items():
                for variant, v in variants.items():
                    rows.append(f"{variant:<13} {dtype:<8} {size + '^3':<6} {v['median_mlups']:9.2f} "
                                f"[{v['min_mlups']:8.2f},{v['max_mlups']:8.2f}]  steps={v['steps']:<5} "
                                f"compile={v['compile_s']:.2f}s  foreign_cpu={_fmt_frac(v.get('foreign_cpu_frac'))}")
    print("\nvariant       dtype    size   med MLUPS [     min,     max]")
    print("\n".join(rows))
    bw = report["codes"].get("bandwidth", {}).get("n/a", {})
    if bw.get("status") == "ok":
        best = max(v["median_gbs"] for v in bw["results"].values())
        print(f"memory-bound D3Q19 ceiling at {best:.1f} GB/s: float32 {best * 1e3 / 152:.0f} MLUPS "
              f"(152 B/node), float64 {best * 1e3 / 304:.0f} MLUPS (304 B/node)")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[64, 96, 128])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=0, help="steps per repeat; 0 = auto (see --repeat-seconds)")
    p.add_argument("--min-steps", type=int, default=4)
    p.add_argument("--max-steps", type=int, default=2000)
    p.add_argument("--repeat-seconds", type=float, default=1.5)
    p.add_argument("--warmup-steps", type=int, default=2)
    p.add_argument("--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    p.add_argument("--codes", nargs="+", default=["xlb", "lbmpy", "bandwidth"], choices=list(BENCH))
    p.add_argument("--threads", type=int, default=2, help="OpenMP threads (lbmpy) / copy threads")
    p.add_argument("--lbmpy-target", default=None, help="pystencils Target name, e.g. X86_AVX512, X86_AVX")
    p.add_argument("--bw-gib", type=float, default=1.0)
    p.add_argument("--json", default=None)
    p.add_argument("--wait-idle", type=float, default=120,
                   help="wait up to this many s for other processes to go idle (before each code/dtype "
                        "and before a busy retry)")
    p.add_argument("--busy-threshold", type=float, default=0.1,
                   help="foreign CPU fraction above which a timing counts as contaminated")
    p.add_argument("--busy-retries", type=int, default=3)
    p.add_argument("--worker-timeout", type=float, default=1200)
    p.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    p.add_argument("--worker-out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    if args.worker:
        return run_worker(args)

    t_start = time.perf_counter()
    report = {"machine": machine_info(), "config": {
        "tau": TAU, "omega": OMEGA, "lattice": "D3Q19", "collision": "BGK/SRT",
        "boundaries": "fully periodic", "init": f"equilibrium, rho=1, u~U(-{U_AMPLITUDE},{U_AMPLITUDE})",
        **{k: v for k, v in vars(args).items() if k not in ("worker", "worker_out")}}, "codes": {}}
    for code in args.codes:
        report["codes"][code] = {}
        for dtype in (["none"] if code == "bandwidth" else args.dtypes):
            print(f"[{code} {dtype}]", file=sys.stderr, flush=True)
            if args.wait_idle > 0:
                fl = wait_idle(args.wait_idle, args.busy_threshold)
                if fl is not None and fl > args.busy_threshold:
                    print(f"  warning: machine still {fl:.0%} busy with other processes", file=sys.stderr)
            with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tf:
                out_path = tf.name
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", code, dtype,
                   "--worker-out", out_path, *forward_args(args)]
            t0 = time.perf_counter()
            try:
                proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                      timeout=args.worker_timeout)
                sys.stderr.write(proc.stderr[-4000:] if proc.returncode else
                                 "".join(l + "\n" for l in proc.stderr.splitlines() if l.startswith("  ")))
                try:
                    with open(out_path) as fh:
                        res = json.load(fh)
                except (OSError, ValueError):
                    res = {"status": f"error: worker exited rc={proc.returncode}",
                           "stderr_tail": proc.stderr[-3000:]}
            except subprocess.TimeoutExpired:
                res = {"status": f"error: worker timed out after {args.worker_timeout}s"}
            finally:
                if os.path.exists(out_path):
                    os.unlink(out_path)
            res["wall_s"] = time.perf_counter() - t0
            report["codes"][code]["n/a" if dtype == "none" else dtype] = res

    report["machine"]["loadavg_end"] = os.getloadavg()
    report["total_wall_s"] = time.perf_counter() - t_start
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=2)
    print_table(report)
    print(f"\nCPU: {report['machine']['cpu_model']}  cores: {report['machine']['affinity_cores']}  "
          f"total {report['total_wall_s']:.0f}s" + (f"  -> {args.json}" if args.json else ""))


if __name__ == "__main__":
    main()
