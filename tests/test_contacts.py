"""Contacts without fluid (VALIDATION.md "Contacts without fluid"): collisions, friction, lubrication,
Newton's third law, friction history across neighbour rebuilds, and gradients. Lattice units, float64."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.contacts import ContactParams, NeighbourGrid, build_pairs, remap
from jaxbed.contacts.assemble import contact_loads
from jaxbed.fluid.boundary import FreeSlip
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from jaxbed.rollout import rollout
from jaxbed.step import step
from jaxbed.system import dry_simulation

F64 = jnp.float64


def _length(v):
    return jnp.linalg.norm(v, axis=-1)


def _run(config, params, state, n_records, every=1):
    """Final state and per-record (position, velocity, omega) of all bodies."""
    save = lambda s, p, c: (s.particles.position, s.particles.velocity, s.particles.omega)  # noqa: E731
    f = jax.jit(lambda s, p: rollout(s, p, config, n_records, every, save))
    return f(state, params)


# ---- neighbour list ----------------------------------------------------------------------------------


@pytest.mark.parametrize("n, lengths", [(10, (10.0, 10.0, 10.0)), (600, (24.0, 24.0, 30.0))])
def test_pair_list_matches_brute_force(n, lengths):
    rng = np.random.default_rng(n)
    x = rng.uniform(0.0, 1.0, (n, 3)) * np.array(lengths)
    radius = rng.uniform(0.5, 1.0, n)
    grid = NeighbourGrid.create(lengths, (True, True, False), 1.0, n, skin=0.4, reach=0.3)
    pairs = jax.jit(build_pairs, static_argnums=2)(jnp.asarray(x), jnp.asarray(radius), grid)
    d = x[None, :, :] - x[:, None, :]
    for a in range(2):
        d[..., a] -= lengths[a] * np.round(d[..., a] / lengths[a])
    close = np.linalg.norm(d, axis=-1) < radius[:, None] + radius[None, :] + 0.7
    expect = set(zip(*np.nonzero(np.triu(close, 1))))
    valid = np.asarray(pairs.valid)
    got = list(zip(np.asarray(pairs.i)[valid].tolist(), np.asarray(pairs.j)[valid].tolist()))
    assert set(got) == {(int(i), int(j)) for i, j in expect} and len(got) == len(expect)
    assert int(pairs.count) == len(expect) and not bool(pairs.overflow)
    k = np.asarray(pairs.i) * n + np.asarray(pairs.j)
    assert np.all(np.diff(k[valid]) > 0) and np.all(valid[: len(got)])  # sorted by key, padding last


def test_pair_list_overflow_is_flagged_and_remap_carries_values():
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.uniform(0, 8.0, (40, 3)))
    grid = NeighbourGrid.create((8.0, 8.0, 8.0), (True, True, True), 1.0, 40, skin=0.5, capacity=5)
    pairs = build_pairs(x, jnp.ones(40), grid)
    assert bool(pairs.overflow) and int(pairs.count) > 5
    big = grid.grown(100.0)
    old = build_pairs(x, jnp.ones(40), big)
    assert not bool(old.overflow)
    values = jnp.where(old.valid[:, None], (old.i * 1000 + old.j)[:, None] * jnp.ones((1, 3)), 0.0)
    moved = x.at[0].add(jnp.array([3.0, 0.0, 0.0]))  # pairs of body 0 change, others stay
    new = build_pairs(moved, jnp.ones(40), big)
    carried = np.asarray(remap(values, old, new))[:, 0]
    old_keys = set((np.asarray(old.i) * 1000 + np.asarray(old.j))[np.asarray(old.valid)].tolist())
    for slot, (i, j) in enumerate(zip(np.asarray(new.i), np.asarray(new.j))):
        if i < 40:
            assert carried[slot] == (i * 1000 + j if i * 1000 + j in old_keys else 0.0)
        else:
            assert carried[slot] == 0.0


# ---- collisions --------------------------------------------------------------------------------------


def _two_spheres(v, d=8.0, density=2.0, k=1.2, lubrication=False, nu=0.0, x_gap=0.5):
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=density, dtype=F64)
    ps = ParticleState.create([[12.0, 16.0, 16.0], [12.0 + d + x_gap, 16.0, 16.0]],
                              velocity=[[v, 0, 0], [-v, 0, 0]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=0.0, viscosity=nu, dtype=F64)
    return props, dry_simulation((40, 32, 32), props, ps, cp, precision="float64", lubrication=lubrication,
                                 friction=False)


def test_head_on_collision_restitution_contact_time_momentum():
    v, k = 0.01, 1.2
    props, (config, params, state) = _two_spheres(v, k=k)
    final, (x, u, _) = _run(config, params, state, 400)
    u, x = np.asarray(u), np.asarray(x)
    e = (u[-1, 1, 0] - u[-1, 0, 0]) / (2 * v)
    assert abs(e - 1.0) < 0.02, e
    momentum = np.asarray(props.mass)[None, :, None] * u
    assert np.max(np.abs(momentum.sum(axis=1))) < 1e-13
    gap = x[:, 1, 0] - x[:, 0, 0] - 8.0
    inside = np.nonzero(gap < 0.1)[0]
    t0, t1 = inside[0], inside[-1]  # linear interpolation of the crossings of δ = δ₀
    t_in = t0 - 1 + (gap[t0 - 1] - 0.1) / (gap[t0 - 1] - gap[t0])
    t_out = t1 + (0.1 - gap[t1]) / (gap[t1 + 1] - gap[t1])
    m_star = float(props.mass[0]) / 2.0
    expected = math.pi * math.sqrt(m_star / k)
    assert abs((t_out - t_in) / expected - 1.0) < 0.05, (t_out - t_in, expected)


def test_lubrication_deceleration_follows_the_analytic_law():
    """A sphere pushed toward a fixed one by a constant force F: the gap δ(t) in δ₀ < δ < δ_d against an
    independent integration of m δ'' = −F − kⁿ(1/δ − 1/δ_d) δ' (scipy RK45), within 0.5 % of δ_d = Δx."""
    from scipy.integrate import solve_ivp

    d, density, nu, force, v0, steps = 8.0, 3.0, 0.05, 1e-3, 0.01, 600
    props = ParticleProperties.create([SPHERE, SPHERE], d, density=density, fixed=[False, True], dtype=F64)
    ps = ParticleState.create([[10.0, 16, 16], [10.0 + d + 1.0, 16, 16]], velocity=[[v0, 0, 0], [0, 0, 0]],
                              dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.0, viscosity=nu, dtype=F64)
    m = float(props.mass[0])
    g = force / ((density - 1.0) * float(props.volume[0]))  # net gravity gives the constant force along +x
    config, params, state = dry_simulation((40, 32, 32), props, ps, cp, gravity=(g, 0.0, 0.0), precision="float64",
                                           friction=False)
    _, (x, _, _) = _run(config, params, state, steps)
    gap = np.asarray(x[:, 1, 0] - x[:, 0, 0]) - d
    k_lub = 6 * math.pi * nu * (d / 4) ** 2  # 6πρν a*², a* = r/2 for equal spheres

    def rhs(t, y):
        delta, ddot = y
        lub = k_lub * (1.0 / max(delta, 0.1) - 1.0) * ddot if delta < 1.0 else 0.0
        return [ddot, (-force - lub) / m]

    sol = solve_ivp(rhs, (0.0, steps - 1.0), [gap[0], gap[1] - gap[0]], rtol=1e-10, atol=1e-12,
                    t_eval=np.arange(float(steps)))
    window = (gap > 0.1) & (sol.y[0] > 0.1)
    assert window.sum() > 80
    assert np.max(np.abs(gap[window] - sol.y[0][window])) < 0.005
    assert gap[window][-1] < 0.15  # it really went through the lubrication range down to contact


