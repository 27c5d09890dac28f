"""The marker-pair contact mode (Derksen 2015, Eqs. 1–3 between surface markers): Newton's third law, static
compression against an independent evaluation of Eq. 2, collisions in a lubricating liquid, the incline,
friction history across neighbour rebuilds, overflow handling and gradients. Lattice units, float64."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.contacts import ContactParams, bounding_radius, build_pairs, run_chunk
from jaxbed.contacts.assemble import carry_over, contact_loads
from jaxbed.contacts.marker_pairs import contact_template
from jaxbed.fluid.boundary import FreeSlip, Periodic
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from jaxbed.rollout import rollout
from jaxbed.step import step
from jaxbed.system import dry_simulation

F64 = jnp.float64
MODE = dict(mode="marker_pair")


def _run(config, params, state, n_records, every=1):
    save = lambda s, p, c: (s.particles.position, s.particles.velocity, s.particles.omega)  # noqa: E731
    return jax.jit(lambda s, p: rollout(s, p, config, n_records, every, save))(state, params)


def test_bad_mode_and_pairing_are_refused_with_the_valid_list():
    props = ParticleProperties.create([SPHERE], 6.0, density=2.0, dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 4.0]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, dtype=F64)
    with pytest.raises(ValueError, match="valid: \\['analytic', 'marker_pair'\\]"):
        dry_simulation((16, 16, 16), props, ps, cp, precision="float64", mode="markers")
    with pytest.raises(ValueError, match="valid: \\['all', 'nearest'\\]"):
        dry_simulation((16, 16, 16), props, ps, cp, precision="float64", mode="marker_pair", pairing="closest")


@pytest.mark.slow
def test_newtons_third_law_for_a_dense_mixed_configuration():
    rng = np.random.default_rng(4)
    n = 14
    kinds = np.where(np.arange(n) % 4 == 0, CYLINDER, SPHERE)
    props = ParticleProperties.create(kinds, 3.0, np.where(kinds == CYLINDER, 3.0, 0.0), density=1.5,
                                      group=np.arange(n) % 2, dtype=F64)
    x = rng.uniform(1.0, 9.0, (n, 3))
    ps = ParticleState.create(x, quaternion=rng.normal(size=(n, 4)), velocity=rng.normal(0, 0.01, (n, 3)),
                              omega=rng.normal(0, 0.01, (n, 3)), dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=[[0.25, 0.4], [0.4, 0.15]], n_groups=2, viscosity=0.05,
                              dtype=F64)
    config, params, state = dry_simulation((10, 10, 10), props, ps, cp, boundaries=(Periodic(),) * 3,
                                           precision="float64", walls=(), **MODE)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 3, lambda _, s: step(s, params, config), s))(state)
    force, _, new = contact_loads(s.particles, props, params.contacts, s.contacts, config.contacts)
    scale = float(jnp.max(jnp.abs(force)))
    assert scale > 1e-5 and np.any(np.linalg.norm(np.asarray(new.markers.spring), axis=-1) > 0)
    assert float(jnp.max(jnp.abs(force.sum(0)))) < 1e-12 * n * scale  # across periodic images too


def test_newtons_third_law_of_the_torque_without_periodic_images():
    rng = np.random.default_rng(7)
    n = 10
    kinds = np.where(np.arange(n) % 3 == 0, CYLINDER, SPHERE)
    props = ParticleProperties.create(kinds, 3.0, np.where(kinds == CYLINDER, 3.0, 0.0), density=1.5, dtype=F64)
    x = rng.uniform(2.0, 9.0, (n, 3))
    ps = ParticleState.create(x, quaternion=rng.normal(size=(n, 4)), velocity=rng.normal(0, 0.01, (n, 3)),
                              omega=rng.normal(0, 0.01, (n, 3)), dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.3, viscosity=0.05, dtype=F64)
    config, params, state = dry_simulation((11, 11, 11), props, ps, cp, boundaries=(FreeSlip(),) * 3,
                                           precision="float64", walls=(), **MODE)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 3, lambda _, s: step(s, params, config), s))(state)
    force, torque, _ = contact_loads(s.particles, props, params.contacts, s.contacts, config.contacts)
    scale = float(jnp.max(jnp.abs(force)))
    total_torque = torque + jnp.cross(s.particles.position, force)
    assert scale > 1e-5
    assert float(jnp.max(jnp.abs(force.sum(0)))) < 1e-12 * n * scale
    assert float(jnp.max(jnp.abs(total_torque.sum(0)))) < 1e-12 * n * scale * 11


def _eq2_wall_force(height, rotation, d, k, delta0=0.1, lam=1.0, spacing=0.6):
    """Eq. 2 summed over the markers of a sphere (template rotated by `rotation`) at centre height `height`
    above a wall, evaluated here with numpy: every marker at height h < δ₀ pushes with k(δ₀ − h)·n_s πλ²/3."""
    pts, _, n_s = contact_template(SPHERE, d, 0.0, spacing)
    h = height + (pts @ rotation.T)[:, 2]
    return float(np.sum(np.where(h < delta0, k * (delta0 - h), 0.0))) * n_s * math.pi * lam**2 / 3.0


@pytest.mark.slow
def test_sphere_resting_on_a_wall_reaches_the_compression_of_eq2():
    """Settled with damping, the sphere rests where Eq. 2 summed over its markers carries its net weight. The
    discrete markers also exert a torque: it first rolls a little into an orientation where they balance."""
    from jaxbed.particles import quaternion as quat

    d, k, density, g = 6.0, 1.0, 1.5, 4e-4
    props = ParticleProperties.create([SPHERE], d, density=density, dtype=F64)
    weight = (density - 1.0) * float(props.volume[0]) * g
    ps = ParticleState.create([[8.0, 8.0, 0.5 * d + 0.05]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=0.3, damping=0.02, dtype=F64)
    config, params, state = dry_simulation((16, 16, 16), props, ps, cp, gravity=(0.0, 0.0, -g), precision="float64",
                                           lubrication=False, **MODE)
    final, _ = _run(config, params, state, 30, every=100)
    assert float(jnp.max(jnp.abs(final.particles.velocity))) < 1e-8
    rotation = np.asarray(quat.to_matrix(final.particles.quaternion[0]))
    lo, hi = 0.5 * d - 0.5, 0.5 * d + 0.1  # bisection of F(z) = W, F decreasing in z
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _eq2_wall_force(mid, rotation, d, k) > weight else (lo, mid)
    assert abs(float(final.particles.position[0, 2]) - 0.5 * (lo + hi)) < 1e-6
    # the weight rule's intent is 0.6 δ₀ = 0.06 for ONE spring; the marker pairs carry it with less compression
    lowest = 0.5 * (lo + hi) + np.min((contact_template(SPHERE, d, 0.0, 0.6)[0] @ rotation.T)[:, 2])
    assert 0.1 - lowest < 0.06


def test_head_on_collision_in_liquid_loses_energy_and_never_overlaps_more_than_delta0():
    d, v = 6.0, 0.02
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=2.0, dtype=F64)
    ps = ParticleState.create([[6.0, 8.0, 8.0], [6.0 + d + 1.5, 8.0, 8.0]],
                              velocity=[[v, 0, 0], [-v, 0, 0]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.25, viscosity=0.002, dtype=F64)
    config, params, state = dry_simulation((24, 16, 16), props, ps, cp, boundaries=(Periodic(),) * 3,
                                           precision="float64", walls=(), **MODE)
    final, (x, u, _) = _run(config, params, state, 600)
    x, u = np.asarray(x), np.asarray(u)
    gap = x[:, 1, 0] - x[:, 0, 0] - d
    closest = int(np.argmin(gap))
    separating = np.max(u[closest:, 1, 0] - u[closest:, 0, 0]) / (2 * v)
    # rebounds off the springs, then the lubrication of the many marker pairs within δ_d drains the rest
    assert 0.01 < separating < 0.9
    assert abs(u[-1, 1, 0] - u[-1, 0, 0]) < 0.01 * 2 * v
    assert gap.min() > -0.1 and gap.min() < 0.1  # made contact, overlap below δ₀
    assert np.max(np.abs(u.sum(axis=1))) < 1e-14  # momentum


def _sphere_on_incline(mu, theta_deg, steps, mode, d=6.0, density=2.0, k=1.0):
    theta = math.radians(theta_deg)
    g = 2.5e-4
    props = ParticleProperties.create([SPHERE], d, density=density, dtype=F64)
    ps = ParticleState.create([[10.0, 8.0, 0.5 * d + 0.07]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=mu, damping=0.0, dtype=F64)
    config, params, state = dry_simulation((64, 16, 20), props, ps, cp, gravity=(g * math.sin(theta), 0.0,
                                           -g * math.cos(theta)), precision="float64", lubrication=False, mode=mode)
    final, (x, u, w) = _run(config, params, state, steps)
    return np.asarray(u)[:, 0], np.asarray(w)[:, 0], g * (density - 1.0) / density, theta


@pytest.mark.parametrize("mu", [0.25])
def test_sphere_on_incline_rolls_below_and_slides_above_the_threshold(mu):
    threshold = math.degrees(math.atan(3.5 * mu))
    for theta_deg in (0.7 * threshold, 1.3 * threshold):
        u, w, g_eff, theta = _sphere_on_incline(mu, theta_deg, 1200, "marker_pair")
        a = np.polyfit(np.arange(400, 1200), u[400:1200, 0], 1)[0]
        slip = np.mean(u[600:1200, 0] - 3.0 * w[600:1200, 1])
        speed = np.mean(u[600:1200, 0])
        if theta_deg < threshold:
            assert abs(a / (5.0 / 7.0 * g_eff * math.sin(theta)) - 1.0) < 0.05
            assert abs(slip) < 0.05 * speed  # the contact patch of several marker pairs creeps a little
        else:
            assert abs(a / (g_eff * (math.sin(theta) - mu * math.cos(theta))) - 1.0) < 0.05
            assert slip > 0.1 * speed


def test_tangential_history_survives_a_neighbour_rebuild():
    """A sphere sliding on a fixed sphere: a rebuild of the pair list into a larger capacity (new slots)
    carries every marker pair's spring by key, so the next step is the same as without the rebuild."""
    d = 6.0
    props = ParticleProperties.create([SPHERE, SPHERE, SPHERE], d, density=1.5, fixed=[True, False, False],
                                      dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 4.0], [8.0, 8.0, 4.0 + d + 0.04], [30.0, 8.0, 8.0]],
                              velocity=[[0, 0, 0], [0.002, 0, 0], [0, 0, 0]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.5, dtype=F64)
    config, params, state = dry_simulation((40, 16, 20), props, ps, cp, precision="float64", lubrication=False,
                                           boundaries=(Periodic(),) * 3, walls=(), **MODE)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 5, lambda _, s: step(s, params, config), s))(state)
    assert np.sum(np.linalg.norm(np.asarray(s.contacts.markers.spring), axis=-1) > 0) >= 2
    grid = config.contacts.grid.grown(3.0)
    config2 = dataclasses.replace(config, contacts=dataclasses.replace(config.contacts, grid=grid))
    new = build_pairs(s.particles.position, bounding_radius(props), grid, props.fixed)
    s2 = eqx.tree_at(lambda t: t.contacts, s, carry_over(s.contacts, new, config2.contacts))
    assert s2.contacts.markers.index.shape[0] == 3 * s.contacts.markers.index.shape[0]
    a, b = jax.jit(lambda s: step(s, params, config))(s), jax.jit(lambda s: step(s, params, config2))(s2)
    np.testing.assert_allclose(np.asarray(b.particles.velocity), np.asarray(a.particles.velocity), rtol=1e-13,
                               atol=1e-18)
    springs = lambda st: np.sort(np.linalg.norm(np.asarray(st.contacts.markers.spring), axis=-1).ravel())  # noqa
    np.testing.assert_allclose(springs(b)[-20:], springs(a)[-20:], rtol=1e-12)
    assert springs(a)[-1] > 0


