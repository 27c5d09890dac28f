"""Scene loading and validation: resolved figures against hand-computed values, and each bad input
failing with a SceneError that names the field and the value."""

import copy
import math
import tomllib

import pytest

from jaxbed.scene import SceneError, builtin_scenes, load_scene, settling_speed

# dx = 1e-4 m, tau = 0.8, nu = 1e-6 m^2/s  ->  nu_lat = 0.1, dt = 0.1 * 1e-8 / 1e-6 = 1e-3 s
BASE = {
    "name": "box",
    "domain": {"size": [1e-3, 1e-3, 2e-3]},
    "fluid": {"density": 1000.0, "viscosity": 1e-6},
    "numerics": {"dx": 1e-4, "tau": 0.8},
    "run": {"duration": 1.0},
}
SPHERE = {"shape": "sphere", "diameter": 2e-4, "density": 1100.0, "position": [5e-4, 5e-4, 1e-3], "group": "bed"}


def scene(*changes, particles=None):
    """BASE with dotted-key changes ("numerics.tau", value) and optional particle tables."""
    data = copy.deepcopy(BASE)
    for key, value in changes:
        *path, last = key.split(".")
        node = data
        for part in path:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    if particles is not None:
        data["particle"] = particles
    return data


def raises(data, *fragments, overrides=()):
    with pytest.raises(SceneError) as info:
        load_scene(data, overrides)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in: {info.value}"
    return str(info.value)


def test_minimal_scene_hand_computed():
    s = load_scene(BASE)
    assert s.shape == (10, 10, 20)
    assert s.numerics.dt == pytest.approx(1e-3, rel=1e-12)
    assert s.tau == pytest.approx(0.8) and s.nu_lattice == pytest.approx(0.1)
    assert s.n_steps == 1000
    assert s.record_every == 5  # default record interval duration/200 = 5e-3 s
    assert s.run.chunk_steps % s.record_every == 0
    assert s.boundaries == {"x": "periodic", "y": "periodic", "z": "periodic"}
    assert (s.numerics.collision, s.numerics.lattice, s.numerics.precision) == ("regularized", "D3Q19", "float32")
    assert s.mach == 0.0 and s.warnings == ()
    # populations: 2 copies x 19 x 2000 cells x 4 bytes
    assert s.population_bytes == 2 * 19 * 2000 * 4


def test_dt_gives_tau():
    s = load_scene(scene(("numerics.tau", None), ("numerics.dt", 1e-3)))
    assert s.tau == pytest.approx(0.8, rel=1e-12)


@pytest.mark.parametrize("tau", [0.5, 0.3, -1.0])
def test_tau_not_above_half(tau):
    raises(scene(("numerics.tau", tau)), "numerics.tau", repr(tau), "0.5")


@pytest.mark.parametrize("dt", [0.0, -1e-3, 1e-30])  # 1e-30 s gives tau = 0.5 to rounding
def test_dt_giving_tau_not_above_half(dt):
    raises(scene(("numerics.tau", None), ("numerics.dt", dt)), "numerics.dt", repr(dt))


def test_non_integral_domain_suggests_dx_and_size():
    # 1.04e-3 / 1e-4 = 10.4 cells -> nearest 10 cells: dx = 1.04e-4 m, or size 1e-3 m
    msg = raises(scene(("domain.size", [1.04e-3, 1e-3, 2e-3])), "domain.size", "0.00104", "10.4")
    assert "dx = 0.000104 m" in msg and "size x = 0.001 m" in msg


@pytest.mark.parametrize("key, field", [("colour", "colour"), ("numerics.taux", "numerics.taux"),
                                        ("fluid.initial.amp", "fluid.initial.amp")])
def test_unknown_keys(key, field):
    raises(scene((key, 42)), field, "42", "valid keys")


def test_unknown_particle_key():
    raises(scene(particles=[{**SPHERE, "radius": 1e-4}]), "particle[0].radius", "valid keys", "diameter")


@pytest.mark.parametrize("key, value, fragment", [
    ("numerics.tau", "0.8", '"0.8"'),
    ("domain.size", [1e-3, 1e-3], "domain.size"),
    ("fluid.density", True, "true"),
    ("numerics.ibm_iterations", 1.5, "numerics.ibm_iterations"),
    ("domain.boundaries", {"z": "sticky"}, '"sticky"'),
    ("numerics.collision", "mrt", "regularized"),
])
def test_wrong_types_and_options(key, value, fragment):
    raises(scene((key, value)), key, fragment)