def test_lubrication_coefficient_of_sphere_cylinder_pairs_uses_the_cylinder_diameter():
    """Spheres (d = 4) approaching the end face and the side of a fixed cylinder (d_c = 8, ℓ = 6) at
    δ = 0.5 feel kⁿ(1/δ − 1/δ_d)|Δuⁿ| with the paper's kⁿ = (3/8)πρν d_c² (docs/design.md §2), a sphere of d = 8
    the harmonic sphere–sphere value 6πρν (a₁a₂/(a₁ + a₂))²; two cylinders take the larger diameter."""
    from jaxbed.contacts.laws import lubrication_radius

    nu, v, gap = 0.05, 0.01, 0.5
    props = ParticleProperties.create([CYLINDER, SPHERE, SPHERE, SPHERE, SPHERE], [8.0, 4.0, 4.0, 8.0, 4.0],
                                      [6.0, 0.0, 0.0, 0.0, 0.0], density=2.0, fixed=[True, False, False, True, False],
                                      dtype=F64)
    ps = ParticleState.create([[16.0, 16.0, 10.0], [16.0, 16.0, 13.0 + 2.0 + gap], [16.0 + 4.0 + 2.0 + gap, 16.0, 10.0],
                               [30.0, 16.0, 24.0], [30.0 - 4.0 - 2.0 - gap, 16.0, 24.0]],
                              velocity=[[0, 0, 0], [0, 0, -v], [-v, 0, 0], [0, 0, 0], [v, 0, 0]], dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.0, viscosity=nu, dtype=F64)
    config, params, state = dry_simulation((40, 32, 32), props, ps, cp, precision="float64", friction=False)
    f, _, _ = contact_loads(state.particles, params.particles, params.contacts, state.contacts, config.contacts)
    f = np.asarray(f)
    law = (1.0 / gap - 1.0) * v
    paper = 3.0 / 8.0 * math.pi * nu * 8.0**2 * law
    np.testing.assert_allclose(f[1], [0.0, 0.0, paper], rtol=1e-10, atol=1e-14)  # end face
    np.testing.assert_allclose(f[2], [paper, 0.0, 0.0], rtol=1e-10, atol=1e-14)  # curved side
    np.testing.assert_allclose(f[4], [-6.0 * math.pi * nu * (2.0 * 4.0 / 6.0) ** 2 * law, 0.0, 0.0], rtol=1e-10)
    np.testing.assert_allclose(f[0] + f[1] + f[2], 0.0, atol=1e-14)  # third law
    np.testing.assert_allclose(float(lubrication_radius(3.0, 4.0, (True, True))), 2.0)  # the larger cylinder, d/4
    np.testing.assert_allclose(float(lubrication_radius(3.0, 4.0, (False, True))), 2.0)
    np.testing.assert_allclose(float(lubrication_radius(3.0, 6.0, (False, False))), 2.0)
    np.testing.assert_allclose(float(lubrication_radius(3.0, 6.0)), 2.0)