def test_too_few_markers_per_pair_overflow_and_the_driver_grows_them():
    d = 6.0
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=1.5, dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 8.0], [8.0, 8.0, 8.0 + d + 0.02]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.3, dtype=F64)
    config, params, state = dry_simulation((16, 16, 24), props, ps, cp, precision="float64",
                                           boundaries=(Periodic(),) * 3, walls=(), markers_per_pair=32, **MODE)
    chunk = lambda s, p, c: (jax.jit(lambda s: step(s, p, c))(s), None)  # noqa: E731
    config2, state2, _ = run_chunk(chunk, state, params, config)
    assert config2.contacts.markers.markers_per_pair > 32 and not bool(state2.contacts.markers.overflow)
    c3, p3, s3 = dry_simulation((16, 16, 24), props, ps, cp, precision="float64", boundaries=(Periodic(),) * 3,
                                walls=(), **MODE)
    f_full = contact_loads(s3.particles, props, p3.contacts, s3.contacts, c3.contacts)[0]
    f_grown = contact_loads(state.particles, props, params.contacts, state2.contacts, config2.contacts)[0]
    np.testing.assert_allclose(np.asarray(f_grown), np.asarray(f_full), rtol=1e-12, atol=1e-15)


def _pair_force(mode="marker_pair", d=6.0):
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=1.5, dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 8.0], [8.3, 8.1, 8.0 + d]], velocity=[[0, 0, 0], [0.001, 0, -0.002]],
                              dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.3, viscosity=0.05, dtype=F64)
    config, params, state = dry_simulation((16, 16, 24), props, ps, cp, precision="float64",
                                           boundaries=(Periodic(),) * 3, walls=(), mode=mode)

    def force(dz):
        p = eqx.tree_at(lambda p: p.position, state.particles, state.particles.position.at[1, 2].add(dz))
        return contact_loads(p, props, params.contacts, state.contacts, config.contacts)[0][1, 2]

    return jax.jit(force)


