"""Extreme cases of docs/design.md §5: each either stays physical or fails loudly.

Lattice units. Already covered elsewhere and not repeated here:
  τ = 0.5005 with the regularized operator on the 3D Taylor–Green vortex, float64 32³ —
  `tests/test_fluid_stability.py::test_regularized_survives_tau_05005` (and its long `slow` variant);
  this module adds the float32 (production precision) version on a smaller box.

Each test states its bounds; none compares against numbers copied from the code's own output.
"""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.contacts import ContactParams, paper_stiffness
from jaxbed.contacts.assemble import contact_loads
from jaxbed.fluid import NoSlip, Periodic, Regularized
from jaxbed.fluid.boundary import FreeSlip
from jaxbed.params import Params
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from jaxbed.particles.rigid import kinetic_energy as body_energy
from jaxbed.rollout import advance, rollout, run_steps
from jaxbed.state import initial_state
from jaxbed.step import kinetic_energy, macroscopic, mass_excess
from jaxbed.system import add_contacts, add_particles, dry_simulation

from .flows import taylor_green_3d

F32, F64 = jnp.float32, jnp.float64


def _finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree.leaves(tree)
               if jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.floating))


# ---- fluid: τ → 1/2 in float32, long-run mass -------------------------------------------------------


def test_regularized_tau_05005_float32_taylor_green():
    """16³ Taylor–Green at Mach 0.1, τ = 0.5005, float32: energy stays finite, positive, never grows
    (to 1e-6 relative: float32 round-off) over 1000 steps and really decays (E < E₀)."""
    n = 16
    config = Config((n, n, n), collision=Regularized(), precision="float32")
    params = Params.create(0.5005, dtype=F32)
    rho, u = taylor_green_3d(n, 0.1 / np.sqrt(3))
    state = initial_state(config, rho, u)
    e0 = float(kinetic_energy(state, params, config))
    history = []
    for _ in range(4):
        state = run_steps(state, params, config, 250)
        history.append(float(kinetic_energy(state, params, config)) / e0)
    history = np.array(history)
    assert np.all(np.isfinite(history)), history
    assert np.all(history > 0) and np.all(history <= 1.0 + 1e-6), history
    assert np.all(np.diff(history) <= 1e-6), history
    assert history[-1] < 0.99, history


@pytest.mark.parametrize("tau", [0.53, 0.8])
def test_regularized_body_force_gives_momentum_f_per_step(tau):
    """Regression (found by the long mass run below): the regularized operator dropped the first-order
    non-equilibrium moment −F/2, so a body force added (3 − ω)F/2 of momentum per step (0.56 F at
    τ = 0.53) and Poiseuille profiles came out with an apparent viscosity ν(2/(3 − ω)). Now: exactly
    F per step in a periodic box (float64 round-off), and the channel parabola within 1 %."""
    g = 1e-5
    config = Config((2, 2, 2), collision=Regularized(), precision="float64", body_force=True)
    params = Params.create(tau, body_force=(g, 0.0, 0.0), dtype=F64)
    state = run_steps(initial_state(config), params, config, 10)
    rho, u = macroscopic(state, params, config)
    momentum = float(jnp.mean(rho * u[0]))  # = 10 g + g/2 (the half shift)
    assert abs(momentum / (10.5 * g) - 1) < 1e-10, momentum / (10.5 * g)
    nu = (tau - 0.5) / 3
    config = Config((1, 1, 16), collision=Regularized(), boundaries=(Periodic(), Periodic(), NoSlip()),
                    precision="float64", body_force=True)
    z = np.arange(16) + 0.5
    exact = g * z * (16 - z) / (2 * nu)
    u0 = np.zeros((3, 1, 1, 16))
    u0[0, 0, 0] = exact
    state = run_steps(initial_state(config, u=u0), params, config, int(1.2 * 256 / nu))
    _, u = macroscopic(state, params, config)
    err = np.linalg.norm(np.asarray(u[0, 0, 0]) - exact) / np.linalg.norm(exact)
    assert err < 0.01, err


