"""Rigid-body math, the Newton–Euler step and analytic solid fractions (float64, see conftest)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.particles import (
    CYLINDER,
    SPHERE,
    ParticleProperties,
    ParticleState,
    angular_momentum,
    inertia_world,
    integrate,
    kinetic_energy,
    net_gravity_force,
    signed_distance,
    solid_fraction_field,
    solid_fraction_stencil,
    stencil_box,
)
from jaxbed.particles import quaternion as Q

F64 = jnp.float64
step = jax.jit(integrate, static_argnames=("periodic_lengths", "n_iter"))


def _random_quats(n, seed=0):
    return Q.normalize(jnp.asarray(np.random.default_rng(seed).normal(size=(n, 4))))


# ---------------------------------------------------------------- quaternions


def test_rotate_matches_matrix_and_composition():
    rng = np.random.default_rng(1)
    p, q = _random_quats(5, 1), _random_quats(5, 2)
    v = jnp.asarray(rng.normal(size=(5, 3)))

    @jax.jit
    def pairs(p, q, v):
        r = Q.to_matrix(q)
        rv = jnp.array([0.3, -0.2, 0.9])
        qz = Q.from_axis_angle(jnp.array([0.0, 0.0, 2.0]), math.pi / 2)
        return [
            (Q.rotate(q, v), jnp.einsum("nij,nj->ni", r, v)),
            (Q.rotate(Q.multiply(p, q), v), Q.rotate(p, Q.rotate(q, v))),
            (Q.rotate(Q.conjugate(q), Q.rotate(q, v)), v),
            (jnp.einsum("nij,nkj->nik", r, r), jnp.broadcast_to(jnp.eye(3), (5, 3, 3))),
            # a right-handed quarter turn about z takes x to y
            (Q.rotate(qz, jnp.array([1.0, 0.0, 0.0])), jnp.array([0.0, 1.0, 0.0])),
            # exp map and Cayley map agree with axis-angle (Cayley angle 2 atan(θ/2))
            (Q.from_rotation_vector(rv), Q.from_axis_angle(rv, jnp.linalg.norm(rv))),
            (Q.from_cayley(rv), Q.from_axis_angle(rv, 2 * jnp.arctan(0.5 * jnp.linalg.norm(rv)))),
        ]

    for actual, expect in pairs(p, q, v):
        np.testing.assert_allclose(actual, expect, atol=1e-14)


def test_orientation_integration_norm_and_exactness():
    omega = jnp.array([[0.01, -0.02, 0.005], [0.0, 0.0, 0.0], [1e-5, 0.0, 0.0]])
    q0 = _random_quats(3, 3)
    q = jax.jit(lambda q: jax.lax.fori_loop(0, 10_000, lambda _, q: Q.integrate_orientation(q, omega, 1.0), q))(q0)
    np.testing.assert_allclose(jnp.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    # constant ω: exact rotation by |ω| t about ω, applied in the world frame
    expect = Q.multiply(Q.from_axis_angle(omega, 1e4 * jnp.linalg.norm(omega, axis=-1)), q0)
    np.testing.assert_allclose(Q.to_matrix(q), Q.to_matrix(expect), atol=1e-9)


def test_orientation_gradient_at_zero_omega():
    q0 = _random_quats(1, 4)[0]
    v = jnp.array([0.3, 0.1, -0.7])

    def loss(omega):
        q = Q.integrate_orientation(q0, omega, 1.0)
        return jnp.sum(Q.rotate(q, v) ** 2 * jnp.arange(1.0, 4.0))

    g = jax.jit(jax.grad(loss))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    # d/dω of R(exp(ω)) v at 0 is −[R v]×: compare with central differences
    eps = 1e-6
    fd = jax.jit(jax.vmap(lambda e: (loss(eps * e) - loss(-eps * e)) / (2 * eps)))(jnp.eye(3))
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
    assert np.all(np.isfinite(jax.jit(jax.grad(lambda a: jnp.sum(Q.from_cayley(a))))(jnp.zeros(3))))


# ---------------------------------------------------------------- inertia


def _grid_inertia(inside, h, extent):
    """Inertia tensor (per unit density) of the points of a midpoint grid satisfying `inside`."""
    ax = np.arange(-extent + h / 2, extent, h)
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
    p = np.stack([x, y, z], -1)[inside(x, y, z)]
    m = len(p) * h**3
    r2 = np.sum(p * p, -1)
    tensor = (np.sum(r2) * np.eye(3) - p.T @ p) * h**3
    return m, tensor


def test_cylinder_and_sphere_inertia_against_grid_integration():
    d, ell = 2.0, 5.0
    q = _random_quats(1, 5)
    rb = np.asarray(Q.to_matrix(q))[0]
    # tilted cylinder: a world point p is inside iff the body point Rᵀp is
    def in_cyl(x, y, z):
        b = np.einsum("ji,...j->...i", rb, np.stack([x, y, z], -1))
        return (b[..., 0] ** 2 + b[..., 1] ** 2 <= 1.0) & (np.abs(b[..., 2]) <= ell / 2)

    vol, tensor = _grid_inertia(in_cyl, 0.05, 2.8)
    props = ParticleProperties.create([CYLINDER], d, ell, density=1.0, dtype=F64)
    np.testing.assert_allclose(vol, props.volume[0], rtol=0.01)
    expect = np.asarray(inertia_world(q, props.inertia_body))[0]
    np.testing.assert_allclose(tensor, expect, rtol=0.0, atol=0.01 * np.max(expect))
    np.testing.assert_allclose(np.linalg.eigvalsh(tensor), np.sort(np.asarray(props.inertia_body[0])), rtol=0.01)

    vol, tensor = _grid_inertia(lambda x, y, z: x * x + y * y + z * z <= 1.0, 0.04, 1.0)
    props = ParticleProperties.create([SPHERE], 2.0, density=2.0, dtype=F64)
    np.testing.assert_allclose(2.0 * np.diag(tensor), props.inertia_body[0], rtol=0.01)
    np.testing.assert_allclose(props.mass[0], 2.0 * 4.0 / 3.0 * math.pi, rtol=1e-14)


# ---------------------------------------------------------------- integration


def _torque_free_run(props, state, steps):
    zero = jnp.zeros_like(state.omega)

    def body(s, _):
        s = integrate(s, props, zero, zero)
        return s, (angular_momentum(s, props), kinetic_energy(s, props)[1], s.omega, s.quaternion)

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(state)


def test_torque_free_cylinder_conserves_momentum_and_energy():
    d, ell = 2.0, 8.0  # ℓ/d = 4
    props = ParticleProperties.create([CYLINDER], d, ell, density=1.5, dtype=F64)
    w0 = jnp.array([[0.01, 0.004, 0.007]])
    state = ParticleState.create([[0.0, 0.0, 0.0]], omega=w0, dtype=F64)
    steps = 10_000
    _, (lw, energy, omega, q) = _torque_free_run(props, state, steps)
    l0 = angular_momentum(state, props)[0]
    e0 = kinetic_energy(state, props)[1][0]
    assert float(jnp.max(jnp.linalg.norm(lw[:, 0] - l0, axis=-1)) / jnp.linalg.norm(l0)) < 1e-6
    assert float(jnp.max(jnp.abs(energy[:, 0] - e0)) / e0) < 1e-6
    np.testing.assert_allclose(jnp.linalg.norm(q[:, 0], axis=-1), 1.0, atol=1e-12)
    # non-trivial motion: ω turns by more than 0.5 rad in the world frame
    cosang = omega[:, 0] @ w0[0] / (jnp.linalg.norm(omega[:, 0], axis=-1) * jnp.linalg.norm(w0))
    assert float(jnp.min(cosang)) < math.cos(0.5)
    # axisymmetric free body (Euler–Poinsot): the axis precesses about L at rate |L|/I_⊥
    i_perp = float(props.inertia_body[0, 0])
    l0 = np.asarray(l0)
    angle = np.linalg.norm(l0) / i_perp * np.arange(1, steps + 1)
    n = l0 / np.linalg.norm(l0)
    z = np.array([0.0, 0.0, 1.0])  # Rodrigues: rotate the initial axis z about n
    axis_exact = (z * np.cos(angle)[:, None] + np.cross(n, z) * np.sin(angle)[:, None]
                  + np.outer(1 - np.cos(angle), n * (n @ z)))
    axis = np.asarray(Q.to_matrix(q[:, 0]))[:, :, 2]
    assert np.max(np.linalg.norm(axis - axis_exact, axis=-1)) < 1e-2  # second-order phase error, ~2e-3 here


def test_constant_force_and_fixed_particles():
    props = ParticleProperties.create([SPHERE, CYLINDER, SPHERE], [4.0, 2.0, 3.0], [0.0, 6.0, 0.0],
                                      density=[1.1, 2.0, 1.5], fixed=[False, False, True], dtype=F64)
    x0 = jnp.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
    state = ParticleState.create(x0, quaternion=_random_quats(3, 6), velocity=[[0.01, 0, 0], [0, 0, 0], [0.3, 0, 0]],
                                 omega=[[0, 0, 0], [0, 0, 0], [0.1, 0, 0]], dtype=F64)
    force = jnp.array([[1.0, -2.0, 0.5], [0.0, 3.0, 1.0], [5.0, 5.0, 5.0]])
    torque = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    steps = 50
    s = jax.jit(lambda s: jax.lax.fori_loop(0, steps, lambda _, s: integrate(s, props, force, torque), s))(state)
    m = props.mass[:2, None]
    v_expect = state.velocity[:2] + force[:2] * steps / m
    np.testing.assert_allclose(s.velocity[:2], v_expect, rtol=1e-12)
    # leapfrog, x_n = x_0 + Σ_{k=1}^{n} v_k: the discrete sum a n(n+1)/2 (the velocity lives at half steps)
    x_expect = x0[:2] + state.velocity[:2] * steps + 0.5 * force[:2] / m * steps * (steps + 1)
    np.testing.assert_allclose(s.position[:2], x_expect, rtol=1e-12)
    np.testing.assert_array_equal(s.position[2], x0[2])
    np.testing.assert_array_equal(s.quaternion[2], state.quaternion[2])
    np.testing.assert_array_equal(s.velocity[2], 0.0)
    np.testing.assert_array_equal(s.omega[2], 0.0)


def test_constant_torque_on_sphere_spins_up_linearly():
    props = ParticleProperties.create([SPHERE], 4.0, density=1.1, dtype=F64)
    state = ParticleState.create([[0.0, 0.0, 0.0]], dtype=F64)
    torque = jnp.array([[0.0, 0.0, 0.5]])
    s = jax.lax.fori_loop(0, 20, lambda _, s: step(s, props, jnp.zeros((1, 3)), torque), state)
    np.testing.assert_allclose(s.omega[0], [0.0, 0.0, 0.5 * 20 / props.inertia_body[0, 2]], rtol=1e-12, atol=1e-15)


def test_periodic_wrap_of_positions():
    props = ParticleProperties.create([SPHERE, SPHERE], 2.0, dtype=F64)
    state = ParticleState.create([[9.9, 0.05, 9.9], [0.1, 5.0, 5.0]], velocity=[[0.3, -0.2, 0.3], [-0.3, 0.0, 0.0]],
                                 dtype=F64)
    s = step(state, props, jnp.zeros((2, 3)), jnp.zeros((2, 3)), periodic_lengths=(10.0, 12.0, None))
    np.testing.assert_allclose(s.position, [[0.2, 11.85, 10.2], [9.8, 5.0, 5.0]], atol=1e-12)


def test_net_gravity_force():
    props = ParticleProperties.create([SPHERE, CYLINDER], [2.0, 2.0], [0.0, 3.0], density=[1.1, 0.5], dtype=F64)
    f = net_gravity_force(props, jnp.array([0.0, 0.0, -1e-4]))
    np.testing.assert_allclose(f[:, 2], [-0.1 * math.pi * 8 / 6 * 1e-4, 0.5 * math.pi * 3.0 * 1e-4], rtol=1e-12)


def test_jvp_and_grad_through_integrate_are_finite():
    props = ParticleProperties.create([SPHERE, CYLINDER, SPHERE], [4.0, 2.0, 3.0], [0.0, 6.0, 0.0],
                                      fixed=[False, False, True], dtype=F64)
    state = ParticleState.create(jnp.ones((3, 3)), dtype=F64)  # ω = 0 everywhere
    force = jnp.full((3, 3), 0.1)
    torque = jnp.full((3, 3), 0.01)

    def run(state, force, torque):
        def one(_, s):
            return integrate(s, props, force, torque, periodic_lengths=(8.0, None, 8.0))

        return jax.lax.fori_loop(0, 5, one, state)

    tangents = jax.tree_util.tree_map(jnp.ones_like, (state, force, torque))
    out, tan = jax.jit(lambda p, t: jax.jvp(run, p, t))((state, force, torque), tangents)
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves((out, tan)))
    # the fixed particle's pose follows only its own initial pose; its velocity stays zero
    np.testing.assert_array_equal(tan.position[2], 1.0)
    np.testing.assert_array_equal(tan.velocity[2], 0.0)

    def loss(torque):
        s = integrate(state, props, force, torque, periodic_lengths=(8.0, None, 8.0))
        return jnp.sum(s.quaternion * jnp.arange(4.0)) + jnp.sum(s.omega**2)

    g = jax.jit(jax.grad(loss))(jnp.zeros((3, 3)))  # zero torque: ω stays exactly 0
    assert np.all(np.isfinite(g)) and float(jnp.max(jnp.abs(g[:2]))) > 0


# ---------------------------------------------------------------- geometry


def test_signed_distance_sphere_and_cylinder():
    pos = jnp.array([3.0, -1.0, 2.0])
    q = _random_quats(1, 7)[0]
    pts = jnp.array([[3.0, -1.0, 2.0], [6.0, 3.0, 2.0], [3.0, -1.0, 4.5]])
    np.testing.assert_allclose(signed_distance(pts, pos, q, SPHERE, 4.0, 0.0), [-2.0, 3.0, 0.5], atol=1e-14)

    r, ell = 2.0, 10.0
    body = jnp.array([
        [3.0, 0.0, 1.0],  # side: r + 1
        [0.0, 0.0, 6.5],  # cap on the axis: 1.5 beyond h = 5
        [0.0, -1.0, -5.25],  # below the bottom cap inside the radius: 0.25
        [3.0, 4.0, 9.0],  # beyond the edge: ρ = 5, ρ − r = 3, z − h = 4 → 5
        [0.0, 0.0, 0.0],  # centre: −min(r, h)
        [0.5, 0.0, 4.5],  # inside near the cap: −0.5
        [-1.5, 0.0, 0.0],  # inside near the side: −0.5
    ])
    world = pos + Q.rotate(q, body)
    sd = jax.jit(signed_distance)(world, pos, q, CYLINDER, 2 * r, ell)
    np.testing.assert_allclose(sd, [1.0, 1.5, 0.25, 5.0, -2.0, -0.5, -0.5], atol=1e-13)
    # gradient-safe on the axis and at the centre, unit gradient off the axis (world[3])
    g = jax.jit(jax.vmap(jax.grad(signed_distance), (0, None, None, None, None, None)))
    gc = g(jnp.concatenate([world, pos[None]]), pos, q, CYLINDER, 2 * r, ell)
    gs = g(pos[None], pos, q, SPHERE, 4.0, 0.0)
    assert np.all(np.isfinite(gc)) and np.all(np.isfinite(gs))
    np.testing.assert_allclose(jnp.linalg.norm(gc[3]), 1.0, rtol=1e-12)


def _phi(props, position, quaternion, shape, periodic=(True, True, True), box=None):
    box = stencil_box(props) if box is None else box
    f = jax.jit(solid_fraction_stencil, static_argnums=(3, 4, 5, 6))
    return f(jnp.asarray(position, F64), jnp.asarray(quaternion, F64), props, shape, box, 4, periodic)


@pytest.mark.parametrize("kind, d, ell", [(SPHERE, 8.0, 0.0), (SPHERE, 16.0, 0.0), (CYLINDER, 8.0, 32.0)])
def test_solid_fraction_volume_and_bounds(kind, d, ell):
    props = ParticleProperties.create([kind], d, ell, dtype=F64)
    q = Q.from_axis_angle(jnp.array([[1.0, 2.0, 0.5]]), 0.7)  # tilted
    pos = jnp.array([[20.3, 20.1, 20.7]])
    shape = (40, 40, 40)
    idx, phi = _phi(props, pos, q, shape)
    np.testing.assert_allclose(jnp.sum(phi), props.volume[0], rtol=0.02)
    assert float(jnp.min(phi)) >= 0.0 and float(jnp.max(phi)) <= 1.0
    # cell centres well inside are full, well outside are empty (1 cell from the surface)
    i, j, k = jnp.unravel_index(idx[0], shape)
    centres = jnp.stack([i, j, k], -1) + 0.5
    sd = signed_distance(centres, pos[0], q[0], kind, d, ell)
    inner, outer = sd < -1.0, sd > 1.0
    assert int(inner.sum()) > 0 and int(outer.sum()) > 0
    np.testing.assert_array_equal(phi[0][inner], 1.0)
    np.testing.assert_array_equal(phi[0][outer], 0.0)
    # the box is unique cells
    assert len(np.unique(np.asarray(idx))) == idx.shape[1]


def test_solid_fraction_periodic_wrap_and_walls():
    props = ParticleProperties.create([SPHERE, CYLINDER], [8.0, 6.0], [0.0, 12.0], dtype=F64)
    q = _random_quats(2, 8)
    shape = (24, 24, 24)
    box = stencil_box(props)
    inner = jnp.array([[12.3, 11.6, 12.2], [12.7, 12.4, 11.9]])
    on_edge = inner - 12.0  # the same offsets from the cells, straddling the corner of the box
    _, phi_in = _phi(props, inner, q, shape, box=box)
    idx_edge, phi_edge = _phi(props, on_edge, q, shape, box=box)
    np.testing.assert_allclose(jnp.sum(phi_edge, axis=1), jnp.sum(phi_in, axis=1), rtol=1e-12)
    assert int(jnp.min(idx_edge)) >= 0 and int(jnp.max(idx_edge)) < 24**3
    field = solid_fraction_field(idx_edge[:1], phi_edge[:1], shape)
    assert float(jnp.max(field)) <= 1.0  # no cell counted twice by the wrap
    for corner in [(0, 0, 0), (23, 23, 23), (0, 23, 0)]:
        assert float(field[corner]) > 0.9  # the sphere sits on the corner
    # a sphere centred on a non-periodic wall keeps only the half inside the domain
    sphere = ParticleProperties.create([SPHERE], 8.0, dtype=F64)
    pos = jnp.array([[12.0, 12.0, 0.0]])
    idx, phi = _phi(sphere, pos, q[:1], shape, periodic=(True, True, False), box=box)
    np.testing.assert_allclose(jnp.sum(phi), 0.5 * sphere.volume[0], rtol=0.02)
    assert int(jnp.min(idx)) >= 0 and int(jnp.max(idx)) < 24**3


def test_solid_fraction_of_a_long_cylinder_in_a_periodic_box_narrower_than_its_stencil():
    # ℓ = 24, d = 6: the orientation-free stencil box is 27 cells, more than the 16-cell periodic x and y
    # axes (as the paper's ℓ_a = 8 d_b cylinder in its 8 d_b lateral box); tilted 15° about x it reaches
    # 6 cells from its centre along y, so it does not touch its own image and the field must equal the
    # one in a box wide enough for the whole stencil, cell by cell
    props = ParticleProperties.create([CYLINDER], 6.0, 24.0, dtype=F64)
    q = Q.from_axis_angle(jnp.array([[1.0, 0.0, 0.0]]), math.radians(15.0))
    pos = jnp.array([[8.3, 7.6, 20.2]])
    narrow, wide = (16, 16, 40), (40, 40, 40)
    assert stencil_box(props) > narrow[0]
    idx_n, phi_n = _phi(props, pos, q, narrow)
    idx_w, phi_w = _phi(props, pos, q, wide)
    assert idx_n.shape[1] == 16 * 16 * 27 and len(np.unique(np.asarray(idx_n))) == idx_n.shape[1]  # each cell once
    field_n = np.asarray(solid_fraction_field(idx_n, phi_n, narrow))
    field_w = np.asarray(solid_fraction_field(idx_w, phi_w, wide))
    assert field_w[16:].max() == 0.0 and field_w[:, 16:].max() == 0.0  # the body lies in x, y < 16
    np.testing.assert_allclose(field_n, field_w[:16, :16], rtol=0, atol=1e-14)
    np.testing.assert_allclose(field_n.sum(), props.volume[0], rtol=0.02)


def test_solid_fraction_gradient_wrt_position():
    props = ParticleProperties.create([SPHERE, CYLINDER], [6.0, 4.0], [0.0, 10.0], dtype=F64)
    q = _random_quats(2, 9)
    shape = (20, 20, 20)
    box = stencil_box(props)
    grid = jnp.stack(jnp.meshgrid(*[jnp.arange(20.0) + 0.5] * 3, indexing="ij"), -1)
    field = jnp.sin(2 * math.pi * grid[..., 0] / 20) + 0.5 * jnp.cos(2 * math.pi * grid[..., 2] / 20)
    field = field.reshape(-1)

    def loss(pos):
        idx, phi = solid_fraction_stencil(pos, q, props, shape, box, 4, (True, True, True))
        return jnp.sum(phi * field[idx])

    pos = jnp.array([[7.3, 10.2, 9.9], [12.5, 10.5, 10.5]])  # the second centred on a node
    g = jax.jit(jax.grad(loss))(pos)
    assert np.all(np.isfinite(g))
    eps = 1e-4
    shifts = jnp.zeros((4, *pos.shape)).at[jnp.arange(4), jnp.array([0, 0, 1, 1]), jnp.array([0, 2, 0, 2])].set(eps)
    fd = jax.jit(jax.vmap(lambda e: (loss(pos + e) - loss(pos - e)) / (2 * eps)))(shifts)
    np.testing.assert_allclose(g[jnp.array([0, 0, 1, 1]), jnp.array([0, 2, 0, 2])], fd, rtol=1e-4, atol=1e-6)
    # physics: d/dx ∫_V f dV = ∫_V ∂f/∂x dV; for f = sin(kx) over a sphere of radius r this is
    # V k cos(k x₀) · 3 (sin kr − kr cos kr)/(kr)³
    k, kr = 2 * math.pi / 20, 2 * math.pi / 20 * 3.0
    exact = props.volume[0] * k * math.cos(k * pos[0, 0]) * 3 * (math.sin(kr) - kr * math.cos(kr)) / kr**3
    np.testing.assert_allclose(g[0, 0], exact, rtol=0.02)