def test_force_is_differentiable_in_position_and_matches_finite_differences():
    force = _pair_force()
    grad = jax.jit(jax.grad(force))
    for dz in (0.03, 0.3, 0.7):  # spring + lubrication, lubrication only, near the lubrication range
        g = float(grad(dz))
        h = 1e-6
        fd = (float(force(dz + h)) - float(force(dz - h))) / (2 * h)
        assert math.isfinite(g) and abs(g - fd) <= 1e-5 * max(abs(fd), 1e-6), (dz, g, fd)
        _, t = jax.jvp(force, (jnp.asarray(dz),), (jnp.asarray(1.0),))
        assert abs(float(t) - g) <= 1e-9 * max(abs(g), 1.0)


@pytest.mark.slow
def test_gradient_of_sliding_distance_with_respect_to_friction():
    """d(x_final)/dμ of a sphere sliding down an incline (tan θ > 3.5μ) against central differences."""
    theta, g, d = math.radians(45.0), 2.5e-4, 6.0
    props = ParticleProperties.create([SPHERE], d, density=2.0, dtype=F64)
    ps = ParticleState.create([[10.0, 8.0, 0.5 * d + 0.07]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.2, dtype=F64)
    config, params, state = dry_simulation((64, 16, 20), props, ps, cp, gravity=(g * math.sin(theta), 0.0,
                                           -g * math.cos(theta)), precision="float64", lubrication=False, **MODE)

    def distance(mu):
        p = eqx.tree_at(lambda p: p.contacts.wall_friction, params, jnp.full((1,), mu))
        final = jax.lax.fori_loop(0, 150, lambda _, s: step(s, p, config), state)
        return final.particles.position[0, 0]

    grad = float(jax.jit(jax.grad(distance))(0.2))
    h = 1e-5
    f = jax.jit(distance)
    fd = (float(f(0.2 + h)) - float(f(0.2 - h))) / (2 * h)
    assert grad < 0 and abs(grad / fd - 1.0) < 5e-3, (grad, fd)


def test_every_builtin_derksen_scene_takes_either_mode_and_show_prints_it():
    import importlib.resources

    from jaxbed.scene import SceneError, builtin_scenes, preview_scene

    folder = importlib.resources.files("jaxbed") / "scenarios"
    names = [n for n in builtin_scenes() if 'scenario = "derksen"' in (folder / f"{n}.toml").read_text()]
    assert len(names) >= 10
    for name in names:
        for mode in ("analytic", "marker_pair"):
            text = preview_scene(name, [f"numerics.contact_mode='{mode}'"]).summary()
            assert f"contacts   mode {mode}" in text, (name, mode)
    with pytest.raises(SceneError, match="numerics.contact_mode.*valid options are 'analytic', 'marker_pair'"):
        preview_scene("base_case", ["numerics.contact_mode='markers'"])
    nearest = preview_scene("reduced_base_case", ["numerics.contact_mode='marker_pair'",
                                                  "numerics.contact_pairing='nearest'"])
    assert nearest.skeleton.contact.pairing == "nearest" and "pairing nearest" in nearest.summary()
    with pytest.raises(SceneError, match="numerics.contact_pairing.*valid options are 'all', 'nearest'"):
        preview_scene("base_case", ["numerics.contact_pairing='closest'"])


def test_scene_contact_mode_is_validated_before_anything_is_built():
    from jaxbed.scene import SceneError, load_scene

    base = {"domain": {"size": [1e-3, 1e-3, 1e-3]}, "numerics": {"dx": 5e-5, "tau": 0.6},
            "fluid": {"density": 1e3, "viscosity": 1e-6, "gravity": [0.0, 0.0, -9.81]}, "run": {"duration": 1e-3},
            "particle": [{"shape": "sphere", "diameter": 2e-4,
                                                                   "density": 2e3, "position": [5e-4, 5e-4, 5e-4]}]}
    for key, value, valid in (("mode", "marker", "'analytic', 'marker_pair'"), ("pairing", "closest", "'all', 'nearest'")):
        with pytest.raises(SceneError, match=valid):
            load_scene({**base, "contact": {key: value}})
    scene = load_scene({**base, "contact": {"mode": "marker_pair", "pairing": "nearest", "markers_per_pair": 40}})
    assert scene.contact.mode == "marker_pair" and scene.contact.markers_per_pair == 40


def _eq2_pair_forces(x_free, q_free, x_other, d, k, delta0=0.1, lam=1.0, r_c=math.sqrt(0.1**2 + 1.0)):
    """Eq. 2 on a free sphere from another sphere, every marker pair of the two templates closer than r_c
    (numpy, no selection; without lubrication the threshold is √(δ₀² + λ²))."""
    from jaxbed.particles import quaternion as quat

    pts, normals, _ = contact_template(SPHERE, d, 0.0, 0.6)
    rot = np.asarray(quat.to_matrix(jnp.asarray(q_free)))
    xa, na = x_free + pts @ rot.T, normals @ rot.T
    xb, nb = x_other + pts, normals
    dx = xb[None] - xa[:, None]
    e = na[:, None] - nb[None]
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    delta = np.sum(dx * e, axis=-1)
    lateral = np.linalg.norm(dx - delta[..., None] * e, axis=-1)
    w = np.where((lateral < lam) & (np.linalg.norm(dx, axis=-1) < r_c), 1.0 - lateral / lam, 0.0)
    mag = np.where(delta < delta0, k * (delta0 - delta) * w, 0.0)
    return -np.sum(mag[..., None] * e, axis=(0, 1))


def test_sphere_resting_on_three_fixed_spheres_carries_its_weight_by_eq2():
    """Frictionless, settled with damping in the pocket of three fixed spheres: the sum of Eq. 2 over every marker
    pair (numpy, all 314 × 314 per neighbour) balances the net weight, and the marker pairs compress the contacts
    less than the one-spring rule's W/(3k cos α)."""
    d, k, density, g = 6.0, 1.0, 1.5, 4e-4
    ring = [[8.0 + 3.1 * math.cos(a), 8.0 + 3.1 * math.sin(a), 3.0] for a in (0.0, 2.1, 4.2)]
    props = ParticleProperties.create([SPHERE] * 4, d, density=density, fixed=[True, True, True, False], dtype=F64)
    z0 = 3.0 + math.sqrt((d + 0.05) ** 2 - 3.1**2)
    ps = ParticleState.create(ring + [[8.0, 8.0, z0]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=0.0, damping=0.02, dtype=F64)
    config, params, state = dry_simulation((16, 16, 20), props, ps, cp, gravity=(0.0, 0.0, -g), precision="float64",
                                           lubrication=False, boundaries=(Periodic(),) * 3, walls=(), **MODE)
    final, _ = _run(config, params, state, 30, every=100)
    assert float(jnp.max(jnp.abs(final.particles.velocity))) < 1e-8
    x, q = np.asarray(final.particles.position[3]), np.asarray(final.particles.quaternion[3])
    total = sum(_eq2_pair_forces(x, q, np.asarray(r), d, k) for r in ring)
    weight = (density - 1.0) * float(props.volume[0]) * g
    np.testing.assert_allclose(total, [0.0, 0.0, weight], atol=1e-6 * weight)
    gap = min(np.linalg.norm(x - np.asarray(r)) - d for r in ring)
    cos_a = (x[2] - 3.0) / np.linalg.norm(x - np.asarray(ring[0]))
    assert 0.1 - gap < weight / (3 * k * cos_a)


def test_a_big_cylinder_among_small_spheres_keeps_its_own_template_and_newtons_third_law():
    """An alien-like cylinder (d = 4, ℓ = 12) lying on and among small spheres (d = 2): its pairs go through the
    big body's own pass; the momentum is conserved to round-off over a scanned run."""
    grid = [[3.0 + 2.5 * i, 8.0 + 2.2 * (j - 0.5), 4.95 + 0.1 * ((i + j) % 2)] for i in range(5) for j in range(2)]
    n = len(grid)
    x = np.concatenate([[[8.0, 8.0, 8.0]], grid])
    kinds = [CYLINDER] + [SPHERE] * n
    props = ParticleProperties.create(kinds, [4.0] + [2.0] * n, [12.0] + [0.0] * n, density=2.0, dtype=F64)
    q = np.asarray(jnp.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]))  # axis along x
    ps = ParticleState.create(x, quaternion=[q] + [[1.0, 0, 0, 0]] * n, velocity=[[0, 0, -0.01]] + [[0, 0, 0]] * n,
                              dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.3, viscosity=0.01, dtype=F64)
    config, params, state = dry_simulation((16, 16, 16), props, ps, cp, boundaries=(Periodic(),) * 3, walls=(),
                                           precision="float64", **MODE)
    assert config.contacts.markers.big == (0,)
    final, (xs, us, ws) = _run(config, params, state, 40)
    assert not bool(final.contacts.markers.overflow)
    mass = np.asarray(props.mass)
    momentum = np.einsum("n,tnk->tk", mass, np.asarray(us))
    np.testing.assert_allclose(momentum, momentum[:1].repeat(len(momentum), 0), atol=1e-12)
    assert np.min(np.asarray(us)[:, 0, 2]) > -0.01 + 1e-4  # the cylinder was slowed by the spheres under it


