"""Calibration benchmark: is the gradient informative, does a twin fit recover μ, what it costs.

    jaxbed bench calibration [--parts sweep sweep_alien twin study study_two cost] [--seeds 0 1] [--steps 3000]
                             [--widths 0 0.05 0.2] [--cost-steps 200] [--cost-modes forward reverse]
                             [--cost-scenes dry wet] [--cost-repeats 3] [--cost-params mu_bb mu_ab]
                             [--study-truths 0.15 0.3 0.5] [--study-starts 0.1 0.3 0.5]
                             [--study-optimisers levenberg_marquardt adam] [--study-seeds-adam 0]
                             [--two-truths 0.3,0.2] [--two-starts 0.45,0.4 0.15,0.1]
                             [--two-orientations vertical horizontal] [--two-curve-every 300]
                             [--out calibration.json] [--markdown calibration.md]

Scene: `jaxbed.calibration.TWIN_CASE` (the built-in `derksen_twin`): a short vertical cylinder
(ℓ_a = d_a = 2 d_b, γ = 4, Ar = 10³) released 2 d_b above an 85-sphere bed, 6 cells per d_b, float64;
run dry (no fluid, bodies under net weight with lubrication) for the sweep and the twin fit, from
release to rest (`--steps`, 3000 steps: the cylinder's speed has fallen below 10⁻³ of its impact speed).

  sweep  depth s(μ_bb) at 9 values 0.1 … 0.5 for each seed and friction width w (0 = the paper's hard
         Coulomb switch; w > 0 the smoothed saturation): the AD slope ds/dμ (forward mode) at each point,
         the slope of the least-squares line through s(μ), and their agreement; the realization spread.
  sweep_alien  is μ_ab identifiable: s and the final angle Ψ against μ_ab (the same 9 values) at μ_bb = 0.25,
         hard law, with the forward-mode slopes of both at each point (not in the default parts).
  twin   depths simulated at μ* = 0.25 for the seeds are the measurements (σ = 0.05 d_b); fitting μ_bb
         from 0.45 (Adam, learning rate 0.1, cosine decay, 30 iterations): the recovered value, its
         iteration, the Gauss–Newton σ.
  study  evaluations a fit needs: for each bed realization (seed) its own twin at each truth μ* of
         `--study-truths` (σ = 0.05 d_b, one residual), fitted from each other start of `--study-starts` by
         Levenberg–Marquardt (the default, at most 12 evaluations) and by the former default, Adam
         (learning rate 0.1, cosine decay, 30 iterations; on the seeds `--study-seeds-adam`): the first
         evaluation within 2 % of μ*, the evaluations used, the best value.
  study_two  the two-parameter twin (μ_bb, μ_ab): for each truth of `--two-truths` (pairs "μ_bb,μ_ab"), the
         depth and the curve z_a(t) (every `--two-curve-every` steps, σ = 0.05 d_b) on every seed of the
         twin released vertically and (`--two-orientations`) horizontally, fitted jointly from each start of
         `--two-starts` by Levenberg–Marquardt (at most 12 evaluations): the first evaluation with both
         parameters within 5 %, the fitted values and their Gauss–Newton σ. Two orientations, because the
         depth's sensitivities to μ_bb and μ_ab stand in different ratios for them.
  cost   wall time (median of 3 after compilation; the cases timed in turn within each repeat, the ratio
         to the forward run the median of the per-repeat ratios) and compiled temporary memory (XLA
         `memory_analysis`) of a forward run, one forward-mode gradient (`--cost-params`, default μ_bb alone) and one
         reverse-mode gradient (checkpointed chunks holding the fewest States of one level, ≈ 2√n, and of
         two levels, ≈ 3∛n; every step checkpointed), dry over
         `--steps` and wet (the same scene with the fluid) over `--cost-steps`.
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..calibration import (
    TWIN_CASE,
    FitParameter,
    ForwardMode,
    ReverseMode,
    evaluate_observables,
    LevenbergMarquardt,
    fit,
    theta_of,
    twin_targets,
)
from ..calibration.fitting import target_residuals
from ..rollout import CheckpointedChunks
from ..scenarios.derksen import default_bed_cache
from .coupled import interleaved_ms
from .output import publish

MU_GRID = [0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
MU_TRUE, MU_START = 0.25, 0.45


def _targets(seeds, steps, width=0.0, dry=True, cache=None, names=("mu_bb",)):
    params = tuple(FitParameter(n, MU_START, 0.0, 1.0) for n in names)
    targets, measured = twin_targets(TWIN_CASE, params, [MU_TRUE] * len(names), seeds=seeds, n_steps=steps, dry=dry,
                                     cache_dir=cache or default_bed_cache(), overrides=[f"contact.friction_width={width}"])
    return params, targets, measured


def _with_slope(observe, params, values, index: int):
    """(observe(θ) at the physical `values`, its forward-mode derivative with respect to values[index] in
    physical units, as floats): one `jax.jvp` along θ's `index` axis, divided by dx/dθ of that parameter."""
    th = theta_of(params, values)
    out, tangent = jax.jvp(observe, (th,), (jnp.zeros_like(th).at[index].set(1.0),))
    scale = float(jax.grad(params[index].to_physical)(th[index]))
    # non-float outputs (the `overflow` flag) have no derivative: None
    return out, jax.tree.map(lambda t: float(t) / scale if jnp.issubdtype(t.dtype, jnp.floating) else None, tangent)