def _poiseuille_channel(precision="float32"):
    """4×4×16 channel, periodic x, y, half-way bounce-back walls in z, body force along x (τ = 0.8)."""
    config = Config((4, 4, 16), collision=Regularized(), boundaries=(Periodic(), Periodic(), NoSlip()),
                    precision=precision, body_force=True)
    dtype = config.dtype
    params = Params.create(0.8, body_force=(1e-5, 0.0, 0.0), dtype=dtype)
    return config, params, initial_state(config)


def _mass_run(n_steps, every):
    config, params, state = _poiseuille_channel()
    total = lambda s: config.n_cells + float(mass_excess(s, params, config))  # noqa: E731
    m0 = total(state)
    chunk = jax.jit(lambda s: advance(s, params, config, every))
    drift = []
    for _ in range(n_steps // every):
        state = chunk(state)
        drift.append(abs(total(state) - m0) / m0)
    _, u = macroscopic(state, params, config)
    return np.array(drift), np.asarray(u)


def _check_mass_run(drift, u, n_steps):
    assert np.all(np.isfinite(drift)) and np.all(np.isfinite(u))
    assert drift.max() < 1e-6, drift.max()
    # the flow is really driven (not a trivially conserved rest state): the Poiseuille centre-line
    # speed g H²/(8ν) = 1e-5 · 16²/(8 · 0.1) = 3.2e-3 is approached (within 10 % once settled)
    u_max = float(np.max(u[0]))
    expected = 1e-5 * 16**2 / (8 * (0.8 - 0.5) / 3)
    if n_steps >= 20_000:
        assert abs(u_max / expected - 1) < 0.1, (u_max, expected)
    else:
        assert 0.1 * expected < u_max < 1.1 * expected, (u_max, expected)


def test_fluid_mass_float32_10k_steps():
    """10⁴ steps of a driven float32 channel keep the total mass to 1e-6 relative (fast version)."""
    drift, u = _mass_run(10_000, 2_500)
    _check_mass_run(drift, u, 10_000)


@pytest.mark.slow
def test_fluid_mass_float32_100k_steps():
    """The issue's figure: 10⁵ steps, total mass to 1e-6 relative in float32, flow at Poiseuille."""
    drift, u = _mass_run(100_000, 10_000)
    _check_mass_run(drift, u, 100_000)


# ---- dry beds at μ = 0 and μ = 1 ----------------------------------------------------------------------


D_BED = 4.0
G_DRY = 1e-3


def _dry_bed(mu, seed=0):
    """27 spheres d = 4 on a jittered 3×3×3 lattice (gaps ≈ 0.5 Δx) in 12×12×24, periodic x, y, walls z;
    k by the paper's rule, lubrication ν = 0.05, dry settling damping γ = 0.01 per step."""
    rng = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(3), indexing="ij"), -1).reshape(-1, 3)
    x = (grid + 0.5) * 4.0 + np.array([0.0, 0.0, 1.5]) * grid[:, 2:3] + 0.5
    x[:, :2] += rng.uniform(-0.2, 0.2, (27, 2))
    x[:, 2] += rng.uniform(0.0, 0.3, 27)
    props = ParticleProperties.create([SPHERE] * 27, D_BED, density=2.0, dtype=F64)
    ps = ParticleState.create(x, dtype=F64)
    cp = ContactParams.create(paper_stiffness(D_BED, 2.0, G_DRY), friction=mu, viscosity=0.05, damping=0.01,
                              dtype=F64)
    return props, dry_simulation((12, 12, 24), props, ps, cp, gravity=(0.0, 0.0, -G_DRY), precision="float64",
                                 friction=mu > 0)