def test_mach_above_limit_is_an_error():
    # u_lat = u dt/dx = 10 u, Mach = 10 sqrt(3) u: u = 0.02 m/s gives Mach 0.346 > 0.3
    raises(scene(("fluid.initial", {"kind": "uniform", "velocity": [0.02, 0.0, 0.0]})), "mach_limit", "0.346")


def test_mach_between_warn_and_limit_warns():
    u = 0.2 / (10 * math.sqrt(3))
    s = load_scene(scene(("fluid.initial", {"kind": "uniform", "velocity": [0.0, u, 0.0]})))
    assert s.mach == pytest.approx(0.2)
    assert any("Mach" in w and "0.2" in w for w in s.warnings)


def test_bgk_near_half_warns_regularized():
    s = load_scene(scene(("numerics.tau", 0.505), ("numerics.collision", "bgk")))
    assert any("regularized" in w and "0.505" in w for w in s.warnings)
    assert not load_scene(scene(("numerics.tau", 0.505))).warnings


def test_cylinder_needs_length_and_sphere_forbids_it():
    raises(scene(particles=[{**SPHERE, "shape": "cylinder"}]), "particle[0].length", "cylinder")
    raises(scene(particles=[{**SPHERE, "length": 3e-4}]), "particle[0].length", "0.0003")


def test_orientation():
    raises(scene(particles=[{**SPHERE, "orientation": [1.0, 0.1, 0.0, 0.0]}]), "particle[0].orientation", "0.1")
    near = load_scene(scene(particles=[{**SPHERE, "orientation": [0.0, 0.0, 0.0, 1.0 + 5e-7]}]))
    assert near.particles[0].orientation == pytest.approx((0.0, 0.0, 0.0, 1.0), abs=1e-15)
    cyl = {**SPHERE, "shape": "cylinder", "length": 4e-4, "orientation": "horizontal"}
    w, x, y, z = load_scene(scene(particles=[cyl])).particles[0].orientation
    # rotate e_z by q: the axis of a horizontal cylinder must be e_x
    axis = (2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z)
    assert axis == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    vertical = load_scene(scene(particles=[{**cyl, "orientation": "vertical"}])).particles[0]
    assert vertical.orientation == (1.0, 0.0, 0.0, 0.0)


def test_wall_group_reserved_and_friction_pairs():
    raises(scene(particles=[{**SPHERE, "group": "wall"}]), "particle[0].group", '"wall"')
    pairs = {"bed-alien": 0.5}
    raises(scene(("contact.friction_pairs", pairs), particles=[SPHERE]), "contact.friction_pairs.bed-alien", "0.5")
    alien = {**SPHERE, "group": "alien", "position": [5e-4, 5e-4, 1.5e-3]}
    s = load_scene(scene(("contact.friction_pairs", {**pairs, "wall-bed": 0.1}), ("contact.stiffness", 3e-4),
                         particles=[SPHERE, alien]))  # no gravity here, so no weight rule: a stiffness in N/m
    assert s.contact.friction_between("alien", "bed") == 0.5 and s.contact.friction_between("bed", "wall") == 0.1
    assert s.contact.friction_between("bed", "bed") == 0.25


def test_resolution_spec_exactly_one():
    raises(scene(("numerics.cells_per_diameter", 8), particles=[SPHERE]), "numerics.dx", "numerics.cells_per_diameter")
    raises(scene(("numerics.dx", None)), "dx", "cells_per_diameter", "neither")
    raises(scene(("numerics.dx", None), ("numerics.cells_per_diameter", 4)), "numerics.cells_per_diameter", "particle")
    # d = 2e-4 m over 4 cells -> dx = 5e-5 m, 20 x 20 x 40 cells
    s = load_scene(scene(("numerics.dx", None), ("numerics.cells_per_diameter", 4), particles=[SPHERE]))
    assert s.numerics.dx == pytest.approx(5e-5) and s.shape == (20, 20, 40)


