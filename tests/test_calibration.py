"""Calibration (issue 6): parameter transforms, differentiable observables, forward and reverse
gradients of the depth through a coupled rollout against central finite differences, the fit loop.
float64 throughout; lattice units."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxbed.calibration import (
    FitParameter,
    ForwardMode,
    LevenbergMarquardt,
    ReverseMode,
    apply_parameter,
    current_value,
    evaluate,
    finite_difference,
    fit,
    gauss_newton,
    make_mode,
    make_target,
    read_log,
    theta_of,
    tilt_degrees,
)
from jaxbed.config import Config
from jaxbed.contacts import ContactParams
from jaxbed.fluid import TRT, FreeSlip, Periodic
from jaxbed.params import Params
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from jaxbed.particles import quaternion as quat
from jaxbed.state import initial_state
from jaxbed.system import add_contacts, add_particles, dry_simulation

jax.config.update("jax_enable_x64", True)
F64 = jnp.float64
GROUPS = ("bed", "alien")
SHAPE = (16, 16, 14)


def _bodies():
    """16 free spheres (d = 3.6, ρ_p/ρ = 3) on the bottom wall in a 4 × 4 square lattice of spacing 4, and
    a horizontal cylinder (d = 4, ℓ = 8, ρ_p/ρ = 4, axis along x) lying on the row y = 6, all slightly in
    contact (gaps 0.05 < δ₀)."""
    xy = [(2.0 + 4 * i, 2.0 + 4 * j) for j in range(4) for i in range(4)]
    centres = [(x, y, 1.85) for x, y in xy] + [(8.0, 6.0, 5.75)]
    kinds = [SPHERE] * 16 + [CYLINDER]
    props = ParticleProperties.create(kinds, [3.6] * 16 + [4.0], [0.0] * 16 + [8.0], [3.0] * 16 + [4.0],
                                      group=[0] * 16 + [1], dtype=F64)
    horizontal = quat.from_axis_angle(jnp.asarray([0.0, 1.0, 0.0], F64), jnp.asarray(0.5 * math.pi, F64))
    q = jnp.concatenate([quat.identity((16,), F64), horizontal[None]])
    return props, ParticleState.create(jnp.asarray(centres, F64), q, dtype=F64)


def _contact_params(mu=0.3, width=0.0):
    return ContactParams.create(1.0, mu, n_groups=2, viscosity=0.1, friction_width=width, dtype=F64)


# gravity tilted along x beyond the friction angle (tan θ = 0.6 > μ): the cylinder slides along its axis,
# and across the row (y), so that it rolls or slides off the sphere tops toward the groove and sinks
GRAVITY = (6e-4, 3e-4, -1e-3)
# μ small enough that the tangential springs reach the Coulomb limit within a few steps (k_t|s| grows by
# about k_t|Δu|Δt ≈ 1e-3 per step against μF_n ≈ 0.17 μ): the contacts slide, and the depth depends on μ
MU_SLIDE = 0.05


def _wet(mu=0.3):
    config = Config(SHAPE, collision=TRT(), precision="float64", boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.8, gravity=GRAVITY, dtype=F64)
    props, bodies = _bodies()
    config, params, state = add_particles(config, params, initial_state(config), props, bodies)
    return add_contacts(config, params, state, _contact_params(mu))


def _dry(mu=0.3, width=0.0):
    props, bodies = _bodies()
    return dry_simulation(SHAPE, props, bodies, _contact_params(mu, width), gravity=GRAVITY, precision="float64")


def test_transforms_round_trip_and_respect_bounds():
    for p in (FitParameter("mu_ab", 0.45, 0.0, 1.0), FitParameter("stiffness_scale", 2.0, 0.0),
              FitParameter("lubrication_range", 1.0)):
        for x in (0.01, 0.45, 0.99):
            assert math.isclose(float(p.to_physical(jnp.asarray(p.to_unconstrained(x), F64))), x, rel_tol=1e-12)
    bounded = FitParameter("mu_bb", 0.3, 0.1, 0.6)
    for theta in (-50.0, 0.0, 50.0):
        assert 0.1 <= float(bounded.to_physical(jnp.asarray(theta, F64))) <= 0.6
    with pytest.raises(ValueError, match="strictly inside"):
        FitParameter("mu_ab", 1.5, 0.0, 1.0)
    with pytest.raises(ValueError, match="not known"):
        FitParameter("mu_xy", 0.2)


def test_parameter_names_address_the_right_friction_entries():
    _, params, _ = _dry()
    cp = apply_parameter(params, GROUPS, "mu_ab", 0.7).contacts
    np.testing.assert_array_equal(np.asarray(cp.friction), [[0.3, 0.7], [0.7, 0.3]])
    np.testing.assert_array_equal(np.asarray(cp.wall_friction), [0.3, 0.7])
    cp = apply_parameter(params, GROUPS, "mu_bb", 0.1).contacts
    np.testing.assert_array_equal(np.asarray(cp.friction), [[0.1, 0.3], [0.3, 0.3]])
    np.testing.assert_array_equal(np.asarray(cp.wall_friction), [0.1, 0.3])
    single = apply_parameter(params, GROUPS, "mu", 0.2)  # μ_bb = μ_ab: every pair with the bed, and the walls
    np.testing.assert_array_equal(np.asarray(single.contacts.friction), [[0.2, 0.2], [0.2, 0.3]])
    np.testing.assert_array_equal(np.asarray(single.contacts.wall_friction), [0.2, 0.2])
    assert current_value(single, GROUPS, "mu") == pytest.approx(0.2)
    cp = apply_parameter(params, GROUPS, "friction:alien-wall", 0.9).contacts
    np.testing.assert_array_equal(np.asarray(cp.wall_friction), [0.3, 0.9])
    scaled = apply_parameter(params, GROUPS, "stiffness_scale", 2.0)
    assert float(scaled.contacts.stiffness) == 2.0 and float(scaled.contacts.tangential_stiffness) == 2.0
    assert current_value(apply_parameter(params, GROUPS, "mu_ab", 0.7), GROUPS, "mu_ab") == 0.7
    with pytest.raises(ValueError, match="group 'lid'"):
        apply_parameter(params, GROUPS, "friction:lid-bed", 0.2)


def test_tilt_angle_and_its_gradient_at_the_vertical():
    for angle in (0.0, 0.3, 1.2, 0.5 * math.pi):
        q = quat.from_axis_angle(jnp.asarray([1.0, 1.0, 0.0], F64) / math.sqrt(2), jnp.asarray(angle, F64))
        assert math.isclose(float(tilt_degrees(q)), math.degrees(min(angle, math.pi - angle)), abs_tol=1e-9)
    upside_down = quat.from_axis_angle(jnp.asarray([0.0, 1.0, 0.0], F64), jnp.asarray(math.pi, F64))
    assert abs(float(tilt_degrees(upside_down))) < 1e-6  # the axis is a line: 180° is vertical
    g = jax.grad(lambda a: tilt_degrees(quat.from_axis_angle(jnp.asarray([1.0, 0.0, 0.0], F64), a)))
    assert np.isfinite(float(g(jnp.asarray(0.0, F64))))
    assert math.isclose(float(g(jnp.asarray(0.4, F64))), math.degrees(1.0), rel_tol=1e-9)


def test_target_needs_alien_and_bed_groups_and_a_measurement():
    sim = _dry()
    with pytest.raises(ValueError, match="groups 'alien' and 'bed'"):
        make_target(sim, ("a", "b"), 10, depth=0.1)
    with pytest.raises(ValueError, match="measured depth"):
        make_target(sim, GROUPS, 10)
    t = make_target(sim, GROUPS, 10, depth=0.1)
    assert math.isclose(float(t.z_bs), 1.85, rel_tol=1e-12) and float(t.d_b) == 3.6  # 10 highest of 16 at 1.85


@pytest.mark.slow
@pytest.mark.ci
def test_depth_gradient_through_a_coupled_sliding_rollout():
    """d(depth)/dμ_ab and d(depth)/dμ_bb at μ = 0.05 over 60 coupled steps (fluid 16·16·14, 17 bodies, the cylinder
    sliding along its axis on the bed): forward and reverse mode agree to 1e-8, both match central
    finite differences to 1e-4; the checkpointed reverse Jacobian (16 stored States) equals the plain one."""
    sim = _wet(mu=MU_SLIDE)
    target = make_target(sim, GROUPS, 60, depth=0.0, depth_sigma=1.0, angle=0.0, angle_sigma=1.0)
    parameters = (FitParameter("mu_ab", MU_SLIDE, 0.0, 1.0), FitParameter("mu_bb", MU_SLIDE, 0.0, 1.0))
    theta = theta_of(parameters, [MU_SLIDE, MU_SLIDE])
    r_f, j_f = evaluate(theta, target, parameters, ForwardMode())
    r_r, j_r = evaluate(theta, target, parameters, ReverseMode(checkpoint=False))
    _, j_c = evaluate(theta, target, parameters, ReverseMode(stored_states=16))
    j_f, j_r, j_c = (np.asarray(j) for j in (j_f, j_r, j_c))
    np.testing.assert_allclose(np.asarray(r_r), np.asarray(r_f), rtol=1e-12)
    np.testing.assert_allclose(j_r, j_f, rtol=1e-8, atol=1e-8 * np.abs(j_f).max())
    np.testing.assert_allclose(j_c, j_r, rtol=1e-10, atol=1e-12 * np.abs(j_r).max())
    dxdtheta = np.asarray([float(jax.grad(p.to_physical)(theta[i])) for i, p in enumerate(parameters)])
    for i in range(2):
        fd = finite_difference(target, parameters, [MU_SLIDE, MU_SLIDE], i, 1e-6)
        ad = j_f[:, i] / dxdtheta[i]
        assert np.all(np.abs(fd) > 1e-7), f"the outcomes do not depend on {parameters[i].name} here: {fd}"
        for k, what in enumerate(("depth", "angle")):  # each outcome on its own scale
            assert abs(ad[k] / fd[k] - 1) < 1e-4, (parameters[i].name, what, ad[k], fd[k])


def test_fit_recovers_friction_of_a_dry_sliding_cylinder(tmp_path):
    """Twin experiment on a smooth problem (dry, 150 steps of sliding): depth and angle 'measured' at
    μ_ab = 0.25 are fitted from μ_ab = 0.45 to within 1 % in ≤ 30 Adam steps; the log has every row."""
    parameters = (FitParameter("mu_ab", 0.45, 0.0, 1.0),)
    probe = make_target(_dry(), GROUPS, 150, depth=0.0, depth_sigma=1.0)
    from jaxbed.calibration import evaluate_observables

    true = evaluate_observables(theta_of(parameters, [0.25]), probe, parameters)
    target = make_target(_dry(), GROUPS, 150, depth=float(true["depth"]), depth_sigma=1e-3,
                         angle=float(true["angle"]), angle_sigma=0.1)
    log = tmp_path / "fit.csv"
    result = fit([target], parameters, optimiser=optax.adam(0.2), iterations=30, tolerance=1e-8, log=log,
                 progress=False)
    assert abs(result.values["mu_ab"] / 0.25 - 1) < 0.01, result.history
    rows = read_log(log)
    assert len(rows["loss"]) == len(result.history) and rows["loss"][-1] < rows["loss"][0]
    assert 0 < result.sigma["mu_ab"] < 0.05


@pytest.mark.parametrize("name", ["levenberg_marquardt", "gauss_newton"])
def test_least_squares_fit_arrives_in_a_handful_of_evaluations(name):
    """The same twin with the least-squares optimisers (the default is Levenberg–Marquardt): within 0.1 % of
    μ_ab = 0.25 from 0.45 in at most 8 evaluations (Adam above takes up to 30 for 1 %), stopped by its own
    rule (not the iteration cap); every row is logged with whether its step was accepted, the best is the
    lowest loss."""
    from jaxbed.calibration import evaluate_observables

    parameters = (FitParameter("mu_ab", 0.45, 0.0, 1.0),)
    probe = make_target(_dry(), GROUPS, 150, depth=0.0, depth_sigma=1.0)
    true = evaluate_observables(theta_of(parameters, [0.25]), probe, parameters)
    target = make_target(_dry(), GROUPS, 150, depth=float(true["depth"]), depth_sigma=1e-3,
                         angle=float(true["angle"]), angle_sigma=0.1)
    optimiser = LevenbergMarquardt() if name == "levenberg_marquardt" else gauss_newton()
    result = fit([target], parameters, optimiser=None if name == "levenberg_marquardt" else optimiser,
                 iterations=30, progress=False)
    assert abs(result.values["mu_ab"] / 0.25 - 1) < 1e-3, result.history
    assert result.evaluations <= 8, [(h["mu_ab"], h["loss"], h["accepted"]) for h in result.history]
    assert result.loss == min(h["loss"] for h in result.history) and result.history[0]["accepted"] == 1
    assert "evaluations" in result.summary()


def test_fit_refuses_a_target_whose_pair_list_overflows():
    """A target built with room for 4 pairs (the scene lists ≈ 40): the rollout overflows, and `fit`
    stops before its first iteration, naming the overflow and the remedy; with the default capacity the
    observables report no overflow."""
    props, bodies = _bodies()
    tight = dry_simulation(SHAPE, props, bodies, _contact_params(), gravity=GRAVITY, precision="float64", capacity=4)
    parameters = (FitParameter("mu_ab", 0.3, 0.0, 1.0),)
    target = make_target(tight, GROUPS, 20, depth=0.0, depth_sigma=1.0, name="tight")
    with pytest.raises(RuntimeError, match="overflowed.*reallocate"):
        fit([target], parameters, iterations=1, progress=False)
    with pytest.raises(ValueError, match=r"target 'tight' \(20 steps\): stored_states = 3 is too few.*>= 8"):
        fit([target], parameters, iterations=1, progress=False, mode=ReverseMode(stored_states=3))
    from jaxbed.calibration import evaluate_observables

    roomy = make_target(_dry(), GROUPS, 20, depth=0.0, depth_sigma=1.0)
    assert not bool(evaluate_observables(theta_of(parameters, [0.3]), roomy, parameters)["overflow"])


CALIBRATION = """
[parameters]
mu_bb = {{ initial = 0.45, lower = 0.0, upper = 1.0 }}
[optimiser]
iterations = 2
[output]
log = "fit.csv"
plot = "fit.png"
[twin]
values = {{ mu_bb = 0.25 }}
[[target]]
scene = "derksen_twin"
dry = true
set = ["run.steps=300", "run.bed_cache='{cache}'"]
observe = ["depth"]
"""


def test_calibrate_command_runs_a_twin_file_and_refuses_bad_keys(tmp_path, capsys):
    from jaxbed.cli import main

    cfg = tmp_path / "cal.toml"
    cfg.write_text(CALIBRATION.format(cache=tmp_path / "beds"))
    assert main(["calibrate", str(cfg), "--quiet"]) == 0  # Levenberg–Marquardt: one row per evaluation, at most 3
    assert "mu_bb" in capsys.readouterr().out
    assert 1 <= len(read_log(tmp_path / "fit.csv")["loss"]) <= 3 and (tmp_path / "fit.png").stat().st_size > 0
    cfg.write_text(CALIBRATION.format(cache=tmp_path / "beds").replace("iterations = 2", 'name = "adam"\niterations = 2'))
    assert main(["calibrate", str(cfg), "--quiet"]) == 0  # an optax optimiser takes every iteration
    assert len(read_log(tmp_path / "fit.csv")["loss"]) == 3
    cfg.write_text(CALIBRATION.format(cache=tmp_path / "beds").replace("iterations = 2", "iteration = 2"))
    assert main(["calibrate", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert "optimiser.iteration" in err and "valid: name, learning_rate" in err
    cfg.write_text(CALIBRATION.format(cache=tmp_path / "beds").replace("upper = 1.0", "upper = 0.3"))
    assert main(["calibrate", str(cfg)]) == 2
    assert "strictly inside" in capsys.readouterr().err
    reverse = '[gradient]\nmode = "reverse"\nstored_states = 3\n[output]'
    cfg.write_text(CALIBRATION.format(cache=tmp_path / "beds").replace("[output]", reverse))
    assert main(["calibrate", str(cfg)]) == 2
    assert "gradient.stored_states = 3 is too few for 300 steps" in capsys.readouterr().err


def test_the_single_mu_cannot_be_fitted_with_a_pair_it_sets(tmp_path):
    """`mu` sets every friction pair with the bed; fitted together with mu_bb (or a bed pair) one would overwrite the
    other, so the file is refused before anything is built, naming the two parameters and the pair; so is
    mu_ab beside friction:bed-alien, the same pair written the other way round."""
    from jaxbed.calibration.config import read_calibration
    from jaxbed.scene import SceneError

    cfg = tmp_path / "cal.toml"
    cfg.write_text("[parameters]\nmu = { initial = 0.4, lower = 0.0, upper = 1.0 }\n"
                   "mu_bb = { initial = 0.4, lower = 0.0, upper = 1.0 }\n"
                   '[[target]]\nscene = "derksen_mini"\ndepth = 1.0\n')
    with pytest.raises(SceneError, match=r"mu and mu_bb both set the friction of bed-bed"):
        read_calibration(cfg)
    cfg.write_text("[parameters]\nmu_ab = { initial = 0.4, lower = 0.0, upper = 1.0 }\n"
                   '"friction:bed-alien" = { initial = 0.4, lower = 0.0, upper = 1.0 }\n'
                   '[[target]]\nscene = "derksen_mini"\ndepth = 1.0\n')
    with pytest.raises(SceneError, match=r"mu_ab and friction:bed-alien both set the friction of alien-bed"):
        read_calibration(cfg)
    cfg.write_text("[parameters]\nmu = { initial = 0.4, lower = 0.0, upper = 1.0 }\n"
                   "stiffness_scale = { initial = 1.0, lower = 0.1 }\n"
                   '[[target]]\nscene = "derksen_mini"\ndepth = 1.0\n')
    assert [p.name for p in read_calibration(cfg).parameters] == ["mu", "stiffness_scale"]


def test_shipped_twin_files_parse_and_the_wet_one_spans_the_dry_twins_physical_time():
    """benchmarks/calibration_twin*.toml read without error (nothing built); the wet twin at 4 cells per d_b runs
    for the physical time of the dry twin's 3000 steps at 6 cells (Δt ∝ Δx² at fixed τ: 3000 · (4/6)² = 1333.3
    steps; the file's 1332 is within 0.1 %), with the fluid on and the virtual mass set."""
    from pathlib import Path

    from jaxbed.calibration.config import _scene, read_calibration

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    dry, wet = (read_calibration(bench / f"calibration_twin{s}.toml") for s in ("", "_wet"))
    assert len(dry.targets) == len(wet.targets) == 2 and dry.twin == wet.twin == {"mu_bb": 0.25}
    dry_scene, wet_scene = _scene(dry.targets[0], dry.base), _scene(wet.targets[0], wet.base)
    assert wet_scene.fluid.enabled and not dry_scene.fluid.enabled
    assert wet_scene.numerics.virtual_mass == 1.0
    duration = [s.n_steps * s.units.dt for s in (dry_scene, wet_scene)]
    assert dry_scene.n_steps == 3000 and duration[1] == pytest.approx(duration[0], rel=1e-3), duration