def test_an_overflow_grows_only_the_capacity_that_ran_short_and_never_past_the_template():
    from jaxbed.contacts import marker_pairs as mp

    mc = mp.MarkerPairConfig(markers_per_pair=50, active_capacity=100, big_markers=(90, 60), big_capacity=64,
                             wall_markers=40, limits=(60, 200))
    grown = mc.grown(mp.ACTIVE)
    assert (grown.active_capacity, grown.markers_per_pair, grown.big_markers, grown.wall_markers) == (150, 50, (90, 60), 40)
    grown = mc.grown(mp.SELECTION | mp.BIG_MARKERS | mp.WALL)
    assert grown.markers_per_pair == 60 and grown.big_markers == (135, 60) and grown.wall_markers == 60
    assert grown.active_capacity == 100 and grown.big_capacity == 64
    needed = [0] * 6
    needed[mp.NEED_BIG_PARTNERS], needed[mp.NEED_K] = 400, 55  # an overflowed run needed 400 partners
    grown = mc.grown(mp.BIG_PARTNERS | mp.SELECTION, needed)
    assert grown.big_capacity == 500 and grown.markers_per_pair == 60  # 1.25 × 400; 1.5 × 50 capped at 60


def test_one_enlargement_suffices_when_the_selection_grows_to_what_the_overflowed_step_needed():
    """Two touching spheres with K = 4 markers kept per pair, far fewer than lie within r_c of the partner:
    the host grows K to 1.25 × the count the overflowed step recorded, counted here independently from the
    template, so the chunk runs twice in all (not once per factor 1.5)."""
    from jaxbed.contacts import marker_pairs as mp

    d = 6.0
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=1.5, dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 8.0], [8.0, 8.0, 8.0 + d + 0.02]], dtype=F64)
    cp = ContactParams.create(stiffness=1.0, friction=0.3, dtype=F64)
    config, params, state = dry_simulation((16, 16, 24), props, ps, cp, precision="float64",
                                           boundaries=(Periodic(),) * 3, walls=(), markers_per_pair=4, **MODE)
    mc = config.contacts.markers
    points, _, _ = mp.contact_template(SPHERE, d, d, mc.spacing)
    gap_to_partner = np.abs(np.linalg.norm(points - np.array([0.0, 0.0, d + 0.02]), axis=1) - 0.5 * d)
    within = int(np.sum(gap_to_partner < mc.selection_radius))
    assert within > 4 * 1.5 ** 2  # growth by the factor alone would need several re-runs
    calls = []

    def chunk(s, p, c):
        calls.append(c.contacts.markers.markers_per_pair)
        return jax.jit(lambda s: step(s, p, c))(s), None

    config2, state2, _ = run_chunk(chunk, state, params, config)
    assert len(calls) == 2 and not bool(state2.contacts.markers.overflow)
    assert int(state2.contacts.markers.needed[mp.NEED_K]) == within
    assert config2.contacts.markers.markers_per_pair == min(math.ceil(1.25 * within), mc.limits[0])


