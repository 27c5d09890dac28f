"""Derksen scene files (`scenario = "derksen"`) and the built-in scenes of every case of the paper:
the cheap preview path against the paper's published figures (docs/design.md §1), overrides,
errors that name the field before anything is built, `jaxbed show`/`scenes`, and one tiny scene
resolved in full (bed built into a temporary cache)."""

import math

import pytest

from jaxbed.cli import main
from jaxbed.estimate import contact_seconds, fluid_mlups, step_cost
from jaxbed.ibm.markers import marker_count
from jaxbed.scenarios.derksen import MINI_CASE, DerksenCase
from jaxbed.scene import SceneError, builtin_scenes, load_scene, preview_scene

# Each built-in case as changes to the paper's base case (docs/design.md §1, Table 1 and the results table).
# The horizontal series keeps the cylinder, liquid and gravity, so Ar = 1.1e5 (gamma - 1).
HORIZONTAL = dict(orientation="horizontal")
CASES = {
    "base_case": {},
    "friction_15_15": dict(mu_bb=0.15, mu_ab=0.15),
    "friction_15_25": dict(mu_bb=0.15, mu_ab=0.25),
    "friction_25_25": dict(mu_bb=0.25, mu_ab=0.25),
    "friction_50_25": dict(mu_bb=0.5, mu_ab=0.25),
    **{f"horizontal_gamma{g}": dict(HORIZONTAL, gamma=float(g), archimedes=1.1e5 * (g - 1)) for g in (2, 3, 4, 6)},
    **{f"lateral_{n}": dict(domain_db=(float(n), float(n), 28.0)) for n in (8, 16, 24)},
    "cylinder_bed_horizontal": dict(HORIZONTAL, gamma=4.0, archimedes=3.3e5, bed_shape="cylinder"),
    "cylinder_bed_vertical": dict(bed_shape="cylinder"),
    "cylinder_bed_shaken": dict(HORIZONTAL, gamma=4.0, archimedes=3.3e5, bed_shape="cylinder", shaken=True),
}


def _same_case(a: DerksenCase, b: DerksenCase):
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        assert (x == pytest.approx(y, rel=1e-12)) if isinstance(x, float) else x == y, (name, x, y)


def test_every_case_of_the_paper_is_built_in_and_listed(capsys):
    names = builtin_scenes()
    assert set(CASES) | {"derksen_mini"} <= set(names)
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_builtin_previews_match_the_paper(name):
    """Paper resolution: d_b = 16 cells, d_b²/(νΔt) = 25 600 → ν = 0.01, τ = 0.53, d_a = 32 cells, and the
    generic resolver's lattice agrees with the domain in d_b."""
    p = preview_scene(name)
    _same_case(p.spec.case, DerksenCase(**CASES[name]))
    c, s = p.spec.case, p.skeleton
    assert s.tau == pytest.approx(0.53, rel=1e-12) and s.nu_lattice == pytest.approx(0.01, rel=1e-12)
    assert s.shape == tuple(round(16 * v) for v in c.domain_db)
    assert s.units.dx == pytest.approx(0.5 * 2.24e-3 / 16, rel=0.01)  # d_a = 2.24 mm from Ar (docs/design.md §1)
    alien = s.particles[-1]
    assert alien.group == "alien" and alien.diameter / s.units.dx == pytest.approx(32)
    assert alien.length / alien.diameter == pytest.approx(4.0)
    assert alien.density / 1000.0 == pytest.approx(c.gamma)
    assert s.n_steps == pytest.approx(3e4, rel=1e-6)  # the paper's ≈ 3·10⁴ steps from release to rest
    assert s.contact.friction_between("alien", "bed") == c.mu_ab
    assert s.contact.friction_between("bed", "bed") == c.mu_bb
    assert s.mach < 0.3 and p.n_particles == p.n_bed + 1