@pytest.mark.slow
def test_twin_experiment_recovers_bed_friction_from_two_realizations(tmp_path):
    """Issue 6 acceptance on the reduced scene (`derksen_twin`, dry, release to rest in 3000 steps):
    depths simulated at μ_bb* = 0.25 on two bed realizations (σ = 0.05 d_b); from μ_bb = 0.45 the
    forward-mode fit recovers μ_bb* within 10 % in ≤ 30 iterations (about 5 minutes on 2 cores)."""
    from jaxbed.calibration import TWIN_CASE, twin_targets

    parameters = (FitParameter("mu_bb", 0.45, 0.0, 1.0),)
    targets, measured = twin_targets(TWIN_CASE, parameters, [0.25], seeds=(0, 1), n_steps=3000, cache_dir=tmp_path)
    assert abs(measured[0]["depth"] - measured[1]["depth"]) < 0.5  # two realizations of one bed
    result = fit(targets, parameters, iterations=30, progress=False)
    assert abs(result.values["mu_bb"] / 0.25 - 1) < 0.10, result.history


def test_the_automatic_gradient_mode_is_forward_for_few_parameters_and_reverse_for_many():
    from jaxbed.calibration import AutoMode

    auto = make_mode("auto", stored_states=7)
    assert isinstance(auto, AutoMode) and isinstance(make_mode("forward"), ForwardMode)
    assert isinstance(auto.resolve(2, 10), ForwardMode)  # 2 tangents are cheaper than 10 adjoints
    assert isinstance(auto.resolve(2, 2), ForwardMode)
    assert auto.resolve(5, 2) == ReverseMode(7)  # many parameters, few residuals: reverse, with its budget
    with pytest.raises(ValueError, match="valid: auto, forward, reverse"):
        make_mode("sideways")