# ---- friction ----------------------------------------------------------------------------------------


def _sphere_on_incline(mu, theta_deg, steps, d=8.0, density=2.0, k=1.2):
    theta = math.radians(theta_deg)
    g = 2.5e-4
    props = ParticleProperties.create([SPHERE], d, density=density, dtype=F64)
    weight = (density - 1.0) * float(props.volume[0]) * g * math.cos(theta)
    z0 = 0.5 * d + 0.1 - weight / k  # resting compression of the wall spring
    ps = ParticleState.create([[10.0, 8.0, z0]], dtype=F64)
    cp = ContactParams.create(stiffness=k, friction=mu, dtype=F64)
    config, params, state = dry_simulation((64, 16, 24), props, ps, cp, gravity=(g * math.sin(theta), 0.0,
                                           -g * math.cos(theta)), precision="float64", lubrication=False)
    final, (x, u, w) = _run(config, params, state, steps)
    g_eff = g * (density - 1.0) / density
    return np.asarray(u)[:, 0], np.asarray(w)[:, 0], g_eff, theta


@pytest.mark.parametrize("mu", [0.15, 0.25, 0.5])
def test_sphere_on_incline_rolls_below_and_slides_above_the_threshold(mu):
    threshold = math.degrees(math.atan(3.5 * mu))
    for theta_deg in (0.8 * threshold, min(1.25 * threshold, 80.0)):
        u, w, g_eff, theta = _sphere_on_incline(mu, theta_deg, 1500)
        a = np.polyfit(np.arange(500, 1500), u[500:1500, 0], 1)[0]
        # velocity of the contact point, u + ω × (−r e_z): u_x − r ω_y. Without damping the tangential
        # spring keeps oscillating (period 2π√(m/(3.5 k_t)) ≈ 71 steps), so it is averaged over 10 periods.
        slip = np.mean(u[790:1500, 0] - 4.0 * w[790:1500, 1])
        speed = np.mean(u[790:1500, 0])
        if theta_deg < threshold:
            assert abs(a / (5.0 / 7.0 * g_eff * math.sin(theta)) - 1.0) < 0.02
            assert abs(slip) < 0.01 * speed  # rolling without slip
        else:
            expected = g_eff * (math.sin(theta) - mu * math.cos(theta))
            assert abs(a / expected - 1.0) < 0.02
            assert slip > 0.1 * speed


def _sphere_hits_wall(tans, mu=0.092, speed=0.01, d=8.0, steps=300):
    """Post-impact (velocity, ω) of a sphere hitting the wall z = 0 at angles arctan(tans) from the normal."""
    props = ParticleProperties.create([SPHERE], d, density=2.0, dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=mu, dtype=F64)
    ps = ParticleState.create([[10.0, 8.0, 0.5 * d + 0.3]], dtype=F64)
    config, params, state = dry_simulation((32, 16, 24), props, ps, cp, precision="float64", lubrication=False)

    def one(t):
        th = jnp.arctan(t)
        v = jnp.stack([speed * jnp.sin(th), 0.0, -speed * jnp.cos(th)])[None]
        s = eqx_set(state, lambda s: s.particles.velocity, v)
        s = jax.lax.fori_loop(0, steps, lambda _, s: step(s, params, config), s)
        return s.particles.velocity[0], s.particles.omega[0]

    v, w = jax.jit(jax.vmap(one))(jnp.asarray(tans))
    return np.asarray(v), np.asarray(w)


def eqx_set(tree, where, value):
    import equinox as eqx

    return eqx.tree_at(where, tree, value)


def test_oblique_impact_chung_ooi_test4():
    """Chung & Ooi (2011) test 4 (μ = 0.092), with the model's e = 1: beyond the rigid-body gross-sliding
    threshold tan θ > 3.5μ(1 + e) = 0.644 the tangential velocity drops by μ(1+e)v_n and ωR = 2.5μ(1+e)v_n
    (within 1 %); clearly below it the contact sticks for part of the impact and the tangential impulse is
    smaller. The tangential spring moves the onset of the full sliding impulse below the rigid threshold (to
    tan θ ≈ 0.55 here, recorded in benchmarks/RESULTS.md): compliant tangential contacts can reverse the
    contact-point velocity and still end at the Coulomb limit."""
    mu, speed, r = 0.092, 0.01, 4.0
    tans = np.array([0.2, 0.3, 0.7, 1.0, 2.0])
    v, w = _sphere_hits_wall(tans, mu, speed)
    vn = speed * np.cos(np.arctan(tans))
    impulse = (speed * np.sin(np.arctan(tans)) - v[:, 0]) / (mu * 2 * vn)
    spin = w[:, 1] * r / (2.5 * mu * 2 * vn)
    np.testing.assert_allclose(v[:, 2] / vn, 1.0, atol=2e-3)  # e = 1 normal restitution
    above = tans > 3.5 * mu * 2
    np.testing.assert_allclose(impulse[above], 1.0, rtol=0.01)
    np.testing.assert_allclose(spin[above], 1.0, rtol=0.01)
    assert np.all(impulse[tans <= 0.3] < 0.8) and np.all(spin[tans <= 0.3] < 0.8)


# ---- assembly, history, overflow -----------------------------------------------------------------------