def test_a_marker_pair_run_resumes_bit_identically_with_its_spring_history(tmp_path):
    """A dry marker-pair scene (a sphere thrown obliquely onto two fixed ones, friction on): 60 steps in one run
    against 30, a checkpoint and 30 more. The resumed run rebuilds the capacities recorded in the checkpoint
    and continues with the same tangential springs per marker pair: the final states are bit-identical."""
    from jaxbed.driver import run_scene
    from jaxbed.scene import load_scene

    d = 2e-4
    scene = {"domain": {"size": [1.2e-3, 1.2e-3, 1.2e-3], "boundaries": {"x": "periodic", "y": "periodic",
                                                                          "z": "free_slip"}},
             "fluid": {"enabled": False, "density": 1e3, "viscosity": 1e-6, "gravity": [0.0, 0.0, -9.81]},
             "numerics": {"dx": 5e-5, "dt": 2e-4, "precision": "float64"},
             "particle": [{"shape": "sphere", "diameter": d, "density": 2e3, "position": [4.5e-4, 6e-4, 1.0e-4],
                           "fixed": True},
                          {"shape": "sphere", "diameter": d, "density": 2e3, "position": [6.5e-4, 6e-4, 1.0e-4],
                           "fixed": True},
                          {"shape": "sphere", "diameter": d, "density": 2e3, "position": [5.3e-4, 6.1e-4, 3.1e-4],
                           "velocity": [2e-3, 0.0, -5e-3]}],
             "contact": {"mode": "marker_pair", "friction": 0.3, "stiffness": 0.01, "lubrication": False},
             "run": {"duration": 60 * 2e-4, "record_interval": 10 * 2e-4}}
    whole = run_scene(load_scene(scene), tmp_path / "whole.h5", progress=False)
    half = {**scene, "run": {**scene["run"], "duration": 30 * 2e-4}}
    first = run_scene(load_scene(half), tmp_path / "a.h5", checkpoint=tmp_path / "ck.h5", progress=False)
    resumed = run_scene(load_scene(scene), tmp_path / "b.h5", resume=tmp_path / "ck.h5", progress=False)
    assert whole.ok and first.ok and resumed.ok and resumed.step == 60, (whole.message, first.message)
    springs = resumed.state.contacts.markers.spring
    assert springs is not None and float(jnp.max(jnp.abs(springs))) > 0  # the history is in use
    for a, b in zip(jax.tree.leaves(whole.state), jax.tree.leaves(resumed.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _sphere_on_a_fixed_one(viscosity, implicit: bool, speed=1e-3):
    """A free sphere (d = 6, ρ_p = 1.5) 0.05 cells above a fixed one, approaching at `speed`, no gravity."""
    d = 6.0
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=1.5, fixed=[True, False], dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 8.0], [8.0, 8.0, 8.0 + d + 0.05]], velocity=[[0, 0, 0], [0, 0, -speed]],
                              dtype=F64)
    cp = ContactParams.create(stiffness=0.5, friction=0.0, viscosity=viscosity, dtype=F64)
    config, params, state = dry_simulation((16, 16, 24), props, ps, cp, precision="float64",
                                           boundaries=(Periodic(),) * 3, walls=(), **MODE)
    markers = dataclasses.replace(config.contacts.markers, implicit_lubrication=implicit)
    config = dataclasses.replace(config, contacts=dataclasses.replace(config.contacts, markers=markers))
    return config, params, state


