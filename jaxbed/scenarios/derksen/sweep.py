"""Parameter sweeps over Derksen run files: depth s and final angle Ψ∞ against μ or γ (the paper's
Figs. 6 and 8). Each run's parameter is read from its resolved scene (root attr "scene"), its outcome
from /results; runs that share a parameter value are realizations of one case (mean ± sample
standard deviation, ddof = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...io import read_run, scene_of
from .figures import is_derksen
from ...plots.figure import Figure

PARAMETERS = {"mu_ab": "μ_ab (–)", "mu_bb": "μ_bb (–)", "gamma": "γ = ρ_a/ρ (–)"}


def _pair(pairs: dict, a: str, b: str):
    return pairs.get(f"{a}-{b}", pairs.get(f"{b}-{a}"))


def run_parameter(run: dict, name: str) -> float:
    """The sweep parameter `name` (see PARAMETERS) of a run, from its resolved scene: μ_ab the
    alien–bed friction, μ_bb the bed–bed friction (both falling back to contact.friction), γ the
    alien's density over the liquid's."""
    if name not in PARAMETERS:
        raise ValueError(f"unknown sweep parameter {name!r}; valid: {', '.join(PARAMETERS)}")
    scene = scene_of(run)
    if name == "gamma":
        group = np.asarray(run["particles"]["group"]).astype(str)
        a = int(np.nonzero(group == "alien")[0][0])
        return float(run["particles"]["density"][a]) / float(scene["fluid"]["density"])
    contact = scene.get("contact", {})
    value = _pair(contact.get("friction_pairs", {}), *(("alien", "bed") if name == "mu_ab" else ("bed", "bed")))
    return float(contact.get("friction", 0.0) if value is None else value)


@dataclass(frozen=True)
class SweepPoint:
    """The realizations that share one parameter value: their depths s (d_b) and final angles (deg)."""

    value: float
    depths: tuple
    angles: tuple
    files: tuple

    @property
    def n(self) -> int:
        return len(self.depths)

    def mean(self, what: str = "depths") -> float:
        return float(np.mean(getattr(self, what)))

    def spread(self, what: str = "depths") -> float:
        """Sample standard deviation (ddof = 1); 0 for a single realization."""
        v = getattr(self, what)
        return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def read_sweep(paths, parameter: str, *, decimals: int = 9) -> list[SweepPoint]:
    """Group Derksen run files by `parameter` (rounded to `decimals` digits), sorted by value.
    Raises ValueError naming a file that is not a Derksen run or has no outcome in /results."""
    if parameter not in PARAMETERS:
        raise ValueError(f"unknown sweep parameter {parameter!r}; valid: {', '.join(PARAMETERS)}")
    groups: dict[float, list] = {}
    for path in paths:
        run = read_run(path, load_fields=False)
        if not is_derksen(run):
            raise ValueError(f"{path}: not a Derksen run (needs particle groups 'alien' and 'bed')")
        res = run["results"]
        if "penetration_depth" not in res or "final_angle_deg" not in res:
            raise ValueError(f"{path}: no Derksen outcome in /results (penetration_depth, final_angle_deg)")
        value = round(run_parameter(run, parameter), decimals)
        groups.setdefault(value, []).append((float(res["penetration_depth"]), float(res["final_angle_deg"]),
                                             str(path)))
    return [SweepPoint(v, tuple(g[0] for g in rows), tuple(g[1] for g in rows), tuple(g[2] for g in rows))
            for v, rows in sorted(groups.items())]


def sweep_figure(points: list[SweepPoint], parameter: str) -> Figure:
    """s and Ψ∞ against the parameter: each realization a small dot, the mean a marker with the
    sample standard deviation as error bar where a value has several realizations."""
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    axes = fig.subplots(1, 2, sharex=True)
    x = np.array([p.value for p in points])
    for ax, what, label in ((axes[0], "depths", "s = (z_bs − z_a∞) / d_b (–)"), (axes[1], "angles", "Ψ∞ (deg)")):
        for p in points:
            ax.plot([p.value] * p.n, getattr(p, what), ".", color="grey", ms=4)
        ax.errorbar(x, [p.mean(what) for p in points], yerr=[p.spread(what) for p in points], fmt="o-",
                    capsize=4, color="tab:blue", gid=what, label="mean ± std of realizations")
        ax.set(xlabel=PARAMETERS[parameter], ylabel=label)
    axes[0].set_title("final depth")
    axes[1].set_title("final angle with the vertical")
    axes[0].legend(fontsize=8)
    n = sum(p.n for p in points)
    fig.suptitle(f"{n} runs, {len(points)} values of {PARAMETERS[parameter].split(' ')[0]}", fontsize=10)
    return fig


def plot_sweep(paths, parameter: str, out_dir) -> Path:
    """Read the run files, write `sweep_<parameter>.png` into out_dir and return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"sweep_{parameter}.png"
    sweep_figure(read_sweep(paths, parameter), parameter).savefig(path, dpi=120)
    return path