def test_base_case_figures():
    """256·256·448 nodes, 4850 bed spheres, g ≈ 3.36·10⁻⁴ (docs/design.md §1), markers from the templates."""
    p = preview_scene("base_case")
    s = p.skeleton
    assert s.shape == (256, 256, 448) and s.n_cells == 29_360_128
    assert abs(p.n_bed - 4850) <= 1
    assert p.spec.figures["gravity"] == pytest.approx(3.36e-4, rel=2e-3)
    assert -s.units.acceleration_to_lattice(s.fluid.gravity)[2] == pytest.approx(3.36e-4, rel=2e-3)
    assert p.bed_markers == round(math.pi * (16 - 2 * 0.4) ** 2 / 0.6**2)  # Fibonacci sphere, retracted 0.4
    assert p.alien_markers == marker_count("cylinder", 32, 128, 0.6, 0.4)
    assert p.n_markers == p.n_bed * p.bed_markers + p.alien_markers
    assert p.memory()["populations"] == 2 * 19 * 29_360_128 * 4
    # the paper's impact Mach ≈ 0.19 (u ≈ 0.11); the drag-free fall over h bounds it from above
    assert 0.19 < s.mach < 0.3


def test_lateral_and_cylinder_bed_counts():
    """Bed particles scale with the lateral area (4850 at 16·16 d_b); the cylinder bed holds as many
    particles as the sphere bed (the paper, §4: "the number of cylinders is the same as the number of
    spheres"), each with the volume of a d_b sphere."""
    for n in (8, 24):
        assert abs(preview_scene(f"lateral_{n}").n_bed - 4850 * (n / 16) ** 2) <= 1
    cyl = preview_scene("cylinder_bed_vertical")
    assert cyl.n_bed == 4850
    assert cyl.skeleton.particles[0].shape == "cylinder"
    d_c = cyl.skeleton.particles[0].diameter / cyl.skeleton.units.dx
    assert d_c == pytest.approx((2 / 3) ** (1 / 3) * 16, rel=1e-9)


def test_horizontal_series_keeps_the_cylinder_and_gravity():
    base = preview_scene("horizontal_gamma2").skeleton
    for g in (3, 4, 6):
        s = preview_scene(f"horizontal_gamma{g}").skeleton
        assert s.units.dx == pytest.approx(base.units.dx, rel=1e-12) and s.units.dt == pytest.approx(base.units.dt)
        assert s.particles[-1].axis == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_derksen_mini_equals_the_demo_case():
    p = preview_scene("derksen_mini")
    _same_case(p.spec.case, DerksenCase(**MINI_CASE))
    assert p.n_bed == 47 and p.n_steps == 1200 and p.skeleton.record_every == 20 and p.skeleton.field_every == 200


def test_overrides():
    p = preview_scene("base_case", ["numerics.cells_per_db=6", "derksen.mu_ab=0.15"])
    s = p.skeleton
    assert s.shape == (96, 96, 168) and s.particles[-1].diameter / s.units.dx == pytest.approx(12)
    assert s.tau == pytest.approx(0.5 + 3 * 36 / 25600, rel=1e-12)
    assert s.contact.friction_between("alien", "bed") == 0.15 and s.contact.friction_between("bed", "bed") == 0.25
    assert any("viscous_steps = 9600" in w for w in p.warnings)  # τ → ½: the equal-Mach alternative
    q = preview_scene("base_case", ["numerics.cells_per_db=6", "numerics.viscous_steps=none", "numerics.tau=0.52",
                                    "run.steps=500", "run.records=10", "numerics.mach_limit=0.9"])
    assert q.skeleton.tau == pytest.approx(0.52) and q.n_steps == 500 and q.skeleton.record_every == 50
    r = preview_scene("base_case", ["derksen.orientation=horizontal", "derksen.offset_db=4"])
    assert r.skeleton.particles[-1].position[0] / r.skeleton.units.dx == pytest.approx(128 + 64)