def test_the_lubrication_limit_keeps_a_stiffly_damped_pair_stable_and_leaves_a_weak_one_alone():
    """Summed over every marker pair in range, Eq. 1's damping of a sphere on a fixed one exceeds 2 m/Δt at
    ν = 0.2 (R = Σ c Δt/m > 2): the explicit update then amplifies the approach speed by ≈ |1 − R| per
    step, more than 100-fold in 30 steps; with the limit (`implicit_limit`) the speed stays below
    the initial approach speed, and the sphere, pushed back by the springs, is slowed at every step. At ν = 10⁻⁴ (R ≪ 1) the limit changes the lubrication by less than 3 %."""
    speeds = {}
    for implicit in (False, True):
        config, params, state = _sphere_on_a_fixed_one(0.2, implicit)
        _, (_, us, _) = _run(config, params, state, 30)
        speeds[implicit] = np.abs(np.asarray(us)[:, 1, 2])
    assert not np.all(np.isfinite(speeds[False])) or speeds[False].max() > 100 * 1e-3  # explicit: blown up
    limited = speeds[True]
    assert limited.max() < 1e-3 and np.all(np.diff(limited[3:]) < 0)  # bounded, then slowed every step
    forces = {}
    for implicit in (False, True):
        config, params, state = _sphere_on_a_fixed_one(1e-4, implicit)
        forces[implicit] = np.asarray(contact_loads(state.particles, params.particles, params.contacts,
                                                    state.contacts, config.contacts, 1e-4)[0])[1, 2]
    spring = np.asarray(contact_loads(*_spring_only(), 1e-4)[0])[1, 2]
    lub_explicit, lub_limited = forces[False] - spring, forces[True] - spring
    assert lub_explicit > 0 and 0.97 < lub_limited / lub_explicit < 1.0


