"""Speed–accuracy trade-off: error, wall time and memory of each numerical knob.

    jaxbed bench tradeoff [--quick] [--problems stokes settling derksen] [--knobs K ...] [--budget S]
                          [--horizon 0.06] [--out out.json] [--markdown out.md] [--plot out.png]

Three problems, one knob varied at a time around a default setting (lattice units unless stated):

  stokes    fixed sphere in a periodic simple-cubic array, d/L = 0.5, body force g = 10⁻⁶, τ = 1, run
            for 2.3 L²/ν; drag coefficient K = F/(6πμaU), U the superficial (box-mean) velocity, F the
            hydrodynamic force on the sphere. Error |K/K_SA − 1| against Sangani & Acrivos (1982),
            K_SA(d/L = 0.5) = 2.842. Knobs: d, IBM kernel, forcing iterations, marker spacing (0.4–1.6Δ),
            precision, collision operator; default d = 8, roma3, 1 iteration, 0.6Δ, float64, TRT.
  settling  free sphere ρ_p/ρ = 1.5 settling in a periodic 3d × 3d × 6d box at Galileo number
            Ga = √((ρ_p/ρ − 1) g d³)/ν = 25, Mach held fixed across resolutions (ν = 0.02 d/4);
            Re = |w| d/ν at t = 2 d²/ν (`drift` in the JSON: its change over the last 20 % of the run).
            Error |Re/Re_ref − 1| against the finest d with the default knobs. Knobs: d, precision,
            collision, kernel, marker spacing, solid-fraction sub-samples per cell axis; default d = 6,
            float32, regularized, roma3, 0.6Δ, 4.
  derksen   the built-in `derksen_mini` scene (vertical cylinder into a 47-sphere bed, Ar = 10³) run to
            a fixed physical horizon (default 0.06 s: first contact is at ≈ 0.016 s, the cylinder has
            lost ≈ 90 % of its peak speed by then, but it still creeps — it is not at rest), depth s =
            (z_bs − z_a)/d_b and angle Ψ (`jaxbed.metrics`) at the horizon. Errors |s/s_ref − 1| and
            |Ψ − Ψ_ref| (degrees) against the finest cells per d_b with the default knobs. Knobs: cells
            per d_b, precision, collision, lateral domain size, bed settling (dry, damped / wet, through
            the liquid: `numerics.bed_settling`; `bed_s` in the JSON is the bed preparation time); default
            6 cells, float32, regularized, 4 × 4 d_b, dry (lateral 4, 5, 6 d_b: at 3 d_b fewer than 10 bed
            spheres are free, too few for z_bs). Each resolution, lateral size and settling mode has its
            own bed (`prepare_bed`). `bed_markers` "h/n" gives the bed group alone the marker spacing h
            (cells) and n solid-fraction sub-samples per cell axis (`[numerics.groups.bed]`); the
            intruder keeps 0.6/4, the default "0.6/4" is the paper's (every particle alike).

`--knobs` runs the default setting and the named knobs only (no reference run; `change` against the
default is reported).

Timing: stokes and settling are run in 10 (20) equal jitted chunks compiled ahead of time; each chunk
is forced with `block_until_ready` and `time_s` = median chunk time × chunks (compile time apart).
A derksen case is one `jaxbed.driver.run_scene` (its chunking, neighbour-list reallocation and
NaN/Mach checks), `time_s` = its wall time minus its compile time — a single run, since repeating a
run to rest is too expensive here (`--derksen-repeats N` takes the median of N). Memory: peak
resident set size of the process during the case (Linux VmHWM, reset before each case through
/proc/self/clear_refs; includes the ≈ 0.3–0.5 GiB of the JAX runtime), and for stokes/settling the
compiled chunk's XLA `memory_analysis()` temp + argument bytes. A case that produces NaN/Inf (or that
the driver stops) is reported `unstable`, never dropped. Knobs the code does not have are listed as
`not available`. The "recommended CPU setting" is the cheapest derksen case whose depth is within 15 %
of the finest run's, with its time ratio (the target: ≤ 1/10).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import re
import resource
import statistics
import tempfile
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import scenarios
from ..config import precision_scope
from ..driver import run_scene
from ..fluid.collision import make_collision
from ..ibm.kernels import make_kernel
from ..reference import sangani_acrivos_k
from ..rollout import advance
from ..scenarios.derksen import default_bed_cache
from ..scene import load_scene
from ..step import macroscopic
from ..system import one_sphere
from .contacts import _compile
from .output import publish

SANGANI_ACRIVOS_K = round(sangani_acrivos_k(0.5), 3)  # 2.842: K at d/L = 0.5, simple-cubic array
DEPTH_TOLERANCE, TIME_RATIO = 0.15, 0.1  # what the recommended Derksen setting must meet

NOT_AVAILABLE = []  # knobs the code lacks: {"problem", "knob", "value", "reason"}
# the bed's coupling resolution, "marker spacing (cells)/solid-fraction sub-samples per cell axis": the
# paper's setting (every particle like the intruder) first, then coarser markers, fewer samples, both
BED_MARKERS = ("0.6/4", "1.0/4", "0.6/2", "1.0/2", "1.4/2")


def bed_marker_overrides(value: str) -> list[str]:
    """Scene overrides of a `bed_markers` knob value "spacing/samples" for the bed group only."""
    spacing, samples = value.split("/")
    return [f"numerics.groups.bed.marker_spacing={float(spacing)}",
            f"numerics.groups.bed.solid_fraction_samples={int(samples)}"]


def _plan(mode: str) -> dict:
    """{problem: (default settings, {knob: values}, reference knob)} for mode full | quick | smoke."""
    full = mode == "full"
    stokes = ({"d": 8, "kernel": "roma3", "iterations": 1, "spacing": 0.6, "precision": "float64", "collision": "trt",
               "t_star": 2.3},
              {"d": [4, 6, 8, 12, 16] if full else [4, 6, 8], "kernel": ["2point", "roma3", "peskin4"],
               "iterations": [1, 2, 3] if full else [1], "spacing": [0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6] if full else [0.6, 1.0],
               "precision": ["float32", "float64"], "collision": ["bgk", "trt", "regularized"] if full else ["trt"]})
    settling = ({"d": 6 if mode != "smoke" else 4, "kernel": "roma3", "precision": "float32",
                 "collision": "regularized", "spacing": 0.6, "solid_fraction_samples": 4, "t_star": 2.0 if full else 1.0},
                {"d": [4, 6, 8, 12] if full else [4, 6], "precision": ["float32", "float64"],
                 "collision": ["bgk", "trt", "regularized"] if full else ["regularized"],
                 "kernel": ["2point", "roma3", "peskin4"] if full else ["roma3"],
                 "spacing": [0.6, 1.0, 1.4], "solid_fraction_samples": [2, 4]}, "d")
    derksen = ({"cells_per_db": 6 if full else 4, "precision": "float32", "collision": "regularized", "lateral": 4.0,
                "bed_settling": "dry", "bed_markers": BED_MARKERS[0]},
               {"cells_per_db": [4, 5, 6, 8, 10] if full else [4, 6], "precision": ["float32", "float64"],
                "collision": ["bgk", "trt", "regularized"] if full else ["regularized"],
                "lateral": [4.0, 5.0, 6.0] if full else [4.0],
                "bed_settling": ["dry", "wet"] if full else ["dry"],
                "bed_markers": list(BED_MARKERS) if full else [BED_MARKERS[0], BED_MARKERS[-1]]}, "cells_per_db")
    if mode == "smoke":
        stokes[0].update(d=4, t_star=0.3)
        stokes = (stokes[0], {"d": [4], "precision": ["float32", "float64"]})
        settling[0].update(t_star=0.05)
        settling = (settling[0], {"d": [4, 5]}, "d")
    return {"stokes": (*stokes, None), "settling": settling, "derksen": derksen}


def _cases(default: dict, knobs: dict, reference_knob):
    """[(knob, value, settings)]: the finest value of the reference knob first (the reference), then
    each knob's values with the others at the default; a setting already listed is not repeated."""
    out, seen = [], set()

    def add(knob, value):
        s = dict(default, **{knob: value})
        key = tuple(sorted(s.items()))
        if key not in seen:
            seen.add(key)
            out.append((knob, value, s))

    if reference_knob:
        add(reference_knob, max(knobs[reference_knob]))
    for knob, values in knobs.items():
        for v in values:
            add(knob, v)
    return out


