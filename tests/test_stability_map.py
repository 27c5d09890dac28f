"""The stability benchmark's criteria and the scene validator tuned to its map (issue 7 deliverable 2).

The map itself is a benchmark (`jaxbed bench stability`, figures in benchmarks/RESULTS.md); these tests
run a few of its cases small and check the validator against the tables it produced.
"""

import pytest

from jaxbed import stability_limits as limits
from jaxbed.bench import stability
from jaxbed.scene import SceneError, load_scene


def test_fluid_cases_flag_blow_up_and_measure_the_decay_error():
    """BGK at τ = 0.5005 and Mach 0.35 on 16³ blows up within 900 steps (the 3D Taylor–Green vortex at
    Re ≈ 2·10⁴ on 16 cells); the regularized operator at τ = 0.6, Mach 0.05 is stable and its 2D
    Taylor–Green velocity after one viscous time is within 5 % of the exact exp(−2νk²t) decay
    (a second-order scheme on 16 cells per wavelength: ≈ 3 %, RESULTS.md)."""
    bad = stability.fluid_map(["bgk"], [16], taus=(0.5005,), machs=(0.35,))
    assert not bad[0]["stable"] and bad[0]["error"] is None, bad
    good = stability.fluid_map(["regularized"], [16], taus=(0.6,), machs=(0.05,))[0]
    assert good["stable"], good
    assert 0 < good["error"] < 0.05, good
    assert good["energy_max"] <= stability.ENERGY_GROWTH


def test_limits_keep_the_benign_corners_only():
    """`limits` keeps an unstable point only if no more benign unstable point covers it."""
    rows = [dict(operator="bgk", tau=t, mach=m, stable=False) for t, m in [(0.5005, 0.35), (0.501, 0.2), (0.5005, 0.2)]]
    rows.append(dict(operator="bgk", tau=0.6, mach=0.35, stable=True))
    out = stability.limits({"fluid": rows})
    assert out["fluid_unstable"] == {"bgk": ((0.501, 0.2),)}, out


def test_tables_come_from_a_run():
    """The validator's tables are filled (from `jaxbed bench stability`) and consistent in sign."""
    assert limits.FLUID_UNSTABLE and limits.PARTICLE_UNSTABLE and limits.VIRTUAL_MASS_MAPPED > 0
    assert all(0.5 < t <= 1.0 and 0 < m < 1 for pts in limits.FLUID_UNSTABLE.values() for t, m in pts)
    assert limits.CONTACT_STEPS_UNSTABLE is not None and limits.CONTACT_STEPS_STABLE is not None
    assert limits.CONTACT_STEPS_UNSTABLE < limits.CONTACT_STEPS_STABLE


def test_fluid_warning_at_a_measured_unstable_point_and_not_at_the_papers_setting():
    op, (tau, mach) = next((op, pts[0]) for op, pts in limits.FLUID_UNSTABLE.items())
    assert "unstable" in limits.fluid_warning(op, tau, mach)
    assert limits.fluid_warning(op, tau, mach + 0.1) is not None  # faster is no better
    assert limits.fluid_warning("regularized", 0.53, 0.1) is None  # Derksen's τ at a moderate Mach


def test_particle_warning_follows_the_map():
    op, (ratio, cells) = next((op, pts[0]) for op, pts in limits.PARTICLE_UNSTABLE.items())
    assert "cells per diameter" in limits.particle_warning(op, ratio, cells)
    assert limits.particle_warning(op, 10 * ratio, 4 * cells) is None


def test_virtual_mass_selects_its_own_map():
    """A point unstable without the virtual mass but stable in the C_V map is flagged only without it, and
    the warning then names numerics.virtual_mass; C_V below the mapped value uses the plain map."""
    op, (ratio, cells) = "regularized", limits.PARTICLE_UNSTABLE["regularized"][0]
    assert not any(ratio <= r and cells <= d for r, d in limits.PARTICLE_UNSTABLE_VIRTUAL_MASS.get(op, ()))
    assert "numerics.virtual_mass" in limits.particle_warning(op, ratio, cells)
    assert limits.particle_warning(op, ratio, cells, limits.VIRTUAL_MASS_MAPPED) is None
    assert limits.particle_warning(op, ratio, cells, 0.5 * limits.VIRTUAL_MASS_MAPPED) is not None