def test_twin_observables_are_checked_before_anything_is_built(tmp_path):
    from jaxbed.calibration import TWIN_CASE, twin_targets

    parameters = (FitParameter("mu_bb", 0.3, 0.0, 1.0),)
    with pytest.raises(ValueError, match="curve_every = 0"):
        twin_targets(TWIN_CASE, parameters, [0.25], observe=("depth", "curve"), cache_dir=tmp_path)
    with pytest.raises(ValueError, match="choose from depth, angle, curve"):
        twin_targets(TWIN_CASE, parameters, [0.25], observe=("height",), cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())  # no bed was prepared


@pytest.mark.slow
def test_least_squares_twin_fits_come_within_two_percent_in_at_most_eight_evaluations(tmp_path):
    """Issue 32's acceptance on one realization (`jaxbed bench calibration --parts study`, dry `derksen_twin`,
    bed 0, 3000 steps): the default optimiser (Levenberg–Marquardt) fitting μ_bb to the depth simulated at
    μ* = 0.3 is within 2 % of μ* by its 8th evaluation from a start on either side (0.1 and 0.5)."""
    from jaxbed.bench.calibration import study

    with jax.enable_x64(True):
        rows = study((0,), 3000, str(tmp_path / "beds"), truths=(0.3,), starts=(0.1, 0.5),
                     optimisers=("levenberg_marquardt",))
    assert len(rows) == 2
    for row in rows:
        assert row["first_within"] is not None and row["first_within"] <= 8, row
        assert abs(row["fitted"] / 0.3 - 1) < 0.02, row