# ------------------------------------------------------------------------------------------ measurement

def _reset_peak_rss() -> bool:
    """Reset the process's peak RSS (VmHWM) to its current RSS; False where Linux does not allow it."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_rss_mib() -> float:
    """Peak resident set size (MiB) since the last reset: VmHWM, else getrusage's ru_maxrss."""
    try:
        with open("/proc/self/status") as fh:
            return int(re.search(r"VmHWM:\s+(\d+)", fh.read()).group(1)) / 1024
    except (OSError, AttributeError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def timed_chunks(config, params, state, steps: int, chunks: int, observe):
    """Advance `steps` steps in `chunks` equal AOT-compiled calls, each forced with `block_until_ready`.

    Returns (final state, [observe(state) after each chunk], info) with info = compile_s, time_s
    (median chunk seconds × chunks, projected to all chunks if it stopped early), measured_s (their
    sum), steps, chunks_run, xla_mib (the compiled chunk's
    temp + argument bytes, MiB). Stops early, with info["finite"] False, when an observation is not finite.
    """
    k = max(1, steps // chunks)
    compiled, compile_s = _compile(lambda s, p: advance(s, p, config, k), (state, params))
    mem = compiled.memory_analysis()
    xla = None if mem is None else (mem.temp_size_in_bytes + mem.argument_size_in_bytes) / 2**20
    times, seen, finite = [], [], True
    for _ in range(chunks):
        t = time.perf_counter()
        state = jax.block_until_ready(compiled(state, params))
        times.append(time.perf_counter() - t)
        seen.append(observe(state))
        if not np.all(np.isfinite(seen[-1])):
            finite = False
            break
    return state, seen, {"compile_s": compile_s, "time_s": statistics.median(times) * chunks,
                         "measured_s": sum(times), "steps": k * chunks, "chunks_run": len(times), "xla_mib": xla, "finite": finite}


def _objects(s: dict):
    return make_collision(s["collision"]), make_kernel(s["kernel"])


def array_drag(s: dict) -> dict:
    """Stokes drag coefficient K of a fixed sphere of diameter d = s["d"] cells in a periodic cube
    L = 2d (simple-cubic array, d/L = 0.5), lattice units.

    Body force g = 10⁻⁶ along x drives the flow (τ = 1, ν = 1/6, Re = U d/ν ≈ 10⁻⁴) for t = t_star L²/ν;
    K = F/(6π ν a U) with a = d/2, U the box-mean velocity and F the x-force the sphere exerts on the fluid.
    `balance` = F/(g L³) − 1 is zero at steady state (the drag carries the body force on the box).
    """
    d, tau, g = float(s["d"]), 1.0, 1e-6
    box, nu = int(round(2 * d)), (tau - 0.5) / 3.0
    collision, kernel = _objects(s)
    config, params, state = one_sphere((box,) * 3, d, (box / 2.0,) * 3, tau=tau, fixed=True, body_force=(g, 0.0, 0.0),
                                       collision=collision, kernel=kernel, precision=s["precision"],
                                       iterations=s["iterations"], spacing=s["spacing"])
    steps = int(math.ceil(s["t_star"] * box**2 / nu))
    state, seen, info = timed_chunks(config, params, state, steps, 10, lambda st: float(st.coupling.force[0, 0]))
    _, u = macroscopic(state, params, config)
    force, superficial = seen[-1], float(jnp.mean(u[0]))
    k = force / (6 * math.pi * nu * (d / 2) * superficial)
    info.update(result=k, metric="K", balance=force / (g * box**3) - 1, error=abs(k / SANGANI_ACRIVOS_K - 1),
                markers=int(params.markers.owner.shape[0]), cells=box**3)
    info["finite"] = info["finite"] and bool(np.isfinite(k))
    return info


def settling_reynolds(s: dict, galileo: float = 25.0, density: float = 1.5, nu4: float = 0.02) -> dict:
    """Reynolds number Re = |w| d/ν of a sphere (d = s["d"] cells, ρ_p/ρ = `density`) settling from rest
    in a periodic 3d × 3d × 6d box, at t = t_star d²/ν (lattice units).

    ν = nu4 · d/4 keeps the Mach number of the settling speed the same at every d (w ∝ Ga ν/d);
    g = (Ga ν)²/((ρ_p/ρ − 1) d³) from Ga = √((ρ_p/ρ − 1) g d³)/ν. The particles' net weight is balanced
    by a uniform force on the fluid (`ParticleConfig.balance_weight`), so the box does not accelerate.
    `drift` = relative change of Re over the last 20 % of the run (small: close to terminal).
    """
    d = float(s["d"])
    nu = nu4 * d / 4.0
    tau, g = 3.0 * nu + 0.5, (galileo * nu) ** 2 / ((density - 1.0) * d**3)
    shape = (int(round(3 * d)), int(round(3 * d)), int(round(6 * d)))
    collision, kernel = _objects(s)
    config, params, state = one_sphere(shape, d, (shape[0] / 2.0, shape[1] / 2.0, 0.75 * shape[2]), tau=tau,
                                       density=density, gravity=(0.0, 0.0, -g), collision=collision, kernel=kernel,
                                       precision=s["precision"], spacing=s.get("spacing", 0.6),
                                       n_sub=s.get("solid_fraction_samples", 4))
    steps = int(math.ceil(s["t_star"] * d**2 / nu))
    _, seen, info = timed_chunks(config, params, state, steps, 20,
                                 lambda st: -float(st.particles.velocity[0, 2]) * d / nu)
    re_end = seen[-1]
    info.update(result=re_end, metric="Re", drift=(re_end - seen[int(0.8 * len(seen)) - 1]) / re_end if re_end else None,
                tau=tau, gravity=g, markers=int(params.markers.owner.shape[0]), cells=int(np.prod(shape)))
    return info


def derksen_outcome(s: dict, horizon: float, bed_cache, repeats: int = 1) -> dict:
    """Depth s = (z_bs − z_a)/d_b and angle Ψ (deg) of `derksen_mini` at t = horizon (s), with
    `cells_per_db`, `precision`, `collision` and the lateral size `lateral` (d_b) of `s`, run by
    `jaxbed.driver.run_scene` (bed prepared once per resolution and size, cached in `bed_cache`)."""
    lat = float(s["lateral"])
    overrides = [f"numerics.cells_per_db={s['cells_per_db']}", f"numerics.precision='{s['precision']}'",
                 f"numerics.collision='{s['collision']}'", f"derksen.domain_db=[{lat}, {lat}, 8.0]",
                 f"numerics.bed_settling='{s.get('bed_settling', 'dry')}'",
                 f"run.duration={horizon}", "run.records=30", "run.fields=0",
                 f"run.bed_cache='{Path(bed_cache).as_posix()}'", *bed_marker_overrides(s.get("bed_markers", "0.6/4"))]
    t = time.perf_counter()
    scene = load_scene(_derksen_mini(), overrides)
    bed_s = time.perf_counter() - t
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            report = run_scene(scene, Path(tmp) / f"run{i}.h5", progress=False, snapshots=False)
            runs.append(report)
            if not report.ok:
                break
    r = runs[-1].results
    depth, angle = r.get("penetration_depth", float("nan")), r.get("final_angle_deg", float("nan"))
    finite = runs[-1].ok  # the driver stops a run on NaN/Inf, Mach or mass drift (its message says which)
    return {"result": depth, "metric": "s", "angle_deg": angle, "impact_reynolds": r.get("impact_reynolds"),
            "first_contact_time": r.get("first_contact_time"), "compile_s": statistics.median(x.compile_s for x in runs),
            "time_s": statistics.median(x.wall_s - x.compile_s for x in runs), "steps": runs[-1].step,
            "bed_s": bed_s, "cells": int(np.prod(scene.shape)), "particles": len(scene.particles),
            "finite": finite, "message": runs[-1].message, "horizon_s": horizon}


def _derksen_mini() -> dict:
    """The built-in `derksen_mini` scene as a dict, without its `run.steps` (the horizon is given as
    `run.duration`, the same physical time at every resolution)."""
    data = tomllib.loads((Path(scenarios.__file__).parent / "derksen_mini.toml").read_text())
    data["run"].pop("steps", None)
    return data


# ----------------------------------------------------------------------------------------------- driver

def run(problems=("stokes", "settling", "derksen"), mode="full", budget=None, horizon=0.06, bed_cache=None,
        derksen_repeats=1, overrides=None, progress_out=None, only_knobs=None) -> dict:
    """The report: every case of `_plan(mode)` for the chosen problems (module docstring); with
    `only_knobs`, the default setting and the cases of those knobs only (no reference run: `change`
    against the default is filled in, `error` only where the reference ran)."""
    bed_cache = bed_cache or default_bed_cache()
    plan = _plan(mode)
    for problem, values in (overrides or {}).items():  # e.g. {"stokes": {"d": [4, 8]}}
        plan[problem][1].update(values)
    t0, rows = time.perf_counter(), []
    for problem in problems:
        default, knobs, ref_knob = plan[problem]
        for knob, value, s in _cases(default, knobs, ref_knob):
            if only_knobs is not None and knob not in only_knobs and s != default:
                continue
            row = {"problem": problem, "knob": knob, "value": value, "settings": s,
                   "is_default": s == default, "is_reference": bool(ref_knob) and knob == ref_knob
                   and value == max(knobs[ref_knob]) and s == dict(default, **{ref_knob: value})}
            if budget is not None and time.perf_counter() - t0 > budget:
                rows.append({**row, "status": "skipped (budget)"})
                continue
            reset = _reset_peak_rss()
            rss0 = _peak_rss_mib()
            prec = s["precision"]
            try:
                with precision_scope(prec):
                    if problem == "stokes":
                        info = array_drag(s)
                    elif problem == "settling":
                        info = settling_reynolds(s)
                    else:
                        info = derksen_outcome(s, horizon, bed_cache, derksen_repeats)
                status = "ok" if info.pop("finite") else "unstable"
                if status == "ok" and not math.isfinite(info["result"]):
                    status = "no contact by the horizon"  # derksen: s is defined from first contact on
            except Exception as err:  # noqa: BLE001 - one failing case (bad input, library error) must not end the run
                info, status = {"message": f"{type(err).__name__}: {err}"}, "failed"
            row.update(info, status=status, peak_rss_mib=_peak_rss_mib(), rss_before_mib=rss0,
                       peak_rss_reset=reset)
            rows.append(row)
            if progress_out:  # the report so far, so that an interrupted run leaves its finished cases
                with open(progress_out, "w") as fh:
                    json.dump({"partial": True, "rows": rows}, fh, indent=1)
            print(f"[{time.perf_counter() - t0:7.1f} s] {problem} {knob}={value}: {row.get('metric', '')} = "
                  f"{row.get('result', float('nan')):.5g}, {row.get('time_s', float('nan')):.2f} s, {status}", flush=True)
    _errors(rows)
    report = {"benchmark": "tradeoff", "mode": mode, "device": str(jax.devices()[0]), "jax": jax.__version__,
              "python": platform.python_version(), "problems": list(problems), "derksen_horizon_s": horizon,
              "reference": {"stokes": f"Sangani & Acrivos K(d/L = 0.5) = {SANGANI_ACRIVOS_K}",
                            "settling": "finest d, default knobs", "derksen": "finest cells_per_db, default knobs"},
              "rows": rows, "not_available": NOT_AVAILABLE, "wall_s": time.perf_counter() - t0}
    if "derksen" in problems:
        report["recommended"] = recommend(rows)
    return report


def _errors(rows):
    """Fill `error` (and derksen `angle_error_deg`) against each problem's reference, and `change`
    = relative difference from the default setting's value, for the rows that ran."""
    for problem in ("stokes", "settling", "derksen"):
        mine = [r for r in rows if r["problem"] == problem and "result" in r]
        ref = next((r for r in mine if r["is_reference"] and r["status"] == "ok"), None)
        base = next((r for r in mine if r["is_default"] and r["status"] == "ok"), None)
        for r in mine:
            ok = r["status"] == "ok"
            if problem != "stokes":
                r["error"] = abs(r["result"] / ref["result"] - 1) if ok and ref else float("nan")
            if problem == "derksen":
                r["angle_error_deg"] = abs(r["angle_deg"] - ref["angle_deg"]) if ok and ref else float("nan")
            if not ok:
                r["error"] = float("nan")
            r["change"] = r["result"] / base["result"] - 1 if ok and base else float("nan")
            if ref and "time_s" in r:
                r["time_ratio"] = r["time_s"] / ref["time_s"]


def recommend(rows, tolerance=DEPTH_TOLERANCE, ratio=TIME_RATIO) -> dict:
    """The cheapest stable derksen case (not the reference) whose depth error is within `tolerance`,
    its time ratio to the reference run, and whether it meets `ratio`."""
    ref = next((r for r in rows if r["problem"] == "derksen" and r.get("is_reference") and r.get("status") == "ok"), None)
    if ref is None:
        return {"setting": None, "note": "the reference (finest) derksen run did not complete"}
    good = [r for r in rows if r["problem"] == "derksen" and r.get("status") == "ok" and not r["is_reference"]
            and r.get("error", float("nan")) <= tolerance]
    if not good:
        return {"setting": None, "meets_acceptance": False,
                "note": f"no setting reproduces the depth within {tolerance:.0%} of the finest run"}
    best = min(good, key=lambda r: r["time_s"])
    meets = best["time_s"] / ref["time_s"] <= ratio
    return {"setting": best["settings"], "depth_error": best["error"], "time_s": best["time_s"],
            "reference_time_s": ref["time_s"], "time_ratio": best["time_s"] / ref["time_s"],
            "meets_acceptance": meets,
            "note": (f"depth within {tolerance:.0%} at {best['time_s'] / ref['time_s']:.3f} of the finest run's time"
                     + ("" if meets else f": the {ratio:g} time ratio is NOT met"))}


# ------------------------------------------------------------------------------------------------ output

def _fmt(x, spec=".3g"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _rise(r):
    """Peak RSS of the case above the process's RSS when it started (MiB), or None."""
    return r["peak_rss_mib"] - r["rss_before_mib"] if "peak_rss_mib" in r else None


def markdown(report) -> str:
    """The trade-off table (one row per case) and the recommended Derksen setting."""
    errors = {"stokes": "abs(K/2.842 − 1)", "settling": "abs(Re/Re_ref − 1)", "derksen": "abs(s/s_ref − 1)"}
    lines = [f"Speed–accuracy trade-off ({report['mode']} mode), {report['device']}, jax {report['jax']}; "
             f"time = run time without compilation (stokes/settling: median chunk × chunks; derksen: one "
             f"`run_scene` to t = {report['derksen_horizon_s']:g} s); peak RSS of the process during the case "
             "(VmHWM, reset per case); XLA = compiled chunk temp + argument bytes.", "",
             "| problem | knob | value | metric | error | change vs default | time s | × ref time | compile s "
             "| peak RSS MiB (rise) | XLA MiB | status |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["rows"]:
        tag = " **ref**" if r["is_reference"] else (" *(default)*" if r["is_default"] else "")
        metric = f"{r.get('metric', '')} = {_fmt(r.get('result'), '.4g')}" if "result" in r else ""
        if r["problem"] == "derksen" and "result" in r:
            metric += f", Ψ = {_fmt(r.get('angle_deg'), '.3g')}° (ΔΨ {_fmt(r.get('angle_error_deg'), '.2g')}°)"
        lines.append(f"| {r['problem']} | {r['knob']} | {r['value']}{tag} | {metric} | {_fmt(r.get('error'))} | "
                     f"{_fmt(r.get('change'), '+.2%')} | {_fmt(r.get('time_s'), '.3g')} | "
                     f"{_fmt(r.get('time_ratio'), '.3g')} | {_fmt(r.get('compile_s'), '.2g')} | "
                     f"{_fmt(r.get('peak_rss_mib'), '.0f')} ({_fmt(_rise(r), '.0f')}) | "
                     f"{_fmt(r.get('xla_mib'), '.2g')} | {r['status']} |")
    lines.append("")
    lines.append("Errors: " + "; ".join(f"{p}: {e}" for p, e in errors.items() if p in report["problems"]) +
                 " (ref = finest run of the problem with the default knobs; derksen angle error in degrees).")
    for na in report["not_available"]:
        if na["problem"] in report["problems"]:
            lines.append(f"- not available: {na['problem']} {na['knob']} = {na['value']} ({na['reason']})")
    rec = report.get("recommended")
    if rec is not None:
        if rec.get("setting"):
            s = rec["setting"]
            lines.append(f"\nrecommended CPU setting (derksen): cells_per_db = {s['cells_per_db']}, {s['precision']}, "
                         f"{s['collision']}, lateral {s['lateral']:g} d_b — depth error {rec['depth_error']:.1%}, "
                         f"time {rec['time_s']:.3g} s = {rec['time_ratio']:.3f} × the finest run's "
                         f"{rec['reference_time_s']:.3g} s; acceptance (≤ 15 % at ≤ 1/10 time) "
                         f"{'met' if rec['meets_acceptance'] else 'NOT met'}")
        else:
            lines.append(f"\nrecommended CPU setting (derksen): none — {rec['note']}")
    lines.append(f"\ntotal benchmark wall time {report['wall_s']:.0f} s")
    return "\n".join(lines)


def plot(report, path) -> str:
    """Pareto plot: error against run time, log axes, one panel per problem, one marker/colour per knob;
    the Pareto front (no case both faster and more accurate) as a line. Unstable and reference cases
    (error NaN or 0) cannot be placed on log axes and are listed in the panel instead."""
    import matplotlib  # lazy: pyplot with the Agg backend, for this benchmark's PNG only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    problems = report["problems"]
    fig, axes = plt.subplots(1, len(problems), figsize=(5.2 * len(problems), 4.4), squeeze=False)
    markers = "osD^v<>ph*"
    knobs = sorted({r["knob"] for r in report["rows"]})
    style = {k: (f"C{i % 10}", markers[i % len(markers)]) for i, k in enumerate(knobs)}
    labels = {"stokes": "|K/K_SA − 1|", "settling": "|Re/Re_ref − 1|", "derksen": "|s/s_ref − 1|"}
    for ax, problem in zip(axes[0], problems):
        rows = [r for r in report["rows"] if r["problem"] == problem and "time_s" in r]
        shown, off = [], []
        for r in rows:
            e, t = r.get("error", float("nan")), r["time_s"]
            if r["status"] == "ok" and math.isfinite(e) and e > 0:
                colour, marker = style[r["knob"]]
                ax.scatter(t, e, c=colour, marker=marker, s=42 if not r["is_default"] else 90,
                           edgecolors="k" if r["is_default"] else "none", zorder=3)
                ax.annotate(str(r["value"]), (t, e), fontsize=7, xytext=(3, 3), textcoords="offset points")
                shown.append((t, e))
            else:
                off.append(f"{r['knob']}={r['value']}: {'reference' if r['is_reference'] else r['status']}")
        front, best = [], float("inf")
        for t, e in sorted(shown):
            if e < best:
                front.append((t, e))
                best = e
        if len(front) > 1:
            ax.plot(*zip(*front), "k--", lw=0.8, zorder=2)
        for k in sorted({r["knob"] for r in rows}):
            ax.scatter([], [], c=style[k][0], marker=style[k][1], label=k)
        ax.set(xscale="log", yscale="log", xlabel="run time (s, compile excluded)", ylabel=labels[problem],
               title=problem)
        if off:
            ax.text(0.02, 0.02, "\n".join(off), transform=ax.transAxes, fontsize=7, va="bottom")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"speed–accuracy trade-off ({report['mode']}), {report['device']}, jax {report['jax']}; "
                 "large edged marker = default setting", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench tradeoff", description=__doc__.split("\n\n")[0])
    p.add_argument("--problems", nargs="+", choices=("stokes", "settling", "derksen"),
                   default=["stokes", "settling", "derksen"], help="which problems to run (default: all three)")
    p.add_argument("--quick", action="store_true", help="fewer knob values, shorter runs (a few minutes)")
    p.add_argument("--smoke", action="store_true", help="the tiniest settings (the test); numbers not meaningful")
    p.add_argument("--budget", type=float, help="seconds; cases starting after this are reported as skipped")
    p.add_argument("--horizon", type=float, default=None,
                   help="derksen physical horizon in s (default 0.06; --quick 0.03): covers first contact (≈ 0.016 s)")
    p.add_argument("--derksen-repeats", type=int, default=1, help="runs per derksen case; the median time is quoted")
    p.add_argument("--stokes-d", type=int, nargs="+", help="diameters (cells) of the stokes d knob")
    p.add_argument("--settling-d", type=int, nargs="+", help="diameters (cells) of the settling d knob")
    p.add_argument("--derksen-cells", type=int, nargs="+", help="cells per d_b of the derksen resolution knob")
    p.add_argument("--knobs", nargs="+", help="run only the default setting and these knobs (e.g. spacing "
                   "solid_fraction_samples bed_markers)")
    p.add_argument("--bed-cache", help="folder of the cached beds (default: the scenes' bed cache)")
    p.add_argument("--out", "--json", dest="out", help="write the JSON report here")
    p.add_argument("--markdown", help="also write the Markdown table here")
    p.add_argument("--plot", help="also write the Pareto plot (PNG) here")
    p.add_argument("--report", help="re-render the Markdown/plot of a saved JSON report instead of running")
    args = p.parse_args(argv)
    if args.report:
        with open(args.report) as fh:
            report = json.load(fh)
        if args.plot:
            report["plot"] = plot(report, args.plot)
        return publish(report, markdown(report), args.out, args.markdown)
    mode = "smoke" if args.smoke else ("quick" if args.quick else "full")
    horizon = args.horizon or (0.06 if mode == "full" else 0.03)
    overrides = {}
    for problem, key, values in (("stokes", "d", args.stokes_d), ("settling", "d", args.settling_d),
                                 ("derksen", "cells_per_db", args.derksen_cells)):
        if values:
            overrides[problem] = {key: values}
    report = run(tuple(args.problems), mode, args.budget, horizon, args.bed_cache, args.derksen_repeats, overrides,
                 progress_out=args.out, only_knobs=args.knobs)
    if args.plot:
        report["plot"] = plot(report, args.plot)
    return publish(report, markdown(report), args.out, args.markdown)


if __name__ == "__main__":
    main()