def test_virtual_mass_stabilises_a_light_sphere_of_the_map():
    """The map's regularized d = 4 sphere at ρ_p/ρ = 1.05 blows up without the virtual mass and settles with
    C_V = 1; its terminal Re then matches the heavier (ρ_p/ρ = 2) sphere to 1 % (at fixed Ga the terminal
    Re does not depend on the ratio), and the heavy sphere's Re moves by < 0.5 % with the virtual mass."""
    plain = stability.particle_map(["regularized"], [4], densities=(1.05, 2.0))
    stabilised = stability.particle_map(["regularized"], [4], densities=(1.05, 2.0), virtual_mass=1.0)
    assert not plain[0]["stable"] and plain[1]["stable"], plain
    assert stabilised[0]["stable"] and stabilised[1]["stable"], stabilised
    assert abs(stabilised[0]["error"]) < 0.01, stabilised
    assert abs(stabilised[1]["reynolds"] / plain[1]["reynolds"] - 1) < 0.005, (plain, stabilised)


def test_stiff_frictional_contacts_are_refused_before_running():
    with pytest.raises(SceneError, match="steps per contact"):
        limits.contact_check(0.9 * limits.CONTACT_STEPS_UNSTABLE, friction=True)
    assert limits.contact_check(0.9 * limits.CONTACT_STEPS_UNSTABLE, friction=False) is None
    assert limits.contact_check(2 * limits.CONTACT_STEPS_STABLE, friction=True) is None


def test_builtin_scenes_are_not_flagged():
    """The built-in particle scenes sit in the stable region of the map."""
    for name in ("settling_sphere", "settling_cylinder", "sphere_array_drag", "taylor_green"):
        scene = load_scene(name)
        assert not [w for w in scene.warnings if "measured" in w], (name, scene.warnings)


def test_scene_validator_warns_in_the_unstable_region():
    """The settling-sphere scene moved onto a measured unstable point (its collision operator, the
    point's density ratio and cells per diameter) is warned about, naming the density ratio."""
    scene = load_scene("settling_sphere")
    raw, d = scene.raw, scene.particles[0].diameter
    op, (ratio, cells) = next((op, pts[0]) for op, pts in limits.PARTICLE_UNSTABLE.items())
    data = dict(raw, numerics=dict(raw["numerics"], collision=op, dx=d / cells),
                particle=[dict(p, density=ratio * scene.fluid.density) for p in raw["particle"]])
    flagged = load_scene(data)
    assert flagged.particles[0].diameter / flagged.units.dx == pytest.approx(cells)
    assert any("density ratio" in w and "measured" in w for w in flagged.warnings), flagged.warnings


def test_unresolved_frictional_springs_refuse_the_scene():
    """A scene whose explicit contact.stiffness leaves a contact < 1 step long is refused at load time,
    naming contact.stiffness; the same scene without friction loads."""
    from tests.test_scene import SPHERE, scene

    alien = {**SPHERE, "group": "alien", "position": [5e-4, 5e-4, 1.5e-3]}
    stiff = scene(("fluid.gravity", [0.0, 0.0, -9.81]), ("numerics.tau", None), ("numerics.dt", 1e-3),
                  ("contact.stiffness", 12.5), particles=[SPHERE, alien])
    with pytest.raises(SceneError, match="contact.stiffness"):
        load_scene(stiff)
    load_scene(scene(("fluid.gravity", [0.0, 0.0, -9.81]), ("numerics.tau", None), ("numerics.dt", 1e-3),
                     ("contact.stiffness", 12.5), ("contact.friction", 0.0), particles=[SPHERE, alien]))
