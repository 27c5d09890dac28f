"""How the penetration depth moves with resolution, and what that does to a friction coefficient fitted on a
coarse grid.

    python benchmarks/resolution.py [--cells 6 8 10 12] [--contacts physical lattice spring] [--seeds 0 1 2]
                                    [--fit] [--out DIR] [--bed-cache DIR] [--quick] [--report]

**The case** is the built-in scene `derksen_twin` with the liquid: a short vertical cylinder (ℓ_a = d_a = 2 d_b,
γ = 4, Ar = 10³) released 2 d_b above an 85-sphere bed (4·4 d_b, ρ_b/ρ = 1.1, the bottom 1.5 d_b fixed) in a
4·4·10 d_b box, μ_bb = μ_ab = 0.25 — the case the calibration twin experiments fit μ_bb on.

**One scene, several lattices.** The scene is kept in SI units — the domain, the bed realization (positions in
metres, prepared at 6 cells per d_b), the liquid, the particles, the run's horizon — and only the lattice spacing
Δx = d_b/n changes. τ stays 0.6, so Δt ∝ Δx² (diffusive scaling: the lattice Mach number falls as 1/n and the
steps to the horizon grow as n²).

**Contacts**, three readings (`--contacts`):

- `physical`: the spring range δ₀ and the lubrication range δ_d kept in units of d_b at their 6-cell values,
  δ₀ = 0.1 d_b/6 and δ_d = d_b/6 (0.1 n/6 and n/6 cells), so that the weight-rule stiffness (0.6 δ₀ under one
  bed particle's net weight) is the same spring in N/m at every n: the contact model is the same in physical
  units while the grid is refined;
- `lattice`: the paper's rule at each resolution, δ₀ = 0.1Δx and δ_d = Δx, k from 0.6 δ₀ = 0.06Δx: the
  contact model moves with the grid, as it does for a user who runs the paper's model at another resolution;
- `spring`: the spring range δ₀ (and with it the spring) in units of d_b as in `physical`, the lubrication range
  δ_d = Δx as in `lattice` — the spring as surface physics, the lubrication correction as the closure of the
  gap flow the grid does not resolve.

All three are identical at 6 cells per d_b.

**Measured per run** (from the run file, `jaxbed.metrics.from_run`): Re_i at first contact (the every-step
series of the cylinder), the depth s = (z_bs − z_a)/d_b and the angle Ψ at the horizon, the cylinder's speed at
the horizon against its impact speed, and the time to rest by the paper's criterion (speed below 1 % of the
impact speed) where it is reached. The horizon is the scene's 0.0729 s (its 3000 steps at 6 cells per d_b),
the time the twin experiments fit depths at; the observed order and a Richardson estimate come from the three
finest resolutions (`jaxbed.metrics.observed_order`).

**The fit** (`--fit`): for each reading, μ_bb fitted at the coarsest resolution (`jaxbed calibrate`,
Levenberg–Marquardt, forward-mode derivatives, float64, start 0.45, bounds 0–1) to the depth of that reading's
finest run, as a user who calibrates on the coarse grid would; the distance of the fitted μ_bb from the 0.25 that produced the depth is the calibration
error of the coarse grid. The calibration file is written to `--out` and can be rerun by itself.

Resumable: one run file (`<contacts>-<n>-s<seed>.h5`) and one JSON row per run, one JSON file per fit, under
`--out`; a rerun skips what is finished, and a run stopped with Ctrl-C continues from its checkpoint. The tables
are printed and written to `--out`/resolution.md, the figure to `--out`/resolution.png (`--report`: tabulate and
plot what is there, nothing run).
`--quick` (the CI test): 6 and 7 cells per d_b, to 0.016 s (just past first contact), no fit.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import tomllib
from pathlib import Path

import numpy as np

from jaxbed.metrics import observed_order

SCENE = "derksen_twin"
BASE_CELLS = 6.0
"""The resolution the bed is prepared at and the contact ranges are referred to (cells per d_b)."""
TRUE_MU_BB = 0.25
QUICK_HORIZON_S = 0.016
CONTACTS = ("physical", "lattice", "spring")
DEPTH_SIGMA_DB = 0.05
"""The depth's measurement scale in the fit (d_b): the residual is (s − s_measured)/σ."""