def _spring_only():
    config, params, state = _sphere_on_a_fixed_one(1e-4, True, speed=0.0)
    return state.particles, params.particles, params.contacts, state.contacts, config.contacts


def _sphere_between_walls(k, capped: bool, steps=200):
    """A sphere (d = 6, ρ_p = 1.5) touching a floor and a ceiling (gap 0, both compressed by δ₀), sticking
    (μ = 100), no gravity, nudged by a small speed and spin: (|u|, |ω|, Ω²) per step."""
    d = 6.0
    props = ParticleProperties.create([SPHERE], d, density=1.5, dtype=F64)
    ps = ParticleState.create([[8.0, 8.0, 0.5 * d]], velocity=[[1e-5, 0, 0]], omega=[[0, 1e-5, 0]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=100.0, dtype=F64)
    config, params, state = dry_simulation((16, 16, 6), props, ps, cp, precision="float64", lubrication=False, **MODE)
    markers = dataclasses.replace(config.contacts.markers, capped_friction=capped)
    config = dataclasses.replace(config, contacts=dataclasses.replace(config.contacts, markers=markers))
    save = lambda s, p, c: (s.particles.velocity, s.particles.omega, s.contacts.markers.tangential_rate)  # noqa: E731
    _, (u, w, rate) = jax.jit(lambda s, p: rollout(s, p, config, steps, 1, save))(state, params)
    return (np.linalg.norm(np.asarray(u)[:, 0], axis=1), np.linalg.norm(np.asarray(w)[:, 0], axis=1),
            np.asarray(rate)[:, 0])


def test_the_stiffness_cap_keeps_sticking_marker_pairs_stable_where_eq3_as_written_blows_up():
    """Every closed wall marker of the sphere carries n_s πλ² springs k: at k = 6 its stiffness rate
    Ω² = Σ k Δt² (1/m + ℓ²/I) is ≈ 11, beyond the leapfrog's bound 4, and Eq. 3 as written spins the sphere
    up 10⁴-fold in 200 steps; with the cap (`stiffness_cap`) it stays at the facet-driven rocking of the
    discrete markers (|ω| < 10⁻³, |u| < 10⁻⁴). The cap's own bound: Ω²/√(1 + Ω⁴) < 1, within 5 % of Ω² below
    Ω² = 0.32."""
    from jaxbed.contacts.marker_pairs import stiffness_cap

    _, w_free, rate = _sphere_between_walls(6.0, False)
    assert rate[0] > 4.0 and w_free.max() > 0.1
    u, w, _ = _sphere_between_walls(6.0, True)
    assert np.all(np.isfinite(w)) and w.max() < 1e-3 and u.max() < 1e-4
    omega2 = np.geomspace(1e-3, 1e3, 61)
    limited = omega2 * np.asarray(stiffness_cap(omega2, 0.0 * omega2))
    assert limited.max() < 1.0 and np.all(np.abs(limited[omega2 < 0.32] / omega2[omega2 < 0.32] - 1) < 0.05)
