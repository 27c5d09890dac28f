"""Figures of a calibration: loss and fitted parameters against iteration (matplotlib object API)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots.figure import Figure


def plot_history(result, path) -> Path:
    """Loss (log scale) and each fitted parameter against iteration, the best iterate marked with its
    Gauss–Newton 1σ band."""
    h = result.history
    it = np.array([r["iteration"] for r in h])
    n = len(result.names)
    fig = Figure(figsize=(4.0 * (n + 1), 3.2), layout="constrained")
    axes = fig.subplots(1, n + 1, squeeze=False)[0]
    loss = np.array([r["loss"] for r in h])
    ax = axes[0]
    (ax.semilogy if np.all(loss > 0) else ax.plot)(it, loss, marker="o", ms=3)
    ax.axvline(result.best_iteration, color="0.6", ls=":")
    ax.set(xlabel="iteration", ylabel="loss ½|r|² (normalised residuals)", title="loss")
    for ax, name in zip(axes[1:], result.names):
        x = np.array([r[name] for r in h])
        ax.plot(it, x, marker="o", ms=3)
        v, s = result.values[name], result.sigma[name]
        if np.isfinite(s):
            ax.axhspan(v - s, v + s, color="C1", alpha=0.2, label=f"best {v:.4g} ± {s:.2g}")
        else:  # the residuals do not depend on it: not identified
            ax.axhline(v, color="C1", label=f"best {v:.4g} (not identified)")
        ax.axvline(result.best_iteration, color="0.6", ls=":")
        ax.set(xlabel="iteration", ylabel=name, title=name)
        ax.legend(loc="best", fontsize="small")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path