@pytest.mark.slow
def test_two_parameter_twin_fit_comes_within_five_percent_in_at_most_twelve_evaluations(tmp_path):
    """The two-parameter twin's acceptance (`jaxbed bench calibration --parts study_two`, dry `derksen_twin`,
    beds 0 and 1, 3000 steps): depth and z_a(t) every 300 steps of the vertical and the horizontal release,
    simulated at (μ_bb, μ_ab) = (0.3, 0.2); Levenberg–Marquardt from (0.45, 0.4) has both within 5 % by its
    12th evaluation (about 15 minutes on 2 cores)."""
    from jaxbed.bench.calibration import study_two

    with jax.enable_x64(True):
        rows = study_two((0, 1), 3000, str(tmp_path / "beds"), truths=((0.3, 0.2),), starts=((0.45, 0.4),))
    (row,) = rows
    assert row["first_within"] is not None and row["first_within"] <= 12, row["history"]
    assert all(abs(v / t - 1) < 0.05 for v, t in zip(row["fitted"], row["truth"])), row


def test_batched_realizations_match_the_loop():
    """Two realizations sharing a Config, vmapped (`fit(batch=True)`), give the loop's residuals and Jacobian."""
    from jaxbed.calibration.fitting import _batches, evaluate_batch

    parameters = (FitParameter("mu_ab", 0.3, 0.0, 1.0),)
    bodies = _bodies()
    shifted = (bodies[0], eqx_shift(bodies[1], 0.3))
    sims = [dry_simulation(SHAPE, *b, _contact_params(0.3), gravity=GRAVITY, precision="float64")
            for b in (bodies, shifted)]
    targets = [make_target(s, GROUPS, 80, depth=d, angle=90.0) for s, d in zip(sims, (-1.0, -0.9))]
    assert _batches(targets, True) == [[0, 1]]
    theta = theta_of(parameters, [0.3])
    loop = [evaluate(theta, t, parameters, ForwardMode()) for t in targets]
    stacked = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *targets)
    r_b, j_b = evaluate_batch(theta, stacked, parameters, ForwardMode())
    for k in range(2):
        np.testing.assert_allclose(np.asarray(r_b[k]), np.asarray(loop[k][0]), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.asarray(j_b[k]), np.asarray(loop[k][1]), rtol=1e-8, atol=1e-12)
    assert not np.allclose(np.asarray(r_b[0]), np.asarray(r_b[1]))  # two different realizations