def test_stiffness_scaling_keeps_the_papers_overlap_in_units_of_d_b():
    """"paper_resolution": k = (the weight rule) × 16/cells_per_db, so a load of n bed-particle weights
    overlaps 0.06 n Δx_paper = 0.06 n d_b/16 at any resolution; "lattice" (default): the rule in lattice units."""
    from jaxbed.contacts.laws import paper_stiffness

    for cells in (6.0, 16.0):
        over = [f"numerics.cells_per_db={cells:g}"]
        a = preview_scene("base_case", over).skeleton
        b = preview_scene("base_case", over + ["numerics.stiffness_scaling=paper_resolution"]).skeleton
        rule = paper_stiffness(cells, 1.1, math.hypot(*a.units.acceleration_to_lattice(a.fluid.gravity)))
        assert a.contact_stiffness() == pytest.approx(rule, rel=1e-9)
        assert b.contact_stiffness() == pytest.approx(rule * 16.0 / cells, rel=1e-9)
        c = preview_scene("base_case", over + ["numerics.stiffness_scaling=paper_resolution",
                                               "numerics.stiffness_factor=4"]).skeleton
        assert c.contact_stiffness() == pytest.approx(4 * rule * 16.0 / cells, rel=1e-9)
    with pytest.raises(SceneError, match="numerics.stiffness_scaling"):
        preview_scene("base_case", ["numerics.stiffness_scaling=soft"])
    with pytest.raises(SceneError, match="numerics.stiffness_factor"):
        preview_scene("base_case", ["numerics.stiffness_factor=-1"])


def test_contact_ranges_kept_in_units_of_d_b_give_the_same_spring_in_newtons_at_every_resolution():
    """contact_reference_cells_per_db = 6: δ₀ = 0.1·n/6 and δ_d = n/6 cells at n cells per d_b, so the weight-rule
    spring, converted to N/m, and the overlap under one bed weight in d_b are those of 6 cells; at 6 cells the
    scene equals the paper's rule; contact_reference_ranges = "spring" keeps δ_d = 1 cell; with
    'paper_resolution' stiffness scaling it is refused."""
    def contact(cells, *extra):
        s = preview_scene("base_case", [f"numerics.cells_per_db={cells:g}", *extra]).skeleton
        k_si = s.contact_stiffness() / s.units.stiffness_to_lattice(1.0)  # N/m
        return s.contact, k_si

    (plain6, k6), (ref6, k6_ref) = contact(6), contact(6, "numerics.contact_reference_cells_per_db=6")
    assert ref6 == plain6 and k6_ref == pytest.approx(k6, rel=1e-12)
    for cells in (8.0, 12.0):
        c, k = contact(cells, "numerics.contact_reference_cells_per_db=6")
        assert c.spring_range == pytest.approx(0.1 * cells / 6) and c.lubrication_range == pytest.approx(cells / 6)
        assert k == pytest.approx(k6, rel=1e-9)
        lattice, k_lattice = contact(cells)  # the paper's rule: the spring stiffens with the grid
        assert lattice.spring_range == 0.1 and k_lattice == pytest.approx(k6 * cells / 6, rel=1e-9)
    spring, k_spring = contact(12, "numerics.contact_reference_cells_per_db=6", "numerics.contact_reference_ranges=spring")
    assert spring.spring_range == pytest.approx(0.2) and spring.lubrication_range == 1.0
    assert k_spring == pytest.approx(k6, rel=1e-9)
    with pytest.raises(SceneError, match="numerics.contact_reference_ranges"):
        preview_scene("base_case", ["numerics.contact_reference_ranges=lubrication"])
    with pytest.raises(SceneError, match="numerics.contact_reference_cells_per_db.*stiffness_scaling = 'lattice'"):
        preview_scene("base_case", ["numerics.contact_reference_cells_per_db=6",
                                    "numerics.stiffness_scaling=paper_resolution"])
    with pytest.raises(SceneError, match="numerics.contact_reference_cells_per_db"):
        preview_scene("base_case", ["numerics.contact_reference_cells_per_db=-2"])


