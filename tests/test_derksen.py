"""The Derksen scenario builder and the outcome metrics (issue 5, first part)."""

import math

import numpy as np
import pytest

import jaxbed.scenarios.derksen.case as derksen_module
from jaxbed.bed import BedPreparationError
from jaxbed.cli import main
from jaxbed.metrics import equal_volume_diameter, outcome, rest_index, tilt_angle_deg
from jaxbed.scenarios.derksen import DerksenCase, bed_particle_count, lattice_figures
from jaxbed.scene import SceneError


def test_base_case_lattice_figures_match_the_paper():
    fig = lattice_figures(DerksenCase())
    assert fig["d_a"] == 32.0 and fig["length_a"] == 128.0
    assert math.isclose(fig["nu"], 0.01, rel_tol=1e-12) and math.isclose(fig["tau"], 0.53, rel_tol=1e-12)
    assert fig["shape"] == (256, 256, 448) and fig["nodes"] == 256 * 256 * 448
    assert math.isclose(fig["gravity"], 1.1e5 * 0.01**2 / 32**3, rel_tol=1e-12)  # 3.357e-4 (docs/design.md: ≈ 3.36e-4)
    assert abs(bed_particle_count(DerksenCase()) - 4850) <= 1
    assert math.isclose(fig["d_a_si"], 2.24e-3, rel_tol=0.01)  # Ar with water and g = 9.81 (docs/design.md §1)
    assert math.isclose(fig["dt"] * 1e-6 / fig["dx"] ** 2, 0.01, rel_tol=1e-12)  # ν_lattice = ν dt/dx²


@pytest.mark.parametrize("changes, match", [
    ({"cells_per_db": 1.5}, "at least 4 cells per d_a"),
    ({"gap_db": -0.5}, "inside the bed"),
    ({"orientation": "horizontal", "domain_db": (6.0, 16.0, 28.0)}, "does not fit"),
    ({"orientation": "sideways"}, "valid"),
    ({"gamma": 0.9}, "heavier"),
    ({"tau": 0.53}, "exactly one"),
])
def test_bad_cases_fail_before_anything_runs(changes, match):
    with pytest.raises(SceneError, match=match):
        DerksenCase(**changes)


def test_metrics_on_a_synthetic_trajectory():
    """Free fall at constant speed 0.1 until t = 2, linear deceleration to rest at t = 3, tilting 0 → 30°."""
    t = np.linspace(0.0, 5.0, 501)
    u = np.where(t < 2.0, -0.1, np.where(t < 3.0, -0.1 * (3.0 - t), 0.0))
    z = 10.0 + np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(t))])
    velocity = np.column_stack([np.zeros_like(t), np.zeros_like(t), u])
    angle = np.radians(np.clip((t - 2.0) * 30.0, 0.0, 30.0))
    quats = np.column_stack([np.cos(angle / 2), np.sin(angle / 2), np.zeros_like(t), np.zeros_like(t)])
    gaps = 0.5 - 0.25 * t  # crosses δ₀ = 0.1 at t = 1.6
    out = outcome(t, z, velocity, quats, gaps, d_a=2.0, d_b=1.0, nu=0.01, z_bs=9.5, contact_range=0.1)
    assert math.isclose(out.first_contact_time, 1.61, abs_tol=0.011)
    assert math.isclose(out.impact_reynolds, 0.1 * 2.0 / 0.01, rel_tol=1e-9)
    assert math.isclose(out.rest_time, 2.99, abs_tol=0.011)  # |u| < 1 % of 0.1 from t = 2.99 on
    z_final = 10.0 - 0.1 * 2.0 - 0.05
    assert math.isclose(out.penetration_depth, (9.5 - z_final) / 1.0, rel_tol=1e-6)
    assert math.isclose(out.final_angle_deg, 30.0, abs_tol=1e-9)
    np.testing.assert_allclose(tilt_angle_deg(quats)[[0, 250]], [0.0, 15.0], atol=1e-9)
    assert rest_index([1.0, 0.5, 0.0, 0.2], 1.0, 0.1) is None  # moves again at the end: not at rest