def test_newtons_third_law_for_a_dense_mixed_configuration():
    rng = np.random.default_rng(3)
    n = 60
    kinds = np.where(np.arange(n) % 4 == 0, CYLINDER, SPHERE)
    props = ParticleProperties.create(kinds, 3.0, np.where(kinds == CYLINDER, 4.0, 0.0), density=1.5,
                                      group=np.arange(n) % 2, dtype=F64)
    x = rng.uniform(2.0, 14.0, (n, 3))  # dense: many overlaps and lubrication pairs
    ps = ParticleState.create(x, quaternion=rng.normal(size=(n, 4)), velocity=rng.normal(0, 0.01, (n, 3)),
                              omega=rng.normal(0, 0.01, (n, 3)), dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=[[0.25, 0.4], [0.4, 0.15]], n_groups=2, viscosity=0.05,
                              dtype=F64)
    config, params, state = dry_simulation((16, 16, 16), props, ps, cp, boundaries=(FreeSlip(),) * 3,
                                           precision="float64", walls=())
    # a few steps first so that the tangential springs are loaded
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 5, lambda _, s: step(s, params, config), s))(state)
    force, torque, _ = contact_loads(s.particles, props, params.contacts, s.contacts, config.contacts)
    total_torque = torque + jnp.cross(s.particles.position, force)
    scale = float(jnp.max(jnp.abs(force)))
    assert scale > 1e-3 and int(s.contacts.pairs.count) > 50
    assert float(jnp.max(jnp.abs(force.sum(0)))) < 1e-12 * n * scale
    assert float(jnp.max(jnp.abs(total_torque.sum(0)))) < 1e-12 * n * scale * 16


def test_fixed_pairs_are_left_out_and_free_bodies_feel_the_same_loads():
    """Half of a dense random mixed configuration fixed: no pair of two fixed bodies is listed, every
    other pair is, and the contact loads on the free bodies equal those with all pairs (round-off)."""
    rng = np.random.default_rng(5)
    n = 40
    kinds = np.where(np.arange(n) % 4 == 0, CYLINDER, SPHERE)
    fixed = np.arange(n) % 2 == 0
    x = rng.uniform(2.0, 14.0, (n, 3))
    ps = ParticleState.create(x, quaternion=rng.normal(size=(n, 4)), velocity=rng.normal(0, 0.01, (n, 3)), dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.3, viscosity=0.05, dtype=F64)
    loads = {}
    for name, fix in (("all", np.zeros(n, bool)), ("half", fixed)):
        props = ParticleProperties.create(kinds, 3.0, np.where(kinds == CYLINDER, 4.0, 0.0), density=1.5,
                                          fixed=fix, dtype=F64)
        config, params, state = dry_simulation((16, 16, 16), props, ps, cp, boundaries=(FreeSlip(),) * 3,
                                               precision="float64", walls=())
        pairs = state.contacts.pairs
        count = int(pairs.count)
        i, j = np.asarray(pairs.i)[:count], np.asarray(pairs.j)[:count]
        loads[name] = (set(zip(i.tolist(), j.tolist())),
                       contact_loads(state.particles, props, params.contacts, state.contacts, config.contacts)[:2])
    every, listed = loads["all"][0], loads["half"][0]
    assert listed == {(a, b) for a, b in every if not (fixed[a] and fixed[b])}
    assert len(listed) < len(every)
    free = ~fixed
    for full, part in zip(loads["all"][1], loads["half"][1]):
        np.testing.assert_allclose(np.asarray(part)[free], np.asarray(full)[free], rtol=1e-12, atol=1e-15)


def test_static_friction_survives_neighbour_rebuilds():
    """An upright cylinder on four fixed spheres under gravity tilted by tan θ = 0.25 < μ = 0.5 is first
    settled with velocity damping; then, undamped, it stays put while a fast neutrally buoyant sphere far
    away forces a pair-list rebuild every other step (the springs holding it are carried by key)."""
    tilt, g = 0.25, 1e-4
    spheres = [[16.0 + a, 12.0 + b, 2.0] for a in (-2.2, 2.2) for b in (-2.2, 2.2)]
    props = ParticleProperties.create([CYLINDER] + [SPHERE] * 5, [8.0] + [4.0] * 5, [6.0] + [0.0] * 5,
                                      density=[2.0] + [1.5] * 4 + [1.0], fixed=[False] + [True] * 4 + [False],
                                      dtype=F64)
    ps = ParticleState.create([[16.0, 12.0, 7.07]] + spheres + [[4.0, 4.0, 20.0]], dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.5, damping=0.02, dtype=F64)
    gravity = (g * tilt / math.hypot(1, tilt), 0.0, -g / math.hypot(1, tilt))
    config, params, state = dry_simulation((32, 24, 28), props, ps, cp, gravity=gravity, precision="float64",
                                           lubrication=False)
    settled, _ = _run(config, params, state, 10, every=100)
    undamped = eqx_set(params, lambda p: p.contacts.damping, jnp.asarray(0.0))
    launched = eqx_set(settled, lambda s: s.particles.velocity, settled.particles.velocity.at[5].set(
        jnp.array([0.3, 0.0, 0.0])))
    final, (x, _, _) = _run(config, undamped, launched, 20, every=100)
    assert int(final.contacts.rebuilds) - int(settled.contacts.rebuilds) >= 500
    drift = np.abs(np.asarray(x[-1, 0]) - np.asarray(settled.particles.position[0]))
    assert np.max(drift) < 1e-4, drift  # held by static friction (springs reset at each rebuild: drift ≈ 4)
    held = np.asarray(final.contacts.spring)[np.asarray(final.contacts.pairs.i) == 0]
    assert np.sum(np.linalg.norm(held, axis=-1) > 1e-4) >= 2  # loaded springs carried across the rebuilds


