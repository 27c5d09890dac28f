"""The paper's impact Reynolds numbers Re_i = |u_zi| d_a/ν: the fall from release to first contact, per case
and resolution.

    python benchmarks/impact.py [--cases base_case horizontal_gamma2 ...] [--cells 6 8 12 16]
                                [--layer-db 2] [--out DIR] [--bed-cache DIR] [--quick]

Derksen (§3–4): the cylinder is released at rest with its lowest point h = 3.62 d_b above the bed surface
z_bs (over the cylinder bed: at the same place in the domain) in a 16·16 d_b periodic box 28 d_b high;
Re_i is taken "at the moment the cylinder gets for the first time in contact with a bed particle".

What is run here, and how it differs from the paper's full run:

- the paper's geometry above the bed: lateral 16·16 d_b, its 28 − 16.1 = 11.9 d_b of liquid above the bed
  surface z_bs (to the nearest 0.5 d_b, so that every resolution has whole cells; the vertical cylinder's top
  then starts ≈ 0.3 d_b below the lid, as in the paper), the release gap h above z_bs;
- the bed below is its **top `--layer-db` d_b, fixed** (the spheres whose lowest point lies above
  z_bs − layer), over a free-slip floor that replaces the rest of the bed: the falling cylinder sees the
  porous, rough top of the settled bed but not its deeper layers. One bed realization (seed 0, prepared at
  `--bed-cells` per d_b under the base case's gravity) serves every sphere-bed case and resolution, its
  positions scaled in units of d_b, so that only the resolution changes between rows;
- the Mach number is kept at the paper's at every resolution: d_b²/(νΔt) = 25 600 · n/16 (τ = 0.5 + 3n/1600:
  0.511 at n = 6, 0.53 at n = 16), the lubrication range δ_d = Δ and the contact range δ₀ = 0.1Δ as in the
  paper (so at coarser grids lubrication reaches farther in units of d_b);
- the bed spheres use the cheaper coupling `[numerics.groups.bed] marker_spacing = 1.0` (drag changed
  < 0.1 %: benchmarks/RESULTS.md, "The coupling cost of a bed"); the cylinder keeps 0.6Δ;
- first contact is found at the step (the tracked gap of `jaxbed.diagnostics.tracked` below δ₀); the run
  goes on to the scene's first record at or past it, where Re_i read from the records (every
  `record_every` steps, as jaxbed did before it tracked the intruder every step) would be taken. Also
  reported: Re at the onset of lubrication (gap < δ_d) and the largest Re before contact.

One JSON file per case and resolution under `--out` (a rerun skips finished ones: resumable); a Markdown
table of Re_i against the paper's, with the observed order of convergence p from the three finest
resolutions, is printed last and written to `--out`/impact.md (`--report`: the table of the files already
there, nothing run). `--quick`: a 4·4 d_b box over a 2.5 d_b bed at
4 and 6 cells per d_b, the base case only (for the CI test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import time
from functools import partial
from pathlib import Path

import numpy as np

from jaxbed.metrics import observed_order
from jaxbed.reference import DERKSEN_PUBLISHED

PAPER_RE_I = {case: p.re_i for case, p in DERKSEN_PUBLISHED.items() if p.re_i is not None}
"""Re_i of the paper (its §4 and Figs. 7 and 10) at d_b = 16Δ: base case, horizontal γ = 2, 3, 4, cylinder bed."""

NO_NEIGHBOUR = 1e30
"""The gap written for a step with no bed particle within the neighbour list's reach (lattice units)."""

PAPER_LIQUID_ABOVE_DB = 28.0 - 16.1
"""Liquid above the bed surface in the paper's base case: the 28 d_b box over z_bs = 16.1 d_b (its §4)."""

PAPER_CELLS = 16
PAPER_VISCOUS_STEPS = 25600.0


def case_at(name: str, cells: float, quick: bool = False, gap_db: float | None = None):
    """The built-in scene's DerksenCase at `cells` per d_b with the paper's Mach number (and release gap
    `gap_db` d_b, if given)."""
    from jaxbed.scene import preview_scene

    c = preview_scene(name).spec.case
    c = dataclasses.replace(c, cells_per_db=float(cells), viscous_steps=PAPER_VISCOUS_STEPS * cells / PAPER_CELLS,
                            tau=None)
    if quick:
        c = dataclasses.replace(c, domain_db=(4.0, 4.0, 14.5), bed_depth_db=2.5)
    return c if gap_db is None else dataclasses.replace(c, gap_db=float(gap_db))