def sweep(seeds, steps, widths, cache) -> list:
    rows = []
    for w in widths:
        params, targets, _ = _targets(seeds, steps, w, cache=cache)
        for seed, tg in zip(seeds, targets):
            s, ad = [], []
            for mu in MU_GRID:
                d, dd = _with_slope(lambda t: evaluate_observables(t, tg, params)["depth"], params, [mu], 0)
                s.append(float(d))
                ad.append(dd)
            line = float(np.polyfit(MU_GRID, s, 1)[0])
            fd = list(np.gradient(np.asarray(s), np.asarray(MU_GRID)))
            rows.append({"width": w, "seed": seed, "mu": MU_GRID, "depth": s, "ad_slope": ad, "line_slope": line,
                         "mean_ad_slope": float(np.mean(ad)), "fd_grid_slope": [float(v) for v in fd],
                         "sign_agreement": float(np.mean(np.sign(ad) == np.sign(fd)))})
            print(f"sweep w={w} seed={seed}: s = {np.round(s, 3).tolist()}, line {line:+.3f}, mean AD "
                  f"{np.mean(ad):+.3f}", flush=True)
    return rows


def sweep_alien(seeds, steps, cache, grid=MU_GRID) -> list:
    """Is μ_ab identifiable? Depth s and final angle Ψ against μ_ab at μ_bb = MU_TRUE, with their
    forward-mode slopes ds/dμ_ab, dΨ/dμ_ab (hard law) at each point, per bed realization."""
    params, targets, _ = _targets(seeds, steps, cache=cache, names=("mu_bb", "mu_ab"))
    rows = []
    for seed, tg in zip(seeds, targets):
        observe = jax.jit(lambda t, tg=tg: evaluate_observables(t, tg, params))
        depth, angle, d_depth, d_angle = [], [], [], []
        for mu in grid:
            obs, slope = _with_slope(observe, params, [MU_TRUE, mu], 1)
            depth.append(float(obs["depth"]))
            angle.append(float(obs["angle"]))
            d_depth.append(slope["depth"])
            d_angle.append(slope["angle"])
        rows.append({"seed": seed, "mu_bb": MU_TRUE, "mu_ab": list(grid), "depth": depth, "angle": angle,
                     "ad_depth_slope": d_depth, "ad_angle_slope": d_angle})
        print(f"sweep mu_ab seed={seed}: s = {np.round(depth, 3).tolist()}, angle = {np.round(angle, 1).tolist()}",
              flush=True)
    return rows


def twin(seeds, steps, cache, iterations=30) -> dict:
    params, targets, measured = _targets(seeds, steps, cache=cache)
    result = fit(targets, params, optimiser=optax.adam(optax.cosine_decay_schedule(0.1, iterations)),
                 iterations=iterations, progress=False)
    mu = [r["mu_bb"] for r in result.history]
    within = next((r["iteration"] for r in result.history if abs(r["mu_bb"] / MU_TRUE - 1) < 0.1), None)
    out = {"mu_true": MU_TRUE, "mu_start": MU_START, "seeds": list(seeds), "measured_depth": [m["depth"] for m in measured],
           "fitted": result.values["mu_bb"], "sigma": result.sigma["mu_bb"], "best_iteration": result.best_iteration,
           "loss": result.loss, "first_iteration_within_10pct": within, "history_mu": mu,
           "history_loss": [r["loss"] for r in result.history], "wall_s": result.wall_s}
    print(f"twin: fitted mu_bb = {out['fitted']:.4f} ± {out['sigma']:.3f} (true {MU_TRUE}), within 10 % from "
          f"iteration {within}, {result.wall_s:.0f} s", flush=True)
    return out