def test_particle_must_fit_between_walls():
    low = {**SPHERE, "position": [5e-4, 5e-4, 5e-5]}  # radius 1e-4 m reaches z = -5e-5 m
    load_scene(scene(particles=[low]))  # periodic z: fine
    raises(scene(("domain.boundaries", {"z": "no_slip"}), particles=[low]), "particle[0].position", "sticks out")
    load_scene(scene(("domain.boundaries", {"z": "no_slip"}), particles=[{**low, "fixed": True}]))  # an obstacle
    resting = {**SPHERE, "position": [5e-4, 5e-4, 0.96e-4]}  # overlaps the wall by 0.02 d: a compressed contact
    load_scene(scene(("domain.boundaries", {"z": "no_slip"}), particles=[resting]))
    cyl = {**SPHERE, "shape": "cylinder", "length": 6e-4, "orientation": "horizontal", "position": [2e-4, 5e-4, 1e-3]}
    raises(scene(("domain.boundaries", {"x": "free_slip"}), particles=[cyl]), "particle[0].position", "x =")
    load_scene(scene(("domain.boundaries", {"y": "free_slip"}), particles=[cyl]))


def test_wall_velocity_rules():
    walls = ("domain.boundaries", {"z": "no_slip"})
    s = load_scene(scene(walls, ("domain.wall_velocity", {"z_high": [1e-3, 0.0, 0.0]})))
    assert s.wall_velocity == {"z_low": (0.0, 0.0, 0.0), "z_high": (1e-3, 0.0, 0.0)}
    raises(scene(walls, ("domain.wall_velocity", {"z_high": [0.0, 0.0, 1e-3]})), "domain.wall_velocity.z_high",
           "tangential")
    raises(scene(walls, ("domain.wall_velocity", {"x_low": [0.0, 1e-3, 0.0]})), "domain.wall_velocity.x_low",
           "no_slip")


def test_scenario_not_available():
    raises(scene(("scenario", "avalanche")), "scenario", "avalanche", "generic", "derksen")


def test_dry_run_takes_dt_only():
    dry = scene(("fluid.enabled", False))
    raises(dry, "numerics.tau")
    s = load_scene(scene(("fluid.enabled", False), ("numerics.tau", None), ("numerics.dt", 1e-3)))
    assert s.tau is None and s.n_steps == 1000


def test_run_and_numerics_ranges():
    raises(scene(("run.chunk_steps", 7)), "run.chunk_steps", "7")
    raises(scene(("numerics.marker_spacing", 2.0)), "numerics.marker_spacing", "2.0", "1.5")
    raises(scene(("numerics.mach_warn", 0.4)), "numerics.mach_warn", "0.4")
    raises(scene(("numerics.virtual_mass", -0.5)), "numerics.virtual_mass", "-0.5", ">= 0")
    raises(scene(("numerics.ibm_overlap_limit", 1.0)), "numerics.ibm_overlap_limit", "1.0", "< 1")
    raises(scene(("run.duration", None)), "run.duration", "required")


def test_overrides():
    s = load_scene(BASE, ["numerics.tau=0.9", "fluid.initial.kind=shear_wave", "fluid.initial.amplitude=1e-3",
                          "domain.boundaries.z=free_slip", "name=my box"])
    assert s.tau == 0.9 and s.fluid.initial.kind == "shear_wave" and s.fluid.initial.amplitude == 1e-3
    assert s.boundaries["z"] == "free_slip" and s.name == "my box"
    assert s.raw["numerics"]["tau"] == 0.9 and BASE["numerics"]["tau"] == 0.8  # input left untouched
    p = load_scene(scene(particles=[SPHERE]), ["particle[0].diameter=3e-4"]).particles[0]
    assert p.diameter == 3e-4
    raises(BASE, "numerics.foo", "valid keys", overrides=["numerics.foo=1"])
    raises(BASE, "fluid.initial.amp", overrides=["fluid.initial.amp=0.01"])
    raises(BASE, "numerics.tau", overrides=["numerics.tau"])
    raises(BASE, "numerics.tau", "0.4", overrides=["numerics.tau=0.4"])


