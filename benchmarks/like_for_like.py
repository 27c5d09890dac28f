"""The paper's cases like for like: per case, Derksen's Re_i, s and Ψ∞ against jaxbed's at the closest
configuration this machine can run to rest.

    python benchmarks/like_for_like.py [--cases base_case lateral_8 ...] [--cells 6] [--seeds 0]
                                       [--contact-mode analytic|marker_pair] [--contact-ranges lattice|paper]
                                       [--bed-depth-db 16]
                                       [--horizontal-gap-db 6.62] [--out DIR] [--bed-cache DIR]
                                       [--quick] [--report] [--plan]

**The paper's numbers** are the ones its text states (`jaxbed.reference.DERKSEN_PUBLISHED`): Re_i for the base
case and the horizontal γ = 2, 3, 4 and cylinder-bed cases, the depth s for the base case and the horizontal γ = 4
case (each the mean of three realizations), and for the three cylinder-bed cases. Everything else (Ψ∞, the
friction pairs, the lateral series, the horizontal depths but γ = 4) is in the paper's figures only; those cells
of the table say so instead of a number read off a plot.

**What is run** for each case is the built-in scene of that name (the paper's Table 1 with the case's changes)
with only these changes, all of them listed in the table's "differs from the paper" column:

- the resolution: `--cells` per d_b (default 6) instead of 16, at the paper's Mach number
  (d_b²/(νΔt) = 25 600·n/16, τ = 0.511 at 6 cells), with the contact stiffness keeping the paper's overlap in units
  of d_b (`stiffness_scaling = "paper_resolution"`) and the virtual mass C_V = 1 that the light bed spheres need at
  such τ (benchmarks/RESULTS.md, the reduced-scale reproduction); `--contact-ranges paper` keeps instead the
  spring range δ₀ = 0.1Δx and lubrication range δ_d = Δx of the paper's 16 cells per d_b in units of d_b (3/8 of
  those at 6 cells), so that the contacts act as the paper's in physical units;
- the bed's coupling at 1.4 cells between markers and 2 solid-fraction sub-samples per cell axis (the intruder
  keeps the paper's 0.6 cells and 4; benchmarks/RESULTS.md, "Bed markers 1.4 cells apart");
- the bed is grown and settled **through the liquid** (`bed_settling = "wet"`, with the run's bed coupling) with
  its bottom 1.5 d_b fixed, one realization per seed (the paper's three realizations of the base case and of
  γ = 4 shift the release by 0, ±4 d_b in x over one bed: `--offsets`); `--bed-settling dry` settles it dry and
  damped instead (minutes rather than hours for the 4850 spheres of a 16·16 d_b bed);
- `--bed-depth-db` below the paper's 16 d_b lowers the box by the same amount (the 11.9 d_b of liquid above the
  bed kept); whether that is deep enough is checked per run (below);
- the horizontal cylinders are released with their lowest point `--horizontal-gap-db` above the bed (default 6.62
  d_b, the vertical cylinder's centre height: at the paper's stated 3.62 d_b they hit the bed ≈ 21 % slower than
  its Re_i, from 6.62 d_b within 1–3 %; benchmarks/RESULTS.md, "Impact Reynolds numbers at the paper's
  resolution"); the paper states h only for the base case;
- the Mach limit raised to 0.6: the streamed populations reach Mach 0.35–0.6 for a few steps right after impact at
  every resolution (same section); the largest value of each run is tabulated.

**Measured per run** (`jaxbed.metrics.from_run` on the run file): Re_i at first contact (the every-step series of
the cylinder), s = (z_bs − z_a)/d_b and Ψ at the end, the time to rest (speed below 1 % of the impact speed for the
rest of the run, for at least `REST_SPAN` = 5 d_a/|u_i| before the horizon) in t|u_i|/d_a, the cylinder's end
speed over its impact speed, and the **clearance**: the smallest
distance, over the run, between the cylinder's lowest point and the top of the fixed bottom layer (in d_b; a bed
deep enough keeps it positive — the paper's cylinders stay ≥ 10 d_b above the floor). A run is "like for like"
only when it is at rest and its clearance stayed positive.

Resumable: one run file (`<case>-<cells>-s<seed>[-<mode>].h5`, with a restart file while it runs) and one JSON row
per run under `--out`; a rerun skips finished rows and continues an interrupted run from its restart file. The
table is printed and written to `--out`/like_for_like.md, the cylinders' paths to `--out`/like_for_like.png
(`path_figure`, with the paper's stated depth as a dotted line; `--report`: tabulate what is there; `--plan`: print each
case's scene overrides, size and estimated run time without running anything; `--fit-file`: write the
`jaxbed calibrate` file that fits one μ = μ_bb = μ_ab on a case's configuration to the paper's published depth).
`--quick` (the CI test): the base case in a 4·4 d_b box over a 3 d_b dry-settled bed, run just past first contact.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from jaxbed.reference import DERKSEN_PUBLISHED

PAPER_CELLS = 16.0
PAPER_VISCOUS_STEPS = 25600.0
PAPER_BED_DEPTH_DB = 16.0
PAPER_GAP_DB = 3.62
HORIZONTAL_GAP_DB = 6.62
"""The horizontal cylinders' release height used here (d_b): the vertical one's centre height, 3.62 + 4 − 1."""
QUICK_DURATION_S = 0.07
"""The quick run's horizon (s): the fall of 3.62 d_b takes ≈ 0.05 s at 6 cells per d_b."""