def _first_within(history, truths: dict, rtol):
    """1-based number of the first evaluation at which every parameter of `truths` ({name: value}) lies within
    `rtol` of its value, or None."""
    return next((k + 1 for k, r in enumerate(history)
                 if all(abs(r[n] / v - 1.0) < rtol for n, v in truths.items())), None)


def study(seeds, steps, cache, truths, starts, optimisers=("levenberg_marquardt", "adam"), adam_seeds=None,
          rtol=0.02, lm_evaluations=12, adam_iterations=30) -> list:
    """Twin fits of μ_bb, one realization at a time, from every start to every truth (module docstring):
    one row per (seed, truth, start, optimiser)."""
    rows = []
    for seed in seeds:
        for truth in truths:
            probe = (FitParameter("mu_bb", 0.5 * (truth + 0.5), 0.0, 1.0),)
            targets, measured = twin_targets(TWIN_CASE, probe, [truth], seeds=(seed,), n_steps=steps,
                                             cache_dir=cache or default_bed_cache())
            for start in (v for v in starts if not math.isclose(v, truth)):  # a start at μ* tells nothing
                for name in optimisers:
                    if name == "adam" and adam_seeds is not None and seed not in adam_seeds:
                        continue
                    params = (FitParameter("mu_bb", start, 0.0, 1.0),)
                    if name == "adam":
                        opt, iterations = optax.adam(optax.cosine_decay_schedule(0.1, adam_iterations)), adam_iterations
                    else:
                        opt, iterations = LevenbergMarquardt(), lm_evaluations - 1
                    result = fit(targets, params, optimiser=opt, iterations=iterations, progress=False)
                    within = _first_within(result.history, {"mu_bb": truth}, rtol)
                    row = {"seed": seed, "truth": truth, "start": start, "optimiser": name,
                           "measured_depth": measured[0]["depth"], "fitted": result.values["mu_bb"],
                           "evaluations": result.evaluations, "first_within": within, "rtol": rtol,
                           "history_mu": [r["mu_bb"] for r in result.history], "wall_s": result.wall_s}
                    rows.append(row)
                    print(f"study seed {seed} μ* {truth} start {start} {name}: fitted {row['fitted']:.4f}, within "
                          f"{100 * rtol:g} % at evaluation {within} of {row['evaluations']}, {result.wall_s:.0f} s",
                          flush=True)
    return rows


def study_two(seeds, steps, cache, truths, starts, orientations=("vertical", "horizontal"), curve_every=300,
              rtol=0.05, evaluations=12) -> list:
    """Joint twin fits of (μ_bb, μ_ab) (module docstring): one row per (truth, start)."""
    names = ("mu_bb", "mu_ab")
    probe = tuple(FitParameter(n, 0.3, 0.0, 1.0) for n in names)  # the names and bounds; its start is not used
    rows = []
    for truth in truths:
        targets, measured = [], []
        for orientation in orientations:
            tg, me = twin_targets({**TWIN_CASE, "orientation": orientation}, probe, list(truth), seeds=seeds,
                                  n_steps=steps, observe=("depth", "curve"), curve_every=curve_every,
                                  cache_dir=cache or default_bed_cache())
            targets += tg
            measured += [{"orientation": orientation, "seed": seed, "depth": m["depth"]} for seed, m in zip(seeds, me)]
        for start in starts:
            params = tuple(FitParameter(n, v, 0.0, 1.0) for n, v in zip(names, start))
            result = fit(targets, params, optimiser=LevenbergMarquardt(), iterations=evaluations - 1, progress=False)
            within = _first_within(result.history, dict(zip(names, truth)), rtol)
            row = {"truth": list(truth), "start": list(start), "orientations": list(orientations), "seeds": list(seeds),
                   "curve_every": curve_every, "measured": measured, "fitted": [result.values[n] for n in names],
                   "sigma": [result.sigma[n] for n in names], "loss": result.loss, "evaluations": result.evaluations,
                   "first_within": within, "rtol": rtol, "warnings": list(result.warnings),
                   "history": [[r[n] for n in names] for r in result.history],
                   "history_loss": [r["loss"] for r in result.history], "wall_s": result.wall_s}
            rows.append(row)
            print(f"study_two truth {truth} start {start}: fitted {np.round(row['fitted'], 4).tolist()} ± "
                  f"{np.round(row['sigma'], 3).tolist()}, both within {100 * rtol:g} % at evaluation {within} of "
                  f"{row['evaluations']}, {result.wall_s:.0f} s", flush=True)
    return rows