def test_velocity_scale_estimates():
    # Poiseuille: u_max = g H^2 / (8 nu) = 1e-4 * (2e-3)^2 / 8e-6 = 5e-5 m/s, H = Lz
    s = load_scene(scene(("domain.boundaries", {"z": "no_slip"}), ("fluid.body_force", [1e-4, 0.0, 0.0])))
    assert s.velocity_scale == pytest.approx(5e-5)
    assert s.mach == pytest.approx(5e-5 * 10 * math.sqrt(3))
    free = load_scene(scene(("fluid.body_force", [1e-6, 0.0, 0.0])))
    assert free.velocity_scale == pytest.approx(1e-6 * 1.0)  # |g| * duration
    assert any("without bound" in w for w in free.warnings)
    heavy = {**SPHERE, "density": 1010.0}
    settle = load_scene(scene(("fluid.gravity", [0.0, 0.0, -9.81]), particles=[heavy]))
    assert settle.velocity_scale == pytest.approx(settling_speed(2e-4, 1010.0, 1000.0, 1e-6, 9.81))


def test_settling_speed():
    # Stokes regime: u = (rho_p - rho) g d^2 / (18 mu), Re ~ 1e-3 so the correction is ~0.1 %
    stokes = 1.5 * 9.81 * 1e-10 / 18e-6
    assert settling_speed(1e-5, 2500.0, 1000.0, 1e-6, 9.81) == pytest.approx(stokes, rel=3e-3)
    # Re ~ 100: the returned speed must satisfy the drag balance C_D u^2 = 4/3 g' d
    d, u = 2e-3, settling_speed(2e-3, 1100.0, 1000.0, 1e-6, 9.81)
    re = u * d / 1e-6
    assert 24 / re * (1 + 0.15 * re**0.687) * u * u == pytest.approx(4 / 3 * 0.1 * 9.81 * d, rel=1e-9)
    assert 10 < re < 1000


def test_builtin_scenes():
    names = builtin_scenes()
    assert {"taylor_green", "poiseuille"} <= set(names) and all(names.values())
    tg = load_scene("taylor_green")
    assert tg.shape == (32, 32, 32) and tg.fluid.initial.kind == "taylor_green"
    assert tg.mach == pytest.approx(0.05, rel=0.05)
    lx, ly = tg.domain_size[:2]
    decay_time = 1.0 / (2 * tg.fluid.viscosity * ((2 * math.pi / lx) ** 2 + (2 * math.pi / ly) ** 2))
    assert 1.5 < tg.run.duration / decay_time < 3.0
    po = load_scene("poiseuille")
    assert po.shape[2] == 32 and po.boundaries["z"] == "no_slip" and po.n_steps < 2e4
    h, g = po.domain_size[2], po.fluid.body_force[0]
    assert po.units.mach(g * h * h / (8 * po.fluid.viscosity)) == pytest.approx(0.05, rel=0.05)
    assert 2.0 < po.run.duration * po.fluid.viscosity / h**2 < 4.0


def test_file_path_and_text(tmp_path):
    path = tmp_path / "my_scene.toml"
    path.write_text(load_scene(BASE).to_toml().replace('name = "box"\n', ""))
    assert load_scene(path).name == "my_scene" and load_scene(str(path)).shape == (10, 10, 20)
    raises(str(tmp_path / "missing.toml"), "missing.toml")
    raises("not_a_scene", "not_a_scene", "taylor_green")
    raises("[domain\nsize = 1", "TOML")


def test_to_toml_round_trip():
    alien = {"shape": "cylinder", "diameter": 4e-4, "length": 8e-4, "density": 1002.0, "orientation": "horizontal",
             "position": [5e-4, 5e-4, 1.5e-3], "velocity": [0.0, 0.0, -1e-3], "omega": [0.0, 1.0, 0.0],
             "group": "alien"}
    data = scene(("description", 'quotes " and unicode ρ, ν'), ("domain.boundaries", {"z": "no_slip"}),
                 ("domain.wall_velocity", {"z_high": [0.0, 1e-4, 0.0]}), ("fluid.gravity", [0.0, 0.0, -9.81]),
                 ("numerics.dx", None), ("numerics.cells_per_diameter", 2), ("numerics.tau", None),
                 ("numerics.dt", 1e-3), ("numerics.collision", "bgk"), ("contact.friction_pairs", {"bed-alien": 0.5}),
                 ("contact.stiffness", 3e-4), ("run.field_interval", 0.1), particles=[SPHERE, alien])
    for s in [load_scene(data), load_scene("taylor_green"), load_scene("poiseuille")]:
        text = s.to_toml()
        tomllib.loads(text)
        again = load_scene(text)
        assert again == s
        assert again.to_toml() == text
    assert load_scene(data).field_every == 100