def test_overflow_reallocates_and_reruns():
    from jaxbed.contacts import run_chunk
    from jaxbed.rollout import advance

    rng = np.random.default_rng(5)
    n = 80
    props = ParticleProperties.create([SPHERE] * n, 2.0, density=1.5, dtype=F64)
    x = rng.uniform(1.0, 11.0, (n, 3))
    ps = ParticleState.create(x, velocity=rng.normal(0, 0.01, (n, 3)), dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.3, dtype=F64)
    config, params, state = dry_simulation((12, 12, 12), props, ps, cp, precision="float64", capacity=8)
    assert bool(state.contacts.pairs.overflow)
    chunk = lambda s, p, c: (advance(s, p, c, 10), None)  # noqa: E731
    config2, final, _ = run_chunk(jax.jit(chunk, static_argnums=2), state, params, config)
    assert config2.contacts.grid.capacity > 8 and not bool(final.contacts.pairs.overflow)
    assert int(final.contacts.pairs.count) <= config2.contacts.grid.capacity


# ---- gradients ---------------------------------------------------------------------------------------


def _check_gradient(loss, x0, h, rtol):
    """jax.grad, jax.jvp and a central finite difference of a scalar loss agree (float64)."""
    g = float(jax.grad(loss)(x0))
    _, t = jax.jvp(loss, (x0,), (jnp.ones_like(x0),))
    fd = float((loss(x0 + h) - loss(x0 - h)) / (2 * h))
    assert np.isfinite(g) and abs(fd) > 0
    assert abs(g - float(t)) <= 1e-10 * abs(fd)
    assert abs(g - fd) <= rtol * abs(fd), (g, fd)


def test_gradient_of_sliding_distance_with_respect_to_friction():
    mu0, theta = 0.15, math.radians(40.0)  # tan θ = 0.84 > 3.5 μ: sliding
    g = 2.5e-4
    props = ParticleProperties.create([SPHERE], 8.0, density=2.0, dtype=F64)
    weight = float(props.volume[0]) * g * math.cos(theta)
    ps = ParticleState.create([[10.0, 8.0, 4.1 - weight / 1.2]], dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=mu0, dtype=F64)
    config, params, state = dry_simulation((64, 16, 24), props, ps, cp, precision="float64", lubrication=False,
                                           gravity=(g * math.sin(theta), 0.0, -g * math.cos(theta)))

    @jax.jit
    def distance(mu):
        p = eqx_set(params, lambda p: p.contacts.friction, jnp.reshape(mu, (1, 1)))
        p = eqx_set(p, lambda p: p.contacts.wall_friction, jnp.reshape(mu, (1,)))
        s = jax.lax.fori_loop(0, 400, lambda _, s: step(s, p, config), state)
        return s.particles.position[0, 0] - state.particles.position[0, 0]

    _check_gradient(distance, jnp.asarray(mu0), 1e-6, 1e-5)


def test_gradient_of_rebound_velocity_with_respect_to_stiffness():
    """Head-on collision with lubrication (dry, ν = 0.02): the rebound speed depends on k through the time
    spent at the lubrication floor δ_min = δ₀ while the spring is compressed."""
    props, (config, params, state) = _two_spheres(0.01, lubrication=True, nu=0.02)

    @jax.jit
    def rebound(k):
        p = eqx_set(params, lambda p: p.contacts.stiffness, k)
        p = eqx_set(p, lambda p: p.contacts.tangential_stiffness, k)
        s = jax.lax.fori_loop(0, 150, lambda _, s: step(s, p, config), state)  # contact ends by step ≈ 80
        return s.particles.velocity[1, 0] - s.particles.velocity[0, 0]

    _check_gradient(rebound, jnp.asarray(1.2), 1e-6, 1e-5)
    assert float(rebound(1.2)) > 0  # it did rebound


def test_smoothed_coulomb_limit_recovers_the_hard_law_and_is_differentiable():
    from jaxbed.contacts.laws import coulomb_limit

    s = jnp.array([[0.3, 0.4, 0.0], [0.03, 0.04, 0.0], [0.0, 0.0, 0.0]])  # |s| = 0.5, 0.05, 0
    limit = jnp.asarray(0.1)
    hard = coulomb_limit(s, limit, jnp.asarray(0.0))
    np.testing.assert_allclose(np.linalg.norm(hard, axis=-1), [0.1, 0.05, 0.0], rtol=1e-12)
    np.testing.assert_array_equal(coulomb_limit(s, limit, jnp.asarray(0.0), smooth=False), hard)
    errors = [float(jnp.max(jnp.abs(coulomb_limit(s, limit, jnp.asarray(w)) - hard))) for w in (0.3, 0.1, 0.03)]
    assert max(errors) < 1e-6 * 0.1  # far from the knee (x = 0.5, 5) the smoothed law is the hard one
    # |g(x) − min(x, 1)| ≤ w (1 − tanh 1) L, the largest gap at x = 1
    mags = jnp.linspace(0.0, 0.3, 3001)[:, None] * jnp.array([[0.6, 0.8, 0.0]])
    for w in (0.3, 0.1, 0.03):
        gap = jnp.abs(_length(coulomb_limit(mags, limit, jnp.asarray(w))) - jnp.minimum(_length(mags), limit))
        assert float(jnp.max(gap)) <= w * (1.0 - math.tanh(1.0)) * 0.1 * (1 + 1e-9)
        assert math.isclose(float(jnp.max(gap)), w * (1.0 - math.tanh(1.0)) * 0.1, rel_tol=1e-3)
    grad = jax.grad(lambda w, lim: jnp.sum(coulomb_limit(s, lim, w) ** 2), argnums=(0, 1))(jnp.asarray(0.1), limit)
    assert all(np.isfinite(float(g)) for g in grad)
    g0 = jax.grad(lambda lim: jnp.sum(coulomb_limit(s, lim, jnp.asarray(0.1))))(jnp.asarray(0.0))
    assert np.isfinite(float(g0))  # no NaN at a zero limit (contact just opening)


