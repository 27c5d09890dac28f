"""Set-up of the cylinder-bed cases against the paper (Derksen, §3 end, §4, §5.5): the weight-rule stiffness
from a particle's own volume (the same k for the bed preparation and the run), a cylinder bed of as many
particles as the sphere bed, and the release at the same height as over the sphere bed."""

import math

import numpy as np
import pytest

from jaxbed.scenarios.derksen import MINI_CASE, DerksenCase, bed_particle_count, derksen_scene, lattice_figures
from jaxbed.scene import SceneError, load_scene, preview_scene

DELTA0 = 0.1  # contact range δ₀ (cells); the rule compresses a contact 0.6 δ₀ under one weight


def _lattice_g(scene) -> float:
    return math.hypot(*scene.units.acceleration_to_lattice(scene.fluid.gravity))


# --------------------------------------------------------------------------- stiffness from the volume
def _generic(rule: str) -> dict:
    """dx = 1e-4 m: three cylinders d = 2 cells, ℓ = 3 cells (the most numerous group) and one sphere."""
    cyl = {"shape": "cylinder", "diameter": 2e-4, "length": 3e-4, "density": 1100.0, "group": "bed",
           "orientation": "vertical"}
    parts = [dict(cyl, position=[x, 5e-4, 1e-3]) for x in (2e-4, 5e-4, 8e-4)]
    parts.append({"shape": "sphere", "diameter": 2e-4, "density": 3000.0, "position": [5e-4, 5e-4, 1.6e-3],
                  "group": "alien"})
    return {"name": "cyl", "domain": {"size": [1e-3, 1e-3, 2e-3]},
            "fluid": {"density": 1000.0, "viscosity": 1e-6, "gravity": [0.0, 0.0, -9.81]},
            "numerics": {"dx": 1e-4, "tau": 0.8, "velocity_scale": 1e-3}, "particle": parts,
            "contact": {"stiffness": "weight_rule", "stiffness_rule_prefactor": rule}, "run": {"duration": 0.01}}


def test_weight_rule_of_a_cylinder_is_the_net_weight_of_its_volume():
    """k = W/(0.6 δ₀): "text" W = (π/4) d² ℓ (ρ_p/ρ − 1) g, "formula" W = (2/3) d_e³ (ρ_p/ρ − 1) g with the
    volume-equivalent d_e³ = (3/2) d² ℓ, i.e. d² ℓ (ρ_p/ρ − 1) g (d = 2, ℓ = 3 cells, ρ_p/ρ = 1.1)."""
    text, formula = load_scene(_generic("text")), load_scene(_generic("formula"))
    g = _lattice_g(text)
    assert text.contact_stiffness() == pytest.approx(math.pi / 4 * 4 * 3 * 0.1 * g / (0.6 * DELTA0), rel=1e-12)
    assert formula.contact_stiffness() == pytest.approx(4 * 3 * 0.1 * g / (0.6 * DELTA0), rel=1e-12)


@pytest.mark.parametrize("rule, prefactor", [("text", math.pi / 6), ("formula", 2 / 3)])
def test_cylinder_bed_is_run_with_the_sphere_beds_stiffness(rule, prefactor):
    """A bed cylinder d_c = ℓ_c = (2/3)^⅓ d_b has the volume of a d_b sphere, so the paper's rule gives the
    sphere bed's k: (π/6) d_b³ (ρ_b/ρ − 1) g/(0.6 δ₀) ("text", ≈ 1.20 at d_b = 16) or (2/3) d_b³ … ("formula")."""
    over = [f"numerics.stiffness_rule={rule}"]
    sphere = preview_scene("base_case", over).skeleton
    cyl = preview_scene("cylinder_bed_vertical", over).skeleton
    expected = prefactor * 16.0**3 * 0.1 * _lattice_g(sphere) / (0.6 * DELTA0)
    assert sphere.contact_stiffness() == pytest.approx(expected, rel=1e-12)
    assert cyl.contact_stiffness() == pytest.approx(expected, rel=1e-12)
    if rule == "text":
        assert cyl.contact_stiffness() == pytest.approx(1.20, abs=0.005)