def bed_layer(case, layer_db: float, bed_cells: float, cache_dir):
    """(bed positions (n, 3) in d_b, z_bs in d_b, cut height in d_b, bed particle kind, (d, ℓ) in d_b) of the
    top `layer_db` of the case's bed realization prepared at `bed_cells` per d_b; the cut is rounded down
    to 0.5 d_b so that every resolution of the table has whole cells."""
    from jaxbed.scenarios.derksen import derksen_bed

    base = dataclasses.replace(case, cells_per_db=float(bed_cells), gamma=2.0, archimedes=1.1e5, gap_db=3.62,
                               orientation="vertical",
                               viscous_steps=PAPER_VISCOUS_STEPS * bed_cells / PAPER_CELLS)
    bed = derksen_bed(base, seed=0, cache_dir=cache_dir)
    pos = np.asarray(bed.positions, float) / bed_cells
    z_bs = float(bed.z_bs) / bed_cells
    cut = math.floor(2.0 * (z_bs - layer_db)) / 2.0
    d, ell = bed.diameter / bed_cells, bed.length / bed_cells
    reach = 0.5 * (math.hypot(d, ell) if bed.kind == "cylinder" else d)
    keep = pos[:, 2] - reach >= cut
    return pos[keep], np.asarray(bed.quaternions)[keep], z_bs, cut, bed.kind, (d, ell)


def impact_scene(case, layer, records: int = 300):
    """The generic scene dict of the fall over the fixed top layer (`bed_layer`), heights shifted down by
    the cut so that the floor z = 0 lies at the cut."""
    from jaxbed.scenarios.derksen import WATER_DENSITY, lattice_figures, scene_dict

    pos, quats, z_bs, cut, kind, (d, ell) = layer
    height = round(2.0 * (z_bs - cut + PAPER_LIQUID_ABOVE_DB)) / 2.0  # whole cells at every resolution
    # the sphere bed's depth is its surface over the cut (its checks and, over cylinders, the release height)
    c = dataclasses.replace(case, domain_db=(*case.domain_db[:2], height), bed_depth_db=z_bs - cut)
    fig = lattice_figures(c)
    n, dx = fig["d_b"], fig["dx"]
    particles = []
    for x, q in zip(pos, quats):
        p = {"shape": kind, "diameter": d * n * dx, "density": c.bed_density * WATER_DENSITY,
             "position": [x[0] * n * dx, x[1] * n * dx, (x[2] - cut) * n * dx], "fixed": True, "group": "bed"}
        if kind == "cylinder":
            p.update(length=ell * n * dx, orientation=[float(v) for v in q])
        particles.append(p)
    data = scene_dict(c, particles, (z_bs - cut) * n, records=records)
    data["numerics"]["groups"] = {"bed": {"marker_spacing": 1.0}}
    # the scene's Mach prediction is the drag-free fall's bound (0.33 at 6 cells for γ = 3 released from
    # h = 6.62 d_b); the largest Mach number the run reaches is measured and tabulated instead
    data["numerics"]["mach_limit"] = 0.6
    return data


def fall_steps(case) -> int:
    """A generous bound on the steps to first contact: the gap h at a third of the paper's impact speed."""
    from jaxbed.scenarios.derksen import lattice_figures

    fig = lattice_figures(case)
    u = PAPER_RE_I.get("base_case") * fig["nu"] / fig["d_a"] / 3.0
    return int(math.ceil(case.gap_db * fig["d_b"] / u)) + 200