CASES = tuple(DERKSEN_PUBLISHED)
"""The paper's cases, by the built-in scene that states each (`jaxbed scenes`)."""


CONTACT_RANGES = ("lattice", "paper")
"""`--contact-ranges`: "lattice", the paper's rule as worded at the run's own resolution (spring range δ₀ = 0.1Δx,
lubrication range δ_d = Δx; the spring keeping the paper's overlap in d_b); "paper", the ranges of the paper's own
16 cells per d_b kept in units of d_b (δ₀ = 0.1 d_b/16, δ_d = d_b/16, the same spring in N/m), so that the
contacts are the paper's in physical units and only the resolved flow differs."""


def _contact_ranges(args) -> str:
    return getattr(args, "contact_ranges", "lattice")


def case_sets(case: str, args, offset_db: float = 0.0) -> list[str]:
    """The `--set` overrides that turn the built-in scene `case` into the configuration run here."""
    from jaxbed.scene import preview_scene

    if case not in CASES:
        raise ValueError(f"case = {case!r}: expected one of {CASES}")
    cells = float(args.cells)
    contacts = (["numerics.stiffness_scaling='paper_resolution'"] if _contact_ranges(args) == "lattice" else
                ["numerics.stiffness_scaling='lattice'", f"numerics.contact_reference_cells_per_db={PAPER_CELLS:g}"])
    sets = [f"numerics.cells_per_db={cells:g}", f"numerics.viscous_steps={PAPER_VISCOUS_STEPS * cells / PAPER_CELLS:g}",
            *contacts, "numerics.virtual_mass=1.0",
            "numerics.groups.bed.marker_spacing=1.4", "numerics.groups.bed.solid_fraction_samples=2",
            f"numerics.bed_settling='{'dry' if args.quick else args.bed_settling}'", "numerics.mach_limit=0.6",
            f"numerics.contact_mode='{args.contact_mode}'", f"run.seed={args.seed}"]
    if args.bed_cache is not None:
        sets.append(f"run.bed_cache='{args.bed_cache}'")
    spec = preview_scene(case).spec.case
    lateral = spec.domain_db[:2]
    depth = 3.0 if args.quick else float(args.bed_depth_db)
    if args.quick:
        lateral = (4.0, 4.0)
    if depth != spec.bed_depth_db or args.quick:
        height = spec.domain_db[2] - spec.bed_depth_db + depth  # the liquid above the bed kept
        sets += [f"derksen.bed_depth_db={depth:g}", f"derksen.domain_db=[{lateral[0]:g}, {lateral[1]:g}, {height:g}]"]
    if spec.orientation == "horizontal" and args.horizontal_gap_db != spec.gap_db:
        sets.append(f"derksen.gap_db={args.horizontal_gap_db:g}")
    if offset_db:
        sets.append(f"derksen.offset_db={offset_db:g}")
    if args.quick:
        sets.append(f"run.duration={QUICK_DURATION_S:g}")
    return sets