def eqx_shift(particles, dx):
    """The same bodies with the cylinder moved by dx along x (another 'realization')."""
    import equinox as eqx

    return eqx.tree_at(lambda p: p.position, particles, particles.position.at[16, 0].add(dx))


def _reverse_temp_states(mode, n_steps=60):
    """Compiled temporaries (XLA `memory_analysis`) of the reverse-mode Jacobian of the depth and angle over
    `n_steps` coupled steps of the sliding scene above, in units of one State's bytes."""
    from jaxbed.calibration.fitting import target_residuals

    target = make_target(_wet(mu=MU_SLIDE), GROUPS, n_steps, depth=0.0, depth_sigma=1.0, angle=0.0, angle_sigma=1.0)
    parameters = (FitParameter("mu_bb", MU_SLIDE, 0.0, 1.0),)
    theta = theta_of(parameters, [MU_SLIDE])
    state_bytes = sum(np.asarray(v).nbytes for v in jax.tree_util.tree_leaves(target.state))

    def jacobian(t, tg):
        return mode.residuals_and_jacobian(lambda u: target_residuals(u, tg, parameters, mode), t)[1]

    return jax.jit(jacobian).lower(theta, target).compile().memory_analysis().temp_size_in_bytes / state_bytes


@pytest.mark.slow
@pytest.mark.ci
def test_reverse_mode_memory_is_its_stored_states_plus_one_step():
    """`stored_states = 12` over 60 coupled steps: two levels of chunks (3 steps, grouped by 4), holding at once
    5 outer boundaries, 4 group and 3 chunk boundaries, and the linearization of one step. That last part was
    ≈ 61 States until the IBM transfers' and the solid fractions' scan bodies were checkpointed (80 States in
    all with 4 + 15, measured); ≈ 16 since (12 + 15.7 = 27.7 measured here), bounded by 20."""
    chunked = ReverseMode(stored_states=12)
    assert chunked.scan_policy(60).levels == (3, 4) and chunked.scan_policy(60).live_states(60) == 12
    held = _reverse_temp_states(chunked)
    assert held <= 12 + 20, f"reverse mode holds {held:.1f} States; expected <= 12 + 20"