def base_scene(seed: int, bed_cache) -> dict:
    """The built-in scene at its own 6 cells per d_b, bed included, as a generic scene dict in SI units."""
    from jaxbed.scene import load_scene

    sets = [f"run.seed={seed}"] + ([] if bed_cache is None else [f"run.bed_cache='{bed_cache}'"])
    scene = load_scene(SCENE, sets)
    return tomllib.loads(scene.to_toml())


def scene_at(base: dict, cells: float, contacts: str, horizon_s: float | None = None, records: int = 60) -> dict:
    """`base` (at `BASE_CELLS`) on a lattice of `cells` per d_b: Δx scaled by BASE_CELLS/cells, τ kept; with
    `contacts` = "physical" δ₀ and δ_d kept in units of d_b (in cells × cells/BASE_CELLS), "lattice" the scene's
    own 0.1Δx and Δx, "spring" δ₀ in units of d_b and δ_d = Δx. The horizon (SI) is the base scene's unless
    given; `records` samples of the particles."""
    from jaxbed.scenarios.derksen import reference_ranges

    if contacts not in CONTACTS:
        raise ValueError(f"contacts = {contacts!r}: expected one of {CONTACTS}")
    data = json.loads(json.dumps(base))  # a deep copy
    data["numerics"]["dx"] = base["numerics"]["dx"] * BASE_CELLS / cells
    if contacts != "lattice":  # the Derksen scenes' contact_reference_cells_per_db = BASE_CELLS
        ranges = "spring" if contacts == "spring" else "spring_and_lubrication"
        data["contact"].update(reference_ranges(cells, BASE_CELLS, ranges))
    run = data["run"]
    run["duration"] = base["run"]["duration"] if horizon_s is None else float(horizon_s)
    run["record_interval"] = run["duration"] / records
    run.pop("field_interval", None)
    run.pop("chunk_steps", None)  # the default: a multiple of the record interval at this resolution
    run["checkpoint"] = True  # a stopped run continues from the restart file next to its run file
    data["name"] = f"{SCENE}-{contacts}-{cells:g}"
    data["description"] = (f"{SCENE} on {cells:g} cells per d_b ({contacts} contact ranges), the bed of "
                           f"{BASE_CELLS:g} cells per d_b")
    return data


def _stem(contacts: str, cells: float, seed: int, quick: bool) -> str:
    return f"{contacts}-{cells:g}-s{seed}{'-quick' if quick else ''}"


def summary(path: Path, contacts: str, cells: float, seed: int) -> dict | None:
    """The row of a finished run file, or None when it is absent or not finished."""
    from jaxbed.io import read_finished
    from jaxbed.metrics import from_run

    run = read_finished(path)
    if run is None:
        return None
    res = run["results"]
    scene = tomllib.loads(str(run["attrs"]["scene"]))
    out = from_run(run)
    parts = run["particles"]
    alien = int(np.nonzero(np.asarray(parts["group"]).astype(str) == "alien")[0][0])
    d_a = float(parts["diameter"][alien])
    u_i = out.impact_reynolds * float(scene["fluid"]["viscosity"]) / d_a
    u_end = float(np.linalg.norm(np.asarray(run["series_particles"]["velocity"])[-1, alien]))
    shape = [int(v) for v in run["attrs"]["shape"]]
    return {"contacts": contacts, "cells_per_db": cells, "seed": seed, "shape": shape, "nodes": int(np.prod(shape)),
            "tau": float(scene["numerics"]["tau"]), "dt_s": float(run["attrs"]["dt"]),
            "steps": int(res.get("steps", 0)), "spring_range_cells": float(scene["contact"]["spring_range"]),
            "lubrication_range_cells": float(scene["contact"]["lubrication_range"]),
            "horizon_s": float(np.asarray(run["time"])[-1]), "re_i": out.impact_reynolds,
            "first_contact_s": out.first_contact_time, "depth_db": out.penetration_depth,
            "angle_deg": out.final_angle_deg, "rest_time_s": out.rest_time,
            "end_speed_ratio": u_end / u_i if u_i > 0 else math.nan, "wall_s": float(res.get("wall_s", math.nan)),
            "file": str(path)}


