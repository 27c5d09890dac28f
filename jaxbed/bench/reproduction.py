"""Reduced-scale reproduction of Derksen's trends: depth s and final angle Ψ∞ of the vertical
cylinder for the paper's friction pairs (μ_bb, μ_ab) = (0.15, 0.15), (0.25, 0.25), (0.5, 0.25) and of the
horizontal cylinder for γ = 2, 4, 6 (and at γ = 4 for μ = 0.15 and 0.5, where the paper finds
s(0.15) ≈ 5 s(0.5)), with several bed realizations of one case.

    jaxbed bench reproduction [--cases mu15 mu25 mu50 gamma2 gamma4 gamma6 gamma4_mu15 gamma4_mu50] [--seeds 0]
                              [--seed-case mu25 --extra-seeds 1 2] [--steps N] [--stiffness-factor K]
                              [--virtual-mass C_V] [--archimedes AR --tau T] [--gap H] [--aspect A --height Z]
                              [--bed-depth B] [--dir reproduction]
                              [--out reproduction.json] [--markdown reproduction.md]

Every case is the built-in `reduced_base_case` (6 cells per d_b, 8·8 d_b, a 303-sphere bed 4 d_b deep,
ℓ_a/d_a = 2, Ar = 5·10³, τ = 0.56) with the case's overrides and the series' `Variant` (stiffness factor,
virtual mass, or the Reynolds number: `--archimedes 1.1e5 --tau 0.51 --virtual-mass 1` is the paper's Ar, which
fails without the virtual mass, benchmarks/RESULTS.md). The horizontal series keeps the paper's reading
"same cylinder, liquid and gravity, heavier material": Ar ∝ γ − 1. Each run writes
DIR/<case>-s<seed>.h5 and its plots; a run file that already holds a Derksen outcome is read instead of
rerun, so the command resumes after an interruption. At the end: `sweep_mu_bb.png` and `sweep_gamma.png`
in DIR, the JSON report and a Markdown table (Re_i, s, Ψ∞, rest time, the largest bed–bed overlap at the
end, wall time). On the 2-core CPU one run of 3000 steps takes ≈ 9 minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import time
from pathlib import Path

import jax
import numpy as np

from ..bed.metrics import max_overlap
from ..config import precision_scope
from ..driver import run_scene
from ..io import read_finished, scene_of
from ..metrics import lowest_point_depth
from ..plot import plot_run
from ..scenarios.derksen.figures import domain_of
from ..scenarios.derksen.sweep import plot_sweep, run_parameter
from ..scene import load_scene, preview_scene
from .output import publish

SCENE = "reduced_base_case"
CASES = {
    "mu15": {"orientation": "vertical", "mu_bb": 0.15, "mu_ab": 0.15},
    "mu25": {"orientation": "vertical", "mu_bb": 0.25, "mu_ab": 0.25},
    "mu50": {"orientation": "vertical", "mu_bb": 0.5, "mu_ab": 0.25},
    "gamma2": {"orientation": "horizontal", "gamma": 2.0},
    "gamma4": {"orientation": "horizontal", "gamma": 4.0},
    "gamma6": {"orientation": "horizontal", "gamma": 6.0},
    "gamma4_mu15": {"orientation": "horizontal", "gamma": 4.0, "mu_bb": 0.15, "mu_ab": 0.15},
    "gamma4_mu50": {"orientation": "horizontal", "gamma": 4.0, "mu_bb": 0.5, "mu_ab": 0.5},
}


@dataclasses.dataclass(frozen=True)
class Variant:
    """What every run of a series changes in `reduced_base_case` besides its case (defaults: nothing).

    stiffness_factor  numerics.stiffness_factor (run files get -k<factor>)
    virtual_mass      numerics.virtual_mass C_V, the light-particle stabilisation (-vm<C_V>)
    archimedes        Ar of the γ = γ₀ cases (-ar<Ar>); a horizontal case of γ gets Ar (γ − 1)/(γ₀ − 1)
    tau               numerics.tau, the relaxation time that sets the lattice viscosity (-tau<τ>)
    gap_db            derksen.gap_db, the release gap h/d_b above the bed surface (-gap<h>; the scene: 1)
    aspect            derksen.aspect, the cylinder's ℓ_a/d_a (-asp<A>; the scene: 2, the paper: 4)
    height_db         the domain height L_z in d_b (-z<Z>; the scene: 12). A dry-settled sphere bed does not
                      depend on it (bed 0 is the same to the last bit at 12 and 18 d_b).
    bed_depth_db      derksen.bed_depth_db, the bed's depth in d_b (-bed<B>; the scene: 4, of which the bottom
                      1.5 d_b are fixed; the paper: 16); a deeper bed has more spheres, so its seeds give other
                      realizations than the 4 d_b bed's
    contact_mode      numerics.contact_mode (-mp for "marker_pair"; the scene: "analytic")
    contact_pairing   numerics.contact_pairing of the marker pairs (-nearest for "nearest"; the scene: "all")
    """

    stiffness_factor: float = 1.0
    virtual_mass: float = 0.0
    archimedes: float | None = None
    tau: float | None = None
    gap_db: float | None = None
    aspect: float | None = None
    height_db: float | None = None
    bed_depth_db: float | None = None
    contact_mode: str = "analytic"
    contact_pairing: str = "all"

    @classmethod
    def of_row(cls, row: dict) -> "Variant":
        """The variant recorded in a summary row (rows from before a field existed get its default)."""
        return cls(**{f.name: row.get(f.name, f.default) for f in dataclasses.fields(cls)})

    def _parts(self):
        parts = [(f"-k{self.stiffness_factor:g}", f"k × {self.stiffness_factor:g}")] if self.stiffness_factor != 1.0 else []
        parts += [(f"-vm{self.virtual_mass:g}", f"C_V = {self.virtual_mass:g}")] if self.virtual_mass else []
        parts += [(f"-ar{self.archimedes:g}", f"Ar = {self.archimedes:g}")] if self.archimedes is not None else []
        parts += [(f"-tau{self.tau:g}", f"τ = {self.tau:g}")] if self.tau is not None else []
        parts += [(f"-gap{self.gap_db:g}", f"h = {self.gap_db:g} d_b")] if self.gap_db is not None else []
        parts += [(f"-asp{self.aspect:g}", f"ℓ_a/d_a = {self.aspect:g}")] if self.aspect is not None else []
        parts += [(f"-z{self.height_db:g}", f"L_z = {self.height_db:g} d_b")] if self.height_db is not None else []
        parts += [(f"-bed{self.bed_depth_db:g}", f"bed {self.bed_depth_db:g} d_b")] if self.bed_depth_db is not None else []
        parts += [("-mp", "marker-pair contacts")] if self.contact_mode == "marker_pair" else []
        parts += [("-nearest", "nearest-marker pairing")] if self.contact_pairing == "nearest" else []
        return parts

    @property
    def suffix(self) -> str:
        """Run-file suffix: "" for the scene's own settings, else -k…, -vm…, -ar…, -tau…, -gap…, -asp…, -z…, -bed…,
        -mp in this order."""
        return "".join(p[0] for p in self._parts())

    @property
    def label(self) -> str:
        """Table label, e.g. "k × 4, C_V = 1" ("" for the scene's own settings)."""
        return ", ".join(p[1] for p in self._parts())


def overrides(case: str, seed: int, steps: int | None, cache: Path, variant: Variant = Variant()) -> list[str]:
    """`--set` overrides of `reduced_base_case` for one case and bed realization. A horizontal case of
    density ratio γ gets Ar = Ar₀ (γ − 1)/(γ₀ − 1) from the base Ar₀ (the scene's own, or the variant's) and
    the scene's γ₀ (same g and ν)."""
    spec = CASES[case]
    out = [f"derksen.orientation='{spec['orientation']}'", f"run.seed={seed}", f"run.bed_cache='{cache.as_posix()}'"]
    base = preview_scene(SCENE).spec.case
    ar0 = base.archimedes if variant.archimedes is None else variant.archimedes
    if "gamma" in spec:
        out += [f"derksen.gamma={spec['gamma']}", f"derksen.archimedes={ar0 * (spec['gamma'] - 1.0) / (base.gamma - 1.0)!r}"]
    elif variant.archimedes is not None:
        out.append(f"derksen.archimedes={ar0!r}")
    out += [f"derksen.{k}={spec[k]}" for k in ("mu_bb", "mu_ab") if k in spec]
    if steps is not None:
        out.append(f"run.steps={steps}")
    if variant.stiffness_factor != 1.0:
        out.append(f"numerics.stiffness_factor={variant.stiffness_factor!r}")
    if variant.virtual_mass:
        out.append(f"numerics.virtual_mass={variant.virtual_mass!r}")
    if variant.tau is not None:
        out.append(f"numerics.tau={variant.tau!r}")
    if variant.gap_db is not None:
        out.append(f"derksen.gap_db={variant.gap_db!r}")
    if variant.aspect is not None:
        out.append(f"derksen.aspect={variant.aspect!r}")
    if variant.height_db is not None:
        lx, ly, _ = base.domain_db
        out.append(f"derksen.domain_db=[{lx!r}, {ly!r}, {variant.height_db!r}]")
    if variant.bed_depth_db is not None:
        out.append(f"derksen.bed_depth_db={variant.bed_depth_db!r}")
    if variant.contact_mode != "analytic":
        out.append(f"numerics.contact_mode='{variant.contact_mode}'")
    if variant.contact_pairing != "all":
        out.append(f"numerics.contact_pairing='{variant.contact_pairing}'")
    return out


def _summary(path: Path, case: str, seed: int) -> dict | None:
    """The row of a finished run file (status "completed" or "failed", with the failure's message), or None
    when there is none to read (absent, unreadable, interrupted or paused). γ, μ_bb and μ_ab are read from
    the run's resolved scene, the wall time from its /results; a failed run's outcome is left out."""
    run = read_finished(path, ("completed", "failed"))
    if run is None:
        return None
    res = run["results"]
    if res["status"] == "failed":
        return {"case": case, "seed": seed, "status": "failed", "message": str(res.get("message", "")),
                "steps": int(res.get("steps", 0)), "file": str(path), "wall_s": float(res.get("wall_s", float("nan")))}
    scene = scene_of(run)
    parts = run["particles"]
    group = np.asarray(parts["group"]).astype(str)
    bed = group == "bed"
    box, periods = domain_of(run)
    final = np.asarray(run["series_particles"]["position"])[-1]
    d_b = float(np.asarray(parts["diameter"])[bed][0])
    alien = int(np.nonzero(group == "alien")[0][0])
    d_a = float(np.asarray(parts["diameter"])[alien])
    length_a = float(np.asarray(parts["length"])[alien])
    u_i = float(res["impact_reynolds"]) * float(scene["fluid"]["viscosity"]) / d_a
    rest = float(res["rest_time"])
    lowest = float(lowest_point_depth(res["penetration_depth"], res["final_angle_deg"], d_a, length_a, d_b))
    return {"case": case, "seed": seed, "orientation": CASES[case]["orientation"],
            **{name: run_parameter(run, name) for name in ("gamma", "mu_bb", "mu_ab")},
            "impact_reynolds": float(res["impact_reynolds"]), "depth_db": float(res["penetration_depth"]),
            "final_angle_deg": float(res["final_angle_deg"]),
            "lowest_point_db": lowest,
            "first_contact_s": float(res["first_contact_time"]),
            "rest_time_s": rest,
            "rest_time_scaled": (rest - float(res["first_contact_time"])) * u_i / d_a if math.isfinite(rest) else rest,
            "end_time_s": float(np.asarray(run["time"])[-1]),
            "end_speed_ratio": float(np.linalg.norm(np.asarray(run["series_particles"]["velocity"])[-1, alien])) / u_i,
            "max_overlap_db": max_overlap(final[bed], d_b, box, [q is not None for q in periods]),
            "floor_clearance_db": _floor_clearance(float(res["bed_surface"]), lowest, final,
                                                   bed & np.asarray(parts["fixed"]).astype(bool), d_b),
            "file": str(path), "wall_s": float(res.get("wall_s", float("nan"))), "status": "completed"}


def _floor_clearance(z_bs: float, lowest_db: float, final, fixed, d_b: float) -> float:
    """Height (d_b) of the cylinder's final lowest point, `lowest_db` below the bed surface z_bs (lattice units),
    above the top of the bed's fixed layer (the highest of the `fixed` spheres at `final` positions): ≤ 0 when
    the tip has reached the fixed spheres, so that the bed's depth, not the friction, bounds the penetration.
    NaN for a bed without fixed particles."""
    if not fixed.any():
        return float("nan")
    return (z_bs - d_b * lowest_db - float(np.max(final[fixed, 2])) - 0.5 * d_b) / d_b


def run_file(out_dir: Path, case: str, seed: int, variant: Variant = Variant()) -> Path:
    """DIR/<case>-s<seed>.h5, with the variant's suffix (`Variant.suffix`: -k<factor>, -vm<C_V>, …) before the extension."""
    return out_dir / (f"{case}-s{seed}{variant.suffix}.h5")


def run_case(case: str, seed: int, steps: int | None, out_dir: Path, progress: bool = True,
             variant: Variant = Variant()) -> dict:
    """Run (or read) one case and realization; returns its summary row (a failed run: status, message)."""
    path = run_file(out_dir, case, seed, variant)
    tags = dataclasses.asdict(variant)
    row = _summary(path, case, seed)
    if row is not None:
        row.update(reused=True, **tags)
        return row
    scene = load_scene(SCENE, overrides(case, seed, steps, out_dir / "bed-cache", variant))
    changes = ", ".join(f"{k} = {v}" for k, v in CASES[case].items())
    print(f"\n== {case} ({changes}), bed seed {seed}{', ' + variant.label if variant.label else ''}: {SCENE}",
          flush=True)
    t0 = time.perf_counter()
    with precision_scope(scene.numerics.precision):
        report = run_scene(scene, path, progress=progress)
    wall = time.perf_counter() - t0
    plot_run(path)
    row = _summary(path, case, seed)
    if row is None:
        return {"case": case, "seed": seed, "status": report.status, "message": report.message, "file": str(path),
                "wall_s": wall, **tags}
    row.update(reused=False, **tags)
    return row


def _fmt(v, spec=".3g"):
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def markdown(report: dict) -> str:
    lines = [f"Reduced-scale reproduction (`{SCENE}`, {report['device']}): one row per run", "",
             "| case | orientation | γ | μ_bb | μ_ab | seed | Re_i | s (d_b) | Ψ∞ (deg) | lowest point (d_b) "
             "| at rest (t u_i/d_a after contact) | end speed / u_i | max overlap (d_b) | tip above the fixed layer (d_b) | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["runs"]:
        label = Variant.of_row(r).label
        name = r["case"] + (f" ({label})" if label else "")
        if "depth_db" not in r:
            lines.append(f"| {name} | {CASES[r['case']]['orientation']} | | | | {r['seed']} | {r.get('status')}: "
                         f"{r.get('message', '')} | | | | | | | | {_fmt(r['wall_s'], '.0f')} |")
            continue
        lines.append(f"| {name} | {r['orientation']} | {r['gamma']:g} | {r['mu_bb']:g} | {r['mu_ab']:g} | "
                     f"{r['seed']} | {_fmt(r['impact_reynolds'])} | "
                     f"{r['depth_db']:.3f} | {r['final_angle_deg']:.1f} | {_fmt(r.get('lowest_point_db'), '.3f')} | "
                     f"{_fmt(r['rest_time_scaled'], '.1f')} | "
                     f"{r['end_speed_ratio']:.3f} | "
                     f"{r['max_overlap_db']:.3f} | {_fmt(r.get('floor_clearance_db'), '.2f')} | "
                     f"{_fmt(r['wall_s'], '.0f')} |")
    for case, g in report["realizations"].items():
        lines.append(f"\n{case}: {g['n']} realizations, s = {g['mean']:.3f} ± {g['std']:.3f} d_b (sample std), "
                     f"Ψ∞ = {g['angle_mean']:.1f} ± {g['angle_std']:.1f} deg"
                     + (f", lowest point {g['lowest_mean']:.3f} ± {g['lowest_std']:.3f} d_b" if "lowest_mean" in g else ""))
    return "\n".join(lines)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench reproduction", description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--seeds", type=int, nargs="+", default=[0], help="bed realizations of every case")
    p.add_argument("--seed-case", default="mu25", choices=list(CASES), help="the case run with --extra-seeds too")
    p.add_argument("--extra-seeds", type=int, nargs="*", default=[1, 2])
    p.add_argument("--steps", type=int, help="lattice steps per run (default: the scene's 3000)")
    p.add_argument("--stiffness-factor", type=float, default=1.0,
                   help="numerics.stiffness_factor of every run (run files get -k<factor>)")
    p.add_argument("--virtual-mass", type=float, default=0.0, metavar="C_V",
                   help="numerics.virtual_mass of every run, the light-particle stabilisation (run files get -vm<C_V>)")
    p.add_argument("--archimedes", type=float, metavar="AR",
                   help="Ar of the vertical (γ = 2) cases; the horizontal ones scale it by (γ − 1) (run files get -ar<Ar>)")
    p.add_argument("--tau", type=float, help="numerics.tau of every run, e.g. 0.51 with Ar = 1.1e5 (run files get -tau<τ>)")
    p.add_argument("--gap", type=float, metavar="H", dest="gap_db",
                   help="release gap h/d_b of every run (the scene: 1; the domain is 12 d_b high; run files get -gap<h>)")
    p.add_argument("--aspect", type=float, metavar="A",
                   help="cylinder aspect ratio ℓ_a/d_a of every run (the scene: 2, the paper: 4; a horizontal cylinder "
                        "must fit the 8 d_b period; run files get -asp<A>)")
    p.add_argument("--height", type=float, metavar="Z", dest="height_db",
                   help="domain height in d_b (the scene: 12; ℓ_a/d_a = 4 with h = 3 needs ≥ 16; run files get -z<Z>)")
    p.add_argument("--bed-depth", type=float, metavar="B", dest="bed_depth_db",
                   help="bed depth in d_b (the scene: 4, the bottom 1.5 d_b fixed; raise --height with it; run files "
                        "get -bed<B>)")
    p.add_argument("--contact-mode", choices=("analytic", "marker_pair"), default="analytic",
                   help="numerics.contact_mode of every run (run files get -mp for marker_pair)")
    p.add_argument("--contact-pairing", choices=("all", "nearest"), default="all",
                   help="numerics.contact_pairing of the marker pairs (run files get -nearest for nearest)")
    p.add_argument("--dir", default="reproduction", help="folder of the run files, plots and bed cache")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--out", "--json", dest="out", help="write the JSON report here")
    p.add_argument("--markdown", help="also write the Markdown table here")
    args = p.parse_args(argv)
    out_dir = Path(args.dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(c, s) for c in args.cases for s in args.seeds]
    jobs += [(args.seed_case, s) for s in args.extra_seeds if (args.seed_case, s) not in jobs]
    t0 = time.perf_counter()
    variant = Variant(args.stiffness_factor, args.virtual_mass, args.archimedes, args.tau, args.gap_db, args.aspect,
                      args.height_db, args.bed_depth_db, args.contact_mode, args.contact_pairing)
    rows = [run_case(c, s, args.steps, out_dir, progress=not args.quiet, variant=variant) for c, s in jobs]
    groups = {}
    for r in rows:
        if "depth_db" in r:
            groups.setdefault(r["case"], []).append(r)
    realizations = {c: {"n": len(g), "mean": float(np.mean([r["depth_db"] for r in g])),
                        "std": float(np.std([r["depth_db"] for r in g], ddof=1)),
                        "angle_mean": float(np.mean([r["final_angle_deg"] for r in g])),
                        "angle_std": float(np.std([r["final_angle_deg"] for r in g], ddof=1)),
                        "lowest_mean": float(np.mean([r["lowest_point_db"] for r in g])),
                        "lowest_std": float(np.std([r["lowest_point_db"] for r in g], ddof=1))}
                    for c, g in groups.items() if len(g) > 1}
    report = {"benchmark": "reproduction", "scene": SCENE, "device": str(jax.devices()[0]), "jax": jax.__version__,
              "python": platform.python_version(), "runs": rows, "realizations": realizations,
              "wall_s": time.perf_counter() - t0, "plots": []}

    for parameter, cases in (("mu_bb", ("mu15", "mu25", "mu50")), ("gamma", ("gamma2", "gamma4", "gamma6"))):
        files = [r["file"] for r in rows if "depth_db" in r and r["case"] in cases]
        if len({r["case"] for r in rows if "depth_db" in r and r["case"] in cases}) >= 2:
            where = out_dir / variant.suffix[1:] if variant.suffix else out_dir
            report["plots"].append(str(plot_sweep(files, parameter, where)))
    return publish(report, markdown(report), args.out, args.markdown)


if __name__ == "__main__":
    main()