@pytest.mark.slow
def test_every_stored_state_costs_one_state():
    """Checkpointing every one of the 60 steps (60 stored States) instead of 16 (10 chunks of 6) costs 60 − 16 =
    44 States more, within 3: nothing else grows with the number of stored States."""
    extra = _reverse_temp_states(ReverseMode()) - _reverse_temp_states(ReverseMode(stored_states=16))
    assert abs(extra - (60 - 16)) <= 3, f"60 stored States cost {extra:.1f} States more than 16; expected 44 ± 3"


@pytest.mark.slow
def test_cost_benchmark_rows_time_the_cases_in_turn(tmp_path):
    """bench calibration's cost part on a short dry horizon: one row per case, the forward run the baseline
    (ratio 1 in every repeat), the forward-mode gradient's temporaries at least the forward run's; with two
    parameters the gradient's time ratio per parameter is half its ratio."""
    from jaxbed.bench.calibration import cost

    with jax.enable_x64(True):
        rows = cost(20, 20, tmp_path, modes=("forward",), scenes=("dry",), repeats=2, names=("mu_bb", "mu_ab"))
    assert [r["case"] for r in rows] == ["forward run", "forward-mode gradient"]
    assert rows[0]["time_ratio"] == 1.0 and rows[0]["memory_ratio"] == 1.0
    assert all(r["median_s"] > 0 and r["compile_s"] > 0 for r in rows)
    assert rows[1]["memory_ratio"] >= 1.0 and np.isfinite(rows[1]["time_ratio"])
    assert rows[1]["parameters"] == ["mu_bb", "mu_ab"]
    assert rows[1]["time_ratio_per_parameter"] == pytest.approx(rows[1]["time_ratio"] / 2, rel=1e-12)


