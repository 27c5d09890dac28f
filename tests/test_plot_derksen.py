"""Derksen figures and sweep plots on synthetic run files whose trajectories, fields and outcomes are
known in closed form (SI units): normalised axes, particle outlines, sweep grouping and statistics."""

import math

import numpy as np
import pytest

from jaxbed.cli import main
from jaxbed.io import RunWriter, read_run
from jaxbed.plot import plot_run
from jaxbed.plots import cylinder_axis, cylinder_projection, cylinder_section_field
from jaxbed.scenarios.derksen.compare import compare_figure, run_labels
from jaxbed.scenarios.derksen.sweep import read_sweep, run_parameter, sweep_figure
from jaxbed.scenarios.derksen.figures import (alien_history, configuration_figure, history_figure, midplane_figure,
                                              midplane_speed)

DX = 1e-4                      # m; 20 x 20 x 40 cells: 2 x 2 x 4 mm
SHAPE = (20, 20, 40)
L = np.array(SHAPE) * DX
D_B, D_A, ELL = 0.4e-3, 0.8e-3, 1.6e-3
T = np.linspace(0.0, 0.1, 51)   # s, a record every 2 ms
T_CONTACT, T_REST, U0, TILT = 0.04, 0.08, 0.02, 20.0
Z0 = 3.0e-3  # m: the bottom face reaches the top of the highest sphere below it (1.4 mm) at T_CONTACT

SCENE = """
[domain]
size = [{lx}, {ly}, {lz}]
[domain.boundaries]
x = "periodic"
y = "periodic"
z = "free_slip"
[fluid]
density = 1000.0
[contact]
friction = {mu_bb}
[contact.friction_pairs]
{pair} = {mu_ab}
"""


def alien_trajectory():
    """u_z = −U0 until first contact, a linear stop by T_REST; tilt about x from 0 to TILT degrees."""
    u = np.where(T < T_CONTACT, -U0, np.where(T < T_REST, -U0 * (T_REST - T) / (T_REST - T_CONTACT), 0.0))
    z = Z0 + np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(T))])
    theta = np.radians(TILT * np.clip((T - T_CONTACT) / (T_REST - T_CONTACT), 0.0, 1.0))
    q = np.column_stack([np.cos(theta / 2), np.sin(theta / 2), np.zeros_like(T), np.zeros_like(T)])
    return z, u, q, theta