def run_fall(name: str, cells: float, args) -> dict:
    """Run one fall to first contact; returns the JSON record."""
    import jax

    from jaxbed import diagnostics as diag
    from jaxbed.build import build
    from jaxbed.contacts import run_chunk, tracked_pair_capacity
    from jaxbed.rollout import rollout
    from jaxbed.scene import load_scene

    case = case_at(name, cells, args.quick, args.gap_db)
    layer = bed_layer(case, args.layer_db, args.bed_cells, args.bed_cache)
    scene = load_scene(impact_scene(case, layer))
    sim = build(scene)
    config, params, state = sim.config, sim.params, sim.state
    tracked = scene.tracked
    nu, d_a = scene.nu_lattice, scene.units.length_to_lattice(scene.particles[tracked[0]].diameter)
    delta0, delta_d = scene.contact.spring_range, scene.contact.lubrication_range
    every = args.chunk

    compiled = {}  # one jitted chunk per set of capacities (a neighbour-list overflow grows them)

    def chunk(s, p, c):
        if c not in compiled:
            probe = partial(diag.tracked, bodies=tracked, capacity=tracked_pair_capacity(p.particles, tracked, c.contacts))
            compiled[c] = jax.jit(lambda s, p: rollout(s, p, c, 1, every, diag.record, probe=probe))
        return compiled[c](s, p)

    t0, compile_s = time.perf_counter(), None
    # the gap may jump from above δ₀ to an overlap in one step: the impact speed (≈ 0.11–0.15 Δ per step at the
    # paper's Mach number) exceeds δ₀ = 0.1Δ; first contact is the first step with a gap below δ₀, overlap or not
    series = {"step": [], "z": [], "u_z": [], "gap": []}
    max_mach, limit = 0.0, fall_steps(case)
    contact, record_every, mach_series = None, scene.record_every, []
    # past contact, on to the scene's first record at or after it (where a record-based Re_i would be read)
    while int(state.step) < limit and (contact is None or int(state.step) < -(-contact // record_every) * record_every):
        tc = time.perf_counter()
        config, state, (record, probe) = run_chunk(chunk, state, params, config)
        jax.block_until_ready(state.f)
        if compile_s is None:
            compile_s = time.perf_counter() - tc
        probe = jax.tree.map(lambda x: np.asarray(x)[0], probe)
        steps = int(state.step) - every + 1 + np.arange(every)
        gap, u_z = probe["gap"][:, 0], probe["velocity"][:, 0, 2]
        if not np.all(np.isfinite(u_z)):
            raise RuntimeError(f"{name} at {cells} cells per d_b: non-finite velocity by step {int(state.step)}")
        series["step"] += steps.tolist()
        series["z"] += probe["position"][:, 0, 2].tolist()
        series["u_z"] += u_z.tolist()
        series["gap"] += np.where(np.isfinite(gap), gap, NO_NEIGHBOUR).tolist()  # JSON has no inf
        mach = float(np.asarray(record["fluid"]["max_speed"])[0]) * math.sqrt(3.0)
        max_mach = max(max_mach, mach)
        mach_series.append((int(state.step), mach))
        hit = np.nonzero(gap < delta0)[0]
        if hit.size and contact is None:
            contact = int(steps[hit[0]])
    wall = time.perf_counter() - t0
    gaps, u = np.asarray(series["gap"]), np.abs(series["u_z"])
    k = int(np.nonzero(gaps < delta0)[0][0]) if np.any(gaps < delta0) else None
    lub = int(np.nonzero(gaps < delta_d)[0][0]) if np.any(gaps < delta_d) else None
    at_record = None if k is None else int(np.searchsorted(series["step"], -(-series["step"][k] // record_every)
                                                           * record_every))
    to_re = d_a / nu
    before = slice(0, None if k is None else k + 1)
    return {
        "case": name, "cells_per_db": cells, "quick": args.quick, "layer_db": args.layer_db, "gap_db": case.gap_db,
        "paper_re_i": PAPER_RE_I[name], "shape": list(config.shape), "nodes": int(np.prod(config.shape)),
        "bed_spheres_fixed": int(len(layer[0])), "markers": int(params.markers.owner.shape[0]),
        "tau": scene.tau, "nu": nu, "d_a": d_a, "steps": int(state.step), "contact_step": None if k is None else
        int(series["step"][k]), "re_i": None if k is None else float(u[k] * to_re),
        "re_lubrication_onset": None if lub is None else float(u[lub] * to_re),
        "re_max": float(u[before].max() * to_re), "record_every": record_every,
        "re_i_first_record": None if at_record is None or at_record >= len(u) else float(u[at_record] * to_re),
        "max_mach": max_mach, "mach_series": mach_series, "wall_s": wall, "compile_s": compile_s, "reallocations": len(compiled) - 1,
        "series": {key: v[::args.keep_every] for key, v in series.items()},
    }


def table(rows: list[dict]) -> str:
    lines = ["| case | cells per d_b | nodes | τ | Re_i | Re_i / paper | Re at δ < δ_d | max Re | Re_i at first record "
             "| Mach max | steps | wall s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (_label(r), r["cells_per_db"])):
        re_i = r["re_i"]
        lines.append(f"| {_label(r)} | {r['cells_per_db']:g} | {r['nodes']:,} | {r['tau']:.4g} | "
                     f"{_fmt(re_i)} | "
                     f"{_fmt(None if re_i is None else re_i / r['paper_re_i'], '.3f')} | "
                     f"{_fmt(r['re_lubrication_onset'])} | {r['re_max']:.1f} | {_fmt(r.get('re_i_first_record'))} | "
                     f"{r['max_mach']:.3f} | {r['steps']} | "
                     f"{r['wall_s']:.0f} |")
    lines += ["", "| case | paper Re_i | observed order p | Richardson Re_i | finest / paper |", "|---|---|---|---|---|"]
    for name in dict.fromkeys(_label(r) for r in rows):
        mine = sorted((r for r in rows if _label(r) == name and r["re_i"] is not None), key=lambda r: r["cells_per_db"])
        if not mine:
            continue
        p, limit = observed_order([r["re_i"] for r in mine], [r["cells_per_db"] for r in mine])
        lines.append(f"| {name} | {mine[0]['paper_re_i']:g} | {_fmt(p, '.2f')} | {_fmt(limit)} | "
                     f"{mine[-1]['re_i'] / mine[-1]['paper_re_i']:.3f} ({mine[-1]['cells_per_db']:g} cells) |")
    return "\n".join(lines)


def _label(row: dict) -> str:
    """The case's name, with its release gap where it is not the paper's 3.62 d_b."""
    gap = row.get("gap_db", 3.62)
    return row["case"] + ("" if abs(gap - 3.62) < 1e-9 else f" (h = {gap:g} d_b)")


def _fmt(v, spec=".1f"):
    return "—" if v is None else format(v, spec)


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", nargs="+", default=list(PAPER_RE_I)[:4], choices=list(PAPER_RE_I))
    p.add_argument("--cells", nargs="+", type=float, default=[6, 8, 12, 16])
    p.add_argument("--layer-db", type=float, default=2.0, help="depth of the fixed top layer of the bed, d_b")
    p.add_argument("--bed-cells", type=float, default=6.0, help="resolution the bed is prepared at")
    p.add_argument("--chunk", type=int, default=25, help="steps per jitted chunk (the stop is checked after each)")
    p.add_argument("--keep-every", type=int, default=5, help="keep every k-th step of the series in the JSON")
    p.add_argument("--out", default="impact-runs")
    p.add_argument("--bed-cache", default=None)
    p.add_argument("--quick", action="store_true")
    p.add_argument("--gap-db", type=float, default=None, help="release gap h/d_b (default: the scene's, 3.62)")
    p.add_argument("--report", action="store_true", help="only tabulate the JSON files already in --out")
    args = p.parse_args(argv)
    if args.quick:
        args.cases, args.cells, args.layer_db = ["base_case"], [4.0, 6.0], 1.0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    if args.report:
        rows = [json.loads(f.read_text()) for f in sorted(out.glob("*.json"))]
        args.cells = []
    for cells in sorted(args.cells):  # the cheap resolutions of every case first
        for name in args.cases:
            gap = "" if args.gap_db is None else f"-h{args.gap_db:g}"
            path = out / f"{name}-{cells:g}{gap}{'-quick' if args.quick else ''}.json"
            if path.exists():
                rows.append(json.loads(path.read_text()))
                continue
            row = run_fall(name, cells, args)
            row["machine"] = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                              "python": platform.python_version()}
            path.write_text(json.dumps(row))
            rows.append(row)
            print(f"{name} at {cells:g} cells per d_b: Re_i = {_fmt(row['re_i'])} (paper {row['paper_re_i']:g}), "
                  f"{row['steps']} steps, {row['wall_s']:.0f} s", flush=True)
    text = table(rows)
    (out / "impact.md").write_text(text + "\n")
    print(text)
    return rows


if __name__ == "__main__":
    main()