@pytest.mark.slow
def test_alien_friction_sweep_reads_depth_and_angle_with_their_slopes(tmp_path):
    """`jaxbed bench calibration --parts sweep_alien` on bed 0 at μ_ab = 0.15, 0.2 (dry, 3000 steps): where the
    cylinder slides into the bed, more friction ends shallower, and the AD slope of the depth has the sign
    of the grid difference at both points (RESULTS.md, "Is μ_ab identifiable")."""
    from jaxbed.bench.calibration import sweep_alien

    with jax.enable_x64(True):
        (row,) = sweep_alien((0,), 3000, str(tmp_path / "beds"), grid=(0.15, 0.2))
    assert np.all(np.isfinite(row["depth"] + row["angle"] + row["ad_depth_slope"] + row["ad_angle_slope"]))
    grid_slope = (row["depth"][1] - row["depth"][0]) / 0.05
    assert grid_slope < 0 and all(np.sign(s) == np.sign(grid_slope) for s in row["ad_depth_slope"]), row


def test_fit_warnings_name_a_bound_and_an_unidentified_parameter():
    """`fit_warnings` on a result at a bound and on Jacobians with a zero column and with two proportional
    columns (rank 1 of 2)."""
    from jaxbed.calibration.fitting import fit_warnings

    params = (FitParameter("mu_bb", 0.3, 0.0, 1.0), FitParameter("mu_ab", 0.3, 0.0, 1.0))
    assert fit_warnings(params, np.array([0.3, 0.4]), np.array([[1.0, 0.0], [0.0, 2.0]])) == ()
    w = fit_warnings(params, np.array([0.9999, 0.4]), np.array([[1.0, 0.0], [0.0, 2.0]]))
    assert len(w) == 1 and "mu_bb = 0.9999 ended at its upper bound 1" in w[0]
    w = fit_warnings(params, np.array([0.3, 0.4]), np.array([[1.0, 0.0], [2.0, 0.0]]))
    assert len(w) == 1 and "mu_ab is not identified" in w[0]
    w = fit_warnings(params, np.array([0.3, 0.4]), np.array([[1.0, 2.0], [2.0, 4.0]]))
    assert len(w) == 1 and "rank 1 < 2" in w[0]