# --------------------------------------------------------------------------- particle count
def test_cylinder_bed_has_as_many_particles_as_the_sphere_bed():
    """The paper's 4850 at 16·16 d_b; an 8·8 d_b box with an 8 d_b sphere bed holds 606 (reduced_deep_bed)."""
    assert preview_scene("cylinder_bed_vertical").n_bed == preview_scene("cylinder_bed_shaken").n_bed == 4850
    small = dict(domain_db=(8.0, 8.0, 16.0), bed_depth_db=8.0, gap_db=3.0, aspect=2.0)
    for shape in ("sphere", "cylinder"):
        c = DerksenCase(bed_shape=shape, **small)
        assert bed_particle_count(c) == lattice_figures(c)["bed_spheres"] == 606


def test_cylinder_bed_must_stay_below_the_release():
    """The sphere bed's count at φ = 0.55 stands 8 · 0.62/0.55 ≈ 9.0 d_b for an 8 d_b sphere bed: a 0.5 d_b gap
    above the sphere bed's surface would start the cylinder inside the bed."""
    with pytest.raises(SceneError, match="derksen.gap_db"):
        DerksenCase(bed_shape="cylinder", domain_db=(8.0, 8.0, 16.0), bed_depth_db=8.0, gap_db=0.5, aspect=2.0)
    DerksenCase(bed_shape="sphere", domain_db=(8.0, 8.0, 16.0), bed_depth_db=8.0, gap_db=0.5, aspect=2.0)


# --------------------------------------------------------------------------- bed preparation and release
@pytest.fixture
def unsettled(monkeypatch):
    """`prepare_bed` with the growth replaced by a simple cubic stack of the circumscribing spheres and the
    settling by a no-op that records the contact stiffness it was given (the stack stays as it is: its
    surface lies well above the sphere bed's)."""
    from jaxbed.bed import packing
    from jaxbed.bed import settle as settle_module

    seen = []

    def stack(n, d, lateral, **_):
        per_row = int(lateral[0] // d), int(lateral[1] // d)
        idx = np.arange(n)
        ij = np.stack([idx % per_row[0], (idx // per_row[0]) % per_row[1], idx // (per_row[0] * per_row[1])], 1)
        pos = (ij + 0.5) * d
        box = np.array([lateral[0], lateral[1], pos[:, 2].max() + 0.5 * d])
        return packing.PackingResult(pos, d, box, 0.0, 0.0, 0, 0.0, True, 0.0)

    def fake(props, particles, box, cp, gravity, **_):
        seen.append(float(cp.stiffness))
        return settle_module.SettleResult(particles, 0, np.zeros(1), True, 0.0, 0.0)

    monkeypatch.setattr(settle_module, "grow_packing", stack)
    monkeypatch.setattr(settle_module, "settle_dry", fake)
    return seen


def _mini_cylinder_bed(**changes) -> DerksenCase:
    return DerksenCase(**{**MINI_CASE, "bed_shape": "cylinder", "domain_db": (4.0, 4.0, 14.0), **changes})


def test_bed_preparation_and_run_share_the_stiffness_and_the_release_height(unsettled):
    """47 cylinders at 6 cells per d_b: the bed is settled with k = (π/6) 6³ (ρ_b/ρ − 1) g/(0.6 δ₀), the run's k;
    the alien (vertical, ℓ_a = d_a = 12 cells) has its lowest point h = 6 d_b above the sphere bed's surface
    2.5 d_b, at z = 8.5 d_b = 51 cells, its centre at 57 cells — whatever the cylinder bed's own surface."""
    c = _mini_cylinder_bed(gap_db=6.0)
    data = derksen_scene(c)
    scene = load_scene(data)
    g = lattice_figures(c)["gravity"]
    expected = math.pi / 6 * 6.0**3 * 0.1 * g / (0.6 * DELTA0)
    assert unsettled and all(k == pytest.approx(expected, rel=1e-6) for k in unsettled)  # float32 ContactParams
    assert scene.contact_stiffness() == pytest.approx(expected, rel=1e-12)
    alien = scene.particles[-1]
    assert alien.group == "alien" and alien.position[2] / scene.units.dx == pytest.approx(57.0, rel=1e-9)
    bed = np.array([p.position for p in scene.particles[:-1]]) / scene.units.dx
    assert np.mean(np.sort(bed[:, 2])[-10:]) > 2.5 * 6 + 6  # the loose bed's surface: not what h is measured from


def test_release_inside_the_built_cylinder_bed_is_refused(unsettled):
    with pytest.raises(SceneError, match="derksen.gap_db.*raise gap_db"):
        derksen_scene(_mini_cylinder_bed(gap_db=1.0))