def test_summary_mentions_figures():
    text = load_scene("taylor_green").summary()
    for fragment in ("τ", "tau", "0.6", "Mach", "32 x 32 x 32", "MiB", "390"):
        assert fragment in text


def test_stiffness_factor_scales_an_explicit_stiffness_too():
    plain = load_scene(scene(("contact.stiffness", 3e-4), particles=[SPHERE]))
    doubled = load_scene(scene(("contact.stiffness", 3e-4), ("contact.stiffness_factor", 2.0), particles=[SPHERE]))
    assert doubled.contact_stiffness() == pytest.approx(2.0 * plain.contact_stiffness(), rel=1e-12)
    assert plain.contact_stiffness() == pytest.approx(plain.units.stiffness_to_lattice(3e-4), rel=1e-12)


def test_virtual_mass_reaches_the_compiled_step():
    """`numerics.virtual_mass` (default 0 = off) is carried into ParticleConfig and through to_toml."""
    from jaxbed.build import build

    assert load_scene(scene(particles=[SPHERE])).numerics.virtual_mass == 0.0
    s = load_scene(scene(("numerics.virtual_mass", 0.5), particles=[SPHERE]))
    assert load_scene(tomllib.loads(s.to_toml())).numerics.virtual_mass == 0.5
    assert build(s).config.particles.virtual_mass == 0.5


def test_ibm_overlap_limit_reaches_scenes_of_two_or_more_particles():
    """`numerics.ibm_overlap_limit` (default 0.9) acts in scenes of two or more particles, whose shells can
    overlap; a lone particle is forced without it (its row sums stay below θ: tests/test_ibm.py)."""
    from jaxbed.build import build

    other = {**SPHERE, "position": [5e-4, 5e-4, 1.5e-3]}
    assert build(load_scene(scene(particles=[SPHERE]))).config.particles.overlap_limit == 0.0
    pair = load_scene(scene(particles=[SPHERE, other]))
    assert pair.numerics.ibm_overlap_limit == 0.9 and build(pair).config.particles.overlap_limit == 0.9
    off = load_scene(scene(("numerics.ibm_overlap_limit", 0.0), particles=[SPHERE, other]))
    assert load_scene(tomllib.loads(off.to_toml())).numerics.ibm_overlap_limit == 0.0
    assert build(off).config.particles.overlap_limit == 0.0


def test_a_cylinder_that_can_reach_its_own_periodic_image_is_warned_about():
    from jaxbed.scene import image_contact_angle

    # ℓ sin Ψ + d cos Ψ = L: ℓ = 8, d = 2, L = 8 at Ψ = asin(8/√68) − atan(2/8) = 61.93°
    assert image_contact_angle(8.0, 2.0, 8.0) == pytest.approx(
        math.degrees(math.asin(8.0 / math.sqrt(68.0)) - math.atan(0.25)), rel=1e-12)
    assert 8.0 * math.sin(math.radians(61.93)) + 2.0 * math.cos(math.radians(61.93)) == pytest.approx(8.0, abs=1e-3)
    assert image_contact_angle(4.0, 2.0, 8.0) is None  # the diagonal √20 < 8: never
    assert image_contact_angle(8.0, 9.0, 8.0) == 0.0  # wider than the period even upright
    # the paper's base-case cylinder (ℓ_a = 8 d_b, d_a = 2 d_b, d_b = 1 cm) in its 8 d_b lateral box
    scene = load_scene({"domain": {"size": [0.08, 0.08, 0.16]}, "fluid": {"viscosity": 1e-6},
                        "numerics": {"dx": 0.002, "tau": 0.6}, "run": {"duration": 0.01},
                        "particle": [{"shape": "cylinder", "diameter": 0.02, "length": 0.08, "density": 2000.0,
                                      "position": [0.04, 0.04, 0.08]}]})
    lines = [w for w in scene.warnings if "own image" in w]
    assert len(lines) == 2 and "61.9°" in lines[0] and "y–z plane" in lines[0] and "x–z plane" in lines[1]
    # the built-in lateral_8 (the paper's smallest lateral size) says so before its bed is built
    from jaxbed.scene import preview_scene

    assert sum("own image" in w for w in preview_scene("lateral_8").warnings) == 2
    assert not any("image" in w for w in preview_scene("base_case").warnings)


