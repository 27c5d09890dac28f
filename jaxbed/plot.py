"""Figures from a run file (SI units). Uses matplotlib's object API, so no GUI backend is needed."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from matplotlib.patches import Circle
from matplotlib.ticker import FuncFormatter, MaxNLocator

from .io import check_complete, read_run, scene_of
from .plots.figure import Figure
from .plots.shapes import cylinder_section_field
from .scenarios.analytic import poiseuille_setup, poiseuille_velocity
from .scene import scenario_of_run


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


CROWD = 5
"""A group with more members than this is drawn in thin, faint lines of one colour (a bed), with one legend entry."""


def particles_figure(run: dict) -> Figure | None:
    """Particle centre heights, vertical velocities and x–z trajectories against time, one colour per particle
    group (a large group, such as a bed, in faint thin lines; the others, such as an intruder, bold), with a
    legend of the groups and their sizes; None without particles."""
    series = run.get("series_particles")
    if not series:
        return None
    t = run["time"]
    pos, vel = np.asarray(series["position"]), np.asarray(series["velocity"])
    static = run.get("particles") or {}
    groups = np.asarray(static.get("group", ["particle"] * pos.shape[1])).astype(str)
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 3)
    colours = {g: f"C{k}" for k, g in enumerate(dict.fromkeys(groups))}
    for g, colour in colours.items():
        members = np.nonzero(groups == g)[0]
        crowd = len(members) > CROWD
        style = dict(color=colour, lw=0.6 if crowd else 1.6, alpha=0.35 if crowd else 1.0)
        for k, i in enumerate(members):
            label = (f"{g} ({len(members)})" if crowd else f"{g} #{i}") if (crowd and k == 0) or not crowd else None
            axes[0].plot(t, pos[:, i, 2], **style)
            axes[1].plot(t, vel[:, i, 2], label=label, **style)
            axes[2].plot(pos[:, i, 0], pos[:, i, 2], **style)
    axes[0].set(xlabel="t (s)", ylabel="z (m)", title="centre height")
    axes[1].set(xlabel="t (s)", ylabel="u_z (m/s)", title="vertical velocity")
    axes[2].set(xlabel="x (m)", ylabel="z (m)", title="trajectories (x–z)")
    axes[2].set_aspect("equal", adjustable="datalim")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(4))
    return fig


def plot_particles(run: dict, path) -> Path | None:
    """`particles_figure` written to `path`, or None without particles."""
    fig = particles_figure(run)
    if fig is None:
        return None
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def _outlines(ax, run: dict, axis: str, level: float, record: int = -1):
    """Draw the sections of the particles cut by the plane normal to `axis` at `level` (m): spheres as
    circles, cylinders as the contour of their exact section (an ellipse, a rectangle or between)."""
    series, static = run.get("series_particles"), run.get("particles")
    if not series or not static:
        return
    pos = np.asarray(series["position"])[record]
    quat = np.asarray(series["quaternion"])[record]
    a = "xyz".index(axis)
    plane_axes = [b for b in range(3) if b != a]
    for i, centre in enumerate(pos):
        d = float(static["diameter"][i])
        gap = abs(centre[a] - level)
        u, v = centre[plane_axes[0]], centre[plane_axes[1]]
        if str(static["shape"][i]) == "sphere":
            if gap < 0.5 * d:
                ax.add_patch(Circle((u, v), np.sqrt(0.25 * d * d - gap * gap), fill=False, color="white", lw=1.2))
            continue
        ell = float(static["length"][i])
        reach = 0.5 * np.hypot(d, ell)
        if gap >= reach:
            continue
        U, V = np.meshgrid(np.linspace(u - reach, u + reach, 160), np.linspace(v - reach, v + reach, 160))
        f = cylinder_section_field(U, V, centre, quat[i], d, ell, axis, level)
        if f.min() < 0:
            ax.contour(U, V, f, levels=[0.0], colors="red" if str(static["group"][i]) == "alien" else "white",
                       linewidths=1.5)


def plot_velocity_slice(run: dict, path, axis: str = "y", velocity=None) -> Path | None:
    """`velocity_slice_figure` written to `path`, or None without snapshots."""
    fig = velocity_slice_figure(run, axis, velocity)
    if fig is None:
        return None
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def velocity_slice_figure(run: dict, axis: str = "y", velocity=None) -> Figure | None:
    """|u| on the mid-plane normal to `axis` of the last velocity snapshot (or of `velocity`,
    (nz, ny, nx, 3) m/s, at the last snapshot time) with the particles' sections, or None without snapshots."""
    fields = run.get("fields")
    if not fields or len(fields["time"]) == 0 or (velocity is None and fields.get("velocity") is None):
        return None
    u = np.asarray(fields["velocity"][-1] if velocity is None else velocity)  # (nz, ny, nx, 3)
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
    t_field = float(fields["time"][-1])
    record = int(np.argmin(np.abs(np.asarray(run["time"]) - t_field))) if len(run["time"]) else -1
    _outlines(ax, run, axis, level, record)
    ax.set(xlim=extent[:2], ylim=extent[2:], xlabel=labels[0], ylabel=labels[1],
           title=f"|u| at t = {t_field:.4g} s, mid-plane normal to {axis}")
    if max(extent) < 0.1:  # a box of millimetres: ticks in mm (metre ticks such as 0.00025 overlap)
        ax.set(xlabel=labels[0].replace("(m)", "(mm)"), ylabel=labels[1].replace("(m)", "(mm)"))
        for a in (ax.xaxis, ax.yaxis):
            a.set_major_formatter(FuncFormatter(lambda v, _: f"{v * 1e3:.3g}"))
    ax.xaxis.set_major_locator(MaxNLocator(4))
    return fig


