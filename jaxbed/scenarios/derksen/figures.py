"""Figures of a Derksen run (J.J. Derksen, "Settling of heavy cylindrical particles in granular beds").

- `history_figure`: the paper's Fig. 4 panels — (z_a − z_bs)/d_b, u_za/|u_zi| and ψ against t|u_zi|/d_a,
  with the bed surface, the first contact and the rest time marked;
- `configuration_figure`: side (x–z) and top (x–y) views of the particles at one record, to scale
  (spheres as circles, cylinders as their projected outlines from the quaternion), the alien in red;
- `midplane_figure`: |u|/|u_zi| on the vertical mid-plane y = L_y/2 at chosen times (Fig. 3), with the
  sections of the cylinder and of the bed spheres drawn.

All read the dict of `jaxbed.read_run` (SI units) of a run with the particle groups "alien" and "bed"
(`is_derksen`; the Derksen plug-in's runs, whose scene records `origin = "derksen"`, and any scene written by
hand with those groups). t is measured from the start of the run (the release).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Polygon, Rectangle
from matplotlib.ticker import FuncFormatter, MaxNLocator

from ...bed.metrics import surface_height
from ...io import scene_of
from ...metrics import bed_gaps, first_contact_index, tilt_angle_deg
from ...plots.figure import Figure
from ...plots.shapes import (
    cylinder_projection,
    cylinder_section_field,
    min_image,
    periodic_shifts,
    wrap,
)

ALIEN_COLOUR = "tab:red"
_MM = FuncFormatter(lambda v, _: f"{v * 1e3:.3g}")


def _in_mm(ax, xlabel: str, ylabel: str | None = None):
    """Tick labels in mm for axes whose data are in m."""
    ax.xaxis.set_major_formatter(_MM)
    ax.yaxis.set_major_formatter(_MM)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel(f"{xlabel} (mm)")
    if ylabel:
        ax.set_ylabel(f"{ylabel} (mm)")


def is_derksen(run: dict) -> bool:
    """True when the run has particle groups "alien" and "bed"."""
    parts = run.get("particles")
    if not parts or run.get("series_particles") is None or "group" not in parts:
        return False
    groups = set(np.asarray(parts["group"]).astype(str))
    return {"alien", "bed"} <= groups


def domain_of(run: dict) -> tuple[np.ndarray, tuple]:
    """Domain size (3,) m and the period of each axis (its length if periodic, else None)."""
    size = np.asarray(run["attrs"]["shape"], float) * float(run["attrs"]["dx"])
    bounds = scene_of(run).get("domain", {}).get("boundaries", {})
    periods = tuple(float(size[k]) if bounds.get(a, "periodic") == "periodic" else None
                    for k, a in enumerate("xyz"))
    return size, periods


def alien_history(run: dict) -> dict:
    """The alien cylinder's series and the scales of the paper's normalisation.

    Returns t (T,) s, z (T,) m, u_z (T,) m/s, psi (T,) deg, the alien's index, d_a, length, d_b (m),
    z_bs (m, `jaxbed.bed.metrics.surface_height` of the first record unless /results holds it),
    first-contact time and index (NaN/None if never), u_i = |u_za| at first contact (m/s; the
    largest |u_za| when it never touches, flagged by contact=False), rest time and outcome (s, Ψ∞).
    """
    if not is_derksen(run):
        raise ValueError("not a Derksen run: the particle groups must include 'alien' and 'bed'")
    parts, series, res = run["particles"], run["series_particles"], run.get("results") or {}
    group = np.asarray(parts["group"]).astype(str)
    a = int(np.nonzero(group == "alien")[0][0])
    bed = group == "bed"
    diameter = np.asarray(parts["diameter"], float)
    d_a, length, d_b = float(diameter[a]), float(parts["length"][a]), float(np.mean(diameter[bed]))
    t = np.asarray(run["time"], float)
    pos, vel = np.asarray(series["position"]), np.asarray(series["velocity"])
    free_bed = bed & ~np.asarray(parts["fixed"]).astype(bool)
    z_bs = float(res["bed_surface"]) if "bed_surface" in res else surface_height(pos[0][bed], free_bed[bed])
    if "first_contact_time" in res:
        t_c = float(res["first_contact_time"])
        i_c = None if not np.isfinite(t_c) else int(np.argmin(np.abs(t - t_c)))
    else:
        size, periods = domain_of(run)
        gaps = bed_gaps(pos[:, a], series["quaternion"][:, a], 0.5 * d_a, 0.5 * length, pos[:, bed], 0.5 * d_b,
                        lateral=(periods[0] or np.inf, periods[1] or np.inf))
        i_c = first_contact_index(gaps, 0.1 * float(run["attrs"]["dx"]))
        t_c = float("nan") if i_c is None else float(t[i_c])
    u_z = vel[:, a, 2]
    contact = i_c is not None
    u_i = abs(float(u_z[i_c])) if contact else float(np.max(np.abs(u_z)))
    psi = tilt_angle_deg(series["quaternion"][:, a])
    depth = float(res.get("penetration_depth", (z_bs - pos[-1, a, 2]) / d_b))
    return {"t": t, "z": pos[:, a, 2], "u_z": u_z, "psi": psi, "index": a, "d_a": d_a, "length": length,
            "d_b": d_b, "z_bs": z_bs, "first_contact_time": t_c, "first_contact_index": i_c, "u_i": u_i,
            "contact": contact, "rest_time": float(res.get("rest_time", float("nan"))),
            "penetration_depth": depth, "final_angle_deg": float(res.get("final_angle_deg", psi[-1]))}


def history_panels(h: dict) -> tuple[np.ndarray, str, list]:
    """The normalised Fig. 4 series of one `alien_history`: (t|u_zi|/d_a (T,), the velocity scale's name,
    [(gid, values (T,), axis label, panel title)] for (z_a − z_bs)/d_b, u_za/|u_zi| and ψ (deg))."""
    ref = "|u_zi|" if h["contact"] else "max|u_za|"
    panels = [("z_a", (h["z"] - h["z_bs"]) / h["d_b"], "(z_a − z_bs) / d_b (–)", "centre height"),
              ("u_za", h["u_z"] / h["u_i"], f"u_za / {ref} (–)", "vertical velocity"),
              ("psi", h["psi"], "ψ (deg)", "tilt from the vertical")]
    return h["t"] * h["u_i"] / h["d_a"], ref, panels


def history_figure(run: dict) -> Figure:
    """Fig. 4: (z_a − z_bs)/d_b, u_za/|u_zi| and ψ against t|u_zi|/d_a (lines carry gids z_a, u_za, psi)."""
    h = alien_history(run)
    tau, ref, panels = history_panels(h)
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 3, sharex=True)
    for ax, (gid, y, label, title) in zip(axes, panels):
        ax.plot(tau, y, color=ALIEN_COLOUR, gid=gid)
        ax.set(xlabel=f"t {ref} / d_a (–)", ylabel=label, title=title)
        for t_mark, style, name in ((h["first_contact_time"], ":", "first contact"),
                                    (h["rest_time"], "--", "at rest")):
            if np.isfinite(t_mark):
                ax.axvline(t_mark * h["u_i"] / h["d_a"], color="grey", ls=style, lw=1, label=name)
    axes[0].axhline(0.0, color="saddlebrown", lw=1.5, label="bed surface z_bs", gid="z_bs")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"alien cylinder: {ref} = {h['u_i']:.3g} m/s, d_a = {h['d_a']:.3g} m, "
                 f"s = {h['penetration_depth']:.3g} d_b, Ψ∞ = {h['final_angle_deg']:.3g}°", fontsize=10)
    return fig


def _particle_patches(run: dict, record: int, view: tuple[str, str], alien: int):
    """(bed patches, alien patches) of one record projected on `view`, ordered far to near."""
    parts, series = run["particles"], run["series_particles"]
    pos = np.asarray(series["position"][record], float)
    quat = np.asarray(series["quaternion"][record], float)
    size, periods = domain_of(run)
    cols = ["xyz".index(view[0]), "xyz".index(view[1])]
    depth_axis = ({0, 1, 2} - set(cols)).pop()
    pos_w = pos.copy()
    for k in cols:
        pos_w[:, k] = wrap(pos[:, k], periods[k])
    # far to near: side view (x–z) seen from y < 0, so large y first; top view seen from above, low z first
    order = np.argsort(-pos_w[:, depth_axis] if depth_axis != 2 else pos_w[:, depth_axis])
    bed, mine = [], []
    for i in order:
        d = float(parts["diameter"][i])
        if str(parts["shape"][i]) == "sphere":
            outline = None
            lo, hi = pos_w[i, cols] - 0.5 * d, pos_w[i, cols] + 0.5 * d
        else:
            outline = cylinder_projection(pos_w[i], quat[i], d, float(parts["length"][i]), view)
            lo, hi = outline.min(axis=0), outline.max(axis=0)
        for sx in periodic_shifts(lo[0], hi[0], periods[cols[0]], size[cols[0]]):
            for sy in periodic_shifts(lo[1], hi[1], periods[cols[1]], size[cols[1]]):
                shift = np.array([sx, sy])
                patch = (Circle(pos_w[i, cols] + shift, 0.5 * d) if outline is None
                         else Polygon(outline + shift, closed=True))
                (mine if i == alien else bed).append((patch, bool(parts["fixed"][i])))
    return bed, mine


def configuration_figure(run: dict, record: int = -1) -> Figure:
    """Side (x–z) and top (x–y) views of all particles at `record` (default: the last), to scale;
    fixed bed particles darker, the alien cylinder red, the bed surface z_bs dashed in the side view."""
    h = alien_history(run)
    size, _ = domain_of(run)
    t = float(run["time"][record])
    fig = Figure(figsize=(11, 5.2), layout="constrained")
    axes = fig.subplots(1, 2, width_ratios=[1, 1])
    for ax, view, title in ((axes[0], ("x", "z"), "side view (x–z)"), (axes[1], ("x", "y"), "top view (x–y)")):
        bed, alien = _particle_patches(run, record, view, h["index"])
        faces = ["#8c8c8c" if fixed else "#e3c58d" for _, fixed in bed]
        ax.add_collection(PatchCollection([p for p, _ in bed], facecolors=faces, edgecolors="#5a4a2a",
                                          linewidths=0.4, gid="bed"))
        ax.add_collection(PatchCollection([p for p, _ in alien], facecolors=ALIEN_COLOUR, edgecolors="black",
                                          linewidths=1.0, alpha=0.9, zorder=3, gid="alien"))
        k0, k1 = "xyz".index(view[0]), "xyz".index(view[1])
        ax.add_patch(Rectangle((0, 0), size[k0], size[k1], fill=False, color="black", lw=1))
        ax.set(xlim=(0, size[k0]), ylim=(0, size[k1]), title=title)
        _in_mm(ax, view[0], view[1])
        ax.set_aspect("equal")
    axes[0].axhline(h["z_bs"], color="saddlebrown", ls="--", lw=1, label="bed surface z_bs")
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"configuration at t = {t:.4g} s (t |u_zi| / d_a = {t * h['u_i'] / h['d_a']:.3g}); "
                 f"alien in red, fixed bed particles grey", fontsize=10)
    return fig


def midplane_speed(run: dict, run_path=None, times=None, max_panels: int = 4):
    """|u| (m/s) on the plane y = L_y/2 (linear between the two nearest cell-centre rows) at the
    snapshots nearest to `times` (s; default: up to `max_panels` evenly spaced ones, the last included).

    Reads only that plane from `run_path` when the run dict was read without fields. Returns
    (snapshot times (S,), planes (S, nz, nx), y0 m), or None without snapshots.
    """
    fields = run.get("fields")
    if not fields or len(fields["time"]) == 0:
        return None
    ft = np.asarray(fields["time"], float)
    if times is None:
        picks = np.unique(np.round(np.linspace(0, len(ft) - 1, min(max_panels, len(ft)))).astype(int))
    else:
        picks = np.array([int(np.argmin(np.abs(ft - float(s)))) for s in times])
    dx = float(run["attrs"]["dx"])
    ny = int(run["attrs"]["shape"][1])
    y0 = 0.5 * ny * dx
    # cell centres at (j + 1/2) dx: the plane lies between rows j0 and j0 + 1, weight w on j0 + 1
    j0 = int(np.floor(y0 / dx - 0.5))
    w = y0 / dx - 0.5 - j0
    rows = [j0 % ny, (j0 + 1) % ny]
    if fields.get("velocity") is not None:
        cut = np.asarray(fields["velocity"])[picks][:, :, rows]
    else:
        if run_path is None:
            raise ValueError("midplane_speed: the run was read without fields; pass run_path")
        with h5py.File(run_path, "r", swmr=True) as f:
            ds = f["fields/velocity"]
            cut = np.stack([np.stack([ds[int(s), :, r] for r in rows], axis=1) for s in picks])
    speed = np.linalg.norm(cut.astype(np.float64), axis=-1)  # (S, nz, 2, nx)
    return ft[picks], (1.0 - w) * speed[:, :, 0] + w * speed[:, :, 1], y0


def _draw_sections(ax, run: dict, record: int, y0: float, alien: int, samples: int = 160):
    """Sections of the particles by the plane y = y0 at `record`: sphere circles and cylinder contours."""
    parts = run["particles"]
    pos = np.asarray(run["series_particles"]["position"][record], float)
    quat = np.asarray(run["series_particles"]["quaternion"][record], float)
    size, periods = domain_of(run)
    for i, c in enumerate(pos):
        d = float(parts["diameter"][i])
        colour, lw = ("red", 2.0) if i == alien else ("white", 0.8)
        gap = abs(min_image(c[1] - y0, periods[1]))
        cx = wrap(c[0], periods[0])
        if str(parts["shape"][i]) == "sphere":
            if gap < 0.5 * d:
                r = np.sqrt(0.25 * d * d - gap * gap)
                for s in periodic_shifts(cx - r, cx + r, periods[0], size[0]):
                    ax.add_patch(Circle((cx + s, c[2]), r, fill=False, color=colour, lw=lw))
            continue
        ell = float(parts["length"][i])
        reach = 0.5 * np.hypot(d, ell)
        if gap > reach:
            continue
        cy = y0 + min_image(c[1] - y0, periods[1])  # the image of the centre nearest the plane
        u = np.linspace(cx - reach, cx + reach, samples)
        v = np.linspace(c[2] - reach, c[2] + reach, samples)
        U, V = np.meshgrid(u, v)
        f = cylinder_section_field(U, V, (cx, cy, c[2]), quat[i], d, ell, "y", y0)
        if f.min() >= 0:
            continue
        for s in periodic_shifts(cx - reach, cx + reach, periods[0], size[0]):
            cs = ax.contour(U + s, V, f, levels=[0.0], colors=colour, linewidths=lw)
            cs.set_gid("alien_section" if i == alien else "bed_section")


def midplane_figure(run: dict, run_path=None, times=None, max_panels: int = 4) -> Figure | None:
    """Fig. 3: |u|/|u_zi| on the mid-plane y = L_y/2 at chosen times (see `midplane_speed`), with the
    cylinder's section (red) and the bed spheres' sections (white); None without snapshots."""
    got = midplane_speed(run, run_path, times, max_panels)
    if got is None:
        return None
    ft, planes, y0 = got
    h = alien_history(run)
    size, _ = domain_of(run)
    scaled = planes / h["u_i"]
    top = max(float(np.max(scaled)), 1e-12)
    levels = MaxNLocator(16).tick_values(0.0, top)
    n = len(ft)
    fig = Figure(figsize=(2.6 * n + 1.2, 0.9 + 2.6 * size[2] / size[0]), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, n, sharey=True))
    dx = float(run["attrs"]["dx"])
    nz, nx = planes.shape[1:]
    xc, zc = (np.arange(nx) + 0.5) * dx, (np.arange(nz) + 0.5) * dx
    ref = "|u_zi|" if h["contact"] else "max|u_za|"
    for ax, t, plane in zip(axes, ft, scaled):
        cs = ax.contourf(xc, zc, plane, levels=levels, cmap="viridis")
        record = int(np.argmin(np.abs(np.asarray(run["time"]) - t)))
        _draw_sections(ax, run, record, y0, h["index"])
        ax.set(xlim=(0, size[0]), ylim=(0, size[2]),
               title=f"t {ref}/d_a = {t * h['u_i'] / h['d_a']:.3g}\n(t = {t:.3g} s)")
        _in_mm(ax, "x")
        ax.set_aspect("equal")
    axes[0].set_ylabel("z (mm)")
    fig.colorbar(cs, ax=list(axes), label=f"|u| / {ref} (–)")
    fig.suptitle(f"velocity magnitude on the mid-plane y = {y0 * 1e3:.3g} mm ({ref} = {h['u_i']:.3g} m/s)", fontsize=10)
    return fig


def plot_derksen(run: dict, out_dir, stem: str, run_path=None, times=None) -> list[Path]:
    """Write the Derksen figures of a run (`<stem>_derksen_history.png`, `_configuration.png`,
    `_midplane.png` when there are snapshots) into out_dir; returns their paths (none for a run without the
    groups "alien" and "bed", e.g. an edited copy of a Derksen scene)."""
    if not is_derksen(run):
        return []
    out_dir = Path(out_dir)
    made = []
    for name, fig in (("history", history_figure(run)), ("configuration", configuration_figure(run)),
                      ("midplane", midplane_figure(run, run_path, times))):
        if fig is not None:
            path = out_dir / f"{stem}_derksen_{name}.png"
            fig.savefig(path, dpi=120)
            made.append(path)
    return made