def _compiled(fn, *args):
    """`fn(*args)` compiled ahead of time: (callable, compile time (s), XLA temporary bytes)."""
    lowered = jax.jit(fn).lower(*args)
    t = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t
    mem = compiled.memory_analysis()
    temp = getattr(mem, "temp_size_in_bytes", None) if mem is not None else None
    return compiled, compile_s, temp


def cost(steps_dry, steps_wet, cache, modes=("forward", "reverse"), scenes=("dry", "wet"), repeats=3,
         names=("mu_bb",)) -> list:
    """Rows of time and temporary memory of every case against the forward run; with several parameters
    `names` the gradient cases give all their derivatives at once, and `time_ratio_per_parameter` divides
    their time ratio by the number of parameters (the cost per parameter)."""
    rows = []
    for dry, steps in [(d, n) for d, n in ((True, steps_dry), (False, steps_wet)) if ("dry" if d else "wet") in scenes]:
        params, targets, _ = _targets((0,), steps, dry=dry, cache=cache, names=names)
        tg = targets[0]
        th = theta_of(params, [0.3] * len(names))
        state_bytes = sum(np.asarray(v).nbytes for v in jax.tree_util.tree_leaves(tg.state))

        def forward(t, target):
            return target_residuals(t, target, params, ForwardMode())

        def grad_with(mode):
            return lambda t, target: mode.residuals_and_jacobian(
                lambda u: target_residuals(u, target, params, mode), t)[1]

        # the fewest States one level of chunks can hold (≈ 2√n) and two levels (≈ 3∛n), with sizes that divide
        # the horizon (a remainder would compile the step once more); a level that cannot is left out
        layouts = {}
        for depth in (1, 2):
            k = CheckpointedChunks.fewest_states(steps, depth, exact=True)
            if k is not None and k < steps and len(CheckpointedChunks.for_states(steps, k).levels) == depth:
                layouts[depth] = k
        cases = {"forward run": forward}
        if "forward" in modes:
            cases["forward-mode gradient"] = grad_with(ForwardMode())
        if "reverse" in modes:
            for depth, k in layouts.items():
                cases[f"reverse-mode gradient ({k} stored States, {depth} level{'s' * (depth > 1)})"] = grad_with(
                    ReverseMode(stored_states=k))
            cases["reverse-mode gradient (every step checkpointed)"] = grad_with(ReverseMode())
            if not dry and 1 in layouts:  # the baseline of the collision's hand-written adjoint: JAX's own
                cases[f"reverse-mode gradient ({layouts[1]} stored States, 1 level, autodiff collision)"] = grad_with(
                    ReverseMode(stored_states=layouts[1], hand_adjoint=False))
        built = {name: _compiled(fn, th, tg) for name, fn in cases.items()}
        # every case timed in turn within each repeat, so a drift of the machine's speed hits them alike;
        # the ratio to the forward run is the median of the per-repeat ratios
        seconds = interleaved_ms([(c, (th, tg)) for c, _, _ in built.values()], 1, repeats) / 1e3
        ratios = np.median(seconds / seconds[:, :1], axis=0)
        base_temp = built["forward run"][2]
        for i, (name, (_, compile_s, temp)) in enumerate(built.items()):
            row = {"scene": "dry" if dry else "wet", "steps": steps, "case": name,
                   "median_s": float(np.median(seconds[:, i])), "compile_s": compile_s, "temp_bytes": temp,
                   "state_bytes": state_bytes, "time_ratio": float(ratios[i]), "parameters": list(names),
                   "time_ratio_per_parameter": float(ratios[i]) / (len(names) if i else 1),
                   "memory_ratio": (temp / base_temp) if temp and base_temp else None}
            rows.append(row)
            print(f"cost {row['scene']} {name}: {row['median_s']:.3f} s ({row['time_ratio']:.2f}x, "
                  f"{row['time_ratio_per_parameter']:.2f}x per parameter of {len(names)}), temp "
                  f"{(temp or 0) / 2**20:.1f} MiB = {(temp or 0) / state_bytes:.1f} States of {state_bytes / 2**20:.2f} MiB",
                  flush=True)
    return rows


