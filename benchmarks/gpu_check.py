"""One prepared GPU check: fluid roofline, coupled step, the paper's base case and a gradient, in one call.

    python benchmarks/gpu_check.py --out DIR [--mini] [--budget 480] [--parts NAME ...] [--bed-cache DIR]
    python benchmarks/gpu_check.py --out DIR --prepare-bed      (the base case's bed only, on this machine)

Parts, each in its own subprocess with its own time limit (so that a crash, an out-of-memory error or a
hang loses that part only; its error is recorded and the others go on), in this order:

  bandwidth     device memory bandwidth: a jitted x + 1 over a large float32 array (bytes read + written)
  fluid_f32     D3Q19 BGK and regularized fluid step, float32, 256³ and 384³: MLUPS, compile time apart,
                and the fraction of the roofline 2·Q·4 bytes per node at the measured bandwidth
  coupled       256³ lattice with 1000 free spheres of d = 16 cells (≈ 2·10⁶ markers at 0.6Δ), the
                paper's IBM setting (and the cheaper bed setting, markers 1.0Δ, 2 sub-samples):
                step against the fluid-only step of the same lattice, interleaved
  base_case     the paper's base case (`base_case`: 256·256·448, 4850 spheres + the cylinder): the bed
                prepared in the call (dry settling; or read from --bed-cache), then a fixed number of
                steps from the release: time per step against the fluid-only step of the same lattice,
                peak device memory, and the projected time of the scene's whole run
  gradient      reverse-mode gradient (checkpointed steps) of a depth-like loss — the mean height of
                216 settling spheres (d = 8) after 100 coupled steps at 128³ — with respect to the
                spheres' density ratio: time and peak memory against the forward run, and a central
                difference of the same loss for comparison
  fluid_f64     as fluid_f32 in float64, 256³ (JAX_ENABLE_X64 set for its subprocess)

`--mini` runs every part at CPU sizes (32³ lattices, `derksen_mini` for the base case): the rehearsal a
test runs on CI so that a GPU call meets no error a CPU could have found. The results are written to
DIR/gpu_check.json after every part (nothing is lost if the call is cut short), and a short table is
printed last. The base case's bed (4850 spheres settled dry at d_b = 16Δ) is prepared in the call
unless found in the bed cache: `--prepare-bed` builds it beforehand on any machine, and the folder can be
taken along to the GPU machine (a few MB) and named with `--bed-cache`. Anchors in the table: FluidX3D's 17 602 MLUPS in FP32 on an H100 (≈ 80 % of its roofline),
and a coupled step of at most 1.5× the fluid step.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import traceback
from pathlib import Path

# Sizes per part: the GPU check and its CPU rehearsal (--mini).
SIZES = {
    False: {"bandwidth_gib": 4.0, "fluid_f32": (256, 384), "fluid_f64": (256,), "repeats": 5,
            "coupled": {"n_cells": 256, "count": 1000, "diameter": 16.0, "steps": 10, "repeats": 5},
            "base_case": {"scene": "base_case", "steps": 20, "repeats": 3},
            "gradient": {"n_cells": 128, "per_axis": 6, "diameter": 8.0, "steps": 100}},
    True: {"bandwidth_gib": 1 / 16, "fluid_f32": (32,), "fluid_f64": (32,), "repeats": 3,
           "coupled": {"n_cells": 32, "count": 8, "diameter": 6.0, "steps": 3, "repeats": 2},
           "base_case": {"scene": "derksen_mini", "steps": 3, "repeats": 2},
           "gradient": {"n_cells": 24, "per_axis": 2, "diameter": 6.0, "steps": 6}},
}
# Each part's time limit in seconds on the GPU (the rehearsal uses the same limits); all are cut to what
# is left of --budget.
PARTS = {"bandwidth": 40, "fluid_f32": 110, "coupled": 100, "base_case": 200, "gradient": 90, "fluid_f64": 60}
# Nominal HBM bandwidths (GB/s), used for the roofline only where the bandwidth part failed.
NOMINAL_GBPS = {"H100": 3350.0, "H200": 4800.0}
FLUIDX3D_H100_FP32_MLUPS = 17602.0
COUPLED_TARGET_RATIO = 1.5


def _peak_memory() -> dict:
    """Peak memory so far: the device allocator's peak where it reports one (GPU), else the process's
    resident-set peak (CPU)."""
    import jax

    stats = jax.local_devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        return {"peak_GiB": stats["peak_bytes_in_use"] / 2**30, "memory_source": "device peak_bytes_in_use"}
    return {"peak_GiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            "memory_source": "host ru_maxrss (no device allocator statistics)"}


# ------------------------------------------------------------------------------------------ the parts
def part_bandwidth(sizes: dict) -> dict:
    """Device bandwidth of a streaming kernel y = x + 1 (one read, one write per element)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxbed.bench.coupled import interleaved_ms

    n = int(sizes["bandwidth_gib"] * 2**30 // 4)
    x = jnp.ones(n, jnp.float32)
    add = jax.jit(lambda a: a + 1.0)
    seconds = float(np.median(interleaved_ms([(add, (x,))], 1, 10))) / 1e3
    return {"array_GiB": sizes["bandwidth_gib"], "GBps": 2 * 4 * n / seconds / 1e9, "seconds": seconds}


def _fluid(sizes: dict, precision: str) -> dict:
    from jaxbed.bench.fluid import measure_cases

    key = "fluid_f32" if precision == "float32" else "fluid_f64"
    return {"cases": measure_cases(sizes[key], precision, ["bgk", "regularized"], sizes["repeats"], baseline=False)}


def part_fluid_f32(sizes: dict) -> dict:
    return _fluid(sizes, "float32")


def part_fluid_f64(sizes: dict) -> dict:
    return _fluid(sizes, "float64")


def part_coupled(sizes: dict) -> dict:
    """Free spheres on a regular lattice; the paper's IBM setting and the bed setting."""
    from jaxbed.bench.coupled import measure_case
    from jaxbed.ibm.forcing import IBM_OVERLAP_LIMIT

    c = sizes["coupled"]
    rows = []
    for label, spacing, n_sub in (("paper 0.6 / 4", 0.6, 4), ("bed 1.0 / 2", 1.0, 2)):
        row = measure_case(c["n_cells"], c["count"], c["diameter"], "sphere", c["steps"], c["repeats"],
                           marker_spacing=spacing, overlap_limit=IBM_OVERLAP_LIMIT, n_sub=n_sub)
        rows.append({"setting": label, **row})
        print(f"  coupled {label}: {row['markers']} markers, step {row['step_ms']:.2f} ms, fluid "
              f"{row['fluid_ms']:.2f} ms, ratio {row['ratio']:.2f}", flush=True)
    return {"rows": rows, **_peak_memory()}


def part_base_case(sizes: dict, bed_cache: Path) -> dict:
    """The bed prepared (or read), then `steps` coupled steps from the release, and the fluid-only step."""
    import jax
    import numpy as np
    from jax import lax

    from jaxbed.bench.coupled import interleaved_ms
    from jaxbed.build import build, build_config
    from jaxbed.params import Params
    from jaxbed.rollout import advance
    from jaxbed.scene import load_scene
    from jaxbed.state import initial_state
    from jaxbed.step import step

    b = sizes["base_case"]
    t = time.perf_counter()
    scene = load_scene(b["scene"], [f"run.bed_cache={bed_cache}"])
    bed_s = time.perf_counter() - t
    t = time.perf_counter()
    sim = build(scene)
    build_s = time.perf_counter() - t
    n = b["steps"]
    coupled = jax.jit(lambda s, p: advance(s, p, sim.config, n))
    t = time.perf_counter()
    out = jax.block_until_ready(coupled(sim.state, sim.params))
    compile_s = time.perf_counter() - t
    finite = bool(jax.numpy.all(jax.numpy.isfinite(out.particles.position)))
    memory = _peak_memory()
    fluid_config = build_config(scene)
    fluid_params = Params.create(scene.tau, dtype=fluid_config.dtype)
    fluid_state = initial_state(fluid_config)
    fluid = jax.jit(lambda s, p: lax.scan(lambda s, _: (step(s, p, fluid_config), None), s, None, length=n)[0])
    # the coupled and the fluid-only scans timed in turn, so that a drift of the machine hits both alike
    ms = interleaved_ms([(coupled, (sim.state, sim.params)), (fluid, (fluid_state, fluid_params))], n, b["repeats"])
    step_s, fluid_s = (float(v) / 1e3 for v in np.median(ms, axis=0))
    nodes = int(np.prod(scene.shape))
    return {"scene": scene.name, "shape": list(scene.shape), "particles": len(scene.particles),
            "markers": int(sim.params.markers.owner.shape[0]), "bed_prepare_s": bed_s, "build_s": build_s,
            "compile_s": compile_s, "steps": n, "step_s": step_s, "fluid_step_s": fluid_s,
            "ratio": float(np.median(ms[:, 0] / ms[:, 1])), "coupled_mlups": nodes / step_s / 1e6, "finite": finite,
            "run_steps": scene.n_steps, "projected_run_h": scene.n_steps * step_s / 3600, **memory}


def part_gradient(sizes: dict) -> dict:
    """d(mean height)/d(density ratio) of settling spheres through `steps` checkpointed coupled steps."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxbed.bench.coupled import interleaved_ms
    from jaxbed.config import Config
    from jaxbed.fluid import Regularized
    from jaxbed.params import Params
    from jaxbed.particles import ParticleProperties, ParticleState
    from jaxbed.rollout import CheckpointedStep, advance
    from jaxbed.state import initial_state
    from jaxbed.system import add_particles

    g = sizes["gradient"]
    shape = (g["n_cells"],) * 3
    k = g["per_axis"]
    grid = (np.arange(k) + 0.5) * g["n_cells"] / k
    pos = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), -1).reshape(-1, 3)
    base = Config(shape, collision=Regularized())
    params = Params.create(0.6, gravity=(0.0, 0.0, -1e-4))
    props = ParticleProperties.create([0] * len(pos), g["diameter"], 0.0, 1.5)
    config, params, state = add_particles(base, params, initial_state(base), props,
                                          ParticleState.create(jnp.asarray(pos, jnp.float32)))
    n = g["steps"]

    def mean_height(density_ratio):
        p = eqx.tree_at(lambda q: q.particles.density, params, params.particles.density * 0 + density_ratio)
        return jnp.mean(advance(state, p, config, n, CheckpointedStep()).particles.position[:, 2])

    forward = jax.jit(mean_height)
    rho = jnp.float32(1.5)
    t = time.perf_counter()
    value = float(forward(rho))
    forward_compile_s = time.perf_counter() - t
    forward_memory = _peak_memory()  # before the reverse pass has run: the forward run's own peak
    grad = jax.jit(jax.grad(mean_height))
    t = time.perf_counter()
    gradient = float(grad(rho))
    grad_compile_s = time.perf_counter() - t
    grad_memory = _peak_memory()
    seconds = interleaved_ms([(forward, (rho,)), (grad, (rho,))], 1, 3) / 1e3  # (repeats, 2), in turn
    forward_s, grad_s = (float(v) for v in np.median(seconds, axis=0))
    h = 0.05
    central = (float(forward(rho + h)) - float(forward(rho - h))) / (2 * h)
    return {"shape": list(shape), "spheres": len(pos), "markers": int(params.markers.owner.shape[0]), "steps": n,
            "loss": value, "gradient": gradient, "central_difference": central, "finite": bool(np.isfinite(gradient)),
            "forward_s": forward_s, "gradient_s": grad_s, "gradient_over_forward": float(np.median(seconds[:, 1] / seconds[:, 0])),
            "forward_compile_s": forward_compile_s, "gradient_compile_s": grad_compile_s,
            "forward_peak_GiB": forward_memory["peak_GiB"], "gradient_peak_GiB": grad_memory["peak_GiB"],
            "memory_source": grad_memory["memory_source"]}


def run_part(name: str, mini: bool, bed_cache: Path) -> dict:
    """Run one part in this process; returns its result with the device it ran on."""
    import jax

    sizes = SIZES[mini]
    parts = {"bandwidth": part_bandwidth, "fluid_f32": part_fluid_f32, "coupled": part_coupled,
             "base_case": lambda sz: part_base_case(sz, bed_cache), "gradient": part_gradient,
             "fluid_f64": part_fluid_f64}
    result = parts[name](sizes)
    return {"device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind,
            "backend": jax.default_backend(), "jax": jax.__version__, **result}


# ------------------------------------------------------------------------------------------ the driver
def _write(path: Path, report: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(path)


def _roofline(report: dict) -> None:
    """Add the roofline fraction to every fluid case, at the measured bandwidth (else the card's nominal)."""
    parts = report["parts"]
    measured = parts.get("bandwidth", {}).get("GBps")
    for name in ("fluid_f32", "fluid_f64"):
        part = parts.get(name, {})
        kind = part.get("device_kind", "")
        gbps, source = measured, "measured"
        if gbps is None:
            gbps = next((v for k, v in NOMINAL_GBPS.items() if k in kind), None)
            source = "nominal" if gbps else None
        for case in part.get("cases", []):
            if gbps:
                case["roofline_fraction"] = case["mlups_median"] * 1e6 * case["bytes_per_node"] / (gbps * 1e9)
                case["bandwidth_source"] = source


def table(report: dict) -> str:
    """The short summary table printed last."""
    parts = report["parts"]
    lines = [f"gpu_check ({'mini' if report['mini'] else 'full'}), {report.get('device', '?')}, "
             f"{report['wall_s']:.0f} s", "| part | result | anchor |", "|---|---|---|"]
    for name in PARTS:
        p = parts.get(name)
        if p is None:
            lines.append(f"| {name} | not run | |")
            continue
        if "error" in p:
            lines.append(f"| {name} | FAILED after {p.get('wall_s', 0):.0f} s: {p['error'].splitlines()[-1][:90]} | |")
            continue
        if name == "bandwidth":
            lines.append(f"| bandwidth | {p['GBps']:.0f} GB/s ({p['array_GiB']:g} GiB, x + 1) | |")
        elif name.startswith("fluid"):
            for c in p["cases"]:
                roof = f", {100 * c['roofline_fraction']:.0f} % of roofline" if "roofline_fraction" in c else ""
                anchor = (f"FluidX3D H100 FP32 {FLUIDX3D_H100_FP32_MLUPS:.0f} MLUPS"
                          if c["precision"] == "float32" else "")
                lines.append(f"| {c['collision']} {c['precision']} {c['size']}³ | {c['mlups_median']:.0f} MLUPS"
                             f"{roof}, compile {c['compile_s']:.1f} s | {anchor} |")
        elif name == "coupled":
            for r in p["rows"]:
                lines.append(f"| coupled {r['particles']} spheres, {r['setting']} | {r['markers']} markers: "
                             f"{r['step_ms']:.2f} ms/step = {r['ratio']:.2f}× fluid | ≤ {COUPLED_TARGET_RATIO}× |")
        elif name == "base_case":
            lines.append(f"| {p['scene']} {'·'.join(map(str, p['shape']))}, {p['markers']} markers | "
                         f"{p['step_s'] * 1e3:.1f} ms/step = {p['ratio']:.2f}× fluid, peak {p['peak_GiB']:.2f} GiB, "
                         f"bed {p['bed_prepare_s']:.0f} s, whole run {p['projected_run_h']:.2f} h | "
                         f"≤ {COUPLED_TARGET_RATIO}× |")
        elif name == "gradient":
            lines.append(f"| gradient {p['spheres']} spheres, {p['steps']} steps | {p['gradient_s']:.2f} s = "
                         f"{p['gradient_over_forward']:.1f}× forward, peak {p['gradient_peak_GiB']:.2f} GiB "
                         f"(forward {p['forward_peak_GiB']:.2f}); dL/dρ {p['gradient']:.4g} "
                         f"(central difference {p['central_difference']:.4g}) | |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder of gpu_check.json (and of the bed cache)")
    ap.add_argument("--mini", action="store_true", help="CPU sizes: the rehearsal")
    ap.add_argument("--budget", type=float, default=480.0, help="seconds for all parts together (default 480)")
    ap.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS), help="parts to run, in order")
    ap.add_argument("--bed-cache", help="folder of prepared beds (default OUT/beds)")
    ap.add_argument("--prepare-bed", action="store_true",
                    help="only prepare (or find) the base case's bed in the bed cache, on this machine")
    ap.add_argument("--worker", choices=list(PARTS), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bed_cache = Path(args.bed_cache) if args.bed_cache else out / "beds"

    if args.prepare_bed:
        from jaxbed.scene import load_scene

        t = time.perf_counter()
        scene = load_scene(SIZES[args.mini]["base_case"]["scene"], [f"run.bed_cache={bed_cache}"])
        print(f"{scene.name}: bed of {len(scene.particles) - 1} particles in {bed_cache} "
              f"({time.perf_counter() - t:.0f} s)")
        return 0
    if args.worker:  # one part, in its own process
        result = run_part(args.worker, args.mini, bed_cache)
        (out / f"part-{args.worker}.json").write_text(json.dumps(result, indent=2))
        return 0

    t0 = time.perf_counter()
    report = {"check": "gpu_check", "mini": args.mini, "budget_s": args.budget, "parts": {}}
    path = out / "gpu_check.json"
    for name in args.parts:
        left = args.budget - (time.perf_counter() - t0)
        limit = min(PARTS[name], left)
        if limit < 10:
            report["parts"][name] = {"error": f"skipped: {left:.0f} s of the budget left"}
            continue
        env = dict(os.environ, JAX_ENABLE_X64="1" if name == "fluid_f64" else "0")
        cmd = [sys.executable, __file__, "--out", str(out), "--bed-cache", str(bed_cache), "--worker", name]
        if args.mini:
            cmd.append("--mini")
        print(f"== {name} (limit {limit:.0f} s)", flush=True)
        start = time.perf_counter()
        part_file = out / f"part-{name}.json"
        part_file.unlink(missing_ok=True)
        try:
            proc = subprocess.run(cmd, env=env, timeout=limit, capture_output=True, text=True)
            sys.stdout.write(proc.stdout)
            if proc.returncode == 0 and part_file.exists():
                result = json.loads(part_file.read_text())
            else:
                result = {"error": (proc.stderr.strip() or f"exit status {proc.returncode}")[-4000:],
                          "returncode": proc.returncode}
        except subprocess.TimeoutExpired as err:
            tail = err.stderr.decode(errors="replace") if isinstance(err.stderr, bytes) else (err.stderr or "")
            result = {"error": tail[-2000:] + f"\ntimed out after {limit:.0f} s"}
        except Exception:  # the driver must survive any part
            result = {"error": traceback.format_exc()[-4000:]}
        result["wall_s"] = time.perf_counter() - start
        report["parts"][name] = result
        report["device"] = result.get("device_kind", report.get("device"))
        report["wall_s"] = time.perf_counter() - t0
        _roofline(report)
        _write(path, report)
        if "error" in result:
            print(f"   {name} failed: {result['error'].splitlines()[-1][:200]}", flush=True)
    report["wall_s"] = time.perf_counter() - t0
    _roofline(report)
    _write(path, report)
    print(f"\nwritten {path}\n")
    print(table(report))
    return 0 if all("error" not in p for p in report["parts"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