@pytest.mark.slow
@pytest.mark.ci
def test_demo_quick_runs_the_tiny_derksen_case_end_to_end(tmp_path, capsys):
    """`jaxbed demo --quick`: the built-in derksen_mini (6 cells per d_b, 47-sphere bed 4·4 d_b, 2.5 d_b
    deep, ℓ_a = d_a = 2 d_b released 1 d_b above it, Ar = 10³, τ = 0.6) for 600 steps: the cylinder
    reaches the bed with a finite impact Reynolds number and depth, the run file is complete and the
    plots are written."""
    from jaxbed.cli import main
    from jaxbed.io import read_run

    assert main(["demo", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    assert "Re_i" in capsys.readouterr().out
    run = read_run(tmp_path / "derksen_mini.h5", load_fields=False)
    res = run["results"]
    assert res["status"] == "completed" and res["steps"] == 600
    assert res["impact_reynolds"] > 0 and np.isfinite(res["penetration_depth"])
    assert 0 < res["first_contact_time"] < 600 * float(run["attrs"]["dt"])
    assert run["series_particles"]["position"].shape[1:] == (48, 3)
    assert len(list(tmp_path.glob("derksen_mini*.png"))) >= 3


@pytest.mark.slow
def test_gradient_of_depth_through_the_tiny_derksen_run(tmp_path):
    """d s/dμ_bb by forward mode through the same 600 coupled steps (float32): finite. Slow only (≈ 2 min);
    CI checks coupled gradients against finite differences in `test_calibration.py`."""
    from jaxbed.build import build, particle_groups
    from jaxbed.calibration import (
        FitParameter,
        ForwardMode,
        evaluate,
        make_target,
        theta_of,
    )
    from jaxbed.scene import load_scene

    scene = load_scene("derksen_mini", [f"run.bed_cache='{tmp_path.as_posix()}'", "run.steps=600", "run.records=6"])
    target = make_target(build(scene), particle_groups(scene), scene.n_steps, depth=0.0, depth_sigma=1.0)
    mu = (FitParameter("mu_bb", 0.25, 0.0, 1.0),)
    r, j = evaluate(theta_of(mu, [0.25], target.config.dtype), target, mu, ForwardMode())
    assert np.isfinite(float(r[0])) and np.isfinite(float(j[0, 0]))


def test_dry_derksen_run_writes_its_outcome(tmp_path):
    """The twin case without the fluid through the driver: in 600 steps the cylinder reaches the bed
    (the fall over h = 2 d_b = 12 cells under the net acceleration g(γ − 1)/γ = 1.6·10⁻⁴ takes ≈ 390
    steps), and /results gets a finite depth and an impact Reynolds number (the scene's nominal ν)."""
    from jaxbed.calibration import TWIN_CASE, dry_scene
    from jaxbed.driver import run_scene
    from jaxbed.scenarios.derksen import derksen_scene
    from jaxbed.scene import load_scene

    data = dry_scene(derksen_scene(DerksenCase(**TWIN_CASE), cache_dir=tmp_path))
    dt = load_scene(data).units.dt
    scene = load_scene(data, [f"run.duration={600 * dt}", f"run.record_interval={10 * dt}"])
    report = run_scene(scene, tmp_path / "dry.h5", progress=False)
    assert report.ok, report.message
    res = report.results
    assert np.isfinite(res["penetration_depth"]) and res["impact_reynolds"] > 0


def test_a_bed_that_cannot_be_prepared_is_an_error_line(tmp_path, monkeypatch, capsys):
    """`jaxbed run` reports a failed bed preparation (here a jammed growth) as one error line with the
    advice of the message, not a traceback."""
    def jammed(*args, **kwargs):
        raise BedPreparationError("prepare_bed: grow_packing did not reach phi = 0.6 (test)")

    monkeypatch.setattr(derksen_module, "prepare_bed", jammed)  # where the scenario looks it up
    code = main(["run", "derksen_mini", "--set", f"run.bed_cache={tmp_path}", "--out", str(tmp_path / "r.h5")])
    assert code != 0 and "grow_packing did not reach phi = 0.6 (test)" in capsys.readouterr().err
    assert not (tmp_path / "r.h5").exists()


def test_outcome_in_words_says_above_or_below_and_whether_at_rest():
    """s = (z_bs − z_a)/d_b: a negative s is a centre above the bed surface; without a rest time the
    depth and angle are called still changing, not final; no contact says so."""
    import math

    from jaxbed.metrics import describe_intrusion

    base = {"first_contact_time": 0.0142, "impact_reynolds": 19.2, "final_angle_deg": 72.5}
    above = describe_intrusion({**base, "penetration_depth": -1.17, "rest_time": math.nan})
    assert "1.17 d_b above the bed surface" in above and "below" not in above
    assert "not at rest" in above and "still changing" in above
    below = describe_intrusion({**base, "penetration_depth": 0.42, "rest_time": 0.25})
    assert "0.42 d_b below the bed surface" in below and "at rest from t = 0.25 s" in below
    assert "no contact" in describe_intrusion({**base, "first_contact_time": math.nan, "penetration_depth": math.nan,
                                               "rest_time": math.nan})


def test_cylinder_bed_depths_are_in_the_equal_volume_diameter():
    """Derksen's unit over a bed of short cylinders is d_be, the diameter of the sphere of their volume: for the
    cylinders d_c = ℓ_c = (2/3)^⅓ d_b of his bed it is d_b; a sphere's is its diameter."""
    from jaxbed.bed import equal_volume_cylinder_diameter

    d_c = equal_volume_cylinder_diameter(6.0)
    assert d_c == pytest.approx(6.0 * (2.0 / 3.0) ** (1.0 / 3.0))
    np.testing.assert_allclose(equal_volume_diameter(["cylinder", "sphere"], [d_c, 6.0], [d_c, 0.0]), [6.0, 6.0])
    assert float(equal_volume_diameter(["cylinder"], [2.0], [8.0])[0]) == pytest.approx((1.5 * 4 * 8) ** (1 / 3))