def differences(case: str, args, offset_db: float = 0.0) -> list[str]:
    """How the configuration run differs from the paper's for this case, in words."""
    from jaxbed.scene import preview_scene

    run = preview_scene(case, case_sets(case, args, offset_db)).spec
    spec = preview_scene(case).spec.case
    dry = args.quick or args.bed_settling == "dry"
    contacts = ("the spring keeping the paper's overlap in d_b" if _contact_ranges(args) == "lattice" else
                "the contact ranges and spring of the paper's 16 cells per d_b kept in d_b (δ₀ = 0.1 d_b/16, "
                "δ_d = d_b/16)")
    out = [f"{args.cells:g} cells per d_b (paper 16), at the paper's Mach number (τ = "
           f"{run.figures['tau']:.4g}), {contacts}, "
           "virtual mass C_V = 1, bed markers 1.4 cells apart with 2 sub-samples, Mach limit 0.6",
           f"one bed realization of this code (seed {args.seed}), settled "
           f"{'dry (damped, no liquid)' if dry else 'through the liquid'}"]
    if args.quick:
        out.append("4·4 d_b box over a 3 d_b bed, run just past first contact (the CI check, not a result)")
    elif float(args.bed_depth_db) != spec.bed_depth_db:
        out.append(f"bed {args.bed_depth_db:g} d_b deep (paper {spec.bed_depth_db:g})")
    if spec.orientation == "horizontal" and args.horizontal_gap_db != spec.gap_db:
        out.append(f"released {args.horizontal_gap_db:g} d_b above the bed (paper: not stated; 3.62 d_b for the "
                   "vertical base case)")
    if args.contact_mode != "analytic":
        out.append(f"contact mode {args.contact_mode}")
    if offset_db:
        out.append(f"release shifted {offset_db:+g} d_b in x")
    return out


def _stem(case: str, args, offset_db: float) -> str:
    mode = "" if args.contact_mode == "analytic" else f"-{args.contact_mode}"
    shift = f"-x{offset_db:+g}" if offset_db else ""
    depth = "" if args.quick or float(args.bed_depth_db) == PAPER_BED_DEPTH_DB else f"-bed{args.bed_depth_db:g}"
    dry = "-dry" if args.bed_settling == "dry" and not args.quick else ""
    from jaxbed.scene import preview_scene

    horizontal = preview_scene(case).spec.case.orientation == "horizontal"
    gap = f"-h{args.horizontal_gap_db:g}" if horizontal and args.horizontal_gap_db != HORIZONTAL_GAP_DB else ""
    ranges = "" if _contact_ranges(args) == "lattice" else f"-r{_contact_ranges(args)}"
    return f"{case}-{args.cells:g}-s{args.seed}{shift}{depth}{gap}{dry}{mode}{ranges}{'-quick' if args.quick else ''}"


def clearance_db(run: dict) -> float:
    """Smallest distance over the records between the cylinder's lowest point and the top of the fixed bed
    layer, in d_b (the bed particles' equal-volume diameter; positive: the cylinder never reached the fixed layer).
    The lowest point is z_a −
    (ℓ_a/2)|cos Ψ| − (d_a/2) sin Ψ; a fixed particle's top is its centre plus its bounding radius (d/2 for a
    sphere, half its diagonal √(d² + ℓ²)/2 for a cylinder)."""
    from jaxbed.metrics import equal_volume_diameter, lowest_point_depth, tilt_angle_deg

    parts, series = run["particles"], run["series_particles"]
    group = np.asarray(parts["group"]).astype(str)
    a = int(np.nonzero(group == "alien")[0][0])
    fixed = np.asarray(parts["fixed"]).astype(bool) & (group == "bed")
    d_b = float(np.mean(equal_volume_diameter(parts["shape"], parts["diameter"], parts["length"])[group == "bed"]))
    if not fixed.any():
        return math.inf
    pos = np.asarray(series["position"])
    reach = 0.5 * np.hypot(np.asarray(parts["diameter"])[fixed], np.asarray(parts["length"])[fixed])
    top = float(np.max(pos[0, fixed, 2] + reach))
    psi = tilt_angle_deg(np.asarray(series["quaternion"])[:, a])
    below_top = lowest_point_depth((top - pos[:, a, 2]) / d_b, psi, float(parts["diameter"][a]),
                                   float(parts["length"][a]), d_b)  # the lowest point's depth below the top
    return float(-np.max(below_top))


