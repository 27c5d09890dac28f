"""Several Derksen runs in one figure: the paper's Fig. 4 panels — (z_a − z_bs)/d_b, u_za/|u_zi| and ψ against
t|u_zi|/d_a — of every run overlaid, each run normalised by its own impact velocity u_zi and bed surface z_bs
(as in `history_figure`), so that realizations of one case, or cases of a sweep, can be compared by eye.

Each run is labelled by its file name, the sweep parameters (μ_bb, μ_ab, γ) that differ between the runs,
and its outcome (s in d_b, Ψ∞ in degrees) from /results.
"""

from __future__ import annotations

from pathlib import Path


from ...io import read_run
from .figures import alien_history, history_panels, is_derksen
from ...plots.figure import Figure
from .sweep import PARAMETERS, run_parameter

SYMBOLS = {"mu_bb": "μ_bb", "mu_ab": "μ_ab", "gamma": "γ"}


def run_labels(runs: list[tuple[str, dict]]) -> list[str]:
    """Legend labels "<name>: μ_bb = …, s = … d_b, Ψ∞ = …°" for (name, run) pairs; a parameter is named
    only when it differs between the runs."""
    values = [{p: round(run_parameter(run, p), 9) for p in PARAMETERS} for _, run in runs]
    varying = [p for p in PARAMETERS if len({v[p] for v in values}) > 1]
    labels = []
    for (name, run), v in zip(runs, values):
        h = alien_history(run)
        parts = [f"{SYMBOLS[p]} = {v[p]:g}" for p in varying]
        parts.append(f"s = {h['penetration_depth']:.2f} d_b, Ψ∞ = {h['final_angle_deg']:.0f}°")
        labels.append(f"{name}: " + ", ".join(parts))
    return labels


def compare_figure(runs: list[tuple[str, dict]]) -> Figure:
    """Fig. 4 panels of several (name, run) pairs overlaid; each run's lines carry gid "<panel>:<k>"
    (panel z_a, u_za or psi; k the run's index), the bed surface gid "z_bs"."""
    if not runs:
        raise ValueError("compare_figure: no runs given")
    fig = Figure(figsize=(11, 3.6 + 0.22 * len(runs)), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    lines = []
    for k, ((_, run), label) in enumerate(zip(runs, run_labels(runs))):
        tau, ref, panels = history_panels(alien_history(run))
        for ax, (gid, y, axis_label, title) in zip(axes, panels):
            (line,) = ax.plot(tau, y, color=f"C{k % 10}", lw=1.2, gid=f"{gid}:{k}", label=label)
            ax.set(xlabel="t |u_zi| / d_a (–)", ylabel=axis_label.replace(ref, "|u_zi|"), title=title)
        lines.append(line)
    axes[0].axhline(0.0, color="black", ls="--", lw=0.8, gid="z_bs")
    fig.legend(handles=lines, loc="outside lower center", fontsize=8, ncols=1 if len(runs) > 4 else 2)
    fig.suptitle(f"{len(runs)} runs, each normalised by its own impact velocity |u_zi| and bed surface z_bs "
                 "(dashed line)", fontsize=10)
    return fig


def plot_compare(paths, out_dir, name: str = "compare_history.png") -> Path:
    """Read the Derksen run files, write their overlaid Fig. 4 panels to out_dir/name and return the path.
    Raises ValueError naming a file that is not a Derksen run."""
    runs = []
    for path in paths:
        run = read_run(path, load_fields=False)
        if not is_derksen(run):
            raise ValueError(f"{path}: not a Derksen run (needs particle groups 'alien' and 'bed')")
        runs.append((Path(path).stem, run))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / name
    compare_figure(runs).savefig(out, dpi=120)
    return out