def test_reduced_base_case_scene():
    """The issue-5 reproduction's case: 6 cells per d_b, 8·8·12 d_b, ℓ_a/d_a = 2, the d_b-relative stiffness."""
    p = preview_scene("reduced_base_case")
    c, s = p.spec.case, p.skeleton
    assert (c.cells_per_db, c.aspect, c.stiffness_scaling) == (6.0, 2.0, "paper_resolution")
    assert s.shape == (48, 48, 72) and p.n_bed == 303 and p.n_steps == 3000
    h = preview_scene("reduced_base_case", ["derksen.orientation=horizontal", "derksen.gamma=6"])
    assert h.skeleton.particles[-1].length / h.skeleton.units.dx == pytest.approx(24)  # 4 d_b: fits the 8 d_b period


def test_reduced_deep_bed_scene_is_the_reproduction_variant_it_names(tmp_path):
    """`reduced_deep_bed` is `reduced_base_case` run as `jaxbed bench reproduction --archimedes 1.1e5 --tau 0.51
    --virtual-mass 1 --gap 3 --steps 3300 --height 16 --bed-depth 8` (the series of benchmarks/RESULTS.md)."""
    from jaxbed.bench import reproduction

    deep = preview_scene("reduced_deep_bed")
    variant = reproduction.Variant(virtual_mass=1.0, archimedes=1.1e5, tau=0.51, gap_db=3.0, height_db=16.0,
                                   bed_depth_db=8.0)
    bench = preview_scene("reduced_base_case", reproduction.overrides("mu25", 0, 3300, tmp_path, variant))
    assert deep.spec.case == bench.spec.case
    assert deep.skeleton.numerics == bench.skeleton.numerics and deep.n_steps == bench.n_steps == 3300
    assert deep.skeleton.shape == (48, 48, 96) and deep.n_bed == 606


def test_preview_toml_round_trip():
    p = preview_scene("cylinder_bed_shaken", ["numerics.cells_per_db=6", "run.seed=2"])
    again = preview_scene(p.to_toml())
    assert again.spec == p.spec and again.skeleton == p.skeleton