def summary(path: Path) -> dict | None:
    """The measured row of a finished run file, or None when it is absent or not finished."""
    from jaxbed.io import read_finished
    from jaxbed.metrics import from_run

    run = read_finished(path)
    if run is None:
        return None
    res, attrs = run["results"], run["attrs"]
    out = from_run(run)
    parts = run["particles"]
    group = np.asarray(parts["group"]).astype(str)
    a = int(np.nonzero(group == "alien")[0][0])
    d_a = float(parts["diameter"][a])
    dx, dt = float(attrs["dx"]), float(attrs["dt"])
    nu = float(attrs["lattice_viscosity"]) * dx**2 / dt
    u_i = out.impact_reynolds * nu / d_a
    time_s = np.asarray(run["time"])
    u_end = float(np.linalg.norm(np.asarray(run["series_particles"]["velocity"])[-1, a]))
    scaled = lambda t: (t - out.first_contact_time) * u_i / d_a  # noqa: E731  t|u_i|/d_a after contact
    shape = [int(v) for v in attrs["shape"]]
    return {"shape": shape, "nodes": int(np.prod(shape)), "particles": int(len(group)),
            "tau": float(attrs["tau"]), "steps": int(res.get("steps", 0)), "horizon_s": float(time_s[-1]),
            "re_i": out.impact_reynolds, "first_contact_s": out.first_contact_time, "depth_db": out.penetration_depth,
            "angle_deg": out.final_angle_deg, "rest_time_s": out.rest_time,
            "rest_after_contact": scaled(out.rest_time) if math.isfinite(out.rest_time) else math.nan,
            "horizon_after_contact": scaled(time_s[-1]) if math.isfinite(out.first_contact_time) else math.nan,
            "end_speed_ratio": u_end / u_i if u_i > 0 else math.nan, "clearance_db": clearance_db(run),
            "max_mach": float(np.nanmax(np.asarray(run["diagnostics"]["max_mach"]))),
            "wall_s": float(res.get("wall_s", math.nan)) + float(res.get("wall_s_earlier", 0.0)), "file": str(path)}