def test_smoothed_coulomb_limit_keeps_a_stuck_spring_below_the_knee():
    """Applied every step to a contact without relative motion, the smoothed law leaves a spring below
    (1 − w)L unchanged — no creep of stuck contacts — and lets one above it relax no further than (1 − w)L;
    g(x) = |s|/L is C¹ at the knee (one-sided slopes 1) and saturates at L."""
    from jaxbed.contacts.laws import coulomb_limit

    limit, w = jnp.asarray(1.0), jnp.asarray(0.1)
    relax = jax.jit(lambda s: jax.lax.fori_loop(0, 1000, lambda _, s: coulomb_limit(s, limit, w), s))
    below = jnp.array([[0.0, 0.89, 0.0]])
    np.testing.assert_array_equal(relax(below), below)
    above = float(_length(relax(jnp.array([[0.0, 0.99, 0.0]])))[0])
    assert 0.9 <= above < 0.99
    g = lambda x: float(_length(coulomb_limit(jnp.array([[x, 0.0, 0.0]]), limit, w))[0])  # noqa: E731
    h = 1e-6
    assert math.isclose((g(0.9 + h) - g(0.9)) / h, 1.0, rel_tol=1e-4)
    assert math.isclose((g(0.9) - g(0.9 - h)) / h, 1.0, rel_tol=1e-9)
    assert 0.999 < g(2.0) < 1.0 and g(1e6) == 1.0


def test_smoothed_spring_onset_recovers_the_hard_law_and_has_no_kink():
    """w·softplus((δ₀ − δ)/w) differs from max(δ₀ − δ, 0) by at most w ln 2, and its slope in δ is
    continuous at δ₀ (the hard law jumps from −k to 0 there)."""
    from jaxbed.contacts.laws import spring_force

    gaps = jnp.linspace(-0.2, 0.6, 161, dtype=F64)
    normal = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 1.0], F64), (161, 3))
    hard = spring_force(gaps, normal, ContactParams.create(1.2, dtype=F64))[1]
    errors = []
    for w in (0.04, 0.01, 0.0025):
        cp = ContactParams.create(1.2, contact_width=w, dtype=F64)
        smooth = spring_force(gaps, normal, cp, smooth=True)[1]
        errors.append(float(jnp.max(jnp.abs(smooth - hard))))
        assert errors[-1] <= 1.2 * w * math.log(2.0) * (1 + 1e-9)
        slope = jax.vmap(jax.grad(lambda g: spring_force(g, normal[0], cp, smooth=True)[1]))
        d = np.asarray(slope(jnp.asarray([0.1 - 1e-9, 0.1 + 1e-9], F64)))
        assert abs(d[0] - d[1]) < 1e-6 and math.isclose(d[0], -0.6, rel_tol=1e-6)  # −k/2 at δ₀
    assert errors[0] > errors[1] > errors[2]
    with pytest.raises(ValueError, match="contact_width"):
        ContactParams.create(1.2, contact_width=0.2)


def test_smoothed_onset_collision_rebounds_and_differentiates():
    """Head-on collision (no lubrication, e = 1 for the hard law) with contact_width = 0.01: the rebound
    speed stays within 1 % of the approach speed, and d(separation after 300 steps)/dk — through the
    contact time π√(m*/k) — matches finite differences."""
    from jaxbed.system import dry_simulation as dry

    props = ParticleProperties.create([SPHERE, SPHERE], 8.0, density=2.0, dtype=F64)
    ps = ParticleState.create([[12.0, 16.0, 16.0], [20.5, 16.0, 16.0]], velocity=[[0.01, 0, 0], [-0.01, 0, 0]],
                              dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.0, contact_width=0.01, dtype=F64)
    config, params, state = dry((40, 32, 32), props, ps, cp, precision="float64", lubrication=False,
                                friction=False)
    assert config.contacts.smooth_contact

    def final(k):
        p = eqx_set(params, lambda p: p.contacts.stiffness, k)
        return jax.lax.fori_loop(0, 300, lambda _, s: step(s, p, config), state).particles

    out = jax.jit(final)(jnp.asarray(1.2))
    assert abs(float(out.velocity[1, 0] - out.velocity[0, 0]) / 0.02 - 1) < 0.01
    separation = jax.jit(lambda k: (lambda q: q.position[1, 0] - q.position[0, 0])(final(k)))
    _check_gradient(separation, jnp.asarray(1.2), 1e-6, 1e-5)


