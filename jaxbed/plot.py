"""Figures from a run file (SI units). Uses matplotlib's object API, so no GUI backend is needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .io import read_run


def plot_diagnostics(run: dict, path) -> Path:
    """Kinetic energy, max Mach number and relative mass drift against time."""
    t = run["time"]
    d = run["diagnostics"]
    fig = Figure(figsize=(10, 3.2), layout="constrained")
    axes = fig.subplots(1, 3)
    energy = np.asarray(d["kinetic_energy"])
    if np.all(energy > 0):
        axes[0].semilogy(t, energy)
    else:
        axes[0].plot(t, energy)
    axes[0].set(xlabel="t (s)", ylabel="kinetic energy (J)", title="energy")
    axes[1].plot(t, d["max_mach"])
    axes[1].set(xlabel="t (s)", ylabel="max |u| / c_s", title="Mach number")
    axes[2].plot(t, d["mass_drift"])
    axes[2].set(xlabel="t (s)", ylabel="(M − M₀)/N (lattice)", title="mass drift")
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_particles(run: dict, path) -> Path | None:
    """Particle centre heights, velocities and x–z trajectories against time, or None without particles."""
    series = run.get("series_particles")
    if not series:
        return None
    t = run["time"]
    pos, vel = np.asarray(series["position"]), np.asarray(series["velocity"])
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    for i in range(pos.shape[1]):
        axes[0].plot(t, pos[:, i, 2])
        axes[1].plot(t, vel[:, i, 2], label=f"u_z #{i}" if i < 5 else None)
        axes[2].plot(pos[:, i, 0], pos[:, i, 2])
    axes[0].set(xlabel="t (s)", ylabel="z (m)", title="centre height")
    axes[1].set(xlabel="t (s)", ylabel="u_z (m/s)", title="vertical velocity")
    axes[2].set(xlabel="x (m)", ylabel="z (m)", title="trajectories (x–z)")
    axes[2].set_aspect("equal", adjustable="datalim")
    if pos.shape[1] <= 5:
        axes[1].legend(fontsize=8)
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def _outlines(ax, run: dict, axis: str, level: float):
    """Draw the sections of spheres (circles) and cylinders (their centre) cut by the mid-plane."""
    series, static = run.get("series_particles"), run.get("particles")
    if not series or not static:
        return
    from matplotlib.patches import Circle

    pos = np.asarray(series["position"])[-1]
    a = "xyz".index(axis)
    plane_axes = [b for b in range(3) if b != a]
    for i, centre in enumerate(pos):
        r = 0.5 * float(static["diameter"][i])
        gap = abs(centre[a] - level)
        if str(static["shape"][i]) == "sphere" and gap < r:
            ax.add_patch(Circle((centre[plane_axes[0]], centre[plane_axes[1]]), np.sqrt(r * r - gap * gap),
                                fill=False, color="white", lw=1.2))
        elif str(static["shape"][i]) != "sphere":
            ax.plot(centre[plane_axes[0]], centre[plane_axes[1]], "w+")


def plot_velocity_slice(run: dict, path, axis: str = "y") -> Path | None:
    """|u| on the mid-plane normal to `axis` of the last velocity snapshot, or None without snapshots."""
    fields = run.get("fields")
    if not fields or fields.get("velocity") is None or len(fields["time"]) == 0:
        return None
    u = np.asarray(fields["velocity"][-1])  # (nz, ny, nx, 3)
    speed = np.linalg.norm(u, axis=-1)
    dx = float(run["attrs"]["dx"])
    nz, ny, nx = speed.shape
    if axis == "y":
        plane, extent, labels = speed[:, ny // 2, :], (0, nx * dx, 0, nz * dx), ("x (m)", "z (m)")
    elif axis == "x":
        plane, extent, labels = speed[:, :, nx // 2], (0, ny * dx, 0, nz * dx), ("y (m)", "z (m)")
    else:
        plane, extent, labels = speed[nz // 2], (0, nx * dx, 0, ny * dx), ("x (m)", "y (m)")
    fig = Figure(figsize=(5, 4.5), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(plane, origin="lower", extent=extent, cmap="viridis")
    fig.colorbar(im, ax=ax, label="|u| (m/s)")
    level = {"x": (nx // 2 + 0.5) * dx, "y": (ny // 2 + 0.5) * dx, "z": (nz // 2 + 0.5) * dx}[axis]
    _outlines(ax, run, axis, level)
    ax.set(xlabel=labels[0], ylabel=labels[1], title=f"|u| at t = {fields['time'][-1]:.4g} s, mid-plane normal to {axis}")
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_run(run_path, out_dir=None) -> list[Path]:
    """All figures of a run file, written next to it (or into `out_dir`); returns their paths."""
    run_path = Path(run_path)
    out_dir = Path(out_dir) if out_dir else run_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    run = read_run(run_path)
    stem = run_path.stem
    made = [plot_diagnostics(run, out_dir / f"{stem}_diagnostics.png")]
    particles_path = plot_particles(run, out_dir / f"{stem}_particles.png")
    if particles_path:
        made.append(particles_path)
    slice_path = plot_velocity_slice(run, out_dir / f"{stem}_velocity.png")
    if slice_path:
        made.append(slice_path)
    return made