def run_one(case: str, args, offset_db: float = 0.0) -> dict:
    """Run (or read) one case; returns its row (also written as JSON next to the run file)."""
    from jaxbed.config import precision_scope
    from jaxbed.driver import run_scene
    from jaxbed.scene import load_scene

    stem = _stem(case, args, offset_db)
    out = Path(args.out)
    path, row_file = out / f"{stem}.h5", out / f"{stem}.json"
    sets = case_sets(case, args, offset_db)
    if row_file.exists():
        row = json.loads(row_file.read_text())
        if [x for x in row["sets"] if not x.startswith("run.bed_cache")] != [
                x for x in sets if not x.startswith("run.bed_cache")]:
            raise SystemExit(f"{row_file} was run with other settings ({row['sets']}); use another --out")
        row["differences"] = differences(case, args, offset_db)  # the same settings, described as now
        return row
    row = {"case": case, "stem": stem, "cells_per_db": float(args.cells), "seed": args.seed, "offset_db": offset_db,
           "contact_mode": args.contact_mode, "contact_ranges": _contact_ranges(args), "sets": sets, "differences": differences(case, args, offset_db),
           "command": f"jaxbed run {case} " + " ".join(f'--set "{s}"' for s in sets)}
    measured = summary(path)
    if measured is None:
        t0 = time.perf_counter()
        scene = load_scene(case, sets)  # prepares (or loads) the bed: the first time, the slow part
        bed_s = time.perf_counter() - t0
        checkpoint = path.with_suffix(".restart.h5")
        resume = checkpoint if checkpoint.exists() else None
        print(f"\n== {stem}: {scene.shape} nodes, {len(scene.particles)} particles, {scene.n_steps} steps"
              f"{' (resumed)' if resume else ''}", flush=True)
        with precision_scope(scene.numerics.precision):
            report = run_scene(scene, path, checkpoint=checkpoint, resume=resume, progress=not args.quiet)
        measured = summary(path)
        if measured is None:
            again = "rerun to continue it" if report.status in ("interrupted", "paused") else "see its run file"
            raise RuntimeError(f"{stem}: the run ended {report.status} ({report.message}); {again}")
        checkpoint.unlink(missing_ok=True)
        row["bed_wall_s"] = bed_s
    row.update(measured)
    row["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                      "python": platform.python_version()}
    row_file.write_text(json.dumps(row))
    return row


FIT_SIGMA_DB = 0.1
"""The published depth's uncertainty in the fit (d_b): of the order of the bed-realization spread measured here
(0.03–0.15 d_b); the paper gives none."""


def fit_file(case: str, args) -> Path:
    """Write a `jaxbed calibrate` file that fits one μ (μ_bb = μ_ab, the fit parameter `mu`) on this case's
    configuration (the scene with `case_sets`) to the paper's published depth; returns its path. With several
    `--offsets` (the paper's 0 4 -4 for its means of three realizations), one target per release, each at the
    published mean with σ√n, which fits the mean of the n simulated depths to it at σ."""
    paper = DERKSEN_PUBLISHED[case]
    if paper.depth_db is None:
        raise ValueError(f"--fit {case}: the paper's text states no depth for it; cases with one: "
                         f"{[c for c, p in DERKSEN_PUBLISHED.items() if p.depth_db is not None]}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"fit-{_stem(case, args, 0.0)}.toml"
    offsets = list(getattr(args, "offsets", [0.0]))
    sigma = FIT_SIGMA_DB * math.sqrt(len(offsets))  # n targets at the paper's mean: the fit of the mean at σ
    targets = "".join(
        f'\n[[target]]\nname = "{case} x {x:+g} d_b"\nscene = "{case}"\n'
        f'set = [{", ".join(json.dumps(v) for v in case_sets(case, args, x))}]\ndry = false\n'
        f"depth = {paper.depth_db!r}\ndepth_sigma = {sigma:.6g}\n" for x in offsets)
    path.write_text(
        f"# mu = mu_bb = mu_ab fitted on {case} at {args.cells:g} cells per d_b to the paper's depth s = "
        f"{paper.depth_db:g} d_b ({paper.source})\n# (written by benchmarks/like_for_like.py; run it with "
        "`jaxbed calibrate` on this file; one evaluation is a forward-mode run of the whole case)\n\n"
        "[parameters]\nmu = { initial = 0.4, lower = 0.02, upper = 1.0 }\n\n"
        '[optimiser]\nname = "levenberg_marquardt"\niterations = 6\n\n'
        '[gradient]\nmode = "forward"\nbatch = false\n\n'
        f'[output]\nlog = "{path.stem}.csv"\n' + targets)
    return path


def plan(cases, args) -> str:
    """Each case's size and estimated run time on this machine (`jaxbed show`'s estimate, bed preparation
    excluded), and the overrides it is run with."""
    from jaxbed.estimate import format_seconds
    from jaxbed.scene import preview_scene

    lines = ["| case | nodes | particles | markers | steps | estimated run (this CPU, ±2×) |", "|---|---|---|---|---|---|"]
    for case in cases:
        p = preview_scene(case, case_sets(case, args))
        lines.append(f"| {case} | {p.skeleton.n_cells:,} | {p.n_particles:,} | {p.n_markers:,} | {p.n_steps:,} | "
                     f"{format_seconds(p.cost().total)} |")
    return "\n".join(lines)


REST_SPAN = 5.0
"""How long (t|u_i|/d_a) a run must have stayed at rest by its end to count as at rest: a single slow record at the
horizon is not rest."""


def at_rest_for(row: dict) -> float:
    """t|u_i|/d_a from the start of the rest (speed below 1 % of u_i from then on) to the horizon; 0 if never."""
    rest = row["rest_after_contact"]
    return row["horizon_after_contact"] - rest if math.isfinite(rest) else 0.0


def _fmt(v, spec=".3g"):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def table(rows: list[dict]) -> str:
    """The like-for-like table: the paper's stated figures against each run, its checks and its differences."""
    lines = ["| case | paper Re_i | jaxbed Re_i | paper s (d_b) | jaxbed s (d_b) | jaxbed Ψ∞ (°) | at rest after "
             "(t·u_i/d_a) | end speed / u_i | clearance over the fixed layer (d_b) | max Mach | like for like? | "
             "differs from the paper | wall s |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (CASES.index(r["case"]) if r["case"] in CASES else 99, r["stem"])):
        paper = DERKSEN_PUBLISHED.get(r["case"])
        p_re = _fmt(paper.re_i) if paper and paper.re_i else "not stated"
        p_s = "not stated" if not (paper and paper.depth_db) else (
            f"{paper.depth_db:g}" + (" (mean of 3)" if paper.depth_is_mean else ""))
        at_rest = at_rest_for(r) >= REST_SPAN
        ok = at_rest and r["clearance_db"] > 0
        verdict = "yes" if ok else ("no: not at rest" if not at_rest else "no: reached the fixed layer")
        shift = f" (x {r['offset_db']:+g} d_b)" if r["offset_db"] else ""
        lines.append(f"| {r['case']}{shift} | {p_re} | "
                     f"{_fmt(r['re_i'])} | {p_s} | {_fmt(r['depth_db'])} | {_fmt(r['angle_deg'])} | "
                     f"{_fmt(r['rest_after_contact'])} (horizon {_fmt(r['horizon_after_contact'])}) | "
                     f"{_fmt(r['end_speed_ratio'], '.3f')} | {_fmt(r['clearance_db'])} | {_fmt(r['max_mach'], '.2f')} | "
                     f"{verdict} | {'; '.join(r['differences'])} | {r['wall_s']:.0f} |")
    lines += ["", "Paper's sources: " + "; ".join(f"{c}: {DERKSEN_PUBLISHED[c].source}"
                                                   for c in dict.fromkeys(r["case"] for r in rows) if c in CASES) + "."]
    return "\n".join(lines)


def path_figure(rows: list[dict]):
    """The cylinders' paths of the rows whose run files are here, overlaid (`jaxbed.scenarios.derksen.compare`: height over
    the bed surface, vertical velocity and tilt against t|u_i|/d_a), with the depth the paper states for a case
    drawn as a dotted line at −s on the height panel; None when no run file is found."""
    from jaxbed.io import read_run
    from jaxbed.scenarios.derksen.compare import compare_figure

    found = [r for r in sorted(rows, key=lambda r: r["stem"]) if Path(r["file"]).exists()]
    if not found:
        return None
    fig = compare_figure([(r["stem"], read_run(r["file"], load_fields=False)) for r in found])
    height = fig.axes[0]
    for case in dict.fromkeys(r["case"] for r in found):
        paper = DERKSEN_PUBLISHED.get(case)
        if paper is not None and paper.depth_db is not None:
            height.axhline(-paper.depth_db, color="black", ls=":", lw=1.0, gid=f"paper:{case}")
            height.annotate(f"paper: {case} s = {paper.depth_db:g}", (0.98, -paper.depth_db), xycoords=(
                "axes fraction", "data"), ha="right", va="bottom", fontsize=7)
    return fig


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", nargs="+", default=["base_case"], choices=CASES)
    p.add_argument("--cells", type=float, default=6.0, help="cells per d_b (the paper: 16)")
    p.add_argument("--seed", type=int, default=0, help="bed realization")
    p.add_argument("--offsets", nargs="+", type=float, default=[0.0],
                   help="release shifts in x (d_b); the paper's three realizations: 0 4 -4")
    p.add_argument("--contact-mode", default="analytic", choices=("analytic", "marker_pair"))
    p.add_argument("--contact-ranges", default="lattice", choices=CONTACT_RANGES,
                   help="lattice: the paper's rule at the run's resolution (δ₀ = 0.1Δx, δ_d = Δx); paper: the "
                        "paper's 16-cell ranges kept in d_b")
    p.add_argument("--bed-depth-db", type=float, default=PAPER_BED_DEPTH_DB)
    p.add_argument("--bed-settling", default="wet", choices=("wet", "dry"),
                   help="how the bed is prepared: through the liquid (the paper's) or dry and damped (fast)")
    p.add_argument("--horizontal-gap-db", type=float, default=HORIZONTAL_GAP_DB)
    p.add_argument("--out", default="like-for-like-runs")
    p.add_argument("--bed-cache", default=None)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--report", action="store_true", help="only tabulate the JSON rows already in --out")
    p.add_argument("--plan", action="store_true", help="print sizes and run-time estimates, run nothing")
    p.add_argument("--fit-file", action="store_true",
                   help="write, for each case with a published depth, the `jaxbed calibrate` file that fits one mu "
                        "to it on this configuration (nothing run)")
    args = p.parse_args(argv)
    if args.quick:
        args.cases, args.offsets = ["base_case"], [0.0]
    if args.fit_file:
        files = [fit_file(case, args) for case in args.cases]
        print("\n".join(f"jaxbed calibrate {f}" for f in files))
        return {"fit_files": files}
    if args.plan:
        text = plan(args.cases, args)
        print(text)
        return {"plan": text}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.report:
        rows = [json.loads(f.read_text()) for f in sorted(out.glob("*.json"))]
    else:
        rows = []
        for case in args.cases:
            for offset in args.offsets:
                row = run_one(case, args, offset)
                rows.append(row)
                print(f"{row['stem']}: Re_i = {_fmt(row['re_i'])}, s = {_fmt(row['depth_db'])} d_b, "
                      f"Ψ = {_fmt(row['angle_deg'])}°, clearance {_fmt(row['clearance_db'])} d_b, "
                      f"{row['wall_s']:.0f} s", flush=True)
    text = table(rows)
    (out / "like_for_like.md").write_text(text + "\n")
    print(text)
    figure = path_figure(rows)
    if figure is not None:
        figure.savefig(out / "like_for_like.png", dpi=100)
        print(f"figure: {out / 'like_for_like.png'}")
    return {"rows": rows}


if __name__ == "__main__":
    main()