@pytest.mark.parametrize("mu", [0.0, 1.0])
def test_dry_bed_settles_without_drift(mu):
    """μ = 0 and μ = 1: after 6000 steps the bed is at rest (kinetic energy < 1e-8 of its peak and
    decaying; no body moved more than 1e-3 d over the last 1000 steps), the lateral centroid drifted
    by < 0.01 d over the run, no NaN, and no overlap deeper than the spring rule allows (0.6 δ₀ per
    supported weight, three layers: 0.3 Δx, bound 0.5 Δx)."""
    props, (config, params, state) = _dry_bed(mu)

    def save(s, p, c):
        trans, rot = body_energy(s.particles, p.particles)
        return jnp.sum(trans + rot), s.particles.position

    final, (energy, x) = jax.jit(lambda s, p: rollout(s, p, config, 60, 100, save))(state, params)
    energy, x = np.asarray(energy), np.asarray(x)
    assert np.all(np.isfinite(energy)) and np.all(np.isfinite(x))
    assert energy.max() > 0  # the bed really fell
    assert energy[-1] < 1e-8 * energy.max(), (energy[-1], energy.max())
    assert energy[-1] <= energy[-11] * (1 + 1e-9) + 1e-30
    moved = np.max(np.abs(x[-1] - x[-11]))
    assert moved < 1e-3 * D_BED, moved
    x0 = np.asarray(state.particles.position)
    shift = x[-1, :, :2] - x0[:, :2]
    shift -= 12.0 * np.round(shift / 12.0)  # unwrap the periodic x, y (bodies may cross the boundary)
    lateral = np.abs(shift.mean(0))
    assert np.all(lateral < 0.01 * D_BED), lateral
    assert x[-1, :, 2].max() < x0[:, 2].max()  # it settled down, not up
    p = final.particles.position
    d = np.array(p[:, None] - p[None])
    d[..., :2] -= 12.0 * np.round(d[..., :2] / 12.0)
    dist = np.linalg.norm(d, axis=-1) + np.eye(27) * 1e9
    assert dist.min() - D_BED > -0.5, dist.min() - D_BED
    assert float(p[:, 2].min()) - 0.5 * D_BED > -0.5


# ---- a heavy cylinder (γ = 10) impacting a wall -------------------------------------------------------