def run_one(base: dict, contacts: str, cells: float, seed: int, args) -> dict:
    """Run (or read) one resolution; returns its row (also written as JSON next to the run file)."""
    from jaxbed.config import precision_scope
    from jaxbed.driver import run_scene
    from jaxbed.scene import load_scene

    stem = _stem(contacts, cells, seed, args.quick)
    path, row_file = Path(args.out) / f"{stem}.h5", Path(args.out) / f"{stem}.json"
    if row_file.exists():
        return json.loads(row_file.read_text())
    data = scene_at(base, cells, contacts, QUICK_HORIZON_S if args.quick else None)
    scene = load_scene(data)
    checkpoint = path.with_suffix(".restart.h5")
    resume = checkpoint if checkpoint.exists() and summary(path, contacts, cells, seed) is None else None
    print(f"\n== {stem}: {scene.shape} nodes, {scene.n_steps} steps{' (resumed)' if resume else ''}", flush=True)
    with precision_scope(scene.numerics.precision):
        report = run_scene(scene, path, checkpoint=checkpoint, resume=resume, progress=not args.quiet)
    row = summary(path, contacts, cells, seed)
    if row is None:
        raise RuntimeError(f"{stem}: the run ended {report.status} ({report.message}); rerun to continue it")
    row["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                      "python": platform.python_version()}
    row_file.write_text(json.dumps(row))
    checkpoint.unlink(missing_ok=True)
    return row


def calibration_file(out: Path, base: dict, cells: float, depth_db: float, contacts: str = "physical") -> Path:
    """Write the coarse grid's scene and a `jaxbed calibrate` file that fits μ_bb on it to `depth_db`; returns
    the calibration file's path."""
    from jaxbed.scene import load_scene

    scene_file = out / f"fit-scene-{contacts}-{cells:g}.toml"
    data = scene_at(base, cells, contacts)
    data["run"]["checkpoint"] = False
    scene_file.write_text(load_scene(data).to_toml())
    path = out / f"fit-{contacts}-{cells:g}.toml"
    path.write_text(
        f"# mu_bb fitted on {cells:g} cells per d_b to the depth s = {depth_db:.6g} d_b of the finest run\n"
        "# (written by benchmarks/resolution.py; rerun with `jaxbed calibrate` on this file)\n\n"
        "[parameters]\nmu_bb = { initial = 0.45, lower = 0.0, upper = 1.0 }\n\n"
        '[optimiser]\nname = "levenberg_marquardt"\niterations = 8\n\n'
        '[gradient]\nmode = "forward"\nbatch = false\n\n'
        f'[output]\nlog = "fit-{contacts}-{cells:g}.csv"\n\n'
        f'[[target]]\nscene = "{scene_file.name}"\ndry = false\n'
        f"depth = {depth_db!r}\ndepth_sigma = {DEPTH_SIGMA_DB}\n")
    return path


def series(rows: list[dict], contacts: str, seed: int) -> list[dict]:
    """The rows of one contact reading and bed realization by resolution; the `BASE_CELLS` run, identical for
    every reading, is taken from another one where this one has none."""
    mine = {r["cells_per_db"]: r for r in rows if r["contacts"] == contacts and r["seed"] == seed}
    if BASE_CELLS not in mine:
        shared = [r for r in rows if r["cells_per_db"] == BASE_CELLS and r["seed"] == seed]
        if shared:
            mine[BASE_CELLS] = shared[0]
    return [mine[n] for n in sorted(mine)]


def run_fit(base: dict, rows: list[dict], args, contacts: str = "physical") -> dict | None:
    """Fit μ_bb on the coarsest resolution to the finest `contacts` run's depth (or read the fit's JSON)."""
    mine = series(rows, contacts, args.seeds[0])
    if len(mine) < 2:
        return None
    coarse, fine = mine[0], mine[-1]
    result_file = Path(args.out) / f"fit-{contacts}-{coarse['cells_per_db']:g}-to-{fine['cells_per_db']:g}.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    from jaxbed.calibration.config import run_calibration
    from jaxbed.config import precision_scope

    path = calibration_file(Path(args.out), base, coarse["cells_per_db"], fine["depth_db"], contacts)
    t0 = time.perf_counter()
    with precision_scope("float64"):  # as `jaxbed calibrate`: derivatives and the fit in float64
        result = run_calibration(path, progress=not args.quiet)
    fit = {"contacts": contacts, "fit_cells_per_db": coarse["cells_per_db"], "target_cells_per_db": fine["cells_per_db"],
           "target_depth_db": fine["depth_db"], "coarse_depth_at_truth_db": coarse["depth_db"],
           "true_mu_bb": TRUE_MU_BB, "mu_bb": result.values["mu_bb"], "sigma_mu_bb": result.sigma["mu_bb"],
           "evaluations": result.evaluations, "loss": result.loss, "wall_s": time.perf_counter() - t0,
           "history": list(result.history),
           "file": str(path)}
    result_file.write_text(json.dumps(fit))
    return fit


def _fmt(v, spec=".4g"):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def tables(rows: list[dict], fits: list[dict]) -> str:
    lines = ["| contacts | cells per d_b | seed | nodes | steps | δ₀, δ_d (cells) | Re_i | s (d_b) | Ψ (°) "
             "| speed / impact speed at the horizon | rest at (s) | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["contacts"], r["cells_per_db"], r["seed"])):
        lines.append(f"| {r['contacts']} | {r['cells_per_db']:g} | {r['seed']} | {r['nodes']:,} | {r['steps']} | "
                     f"{r['spring_range_cells']:.3g}, {r['lubrication_range_cells']:.3g} | {_fmt(r['re_i'])} | "
                     f"{_fmt(r['depth_db'])} | {_fmt(r['angle_deg'], '.3g')} | {_fmt(r['end_speed_ratio'], '.3f')} | "
                     f"{_fmt(r['rest_time_s'])} | {r['wall_s']:.0f} |")
    lines += ["", "| contacts | quantity | values (coarse → fine) | observed order p | Richardson limit | "
              "finest − Richardson |", "|---|---|---|---|---|---|"]
    seed0 = min((r["seed"] for r in rows), default=0)
    for contacts in dict.fromkeys(r["contacts"] for r in rows):
        mine = series(rows, contacts, seed0)
        cells = [r["cells_per_db"] for r in mine]
        for key, label in (("re_i", "Re_i"), ("depth_db", "s (d_b)"), ("angle_deg", "Ψ (°)")):
            values = [r[key] for r in mine]
            p, limit = observed_order(values, cells)
            lines.append(f"| {contacts} | {label} | {', '.join(_fmt(v) for v in values)} | {_fmt(p, '.2f')} | "
                         f"{_fmt(limit)} | {_fmt(None if limit is None else values[-1] - limit)} |")
    coarsest = min((r["cells_per_db"] for r in rows), default=None)
    spread = list({r["seed"]: r["depth_db"] for r in rows if r["cells_per_db"] == coarsest}.values())
    if len(spread) > 1:
        lines += ["", f"Bed realizations at the coarsest resolution ({len(spread)}): s = "
                      f"{np.mean(spread):.4g} ± {np.std(spread, ddof=1):.2g} d_b (mean ± sample standard deviation), "
                      f"range {min(spread):.4g}–{max(spread):.4g}."]
    for f in fits:
        lines += ["", f"Fit ({f['contacts']} contacts): μ_bb fitted at {f['fit_cells_per_db']:g} cells per d_b to "
                      f"s = {f['target_depth_db']:.4g} d_b of {f['target_cells_per_db']:g} cells per d_b: "
                      f"**μ_bb = {f['mu_bb']:.4g} ± {f['sigma_mu_bb']:.2g}** against the true {f['true_mu_bb']:g} "
                      f"({f['mu_bb'] - f['true_mu_bb']:+.3g}); at the true μ_bb the coarse grid gives "
                      f"s = {f['coarse_depth_at_truth_db']:.4g} d_b; {f['evaluations']} evaluations, "
                      f"{f['wall_s']:.0f} s."]
    return "\n".join(lines)


def figure(rows: list[dict], fits: list[dict]):
    """s, Ψ and Re_i against the resolution, one line per contact reading (the first bed realization), the
    other realizations at the coarsest resolution as grey dots, and each fit's target depth; a
    `jaxbed.plots.Figure` (it renders in Jupyter)."""
    from jaxbed.plots import Figure

    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    seed0 = min((r["seed"] for r in rows), default=0)
    for contacts, colour in zip(CONTACTS, ("tab:blue", "tab:orange", "tab:green")):
        mine = series(rows, contacts, seed0)
        if len(mine) < 2 or not any(r["contacts"] == contacts for r in rows):
            continue
        n = [r["cells_per_db"] for r in mine]
        for ax, key in zip(axes, ("depth_db", "angle_deg", "re_i")):
            ax.plot(n, [r[key] for r in mine], "o-", color=colour, label=f"{contacts} contact ranges")
    for ax, key, label in zip(axes, ("depth_db", "angle_deg", "re_i"),
                              ("s = (z_bs − z_a)/d_b at the horizon (–)", "Ψ at the horizon (deg)", "Re_i (–)")):
        others = [r for r in rows if r["seed"] != seed0]
        ax.plot([r["cells_per_db"] for r in others], [r[key] for r in others], ".", color="grey",
                label="other bed realizations")
        ax.set(xlabel="cells per d_b", ylabel=label)
    for f in fits:
        axes[0].axhline(f["target_depth_db"], ls=":", color="k", lw=0.8)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{SCENE} with the liquid: one SI scene on several lattices (τ = 0.6, bed of {BASE_CELLS:g} cells "
                 "per d_b)", fontsize=10)
    return fig


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cells", nargs="+", type=float, default=[6, 8, 10, 12])
    p.add_argument("--contacts", nargs="+", default=["physical"], choices=CONTACTS,
                   help="contact-range readings (the module docstring); the base resolution is run once for all")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2],
                   help="bed realizations; the first at every resolution, the others at the coarsest only")
    p.add_argument("--fit", action="store_true", help="fit mu_bb on the coarsest grid to the finest depth")
    p.add_argument("--out", default="resolution-runs")
    p.add_argument("--bed-cache", default=None)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--report", action="store_true", help="only tabulate the JSON files already in --out")
    args = p.parse_args(argv)
    if args.quick:
        args.cells, args.seeds, args.fit = [6.0, 7.0], [0], False
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.report:
        rows = [json.loads(f.read_text()) for f in sorted(out.glob("*-s*.json")) if not f.name.startswith("fit-")]
        fits = [json.loads(f.read_text()) for f in sorted(out.glob("fit-*-to-*.json"))]
    else:
        rows, fits, bases = [], [], {}
        cells = sorted(args.cells)
        # the readings coincide at the base resolution: that run is made once, under the first reading's name
        plan = list(dict.fromkeys((CONTACTS[0] if n == BASE_CELLS else c, n, args.seeds[0])
                                  for n in cells for c in args.contacts))
        first = plan[0][0]
        plan[1:1] = [(first, cells[0], s) for s in args.seeds[1:]]  # the spread, right after the first
        for contacts, n, seed in plan:
            if seed not in bases:
                bases[seed] = base_scene(seed, args.bed_cache)
            row = run_one(bases[seed], contacts, n, seed, args)
            rows.append(row)
            print(f"{contacts} contacts, {n:g} cells per d_b, seed {seed}: Re_i = {_fmt(row['re_i'])}, "
                  f"s = {_fmt(row['depth_db'])} d_b, Ψ = {_fmt(row['angle_deg'], '.3g')}°, {row['wall_s']:.0f} s",
                  flush=True)
        if args.fit:
            for contacts in args.contacts:
                fit = run_fit(bases[args.seeds[0]], rows, args, contacts)
                if fit is not None:
                    fits.append(fit)
    text = tables(rows, fits)
    (out / "resolution.md").write_text(text + "\n")
    if rows:
        figure(rows, fits).savefig(out / "resolution.png", dpi=120)
    print(text)
    return {"rows": rows, "fits": fits}


if __name__ == "__main__":
    main()
