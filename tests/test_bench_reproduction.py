"""`jaxbed bench reproduction` (issue 5): the cases are the built-in reduced scene with the paper's
changes, a horizontal case keeps the liquid and gravity, and the table reads run files without rerunning."""

import math

import numpy as np
import pytest

from jaxbed.bench import reproduction
from jaxbed.scene import preview_scene


@pytest.mark.parametrize("case", sorted(reproduction.CASES))
def test_cases_change_only_what_the_paper_changes(case, tmp_path):
    base = preview_scene(reproduction.SCENE)
    p = preview_scene(reproduction.SCENE, reproduction.overrides(case, 2, 50, tmp_path))
    spec, c = reproduction.CASES[case], p.spec.case
    assert c.orientation == spec["orientation"] and p.spec.seed == 2 and p.n_steps == 50
    assert (c.mu_bb, c.mu_ab) == (spec.get("mu_bb", base.spec.case.mu_bb), spec.get("mu_ab", base.spec.case.mu_ab))
    assert c.gamma == spec.get("gamma", base.spec.case.gamma)
    # the same liquid and gravity (lattice ν, g, dx) for every γ: Ar ∝ γ − 1
    s, s0 = p.skeleton, base.skeleton
    assert s.tau == pytest.approx(s0.tau, rel=1e-12) and s.units.dx == pytest.approx(s0.units.dx, rel=1e-12)
    g = math.hypot(*s.units.acceleration_to_lattice(s.fluid.gravity))
    g0 = math.hypot(*s0.units.acceleration_to_lattice(s0.fluid.gravity))
    assert g == pytest.approx(g0, rel=1e-9)


def test_unfinished_runs_are_not_summarized(tmp_path):
    assert reproduction._summary(tmp_path / "missing.h5", "mu25", 0) is None
    (tmp_path / "broken.h5").write_bytes(b"not hdf5")
    assert reproduction._summary(tmp_path / "broken.h5", "mu25", 0) is None
    text = reproduction.markdown({"device": "cpu", "realizations": {}, "runs": [
        {"case": "mu25", "seed": 0, "status": "failed", "message": "max_mach exceeds", "wall_s": 3.0}]})
    assert "failed: max_mach exceeds" in text


def test_stiffness_factor_runs_get_their_own_files(tmp_path):
    base = preview_scene(reproduction.SCENE, reproduction.overrides("gamma6", 0, None, tmp_path)).skeleton
    stiff = preview_scene(reproduction.SCENE, reproduction.overrides("gamma6", 0, None, tmp_path, reproduction.Variant(4.0))).skeleton
    assert stiff.contact_stiffness() == pytest.approx(4.0 * base.contact_stiffness(), rel=1e-9)
    assert reproduction.run_file(tmp_path, "gamma6", 0, reproduction.Variant(4.0)).name == "gamma6-s0-k4.h5"
    assert reproduction.run_file(tmp_path, "gamma6", 0).name == "gamma6-s0.h5"


def test_virtual_mass_runs_get_their_own_files_and_label(tmp_path):
    scene = preview_scene(reproduction.SCENE, reproduction.overrides("gamma4", 0, None, tmp_path, reproduction.Variant(virtual_mass=1.0))).skeleton
    assert scene.numerics.virtual_mass == 1.0
    assert reproduction.run_file(tmp_path, "gamma4", 0, reproduction.Variant(virtual_mass=1.0)).name == "gamma4-s0-vm1.h5"
    assert reproduction.run_file(tmp_path, "gamma4", 0, reproduction.Variant(4.0, 1.0)).name == "gamma4-s0-k4-vm1.h5"
    text = reproduction.markdown({"device": "cpu", "realizations": {}, "runs": [
        {"case": "gamma4", "seed": 0, "status": "failed", "message": "x", "wall_s": 3.0, "virtual_mass": 1.0}]})
    assert "gamma4 (C_V = 1)" in text


def test_reynolds_number_variant_sets_ar_and_tau_and_scales_ar_with_gamma(tmp_path):
    paper = reproduction.Variant(archimedes=1.1e5, tau=0.515)
    vertical = preview_scene(reproduction.SCENE, reproduction.overrides("mu15", 0, None, tmp_path, paper))
    horizontal = preview_scene(reproduction.SCENE, reproduction.overrides("gamma4", 0, None, tmp_path, paper))
    assert vertical.spec.case.archimedes == 1.1e5 and vertical.skeleton.tau == pytest.approx(0.515, rel=1e-12)
    # γ = 4 against the scene's γ₀ = 2: Ar (4 − 1)/(2 − 1), the same liquid and gravity
    assert horizontal.spec.case.archimedes == pytest.approx(3.3e5, rel=1e-12)
    g = [math.hypot(*p.skeleton.units.acceleration_to_lattice(p.skeleton.fluid.gravity)) for p in (vertical, horizontal)]
    assert g[0] == pytest.approx(g[1], rel=1e-9)
    assert reproduction.run_file(tmp_path, "mu15", 0, paper).name == "mu15-s0-ar110000-tau0.515.h5"
    assert reproduction.Variant.of_row({"archimedes": 1.1e5, "tau": 0.515}).label == "Ar = 110000, τ = 0.515"
    assert reproduction.Variant.of_row({"stiffness_factor": 4.0}) == reproduction.Variant(4.0)