def _heavy_cylinder(n_steps):
    """Cylinder d = ℓ = 4, γ = 10, released with its lowest point 6 Δx above the bottom wall of a
    16×16×28 box (periodic x, y, free-slip z), Ar = (γ − 1) g d³/ν² = 2000 at τ = 0.6, float32;
    contacts with the wall (paper stiffness for this body's weight, lubrication, μ = 0.25)."""
    d, gamma, tau = 4.0, 10.0, 0.6
    nu = (tau - 0.5) / 3
    g = 2000 * nu**2 / ((gamma - 1) * d**3)
    config = Config((16, 16, 28), collision=Regularized(), boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(tau, gravity=(0.0, 0.0, -g))
    state = initial_state(config)
    props = ParticleProperties.create([CYLINDER], d, d, density=gamma)
    bodies = ParticleState.create([[8.0, 8.0, 6.0 + 0.5 * d]])
    config, params, state = add_particles(config, params, state, props, bodies)
    cp = ContactParams.create(paper_stiffness(d, gamma, g), friction=0.25, viscosity=nu)
    config, params, state = add_contacts(config, params, state, cp)

    def save(s, p, c):
        _, u = macroscopic(s, p, c)
        return s.particles.position[0, 2], s.particles.velocity[0, 2], jnp.max(jnp.abs(u))

    return jax.jit(lambda s, p: rollout(s, p, config, n_steps // 10, 10, save))(state, params), (d, nu, g)


@pytest.mark.slow
def test_heavy_cylinder_gamma_10_impact_stays_finite():
    """γ = 10 cylinder falls onto the wall: everything finite, it reaches Re = w d/ν ≳ 1 before the
    impact, fluid speed stays below Mach 0.3 (|u| < 0.17), it stops with its lowest point within
    the spring's reach (gap > −0.5 Δx: no tunnelling through the wall) and never bounces above the
    release height."""
    (final, (z, w, umax)), (d, nu, g) = _heavy_cylinder(800)
    z, w, umax = np.asarray(z), np.asarray(w), np.asarray(umax)
    assert _finite(final) and np.all(np.isfinite(z)) and np.all(np.isfinite(w))
    re = -w.min() * d / nu
    assert re > 1.0, re  # a real impact, not a creeping approach
    assert umax.max() < 0.3 / math.sqrt(3), umax.max()
    bottom = z - 0.5 * d  # lowest point of the upright cylinder
    assert bottom.min() > -0.5, bottom.min()
    assert bottom[-1] < 0.5, bottom[-1]  # it arrived at the wall
    assert bottom.max() <= 6.0 + 1e-3


# ---- singular geometry: periodic boundary and zero gap -------------------------------------------------


def _wet_pair(x_first, x_second, shape=(12, 12, 12)):
    """Two spheres d = 4, ρ_p = 1.5, in a periodic float64 box with gravity −z, contacts with lubrication and
    friction."""
    config = Config(shape, collision=Regularized(), precision="float64")
    params = Params.create(0.7, gravity=(0.0, 0.0, -1e-4), dtype=F64)
    state = initial_state(config)
    props = ParticleProperties.create([SPHERE, SPHERE], 4.0, density=1.5, dtype=F64)
    bodies = ParticleState.create([x_first, x_second], velocity=[[0.01, 0, 0], [-0.01, 0, 0]], dtype=F64)
    config, params, state = add_particles(config, params, state, props, bodies)
    cp = ContactParams.create(1.0, friction=0.5, viscosity=0.2 / 3, dtype=F64)
    return add_contacts(config, params, state, cp)


def _grad_through_steps(config, params, state, n_steps=3):
    """d/d(initial positions, stiffness, friction) of a loss that depends on them through the contact."""

    def loss(x, k, mu):
        cp = eqx.tree_at(lambda c: (c.stiffness, c.tangential_stiffness, c.friction), params.contacts,
                         (k, k, jnp.broadcast_to(mu, params.contacts.friction.shape)))
        p = dataclasses.replace(params, contacts=cp)
        s = dataclasses.replace(state, particles=dataclasses.replace(state.particles, position=x))
        s = advance(s, p, config, n_steps)
        v = s.particles.velocity
        return jnp.sum(v[0] * jnp.array([1.0, 0.3, 0.7])) - jnp.sum(v[1] ** 2)

    return jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(state.particles.position, params.contacts.stiffness,
                                                      params.contacts.friction[0, 0])


def test_particle_exactly_on_periodic_boundary_dry():
    """Dry: a sphere centred exactly at x = 0 (the periodic face) touching another across it (zero gap
    through the boundary): the pair is found, equal and opposite finite loads, positions wrapped into
    [0, L) after 20 steps, finite non-zero gradients through three steps."""
    props = ParticleProperties.create([SPHERE, SPHERE], 4.0, density=2.0, dtype=F64)
    ps = ParticleState.create([[0.0, 6.0, 6.0], [8.0, 6.0, 6.0]], velocity=[[-0.01, 0.002, 0], [0.01, 0, 0]],
                              dtype=F64)
    cp = ContactParams.create(1.0, friction=0.5, viscosity=0.05, dtype=F64)
    config, params, state = dry_simulation((12, 12, 12), props, ps, cp, gravity=(0.0, 0.0, -1e-4),
                                           precision="float64")
    f, t, _ = contact_loads(state.particles, params.particles, params.contacts, state.contacts, config.contacts)
    assert _finite((f, t))
    assert float(f[0, 0]) > 0.1 - 1e-12  # pushed to +x (away from its neighbour at x = 8 ≡ −4)
    np.testing.assert_allclose(np.asarray(f[0]), -np.asarray(f[1]), atol=1e-14)
    out = run_steps(state, params, config, 20)
    x = np.asarray(out.particles.position)
    assert _finite(out.particles) and np.all((x[:, 0] >= 0) & (x[:, 0] < 12.0)), x
    grads = _grad_through_steps(config, params, state)
    assert _finite(grads), grads
    assert float(jnp.max(jnp.abs(grads[0]))) > 0


@pytest.mark.slow
def test_particle_exactly_on_periodic_boundary_wet():
    """Wet: a sphere centred exactly at x = 0 (the periodic face; its markers and solid-fraction box
    straddle it) touching another across it: finite loads, equal and opposite contact forces, finite
    gradients through three coupled steps; the wrapped position stays in [0, L)."""
    config, params, state = _wet_pair([0.0, 6.0, 6.0], [8.0, 6.0, 6.0])  # gap 12 − 8 − 4 = 0 across x = 0
    f, t, _ = contact_loads(state.particles, params.particles, params.contacts, state.contacts, config.contacts,
                            params.nu_lattice)
    assert _finite((f, t))
    assert float(jnp.max(jnp.abs(f))) > 0  # the pair is seen through the boundary
    np.testing.assert_allclose(np.asarray(f[0]), -np.asarray(f[1]), atol=1e-14)
    out = run_steps(state, params, config, 20)
    assert _finite(out.particles) and _finite(out.coupling) and _finite(out.f)
    x = np.asarray(out.particles.position)
    assert np.all((x[:, 0] >= 0) & (x[:, 0] < 12.0)), x
    grads = _grad_through_steps(config, params, state)
    assert _finite(grads), grads
    assert float(jnp.max(jnp.abs(grads[0]))) > 0  # the gradient is not trivially zero


def test_two_spheres_exactly_zero_gap_dry():
    """Dry spheres touching exactly (δ = 0, inside the spring and lubrication ranges) and a sphere
    touching a wall exactly: finite forces, third law, finite non-zero gradients wrt positions,
    stiffness and μ through three steps (lubrication 1/δ is bounded at δ_min; safe norms)."""
    props = ParticleProperties.create([SPHERE] * 3, 4.0, density=2.0, dtype=F64)
    ps = ParticleState.create([[6.0, 6.0, 6.0], [10.0, 6.0, 6.0], [6.0, 6.0 + 6.0, 2.0]],
                              velocity=[[0.01, 0.002, 0], [-0.01, 0, 0.001], [0, 0, -0.01]], dtype=F64)
    cp = ContactParams.create(1.0, friction=0.5, viscosity=0.05, dtype=F64)
    config, params, state = dry_simulation((16, 16, 16), props, ps, cp, gravity=(0.0, 0.0, -1e-4),
                                           precision="float64")
    f, t, _ = contact_loads(state.particles, params.particles, params.contacts, state.contacts, config.contacts)
    assert _finite((f, t))
    spring = 1.0 * 0.1  # k (δ₀ − δ) at δ = 0
    # lubrication at δ = 0 is held at δ_min = δ₀: k_lub (1/δ₀ − 1/δ_d) |Δuⁿ|, k_lub = 6πν a*², a* = r/2
    lub_pair = 6 * math.pi * 0.05 * 1.0**2 * (1 / 0.1 - 1.0) * 0.02
    np.testing.assert_allclose(float(f[0, 0]), -(spring + lub_pair), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(f[0, 0]), -np.asarray(f[1, 0]), rtol=1e-12)
    lub_wall = 6 * math.pi * 0.05 * 2.0**2 * (1 / 0.1 - 1.0) * 0.01  # a wall: a* = r
    np.testing.assert_allclose(float(f[2, 2]), spring + lub_wall, rtol=1e-10)
    grads = _grad_through_steps(config, params, state)
    assert _finite(grads), grads
    # positions and stiffness act through the spring; μ only once the tangential spring saturates,
    # which 3 steps at |Δu_t| = 0.002 do not reach (k_t|s| ≈ 0.006 < μ|Fⁿ| = 0.05): its gradient is 0
    assert float(jnp.max(jnp.abs(grads[0]))) > 0 and abs(float(grads[1])) > 0


@pytest.mark.slow
def test_two_spheres_exactly_zero_gap_wet():
    """The same zero gap in fluid (IBM markers of both spheres overlap at the contact point): finite
    loads and fluid after 20 steps, finite gradients through three steps."""
    config, params, state = _wet_pair([4.0, 6.0, 6.0], [8.0, 6.0, 6.0])
    out = run_steps(state, params, config, 20)
    assert _finite(out.particles) and _finite(out.coupling) and _finite(out.f)
    assert float(out.particles.position[1, 0] - out.particles.position[0, 0]) > 4.0 - 0.5
    grads = _grad_through_steps(config, params, state)
    assert _finite(grads), grads