def markdown(report) -> str:
    out = []
    if report.get("sweep"):
        out += ["| w | seed | s(μ = 0.1 … 0.5) (d_b) | line slope ds/dμ | mean AD slope | AD/grid sign agreement |",
                "|---|---|---|---|---|---|"]
        for r in report["sweep"]:
            out.append(f"| {r['width']:g} | {r['seed']} | {', '.join(f'{v:.3f}' for v in r['depth'])} | "
                       f"{r['line_slope']:+.3f} | {r['mean_ad_slope']:+.3f} | {r['sign_agreement']:.2f} |")
    if report.get("sweep_alien"):
        out += ["", "| seed | μ_ab | s (d_b) | AD ds/dμ_ab | Ψ (deg) | AD dΨ/dμ_ab |", "|---|---|---|---|---|---|"]
        for r in report["sweep_alien"]:
            out += [f"| {r['seed']} | {mu:g} | {s:.3f} | {ds:+.2f} | {a:.1f} | {da:+.0f} |"
                    for mu, s, ds, a, da in zip(r["mu_ab"], r["depth"], r["ad_depth_slope"], r["angle"],
                                                r["ad_angle_slope"])]
    if report.get("twin"):
        t = report["twin"]
        out += ["", f"Twin: μ* = {t['mu_true']}, start {t['mu_start']}, seeds {t['seeds']}: fitted "
                    f"{t['fitted']:.4f} ± {t['sigma']:.3f} (best iteration {t['best_iteration']}), within 10 % from "
                    f"iteration {t['first_iteration_within_10pct']}, {t['wall_s']:.0f} s"]
    if report.get("study"):
        out += ["", "| seed | μ* | start | optimiser | s(μ*) (d_b) | fitted | evaluation within 2 % | evaluations |",
                "|---|---|---|---|---|---|---|---|"]
        for r in report["study"]:
            out.append(f"| {r['seed']} | {r['truth']:g} | {r['start']:g} | {r['optimiser']} | {r['measured_depth']:.3f} | "
                       f"{r['fitted']:.4f} | {r['first_within'] if r['first_within'] else 'not reached'} | "
                       f"{r['evaluations']} |")
    if report.get("study_two"):
        out += ["", "| truth (μ_bb, μ_ab) | start | orientations | fitted ± σ | loss | evaluation within 5 % "
                    "| evaluations | wall (s) |", "|---|---|---|---|---|---|---|---|"]
        for r in report["study_two"]:
            fitted = ", ".join(f"{v:.4f} ± {e:.3f}" for v, e in zip(r["fitted"], r["sigma"]))
            out.append(f"| {r['truth'][0]:g}, {r['truth'][1]:g} | {r['start'][0]:g}, {r['start'][1]:g} | "
                       f"{' + '.join(r['orientations'])} | {fitted} | {r['loss']:.3g} | "
                       f"{r['first_within'] or 'not reached'} | {r['evaluations']} | {r['wall_s']:.0f} |")
    if report.get("cost"):
        out += ["", "| scene | steps | parameters | case | time (s) | × forward | × forward per parameter "
                    "| temp memory (MiB) | × forward |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in report["cost"]:
            mem = (r["temp_bytes"] or 0) / 2**20
            ratio = f"{r['memory_ratio']:.2f}" if r["memory_ratio"] else "–"
            per = r.get("time_ratio_per_parameter", r["time_ratio"])
            out.append(f"| {r['scene']} | {r['steps']} | {', '.join(r.get('parameters', ['mu_bb']))} | {r['case']} | "
                       f"{r['median_s']:.3f} | {r['time_ratio']:.2f} | {per:.2f} | {mem:.1f} | {ratio} |")
    return "\n".join(out)


def _pair(text: str) -> tuple:
    """"0.3,0.2" -> (0.3, 0.2): two friction coefficients, each in (0, 1)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(0.0 < v < 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give two friction coefficients in (0, 1) as MU_BB,MU_AB")
    return values


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench calibration", description=__doc__.split("\n\n")[0])
    p.add_argument("--parts", nargs="+", default=["sweep", "twin", "cost"],
                   choices=["sweep", "sweep_alien", "twin", "study", "study_two", "cost"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                   help="bed realizations (seeds 2 and 3 jam in the growth stage of this thin box)")
    p.add_argument("--steps", type=int, default=3000, help="horizon, release to rest (dry)")
    p.add_argument("--widths", type=float, nargs="+", default=[0.0, 0.05, 0.2], help="friction widths of the sweep")
    p.add_argument("--cost-steps", type=int, default=200, help="horizon of the wet cost case")
    p.add_argument("--cost-modes", nargs="+", default=["forward", "reverse"], choices=["forward", "reverse"],
                   help="gradient modes of the cost part (each against a forward run)")
    p.add_argument("--cost-scenes", nargs="+", default=["dry", "wet"], choices=["dry", "wet"])
    p.add_argument("--cost-repeats", type=int, default=3, help="timed repeats of every cost case (interleaved)")
    p.add_argument("--cost-params", nargs="+", default=["mu_bb"], choices=["mu_bb", "mu_ab"],
                   help="parameters of the cost part's gradients (all derivatives in one gradient call)")
    p.add_argument("--study-truths", type=float, nargs="+", default=[0.15, 0.3, 0.5], help="μ* of the study's twins")
    p.add_argument("--study-starts", type=float, nargs="+", default=[0.1, 0.3, 0.5],
                   help="start values of its fits (a start equal to a truth is skipped)")
    p.add_argument("--study-optimisers", nargs="+", default=["levenberg_marquardt", "adam"],
                   choices=["levenberg_marquardt", "adam"])
    p.add_argument("--study-seeds-adam", type=int, nargs="+", default=None,
                   help="seeds on which the study also runs Adam (default: all)")
    p.add_argument("--two-truths", type=_pair, nargs="+", default=[(0.3, 0.2)], metavar="MU_BB,MU_AB",
                   help="truths of the two-parameter study")
    p.add_argument("--two-starts", type=_pair, nargs="+", default=[(0.45, 0.4), (0.15, 0.1)], metavar="MU_BB,MU_AB",
                   help="start values of its fits")
    p.add_argument("--two-orientations", nargs="+", default=["vertical", "horizontal"],
                   choices=["vertical", "horizontal"], help="twin releases whose targets are fitted jointly")
    p.add_argument("--two-curve-every", type=int, default=300, help="steps between the curve's points")
    p.add_argument("--cache", default=None, help="bed cache folder (default: the scene default)")
    p.add_argument("--out", "--json", dest="out")
    p.add_argument("--markdown")
    args = p.parse_args(argv)
    with jax.enable_x64(True):  # the gradient checks are float64 (scoped, nothing global)
        return _run(args)


def _run(args) -> dict:
    t0 = time.perf_counter()
    report = {"benchmark": "calibration", "device": str(jax.devices()[0]), "jax": jax.__version__,
              "python": platform.python_version(), "dtype": "float64", "steps": args.steps}
    if "sweep" in args.parts:
        report["sweep"] = sweep(args.seeds, args.steps, args.widths, args.cache)
    if "sweep_alien" in args.parts:
        report["sweep_alien"] = sweep_alien(args.seeds, args.steps, args.cache)
    if "twin" in args.parts:
        report["twin"] = twin(args.seeds[:2], args.steps, args.cache)
    if "study" in args.parts:
        report["study"] = study(args.seeds, args.steps, args.cache, args.study_truths, args.study_starts,
                                tuple(args.study_optimisers), args.study_seeds_adam)
    if "study_two" in args.parts:
        report["study_two"] = study_two(args.seeds, args.steps, args.cache, args.two_truths, args.two_starts,
                                        tuple(args.two_orientations), args.two_curve_every)
    if "cost" in args.parts:
        report["cost"] = cost(args.steps, args.cost_steps, args.cache, args.cost_modes, args.cost_scenes,
                              args.cost_repeats, tuple(args.cost_params))
    report["wall_s"] = time.perf_counter() - t0
    return publish(report, markdown(report), args.out, args.markdown)