def test_pair_list_with_a_big_body_matches_brute_force():
    """One long cylinder among small spheres: left out of the cells and tested against every body."""
    rng = np.random.default_rng(7)
    n, lengths = 300, (24.0, 24.0, 40.0)
    kinds = [SPHERE] * (n - 1) + [CYLINDER]
    props = ParticleProperties.create(kinds, [2.0] * (n - 1) + [4.0], [0.0] * (n - 1) + [16.0], dtype=F64)
    x = rng.uniform(0.0, 1.0, (n, 3)) * np.array(lengths)
    from jaxbed.contacts import ContactConfig, bounding_radius

    cc = ContactConfig.create(props, lengths, (True, True, False), skin=0.5, reach=1.0)
    assert cc.grid.big == (n - 1,) and cc.grid.cells[0] >= 6
    pairs = build_pairs(jnp.asarray(x), bounding_radius(props), cc.grid)
    radius = np.asarray(bounding_radius(props))
    d = x[None, :, :] - x[:, None, :]
    for a in range(2):
        d[..., a] -= lengths[a] * np.round(d[..., a] / lengths[a])
    close = np.linalg.norm(d, axis=-1) < radius[:, None] + radius[None, :] + 1.5
    expect = {(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(close, 1)))}
    valid = np.asarray(pairs.valid)
    got = set(zip(np.asarray(pairs.i)[valid].tolist(), np.asarray(pairs.j)[valid].tolist()))
    assert got == expect and any(j == n - 1 for _, j in got) and not bool(pairs.overflow)


def _bisect_to_gap(gap_of, direction, target, far=40.0, iterations=30):
    """The position t·direction at which gap_of(position) (increasing in t) crosses `target`."""
    lo, hi = 0.0, far
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap_of(mid * direction) < target else (lo, mid)
    return hi * direction


def test_large_cylinder_rims_give_the_gap_of_its_full_template():
    """A long cylinder (r = 4, h = 16: 2522 markers) against a short one (r = h = 3: 469) at 40 random
    relative poses with gaps in [−0.2, 0.3]: the long one's two rims alone (84 markers) give the gap of its
    full template within 0.02 cells (a fifth of δ₀ = 0.1) and never below it — its faces are found by the
    short body's markers inside it."""
    from jaxbed.contacts import geometry as geo
    from jaxbed.particles import quaternion as quat

    full = jnp.asarray(geo.cylinder_contact_markers(4.0, 16.0))
    rims = jnp.asarray(geo.cylinder_rim_markers(4.0, 16.0))
    short = jnp.asarray(geo.cylinder_contact_markers(3.0, 3.0))
    assert rims.shape == (84, 3) and full.shape[0] == 2522
    np.testing.assert_allclose(np.abs(np.asarray(rims[:, 2])), 16.0)
    np.testing.assert_allclose(np.hypot(rims[:, 0], rims[:, 1]), 4.0)
    gap = jax.jit(lambda q1, x2, q2, m1: geo.cylinder_cylinder(jnp.zeros(3, F64), q1, 4.0, 16.0, x2, q2, 3.0, 3.0,
                                                               m1, short, 0.6)[0])
    rng = np.random.default_rng(0)
    excess = []
    for _ in range(40):
        q1, q2 = (quat.normalize(jnp.asarray(rng.normal(size=4))) for _ in range(2))
        d = rng.normal(size=3)
        x2 = _bisect_to_gap(lambda x: float(gap(q1, jnp.asarray(x), q2, full)), d / np.linalg.norm(d),
                            rng.uniform(-0.2, 0.3))
        excess.append(float(gap(q1, jnp.asarray(x2), q2, rims)) - float(gap(q1, jnp.asarray(x2), q2, full)))
    assert min(excess) > -1e-12 and max(excess) < 0.02


def test_templates_of_unequal_cylinders():
    """Equal cylinders keep one full template; a bed of short cylinders with one long cylinder gets the bed's
    full template and the long one's rims, padded (weight 0) to one length; two long ones are refused."""
    from jaxbed.contacts.geometry import cylinder_templates

    equal = ParticleProperties.create([CYLINDER] * 3, 6.0, 6.0, 2.0, dtype=F64)
    markers, weights, shapes = cylinder_templates(equal, 0.6)
    assert markers.shape == (1, 469, 3) and weights.min() == 1.0 and shapes == ((3.0, 3.0),)
    bed = ParticleProperties.create([CYLINDER] * 4 + [SPHERE], [6.0] * 3 + [8.0, 5.0], [6.0] * 3 + [32.0, 0.0], 2.0,
                                    dtype=F64)
    markers, weights, shapes = cylinder_templates(bed, 0.6)
    assert shapes == ((3.0, 3.0), (4.0, 16.0)) and markers.shape == (2, 469, 3)
    assert weights[0].sum() == 469 and weights[1].sum() == 84 and not weights[1, 84:].any()
    np.testing.assert_array_equal(markers[1, 84:], np.broadcast_to(markers[1, 0], (469 - 84, 3)))
    two_long = ParticleProperties.create([CYLINDER] * 5, [6.0] * 3 + [8.0] * 2, [6.0] * 3 + [32.0] * 2, 2.0, dtype=F64)
    with pytest.raises(ValueError, match="more than one cylinder larger"):
        cylinder_templates(two_long, 0.6)