def test_release_gap_variant_moves_the_cylinder_and_names_its_run_files(tmp_path):
    high = reproduction.Variant(archimedes=1.1e5, tau=0.51, virtual_mass=1.0, gap_db=3.0)
    base, raised = (preview_scene(reproduction.SCENE, reproduction.overrides("mu25", 0, None, tmp_path, v))
                    for v in (reproduction.Variant(), high))
    assert base.spec.case.gap_db == 1.0 and raised.spec.case.gap_db == 3.0
    assert reproduction.run_file(tmp_path, "mu25", 0, high).name == "mu25-s0-vm1-ar110000-tau0.51-gap3.h5"
    assert reproduction.Variant.of_row({"gap_db": 3.0}).label == "h = 3 d_b"


def test_aspect_height_and_bed_depth_variants_build_their_scenes(tmp_path):
    paper = reproduction.Variant(virtual_mass=1.0, gap_db=3.0, aspect=4.0, height_db=18.0)
    long = preview_scene(reproduction.SCENE, reproduction.overrides("mu25", 0, None, tmp_path, paper))
    assert long.spec.case.aspect == 4.0 and long.spec.case.domain_db == pytest.approx((8.0, 8.0, 18.0))
    # ℓ_a = 4 d_a = 8 d_b at 6 cells per d_b; the lateral size of the scene is kept
    assert long.skeleton.shape == (48, 48, 108)
    alien = [q for q in long.skeleton.particles if q.group == "alien"][0]
    assert alien.length == pytest.approx(4.0 * alien.diameter, rel=1e-12)
    assert reproduction.run_file(tmp_path, "mu25", 0, paper).name == "mu25-s0-vm1-gap3-asp4-z18.h5"
    assert reproduction.Variant.of_row({"aspect": 4.0, "height_db": 18.0}).label == "ℓ_a/d_a = 4, L_z = 18 d_b"
    deep = preview_scene(reproduction.SCENE, reproduction.overrides(
        "mu25", 0, None, tmp_path, reproduction.Variant(gap_db=3.0, height_db=16.0, bed_depth_db=8.0)))
    assert deep.spec.case.bed_depth_db == 8.0 and deep.n_bed == 2 * preview_scene(reproduction.SCENE).n_bed
    assert reproduction.Variant(bed_depth_db=8.0, height_db=16.0).suffix == "-z16-bed8"
    # in the scene's 12 d_b the long cylinder released 3 d_b above the 4 d_b bed does not fit: a clear error
    with pytest.raises(ValueError, match="domain_db"):
        preview_scene(reproduction.SCENE, reproduction.overrides("mu25", 0, None, tmp_path,
                                                                 reproduction.Variant(gap_db=3.0, aspect=4.0)))


def test_lowest_point_depth_of_upright_toppled_and_tilted_cylinders():
    from jaxbed.metrics import lowest_point_depth

    # d_a = 2, ℓ_a = 4 (in d_b = 1): upright the tip is ℓ/2 = 2 below the centre, lying flat d/2 = 1
    assert lowest_point_depth(-2.0, 0.0, 2.0, 4.0, 1.0) == pytest.approx(0.0, abs=1e-12)
    assert lowest_point_depth(-1.0, 90.0, 2.0, 4.0, 1.0) == pytest.approx(0.0, abs=1e-12)
    # tilted by 30°: 2 cos 30° + 1 sin 30° = √3 + 1/2 below the centre; upside down is the same
    assert lowest_point_depth(0.25, 30.0, 2.0, 4.0, 1.0) == pytest.approx(0.25 + math.sqrt(3) + 0.5, rel=1e-12)
    assert lowest_point_depth(0.25, 150.0, 2.0, 4.0, 1.0) == pytest.approx(0.25 + math.sqrt(3) + 0.5, rel=1e-12)
    # lengths in d_b: d_b = 2 halves the reach
    assert lowest_point_depth(0.0, 0.0, 2.0, 4.0, 2.0) == pytest.approx(1.0, rel=1e-12)


def test_floor_clearance_is_the_tip_height_above_the_fixed_spheres():
    from jaxbed.metrics import lowest_point_depth

    # d_b = 1; an upright cylinder d_a = 2, ℓ_a = 4 with its centre s = 1 below z_bs = 10 has its tip at
    # 10 − 1 − 2 = 7; the highest fixed sphere (centre 3) tops out at 3.5: clearance 3.5 d_b
    final = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0], [0.0, 0.0, 6.5], [0.0, 0.0, 9.0]])
    fixed = np.array([True, True, False, False])
    upright = float(lowest_point_depth(1.0, 0.0, 2.0, 4.0, 1.0))
    assert reproduction._floor_clearance(10.0, upright, final, fixed, 1.0) == pytest.approx(3.5, rel=1e-12)
    # lying flat (Ψ = 90°) its lowest point is d_a/2 below the centre: 10 − 1 − 1 − 3.5 = 4.5
    flat = float(lowest_point_depth(1.0, 90.0, 2.0, 4.0, 1.0))
    assert reproduction._floor_clearance(10.0, flat, final, fixed, 1.0) == pytest.approx(4.5, rel=1e-12)
    assert math.isnan(reproduction._floor_clearance(10.0, upright, final, np.zeros(4, bool), 1.0))