def poiseuille_figure(run: dict, velocity=None) -> Figure | None:
    """The flow-direction velocity of the last snapshot (or of `velocity`, (nz, ny, nx, 3) m/s), averaged
    over the planes parallel to the walls, against the plane Poiseuille profile u(z) = g z (H − z)/(2ν)
    (`scenarios.analytic`), with the relative L2 error; None unless the scene is a body-force-driven
    channel between no-slip walls with a snapshot."""
    scene = scene_of(run)
    setup = poiseuille_setup(scene)
    fields = run.get("fields")
    if setup is None or (velocity is None and not (fields and fields.get("velocity") is not None
                                                    and len(fields["time"]))):
        return None
    flow, wall, g = setup
    u = np.asarray(fields["velocity"][-1] if velocity is None else velocity)[..., flow]  # (nz, ny, nx)
    grid_axis = {0: 2, 1: 1, 2: 0}  # lattice axis → axis of the (nz, ny, nx) array
    profile = u.mean(axis=tuple(grid_axis[a] for a in range(3) if a != wall))
    dx, nu = float(run["attrs"]["dx"]), float(scene["fluid"]["viscosity"])
    height = profile.size * dx
    z = (np.arange(profile.size) + 0.5) * dx
    fine = np.linspace(0.0, height, 200)
    exact = poiseuille_velocity(z, g, height, nu)
    error = float(np.linalg.norm(profile - exact) / np.linalg.norm(exact))
    fig = Figure(figsize=(5, 4), layout="constrained")
    ax = fig.subplots()
    ax.plot(poiseuille_velocity(fine, g, height, nu) * 1e3, fine * 1e3, "k-", lw=1, label="g z (H − z)/(2ν)")
    ax.plot(profile * 1e3, z * 1e3, "o", ms=3.5, label="lattice (node centres)")
    t_field = float(fields["time"][-1]) if fields and len(fields["time"]) else float("nan")
    ax.set(xlabel=f"u_{'xyz'[flow]} (mm/s)", ylabel=f"{'xyz'[wall]} (mm)",
           title=f"Poiseuille profile at t = {t_field:.4g} s: L2 error {error:.2e}")
    ax.legend(loc="lower right", fontsize=8)
    return fig


def _slice_axis(run: dict) -> str:
    """The mid-plane a velocity slice is taken on: normal to z for a flow in the x–y plane (the
    Taylor–Green vortex), normal to y otherwise (a settling body, a channel's cross-section)."""
    initial = scene_of(run).get("fluid", {}).get("initial", {})
    return "z" if initial.get("kind") == "taylor_green" else "y"


def _last_snapshot(run_path):
    """The last velocity snapshot (nz, ny, nx, 3) of a run file, or None (reads only that one)."""
    check_complete(run_path)
    with h5py.File(run_path, "r", swmr=True) as f:
        if "fields" not in f:
            return None
        n = min(f["fields/time"].shape[0], f["fields/velocity"].shape[0])
        return f["fields/velocity"][n - 1] if n else None


def plot_run(run_path, out_dir=None, times=None) -> list[Path]:
    """All figures of a run file, written next to it (or into `out_dir`); returns their paths.
    A run of a scenario plug-in's scene also gets that scenario's figures (`Scenario.figures`; for Derksen
    runs `jaxbed.scenarios.derksen.figures`, the mid-plane ones at the snapshots nearest to `times` in s,
    default up to four spread over the run)."""
    run_path = Path(run_path)
    out_dir = Path(out_dir) if out_dir else run_path.parent
    out_dir.mkdir(parents=True, exist_ok=True)
    run = read_run(run_path, load_fields=False)  # snapshots are read plane by plane below
    stem = run_path.stem
    made = [plot_diagnostics(run, out_dir / f"{stem}_diagnostics.png")]
    particles_path = plot_particles(run, out_dir / f"{stem}_particles.png")
    if particles_path:
        made.append(particles_path)
    snapshot = _last_snapshot(run_path)
    if snapshot is not None:
        made.append(plot_velocity_slice(run, out_dir / f"{stem}_velocity.png", axis=_slice_axis(run),
                                        velocity=snapshot))
        profile = poiseuille_figure(run, velocity=snapshot)
        if profile is not None:
            path = out_dir / f"{stem}_profile.png"
            profile.savefig(path, dpi=120)
            made.append(path)
    plugin = scenario_of_run(run)
    if plugin is not None and plugin.figures is not None:
        made += plugin.figures(run, out_dir, stem, run_path=run_path, times=times)
    return made