@pytest.mark.parametrize("override, fragments", [
    ("derksen.bogus=1", ("derksen.bogus", "archimedes", "shaken")),
    ("numerics.dx=1e-4", ("numerics.dx", "cells_per_db", "viscous_steps")),
    ("run.bogus=1", ("run.bogus", "bed_cache", "records")),
    ("domain.size=[1, 1, 1]", ("domain", "derksen")),
    ("derksen.gamma=0.9", ("derksen.gamma", "0.9", "heavier")),
    ("derksen.mu_bb=-0.1", ("derksen.mu_bb", ">= 0")),
    ("derksen.mu_ab=high", ("derksen.mu_ab", "high", "number")),
    ("derksen.orientation=sideways", ("derksen.orientation", "sideways", "vertical")),
    ("derksen.gap_db=-1", ("derksen.gap_db", "inside the bed")),
    ("derksen.domain_db=[16, 16, 20]", ("derksen.domain_db", "domain height")),
    ("numerics.cells_per_db=1.5", ("numerics.cells_per_db", "1.5", "4 cells per d_a")),
    ("numerics.collision=lbgk", ("numerics.collision", "lbgk", "regularized")),
    ("numerics.tau=0.6", ("numerics.viscous_steps", "exactly one")),
    ("numerics.ibm_kernel=gauss", ("numerics.ibm_kernel", "gauss", "roma3")),
    ("numerics.bed_settling=damp", ("numerics.bed_settling", "damp", "'wet'")),
    ("run.steps=0", ("run.steps", ">= 1")),
])
def test_bad_input_names_the_field_before_building(override, fragments, tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene("base_case", [override, f"run.bed_cache={tmp_path / 'beds'}"])  # the full path
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in: {info.value}"
    assert not (tmp_path / "beds").exists()  # nothing was built


def test_horizontal_cylinder_must_fit_the_periodic_box():
    with pytest.raises(SceneError, match="does not fit"):
        preview_scene("horizontal_gamma4", ["derksen.domain_db=[8, 8, 28]"])


def test_default_bed_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("JAXBED_CACHE", str(tmp_path))
    assert preview_scene("base_case").spec.bed_cache == tmp_path / "beds"
    monkeypatch.delenv("JAXBED_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert preview_scene("base_case").spec.bed_cache == tmp_path / "xdg" / "jaxbed" / "beds"
    assert preview_scene("base_case", ["run.bed_cache=here"]).spec.bed_cache.name == "here"


def test_show_prints_the_figures_and_the_estimate(capsys):
    assert main(["show", "base_case", "--set", "numerics.cells_per_db=6"]) == 0
    out = capsys.readouterr().out
    for fragment in ("96 x 96 x 168 = 1548288 nodes", "4851 = 4850 bed spheres + 1 alien cylinder", "markers",
                     "30000", "MiB", "estimate", "2-core CPU", "RESULTS.md", "per step"):
        assert fragment in out, fragment
    assert main(["show", "taylor_green"]) == 0 and "32 x 32 x 32" in capsys.readouterr().out  # generic unchanged
    assert main(["show", "base_case", "--set", "derksen.gamma=0.5"]) == 2
    assert "derksen.gamma" in capsys.readouterr().err


def test_cost_model_follows_the_benchmarks():
    """The constants are RESULTS.md's: regularized float32 22.8 MLUPS at 128³ (and above; the BGK table's
    27.9 times the measured regularized/BGK ratio 15.54/19.04), 0.4 µs per marker-step and 1.1 ns per
    solid-fraction sub-point (RESULTS.md, "The coupling cost of a bed"), dry contact step 11.3 ms at 5000
    spheres; interpolation stays between the points."""
    assert fluid_mlups("regularized", "float32", 128**3) == 22.8 == fluid_mlups("regularized", "float32", 256**3)
    assert 22.8 < fluid_mlups("regularized", "float32", 110**3) < 23.5
    assert contact_seconds(5000) == pytest.approx(11.3e-3) and 1.84e-3 < contact_seconds(2000) < 11.3e-3
    cost = step_cost(128**3, 10**5, 5000, 1000, "regularized", "float32", sub_samples=10**6)
    assert cost.per_step == pytest.approx(128**3 / 22.8e6 + 0.04 + 0.0011 + 11.3e-3)
    assert cost.solid_fractions == pytest.approx(0.0011)
    assert cost.total == pytest.approx(1000 * cost.per_step)
    assert step_cost(128**3, 0, 0, 1, "bgk", "float64", scale=2.0).fluid == pytest.approx(2 * 128**3 / 9.7e6)
    # compilation: once per distinct chunk, 20.6 s for derksen_mini's coupled step, 4.9 s for its fluid step
    # alone, 5.8 s dry (RESULTS.md "What a scene requires")
    coupled = step_cost(128**3, 10**5, 5000, 1000, "regularized", "float32", sub_samples=10**6, chunk_shapes=2)
    assert coupled.compile == pytest.approx(41.2) and coupled.total == pytest.approx(1000 * cost.per_step + 41.2)
    assert step_cost(128**3, 0, 0, 1, "bgk", "float32", chunk_shapes=1).compile == pytest.approx(4.9)
    assert step_cost(0, 0, 50, 1, "bgk", "float32", chunk_shapes=3).compile == pytest.approx(17.4)
    # marker pairs: the reduced base case's 0.647 − 0.182 s of marker-pair contacts for its ≈ 2.01e6 pairs
    extra = step_cost(0, 0, 300, 1, "bgk", "float32", marker_pairs=2.01e6).contacts - contact_seconds(300)
    assert extra == pytest.approx(0.465)
    marker = preview_scene("reduced_base_case", ["numerics.contact_mode='marker_pair'"]).cost()
    assert marker.contacts > 20 * preview_scene("reduced_base_case").cost().contacts


def test_the_chunk_plan_covers_the_run_and_names_what_compiles():
    preview = preview_scene("derksen_mini", ["run.chunk_steps=500", "run.fields=0"])
    scene = preview.skeleton  # the generic scene without its bed
    plan = scene.chunk_plan()
    assert sum(n * every for n, every in plan) == scene.n_steps
    assert all(every == scene.record_every for _, every in plan)
    assert scene.chunk_shapes() == list(dict.fromkeys(plan)) and len(scene.chunk_shapes()) == 2  # 500, 500, 200
    assert "compile 41.2 s (2 distinct chunks)" in preview.summary()


def test_tiny_scene_resolves_in_full(tmp_path):
    """derksen_mini with the bed built into a temporary cache (≈ 10 s): a runnable generic scene whose
    figures are the preview's, with the bed in groups "bed" and the cylinder in "alien"."""
    over = [f"run.bed_cache={tmp_path}", "run.steps=100", "run.records=5"]
    scene, p = load_scene("derksen_mini", over), preview_scene("derksen_mini", over)
    assert list(tmp_path.glob("*.h5"))
    groups = [q.group for q in scene.particles]
    assert groups.count("bed") == p.n_bed == 47 and groups[-1] == "alien" and groups.count("alien") == 1
    assert (scene.shape, scene.n_steps, scene.record_every, scene.tau) == \
        (p.skeleton.shape, p.n_steps, p.skeleton.record_every, p.skeleton.tau)
    assert scene.name == "derksen_mini" and scene.mach == pytest.approx(p.skeleton.mach)
    alien, top = scene.particles[-1], max(q.position[2] for q in scene.particles[:-1])
    assert alien.position[2] - 0.5 * alien.length > top  # released above the bed
    assert any(q.fixed for q in scene.particles)  # the bottom layer


@pytest.mark.parametrize("name", ["taylor_green", "derksen_mini"])
def test_show_toml_writes_the_toml_alone(capsys, name):
    """`jaxbed show X --toml > x.toml` gives a file that loads back to the same scene: standard output holds
    the TOML alone, the summary goes to standard error."""
    import tomllib

    from jaxbed.scene import load_scene

    assert main(["show", name, "--toml"]) == 0
    captured = capsys.readouterr()
    data = tomllib.loads(captured.out)
    first = captured.err.splitlines()[0]
    assert first.startswith("scene ") and first not in captured.out
    assert preview_scene(data).summary() == preview_scene(name).summary() if name != "taylor_green" \
        else load_scene(data) == load_scene(name)


@pytest.mark.parametrize("sets", [[], ["numerics.stiffness_scaling='paper_resolution'"],
                                  ["numerics.contact_reference_cells_per_db=16"]])
def test_the_bed_is_prepared_with_the_runs_own_spring(sets):
    """The bed's dry settling uses the spring the run uses — its weight-rule k and its range δ₀ (cells) — under
    the paper's rule, the paper-resolution scaling and contact ranges kept in d_b from 16 cells per d_b (δ₀ =
    0.1·6/16 cells, k = W/(0.6 δ₀)), so that the run starts from a bed at rest under its own contacts; a default
    δ₀ adds nothing to the bed's cache key."""
    from jaxbed.scenarios.derksen import bed_spec

    preview = preview_scene("base_case", ["numerics.cells_per_db=6", "numerics.viscous_steps=9600", *sets])
    spec = bed_spec(preview.spec.case)
    run = preview.skeleton
    assert spec.contact_range == pytest.approx(run.contact.spring_range, rel=1e-12)
    assert spec.stiffness == pytest.approx(run.contact_stiffness(), rel=1e-9)
    assert ("contact_range" in spec.cache_key()) == (run.contact.spring_range != 0.1)