def test_a_cylinder_that_can_touch_a_neighbour_through_two_periodic_images_is_warned_about():
    """ℓ sin Ψ + d cos Ψ + w + 2δ_d ≥ L: a cylinder ℓ = 6 cm, d = 2 cm (widest extent √40 = 6.32 cm) in
    8 cm periods with δ_d = one 2 mm cell: 1 cm spheres never (8 − 1 − 0.4 = 6.6 > 6.32); 2 cm spheres
    past Ψ = asin(5.6/√40) − atan(2/6) = 43.9° (lying along x, Ψ = 90°, it can); without contacts δ_d = 0."""
    def scene(d_sphere, contact=True):
        data = {"domain": {"size": [0.08, 0.08, 0.16]}, "fluid": {"viscosity": 1e-6},
                "numerics": {"dx": 0.002, "tau": 0.6}, "run": {"duration": 0.01},
                "particle": [{"shape": "cylinder", "diameter": 0.02, "length": 0.06, "density": 2000.0,
                              "position": [0.04, 0.04, 0.08], "orientation": "horizontal"},
                             {"shape": "sphere", "diameter": d_sphere, "density": 1100.0,
                              "position": [0.04, 0.04, 0.02]}]}
        if contact:
            data["contact"] = {"friction": 0.25, "stiffness": 1e-3}  # N/m: no gravity, so no weight rule
        return [w for w in load_scene(data).warnings if "two of its periodic" in w]

    assert scene(0.01) == []
    lines = scene(0.02)
    expected = math.degrees(math.asin(5.6 / math.sqrt(40.0)) - math.atan(2.0 / 6.0))
    assert len(lines) == 2 and "x images" in lines[0] and "y images" in lines[1]
    assert f"{expected:.1f}°" in lines[0] and "0.02 m wide" in lines[0]
    bare = math.degrees(math.asin(6.0 / math.sqrt(40.0)) - math.atan(2.0 / 6.0))
    assert all(f"{bare:.1f}°" in w for w in scene(0.02, contact=False))  # without contacts δ_d = 0


def test_scene_file_that_is_not_utf8_is_refused_with_a_message(tmp_path):
    """A Latin-1 or binary file given as the scene is a SceneError naming the byte, not a UnicodeDecodeError."""
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    message = raises(str(latin), "is not UTF-8 text", "0xe9")
    assert "latin.toml" in message
    binary = tmp_path / "run.toml"
    binary.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(range(256)))
    raises(str(binary), "is not UTF-8 text")


def test_a_walled_axis_of_one_cell_is_refused():
    """`show` used to pass a no-slip axis one cell wide, which `run` then failed on with a traceback."""
    raises("poiseuille", "along z the no_slip walls enclose 1 cell", "domain.size",
           overrides=["domain.size=[4e-4, 4e-4, 1e-4]"])


def test_overlapping_bodies_and_bodies_wider_than_their_period_are_refused():
    """Coincident and half-overlapping spheres (and across the periodic x boundary), a cylinder whose
    inscribed sphere sits inside a sphere, and a sphere as wide as the periodic box are refused naming both
    bodies; spheres touching with an overlap of 0.05 d (a bed at rest) are accepted."""
    at = lambda x, y=5e-4, z=1e-3, **kw: {**SPHERE, "position": [x, y, z], **kw}  # noqa: E731
    raises(scene(particles=[at(5e-4), at(5e-4)]), "particle[1].position", "particle[0] and particle[1] overlap")
    raises(scene(particles=[at(5e-4), at(6e-4)]), "overlap by 0.0001 m")
    raises(scene(particles=[at(0.5e-4), at(9.5e-4)]), "overlap")  # 1e-4 apart through the periodic x boundary
    cylinder = at(6e-4, shape="cylinder", length=4e-4, orientation="vertical")
    raises(scene(particles=[at(5e-4), cylinder]), "inscribed spheres")
    load_scene(scene(particles=[at(3e-4), at(3e-4 + 1.9e-4)]))  # 1e-5 m = 0.05 d into each other
    raises(scene(particles=[at(5e-4, diameter=1e-3, fixed=True)]), "particle[0].diameter",
           "at least as wide as the periodic x extent")