def test_unequal_cylinders_collide_conserving_momentum():
    """A long cylinder (d = 8, ℓ = 32) falling on a short tilted one (d = ℓ = 6) moving up, its rim meeting
    the long one's cap off the axis, without friction or lubrication: they part, linear momentum is kept
    to round-off, and the kinetic energy (translation and rotation) after the impact is 85–100 % of the
    energy before (the linear spring is elastic; the marker-based normal turns during the contact)."""
    from jaxbed.particles import quaternion as quat

    tilt = quat.from_axis_angle(jnp.asarray([1.0, 0.0, 0.0], F64), jnp.asarray(0.3, F64))
    props = ParticleProperties.create([CYLINDER, CYLINDER], [8.0, 6.0], [32.0, 6.0], 2.0, dtype=F64)
    ps = ParticleState.create([[24.0, 16.0, 30.0], [26.5, 16.0, 8.0]],
                              quaternion=jnp.stack([quat.identity((), F64), tilt]),
                              velocity=[[0, 0, -0.01], [0, 0, 0.01]], dtype=F64)
    cp = ContactParams.create(stiffness=1.2, friction=0.0, dtype=F64)
    config, params, state = dry_simulation((48, 32, 48), props, ps, cp, precision="float64", lubrication=False,
                                           friction=False)
    assert config.contacts.cylinder_shapes == ((3.0, 3.0), (4.0, 16.0))
    final, _ = _run(config, params, state, 13, 20)  # contact from step ≈ 105 to ≈ 160
    p = final.particles
    m = np.asarray(props.mass)
    momentum = np.sum(m[:, None] * np.asarray(p.velocity), axis=0)
    np.testing.assert_allclose(momentum, [0.0, 0.0, (m[1] - m[0]) * 0.01], atol=1e-12 * m.sum())
    assert float(p.velocity[1, 2]) < float(p.velocity[0, 2]) < 0  # the short one (below) pushed down faster: parting
    energy = 0.0
    for k, (r, ell) in enumerate(((4.0, 32.0), (3.0, 6.0))):
        inertia = m[k] * np.array([(3 * r * r + ell * ell) / 12] * 2 + [r * r / 2])
        w_body = np.asarray(quat.to_matrix(p.quaternion[k])).T @ np.asarray(p.omega[k])
        energy += 0.5 * m[k] * float(np.sum(np.asarray(p.velocity[k]) ** 2)) + 0.5 * float(np.sum(inertia * w_body**2))
    assert 0.85 < energy / (0.5 * np.sum(m) * 1e-4) < 1.0


@pytest.mark.parametrize("e", [1.0, 0.8, 0.5])
def test_restitution_coefficient_gives_the_analytic_rebound(e):
    """A dry sphere (d = 8, density ratio 2, k = 1.2) hitting a wall at 0.01, and two such spheres head-on:
    the linear spring–dashpot with ζ = −ln e/√(π² + ln² e) rebounds at e times the approach speed — exactly
    for the continuous-time model; the explicit step's error is within 2 % here (the contact lasts ≈ 47–67
    steps). e = 1 (the paper's) compiles no dashpot and rebounds elastically (0.1 %)."""
    import jaxbed
    from jaxbed.contacts import ContactParams
    from jaxbed.particles import SPHERE, ParticleProperties, ParticleState
    from jaxbed.system import dry_simulation

    cp = ContactParams.create(stiffness=1.2, friction=0.0, restitution=e, dtype="float64")
    props = ParticleProperties.create([SPHERE], 8.0, density=2.0, dtype="float64")
    wall = ParticleState.create([[16, 16, 6.1]], velocity=[[0, 0, -0.01]], dtype="float64")
    config, params, state = dry_simulation((32, 32, 32), props, wall, cp, precision="float64")
    assert config.contacts.damped == (e < 1)
    state = jaxbed.run_steps(state, params, config, 700)
    assert float(state.particles.velocity[0, 2]) / 0.01 == pytest.approx(e, rel=0.02 if e < 1 else 1e-3)
    props = ParticleProperties.create([SPHERE, SPHERE], 8.0, density=2.0, dtype="float64")
    pair = ParticleState.create([[10, 16, 16], [20.1, 16, 16]], velocity=[[0.01, 0, 0], [-0.01, 0, 0]], dtype="float64")
    config, params, state = dry_simulation((48, 32, 32), props, pair, cp, precision="float64")
    state = jaxbed.run_steps(state, params, config, 500)
    v = np.asarray(state.particles.velocity[:, 0]) / 0.01
    np.testing.assert_allclose(v, [-e, e], rtol=0.02 if e < 1 else 1e-3)


def test_restitution_is_refused_outside_its_range_and_in_marker_mode():
    from jaxbed.scene import SceneError, load_scene

    with pytest.raises(ValueError, match="restitution = 0.0"):
        ContactParams.create(stiffness=1.0, restitution=0.0)
    base = load_scene("derksen_mini").to_toml()
    with pytest.raises(SceneError, match="contact.restitution = 1.5"):
        load_scene(base, ["contact.restitution=1.5"])
    with pytest.raises(SceneError, match="contact.restitution = 0.5 is invalid: a normal dashpot"):
        load_scene(base, ["contact.restitution=0.5", "contact.mode='marker_pair'"])
    assert load_scene(base, ["contact.restitution=0.5"]).contact.restitution == 0.5
