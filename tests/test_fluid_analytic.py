"""Fluid core against analytic solutions (VALIDATION.md, "Fluid alone"). Lattice units, float64."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.fluid import BGK, TRT, FreeSlip, NoSlip, Periodic, Regularized
from jaxbed.params import Params
from jaxbed.rollout import rollout, run_steps
from jaxbed.state import initial_state
from jaxbed.step import kinetic_energy, macroscopic, mass_excess

from .flows import convergence_order, fit_rate, taylor_green

OPERATORS = [BGK(), TRT(), Regularized()]


@partial(jax.jit, static_argnames=("config", "n_records", "every", "save"))
def _history(state, params, config, n_records, every, save):
    return rollout(state, params, config, n_records, every, save)


def _energy(s, p, c):
    return kinetic_energy(s, p, c)


# --- Poiseuille flow ------------------------------------------------------------------------------


def _poiseuille_error(collision, height, tau=1.0, g=1e-6, decay_times=12.0):
    """Relative L2 error of the steady channel profile u(z) = g z (H − z)/(2ν), walls at 0 and H."""
    nu = (tau - 0.5) / 3.0
    config = Config((1, 1, height), collision=collision, precision="float64", body_force=True,
                    boundaries=(Periodic(), Periodic(), NoSlip()))
    params = Params.create(tau, body_force=(g, 0.0, 0.0), dtype=jnp.float64)
    z = np.arange(height) + 0.5
    exact = g * z * (height - z) / (2 * nu)
    u0 = np.zeros((3, 1, 1, height))
    u0[0, 0, 0] = exact  # start near the answer; the discrete steady state is reached by relaxation
    state = initial_state(config, u=u0)
    n_steps = int(decay_times * height**2 / (nu * np.pi**2))
    state = run_steps(state, params, config, n_steps)
    _, u = macroscopic(state, params, config)
    ux = np.asarray(u[0, 0, 0])
    assert np.all(np.abs(np.asarray(u[1:])) < 1e-14)
    return np.linalg.norm(ux - exact) / np.linalg.norm(exact)


def test_poiseuille_bgk_second_order():
    """BGK + half-way bounce-back: error ∝ H⁻² (fitted order 2 ± 0.15) at fixed τ = 1."""
    heights = [8, 16, 32]
    errors = [_poiseuille_error(BGK(), h) for h in heights]
    order = -convergence_order(heights, errors)
    assert errors[-1] < 2e-3
    assert 1.85 < order < 2.15, (errors, order)


@pytest.mark.parametrize("tau", [0.6, 1.0, 1.7])
def test_poiseuille_trt_magic_exact(tau):
    """TRT with Λ = 3/16 reproduces the parabola to round-off for any τ (Ginzburg et al. 2008)."""
    err = _poiseuille_error(TRT(magic=3 / 16), 12, tau=tau, decay_times=40.0)
    assert err < 1e-10, err


# --- Taylor–Green vortex -------------------------------------------------------------------------


def _tg_rate_error(collision, shape, tau, amplitude, decay_fraction=1.0, n_records=20):
    """Relative error of the measured energy decay rate against 2ν(kx² + ky²)."""
    nu = (tau - 0.5) / 3.0
    config = Config(shape, collision=collision, precision="float64")
    params = Params.create(tau, dtype=jnp.float64)
    rho, u, k2 = taylor_green(shape, amplitude)
    state = initial_state(config, rho, u)
    rate = 2 * nu * k2
    every = max(1, int(decay_fraction / rate / n_records))
    _, energy = _history(state, params, config, n_records, every, _energy)
    t = every * (np.arange(n_records) + 1)
    measured = -fit_rate(t[2:], np.asarray(energy)[2:])
    return measured / rate - 1.0


@pytest.mark.parametrize("collision", OPERATORS, ids=lambda c: c.name)
def test_taylor_green_decay_rate_32(collision):
    """Energy decay rate within 1% of 2νk² at 32³ (Mach ≈ 0.02)."""
    err = _tg_rate_error(collision, (32, 32, 32), tau=0.6, amplitude=0.01)
    assert abs(err) < 0.01, err


@pytest.mark.parametrize("collision", OPERATORS, ids=lambda c: c.name)
def test_taylor_green_second_order(collision):
    """Diffusive scaling (U ∝ 1/N, fixed τ): the rate error falls as N⁻² (order 2 ± 0.3)."""
    sizes = [16, 32, 64]
    errors = [abs(_tg_rate_error(collision, (n, n, 1), tau=0.8, amplitude=0.02 * 16 / n)) for n in sizes]
    order = -convergence_order(sizes, errors)
    assert 1.7 < order < 2.3, (errors, order)


# --- Shear wave and Galilean invariance ----------------------------------------------------------


def _shear_wave_rate(collision, n, tau, background):
    """Decay rate of the Fourier amplitude of u_x = U sin(kz), advected by a uniform u_z."""
    config = Config((1, 1, n), collision=collision, precision="float64")
    params = Params.create(tau, dtype=jnp.float64)
    z = np.arange(n) + 0.5
    k = 2 * np.pi / n
    u = np.zeros((3, 1, 1, n))
    u[0, 0, 0] = 1e-3 * np.sin(k * z)
    u[2] = background
    state = initial_state(config, u=u)
    phase = np.exp(-1j * k * z)

    def amplitude(s, p, c):
        _, uu = macroscopic(s, p, c)
        return jnp.abs(jnp.sum(uu[0, 0, 0] * phase))

    nu = (tau - 0.5) / 3.0
    n_records, every = 20, max(1, int(1.0 / (nu * k * k) / 20))
    _, amp = _history(state, params, config, n_records, every, amplitude)
    t = every * (np.arange(n_records) + 1)
    return -fit_rate(t, np.asarray(amp)), nu * k * k


@pytest.mark.parametrize("collision", OPERATORS, ids=lambda c: c.name)
@pytest.mark.parametrize("background", [0.0, 0.05])
def test_shear_wave_decay_galilean(collision, background):
    """Shear-wave decay rate νk² within 1%, at rest and advected by u_z = 0.05 (Mach 0.09)."""
    measured, expected = _shear_wave_rate(collision, 32, 0.7, background)
    assert abs(measured / expected - 1) < 0.01, (measured, expected)


# --- Conservation and walls ----------------------------------------------------------------------


@pytest.mark.parametrize("walls", ["periodic", "free_slip_z", "free_slip_xz"])
def test_mass_conserved_10k_steps(walls):
    """Total mass constant to 1e-12 relative over 10⁴ steps (float64) with periodic and free-slip walls."""
    b = {"periodic": (Periodic(),) * 3,
         "free_slip_z": (Periodic(), Periodic(), FreeSlip()),
         "free_slip_xz": (FreeSlip(), Periodic(), FreeSlip())}[walls]
    shape = (12, 10, 14)
    config = Config(shape, collision=Regularized(), precision="float64", boundaries=b)
    params = Params.create(0.7, dtype=jnp.float64)
    rng = np.random.default_rng(0)
    rho = 1.0 + 0.01 * rng.standard_normal(shape)
    u = 0.02 * rng.standard_normal((3, *shape))
    state = initial_state(config, rho, u)
    m0 = config.n_cells + float(mass_excess(state, params, config))
    state = run_steps(state, params, config, 10_000)
    m1 = config.n_cells + float(mass_excess(state, params, config))
    assert abs(m1 / m0 - 1) < 1e-12, m1 / m0 - 1
    assert np.isfinite(np.asarray(state.f)).all()


def test_free_slip_leaves_wall_parallel_wave_undamped():
    """A shear wave u_x(y), uniform in z, evolves between free-slip z walls exactly as in a periodic box."""
    shape = (4, 32, 8)
    tau = 0.8
    y = np.arange(shape[1]) + 0.5
    u = np.zeros((3, *shape))
    u[0] = (1e-3 * np.sin(2 * np.pi * y / shape[1]))[None, :, None]
    results = []
    for b in [(Periodic(),) * 3, (Periodic(), Periodic(), FreeSlip())]:
        config = Config(shape, collision=BGK(), precision="float64", boundaries=b)
        params = Params.create(tau, dtype=jnp.float64)
        state = run_steps(initial_state(config, u=u), params, config, 500)
        results.append(np.asarray(macroscopic(state, params, config)[1]))
    periodic, free_slip = results
    assert np.max(np.abs(free_slip - periodic)) < 1e-14
    # the wall-adjacent layers carry the same tangential velocity as the middle of the channel
    np.testing.assert_allclose(free_slip[0, :, :, 0], free_slip[0, :, :, shape[2] // 2], atol=1e-15)


def test_free_slip_half_wave_decay():
    """u_x = U cos(πz/H) has zero shear at both free-slip walls: it decays at ν(π/H)² (1%), with the
    wall-adjacent velocity following the cosine (it is not pinned to zero as at a no-slip wall)."""
    h = 32
    tau = 0.8
    config = Config((1, 1, h), collision=Regularized(), precision="float64",
                    boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(tau, dtype=jnp.float64)
    z = np.arange(h) + 0.5
    mode = np.cos(np.pi * z / h)
    u = np.zeros((3, 1, 1, h))
    u[0, 0, 0] = 1e-3 * mode

    def projection(s, p, c):
        _, uu = macroscopic(s, p, c)
        return jnp.sum(uu[0, 0, 0] * mode) / jnp.sum(mode * mode)

    nu = (tau - 0.5) / 3
    rate = nu * (np.pi / h) ** 2
    every = int(1.0 / rate / 20)
    state, amp = _history(initial_state(config, u=u), params, config, 20, every, projection)
    t = every * (np.arange(20) + 1)
    measured = -fit_rate(t, np.asarray(amp))
    assert abs(measured / rate - 1) < 0.01, (measured, rate)
    _, uu = macroscopic(state, params, config)
    profile = np.asarray(uu[0, 0, 0])
    np.testing.assert_allclose(profile / profile[0], mode / mode[0], atol=2e-3)


@pytest.mark.parametrize("collision", OPERATORS, ids=lambda c: c.name)
def test_couette_moving_walls_linear_profile(collision):
    """Walls at z = 0 and H moving at ∓U: the steady profile u_x = U(2z/H − 1) is exact (1e-10 of U)."""
    h, wall_u = 16, 0.01
    config = Config((1, 1, h), collision=collision, precision="float64",
                    boundaries=(Periodic(), Periodic(), NoSlip(velocity_low=(-wall_u, 0, 0), velocity_high=(wall_u, 0, 0))))
    params = Params.create(1.0, dtype=jnp.float64)
    state = run_steps(initial_state(config), params, config, 8000)
    _, u = macroscopic(state, params, config)
    z = np.arange(h) + 0.5
    assert np.max(np.abs(np.asarray(u[0, 0, 0]) - wall_u * (2 * z / h - 1))) < 1e-10 * wall_u


def test_make_boundary_keeps_wall_velocities():
    """Scene wall velocities reach the no-slip object in the right slots (regression: positional fields)."""
    from jaxbed.fluid import make_boundary

    wall = make_boundary("no_slip", (-1.0, 0.0, 0.0), (2.0, 0.0, 0.0))
    assert wall.velocity_low == (-1.0, 0.0, 0.0) and wall.velocity_high == (2.0, 0.0, 0.0) and wall.name == "no_slip"