def bed_positions():
    """12 free spheres (d_b = 0.4 mm) at heights 0.2 … 1.3 mm (z_bs = mean of the top 10 = 0.85 mm) in rows
    y = 0.3, 0.75, 1.1 mm, the first one astride the periodic x boundary, and 3 fixed spheres placed high
    (counting them would change z_bs). Below the alien's bottom face (radius 0.4 mm about x = y = 1 mm) the
    highest is #10 at (1.2, 1.1, 1.2) mm; no sphere is within reach of its rim."""
    free = [[0.05e-3 if k == 0 else 0.3e-3 + 0.45e-3 * (k % 4), [0.3e-3, 0.75e-3, 1.1e-3][k // 4],
             0.2e-3 + 0.1e-3 * k] for k in range(12)]
    fixed = [[0.5e-3 + 0.5e-3 * k, 1.7e-3, 2.0e-3] for k in range(3)]
    return np.array(free + fixed), np.array([False] * 12 + [True] * 3)


def write_run(path, *, mu_ab=0.25, mu_bb=0.3, pair="alien-bed", results=None, gamma=2.0, fields=True,
              groups=("bed", "alien")):
    bed, fixed = bed_positions()
    n = len(bed) + 1
    z, u, q, _ = alien_trajectory()
    k = len(T)
    pos = np.broadcast_to(np.vstack([bed, [[1e-3, 1e-3, 0.0]]]), (k, n, 3)).copy()
    pos[:, -1, 2] = z
    vel = np.zeros((k, n, 3))
    vel[:, -1, 2] = u
    quat = np.zeros((k, n, 4))
    quat[..., 0] = 1.0
    quat[:, -1] = q
    scene = SCENE.format(lx=L[0], ly=L[1], lz=L[2], mu_bb=mu_bb, mu_ab=mu_ab, pair=pair)
    particles = {"shape": np.array(["sphere"] * (n - 1) + ["cylinder"]),
                 "diameter": np.array([D_B] * (n - 1) + [D_A]), "length": np.array([0.0] * (n - 1) + [ELL]),
                 "density": np.array([1100.0] * (n - 1) + [1000.0 * gamma]),
                 "fixed": np.append(fixed, False), "group": np.array([groups[0]] * (n - 1) + [groups[1]])}
    field_shape = (SHAPE[2], SHAPE[1], SHAPE[0]) if fields else None
    w = RunWriter(path, attrs={"scene": scene, "dt": 1e-4, "tau": 0.6, "lattice_viscosity": 0.1 / 3,
                               "shape": np.array(SHAPE)},
                  particles=particles, diagnostics=("kinetic_energy", "max_mach", "mass_drift"), n_particles=n,
                  field_shape=field_shape, dx=DX)
    w.append_series(T, {"kinetic_energy": 1.0 + T, "max_mach": 0.01 + 0 * T, "mass_drift": 0 * T},
                    {"position": pos, "velocity": vel, "quaternion": quat, "omega": np.zeros((k, n, 3))})
    if fields:
        for t in (T[0], T[-1]):
            w.append_field(t, speed_field())
    w.close(results)
    return path


def speed_field():
    """u = (0, 0, w) with w = 0.01 m/s · (y/L_y)(1 + x/L_x) at the cell centres, (nz, ny, nx, 3):
    linear in y, so its value on the plane y = L_y/2 is 0.005 (1 + x/L_x) exactly."""
    nx, ny, nz = SHAPE
    x, y = (np.arange(nx) + 0.5) * DX, (np.arange(ny) + 0.5) * DX
    w = 0.01 * (y[:, None] / L[1]) * (1.0 + x[None, :] / L[0])
    u = np.zeros((nz, ny, nx, 3), np.float32)
    u[..., 2] = w[None]
    return u


RESULTS = {"first_contact_time": T_CONTACT, "rest_time": T_REST, "final_angle_deg": TILT, "penetration_depth": 1.0}


@pytest.fixture
def run_file(tmp_path):
    return write_run(tmp_path / "run.h5", results=RESULTS)


def _line(ax, gid):
    return next(line for line in ax.lines if line.get_gid() == gid)


def test_history_axes_are_the_papers_normalisation(run_file):
    run = read_run(run_file, load_fields=False)
    z, u, _, theta = alien_trajectory()
    z_bs = np.mean(0.2e-3 + 0.1e-3 * np.arange(2, 12))  # 10 highest free spheres; fixed ones excluded
    h = alien_history(run)
    assert math.isclose(h["z_bs"], z_bs, rel_tol=1e-12) and math.isclose(h["u_i"], U0, rel_tol=1e-12)
    fig = history_figure(run)
    z_line, u_line, psi_line = (_line(ax, g) for ax, g in zip(fig.axes, ("z_a", "u_za", "psi")))
    np.testing.assert_allclose(z_line.get_xdata(), T * U0 / D_A, rtol=1e-12)
    np.testing.assert_allclose(z_line.get_ydata(), (z - z_bs) / D_B, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(u_line.get_ydata(), u / U0, rtol=1e-12)
    np.testing.assert_allclose(psi_line.get_ydata(), np.degrees(theta), atol=1e-9)
    assert _line(fig.axes[0], "z_bs").get_ydata()[0] == 0.0  # the bed surface, at (z − z_bs)/d_b = 0
    marks = [line.get_xdata()[0] for line in fig.axes[1].lines if line.get_gid() is None]
    np.testing.assert_allclose(sorted(marks), [T_CONTACT * U0 / D_A, T_REST * U0 / D_A], rtol=1e-12)


def test_first_contact_is_found_from_the_gaps_without_results(tmp_path):
    """Without /results the first contact comes from the exact cylinder–sphere gaps: the bottom face
    (z_a − ℓ/2) meets the top of sphere #10 (1.4 mm) at T_CONTACT; 2 ms earlier the gap is 0.04 mm,
    above the contact range 0.1 Δx. Without a bed below, it never touches and u_i is max |u_za|."""
    h = alien_history(read_run(write_run(tmp_path / "r.h5", fields=False), load_fields=False))
    assert h["first_contact_index"] == int(np.argmin(np.abs(T - T_CONTACT))) and h["contact"]
    assert math.isclose(h["first_contact_time"], T_CONTACT) and math.isclose(h["u_i"], U0, rel_tol=1e-12)
    run = read_run(write_run(tmp_path / "far.h5", fields=False), load_fields=False)
    run["series_particles"]["position"][:, :-1, 2] -= 3e-3  # the bed 3 mm lower: never reached
    h = alien_history(run)
    assert h["first_contact_index"] is None and not h["contact"] and math.isclose(h["u_i"], U0)


def test_cylinder_geometry_against_closed_forms():
    from jaxbed.particles.quaternion import rotate

    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.testing.assert_allclose(cylinder_axis(q), np.asarray(rotate(q, np.array([0.0, 0.0, 1.0]))), atol=1e-12)
    th = np.radians(30.0)
    tilted = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]  # about y: the axis leans in the x–z plane
    side = cylinder_projection([0, 0, 0], tilted, D_A, ELL, ("x", "z"), samples=720)
    np.testing.assert_allclose(np.ptp(side, axis=0), [ELL * np.sin(th) + D_A * np.cos(th),
                                                      ELL * np.cos(th) + D_A * np.sin(th)], rtol=1e-4)
    top = cylinder_projection([0, 0, 0], tilted, D_A, ELL, ("x", "y"), samples=720)
    np.testing.assert_allclose(np.ptp(top, axis=0), [ELL * np.sin(th) + D_A * np.cos(th), D_A], rtol=1e-4)
    end_on = cylinder_projection([0, 0, 0], [1, 0, 0, 0], D_A, ELL, ("x", "y"), samples=720)
    np.testing.assert_allclose(np.hypot(*end_on.T), 0.5 * D_A, rtol=1e-12)  # a vertical cylinder from above
    # a vertical cylinder cut 0.3 mm off its axis: a rectangle 2·sqrt(r² − 0.3²) wide and ℓ tall
    half = np.sqrt((0.5 * D_A) ** 2 - 0.3e-3**2)
    f = cylinder_section_field([0.99 * half, 1.01 * half, 0.0, 0.0], [0.0, 0.0, 0.49 * ELL, 0.51 * ELL],
                               [0, 0, 0], [1, 0, 0, 0], D_A, ELL, "y", 0.3e-3)
    assert f[0] < 0 < f[1] and f[2] < 0 < f[3]


def test_midplane_reads_the_plane_and_draws_the_tilted_cylinders_section(run_file):
    run = read_run(run_file)
    lazy = read_run(run_file, load_fields=False)
    times, planes, y0 = midplane_speed(lazy, run_file)
    assert y0 == 0.5 * L[1] and list(times) == [T[0], T[-1]]
    x = (np.arange(SHAPE[0]) + 0.5) * DX
    np.testing.assert_allclose(planes[1], np.broadcast_to(0.005 * (1 + x / L[0]), planes[1].shape), rtol=1e-6)
    np.testing.assert_array_equal(midplane_speed(run)[1], planes)  # fields in memory or read plane by plane
    fig = midplane_figure(lazy, run_file)
    last = fig.axes[1]
    assert last.collections[0].get_array() is not None  # the contourf
    np.testing.assert_allclose(np.max(last.collections[0].levels), np.max(planes) / U0, rtol=0.1)
    section = next(c for c in last.collections if c.get_gid() == "alien_section")
    verts = np.vstack([p.vertices for p in section.get_paths()])
    z_end = Z0 - U0 * T_CONTACT - 0.5 * U0 * (T_REST - T_CONTACT)  # final centre height
    th = np.radians(TILT)  # the section of an axis tilted in the y–z plane by y = y0 through the centre
    half_z = min(0.5 * ELL / np.cos(th), 0.5 * D_A / np.sin(th))
    np.testing.assert_allclose([verts[:, 0].min(), verts[:, 0].max()], [1e-3 - 0.5 * D_A, 1e-3 + 0.5 * D_A],
                               atol=2e-5)
    np.testing.assert_allclose([verts[:, 1].min(), verts[:, 1].max()], [z_end - half_z, z_end + half_z], atol=2e-5)
    # bed spheres cut by y = 1 mm: the row at y = 1.1 mm, circles of radius sqrt(0.2² − 0.1²) mm
    radii = sorted(p.get_radius() for p in last.patches if hasattr(p, "get_radius"))
    np.testing.assert_allclose(radii, [math.sqrt(0.2**2 - 0.1**2) * 1e-3] * 4, rtol=1e-9)


def test_configuration_views_draw_every_particle_with_periodic_images(run_file):
    fig = configuration_figure(read_run(run_file, load_fields=False))
    side, top = fig.axes
    for ax, images in ((side, 1), (top, 1)):
        bed = next(c for c in ax.collections if c.get_gid() == "bed")
        alien = next(c for c in ax.collections if c.get_gid() == "alien")
        assert len(bed.get_paths()) == 15 + images  # the sphere at x = 0.05 mm also drawn at x + L_x
        assert len(alien.get_paths()) == 1
    assert "mm" in side.get_xlabel() and "mm" in top.get_ylabel()


def test_plot_run_writes_the_derksen_figures_only_for_derksen_runs(run_file, tmp_path):
    made = {p.name for p in plot_run(run_file, tmp_path / "figs")}
    assert {"run_derksen_history.png", "run_derksen_configuration.png", "run_derksen_midplane.png",
            "run_velocity.png"} <= made
    assert all((tmp_path / "figs" / m).stat().st_size > 0 for m in made)
    other = write_run(tmp_path / "other.h5", groups=("a", "b"))
    assert not any("derksen" in p.name for p in plot_run(other, tmp_path / "figs"))


def test_sweep_groups_realizations_and_computes_mean_and_spread(tmp_path):
    cases = [(0.5, 0.5, 30.0, "alien-bed"), (0.25, 1.0, 10.0, "bed-alien"), (0.15, 2.0, 5.0, "alien-bed"),
             (0.25, 1.4, 14.0, "alien-bed")]
    paths = [write_run(tmp_path / f"r{i}.h5", mu_ab=mu, pair=pair, fields=False,
                       results={**RESULTS, "penetration_depth": s, "final_angle_deg": psi})
             for i, (mu, s, psi, pair) in enumerate(cases)]
    points = read_sweep(paths, "mu_ab")
    assert [p.value for p in points] == [0.15, 0.25, 0.5] and [p.n for p in points] == [1, 2, 1]
    mid = points[1]
    assert math.isclose(mid.mean(), 1.2) and math.isclose(mid.spread(), 0.4 / math.sqrt(2))
    assert math.isclose(mid.mean("angles"), 12.0) and math.isclose(mid.spread("angles"), 4.0 / math.sqrt(2))
    assert points[0].spread() == 0.0
    fig = sweep_figure(points, "mu_ab")
    ax = fig.axes[0]
    np.testing.assert_allclose(np.asarray(_line(ax, "depths").get_ydata(), float), [2.0, 1.2, 0.5])
    bars = ax.containers[0].lines[2][0].get_segments()
    np.testing.assert_allclose([0.5 * (s[1][1] - s[0][1]) for s in bars], [0.0, 0.4 / math.sqrt(2), 0.0], atol=1e-12)
    run = read_run(paths[0], load_fields=False)
    assert run_parameter(run, "mu_bb") == 0.3 and run_parameter(run, "gamma") == 2.0
    assert [p.value for p in read_sweep(paths, "mu_bb")] == [0.3]  # all four share μ_bb


def test_cli_plot_and_sweep(tmp_path, capsys):
    a = write_run(tmp_path / "a.h5", mu_ab=0.15, fields=False, results=RESULTS)
    b = write_run(tmp_path / "b.h5", mu_ab=0.5, fields=False, results=RESULTS)
    assert main(["plot", str(a), "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "a_derksen_history.png").exists()
    assert main(["plot", "--sweep", "mu_ab", str(a), str(b), "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "sweep_mu_ab.png").stat().st_size > 0
    assert main(["plot", "--sweep", "friction", str(a)]) == 2
    assert "valid parameters" in capsys.readouterr().err
    c = write_run(tmp_path / "c.h5", fields=False)  # no outcome in /results
    assert main(["plot", "--sweep", "gamma", str(a), str(c)]) == 2
    assert "no Derksen outcome" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.h5")]) == 2


def test_compare_overlays_every_run_with_its_own_normalisation_and_labels(tmp_path):
    """Two runs of the same trajectory with different μ_ab and outcomes: each run's three lines have the
    single-run figure's data, and the labels name μ_ab (which differs) but not μ_bb or γ (shared)."""
    a = write_run(tmp_path / "a.h5", mu_ab=0.15, fields=False, results={**RESULTS, "penetration_depth": 2.0})
    b = write_run(tmp_path / "b.h5", mu_ab=0.5, fields=False, results={**RESULTS, "penetration_depth": 0.5})
    runs = [(p.stem, read_run(p, load_fields=False)) for p in (a, b)]
    labels = run_labels(runs)
    assert labels[0].startswith("a: μ_ab = 0.15,") and "s = 2.00 d_b" in labels[0] and "Ψ∞ = 20°" in labels[0]
    assert labels[1].startswith("b: μ_ab = 0.5,") and "s = 0.50 d_b" in labels[1]
    assert not any("μ_bb" in s or "γ" in s for s in labels)
    fig = compare_figure(runs)
    single = history_figure(runs[0][1])
    for k in range(2):
        for ax, ax1, gid in zip(fig.axes, single.axes, ("z_a", "u_za", "psi")):
            line = _line(ax, f"{gid}:{k}")
            np.testing.assert_allclose(line.get_xdata(), T * U0 / D_A, rtol=1e-12)
            np.testing.assert_allclose(line.get_ydata(), _line(ax1, gid).get_ydata(), rtol=1e-12)
            assert line.get_label() == labels[k]
    assert _line(fig.axes[0], "z_bs").get_ydata()[0] == 0.0


def test_cli_plot_compare(tmp_path, capsys):
    a = write_run(tmp_path / "a.h5", mu_ab=0.15, fields=False, results=RESULTS)
    b = write_run(tmp_path / "b.h5", mu_ab=0.5, fields=False, results=RESULTS)
    assert main(["plot", "--compare", str(a), str(b), "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "compare_history.png").stat().st_size > 0
    assert main(["plot", "--compare", "--sweep", "mu_ab", str(a), str(b)]) != 0
    assert "choose one" in capsys.readouterr().err
    other = write_run(tmp_path / "other.h5", groups=("a", "b"), fields=False)
    assert main(["plot", "--compare", str(a), str(other)]) != 0
    assert "other.h5: not a Derksen run" in capsys.readouterr().err


def test_particle_figure_colours_groups_and_summarises_a_bed():
    """Ten bed spheres and one intruder: the bed in one faint colour with one legend entry naming its size,
    the intruder bold with its own; a millimetre box's velocity slice is labelled in mm."""
    from jaxbed.plot import particles_figure, velocity_slice_figure

    t = np.linspace(0.0, 1.0, 5)
    pos = np.zeros((5, 11, 3))
    pos[:, :, 2] = np.linspace(1e-3, 2e-3, 11)
    run = {"time": t, "series_particles": {"position": pos, "velocity": np.zeros((5, 11, 3))},
           "particles": {"group": np.array(["bed"] * 10 + ["alien"])}}
    fig = particles_figure(run)
    assert [x.get_text() for x in fig.axes[1].get_legend().get_texts()] == ["bed (10)", "alien #10"]
    lines = fig.axes[0].get_lines()
    assert len(lines) == 11 and {ln.get_alpha() for ln in lines[:10]} == {0.35} and lines[10].get_alpha() == 1.0
    assert lines[0].get_color() != lines[10].get_color()
    field = {"time": np.array([1.0]), "velocity": np.zeros((1, 8, 4, 4, 3))}
    slice_run = {**run, "attrs": {"dx": 1e-4}, "fields": field, "particles": None, "series_particles": None}
    ax = velocity_slice_figure(slice_run).axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (mm)", "z (mm)") and len(ax.get_xticks()) <= 6