@pytest.mark.parametrize("optimiser", [LevenbergMarquardt(), gauss_newton()], ids=["lm", "gauss_newton"])
@pytest.mark.parametrize("start", [(2.0, 1.0), (4.0, 3.0), (0.5, 0.5)])
def test_the_least_squares_iteration_converges_quadratically_on_a_zero_residual_problem(optimiser, start):
    """Himmelblau's equations as least squares, r(x) = (x₀² + x₁ − 11, x₀ + x₁² − 7), with the zero-residual
    minimum x* = (3, 2) (J(x*) regular): near x* each error is at most a bounded multiple of the square of
    the one before (e_{k+1} ≤ C e_k², C = 5 here against 0.26 for Newton's own constant), from three starts,
    and the iteration stops by its own rule there."""

    def residuals(x):
        return np.array([x[0] ** 2 + x[1] - 11.0, x[0] + x[1] ** 2 - 7.0])

    def jacobian(x):
        return np.array([[2.0 * x[0], 1.0], [1.0, 2.0 * x[1]]])

    x, memory, errors = np.array(start), optimiser.start(), []
    for _ in range(30):
        r = residuals(x)
        errors.append(float(np.linalg.norm(x - [3.0, 2.0])))
        x_next, memory = optimiser.next_point(memory, x, r, jacobian(x), 0.5 * float(r @ r))
        if x_next is None:
            break
        x = x_next
    assert np.linalg.norm(memory[0][0] - [3.0, 2.0]) < 1e-12 and len(errors) <= 16, errors
    near = [(a, b) for a, b in zip(errors, errors[1:]) if 1e-7 < a < 0.1]
    assert len(near) >= 2, errors
    assert all(b <= 5.0 * a * a for a, b in near), errors  # quadratic: e_{k+1}/e_k² stays bounded
