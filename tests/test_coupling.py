"""Fluid–particle coupling against published numbers (VALIDATION.md, "Immersed boundary, one particle").

Lattice units, float64. The marker retraction is the default calibrated on the Sangani–Acrivos array
(`jaxbed.ibm.markers.MARKER_RETRACTION`).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.fluid import BGK, TRT, NoSlip, Periodic, Regularized
from jaxbed.params import Params
from jaxbed.particles import ParticleProperties
from jaxbed.reference import sangani_acrivos_k as sangani_acrivos
from jaxbed.rollout import advance, run_steps
from jaxbed.step import macroscopic, step, streamed_fields
from jaxbed.system import one_sphere


def test_sangani_acrivos_check_values():
    """The series reproduces the check values quoted in VALIDATION.md."""
    for c, k in [(0.001, 1.212), (0.01, 1.586), (0.05, 2.507), (0.10, 3.642), (0.20, 6.777)]:
        assert abs(sangani_acrivos((c / (np.pi / 6)) ** (1 / 3)) - k) < 0.002
    assert abs(sangani_acrivos(0.5) - 2.842) < 0.001


def _sphere_sim(shape, diameter, position, *, collision=TRT(), tau=1.0, dtype=jnp.float64, **kw):
    precision = "float64" if dtype == jnp.float64 else "float32"
    return one_sphere(shape, diameter, position, tau=tau, collision=collision, precision=precision, **kw)


def _array_drag(d, box, steps):
    tau, g = 1.0, 1e-6
    nu = (tau - 0.5) / 3
    config, params, state = _sphere_sim((box,) * 3, d, (box / 2,) * 3, fixed=True, tau=tau, body_force=(g, 0, 0))
    state = run_steps(state, params, config, steps)
    _, u = macroscopic(state, params, config)
    superficial = float(jnp.mean(u[0]))
    force = float(state.coupling.force[0, 0])
    assert abs(force / (g * box**3) - 1) < 1e-3  # steady: the drag balances the body force on the box
    return force / (6 * np.pi * nu * (d / 2) * superficial)


def test_stokes_drag_periodic_array_d8():
    """K within 5% of Sangani & Acrivos at d/L = 0.5 with d = 8 cells (measured +0.9%)."""
    k = _array_drag(8, 16, 3500)
    assert abs(k / sangani_acrivos(0.5) - 1) < 0.05, k


@pytest.mark.slow
def test_stokes_drag_periodic_array_d16():
    """K within 3% at d/L = 0.5 with d = 16 cells."""
    k = _array_drag(16, 32, 8500)
    assert abs(k / sangani_acrivos(0.5) - 1) < 0.03, k


def test_neutrally_buoyant_sphere_stays_at_rest():
    config, params, state = _sphere_sim((16, 16, 16), 6.0, (8.2, 7.9, 8.4), density=1.0, gravity=(0, 0, -1e-4),
                                        collision=Regularized(), tau=0.53)
    state = run_steps(state, params, config, 1000)
    _, u = macroscopic(state, params, config)
    assert float(jnp.max(jnp.abs(u))) < 1e-6
    assert float(jnp.max(jnp.abs(state.particles.velocity))) < 1e-6


RUNAWAY_1_05 = ("regularized, d = 6, no virtual mass: rho_p/rho = 1.05 runs away in rotation since the forced "
                "regularized collision gains the full impulse F per step (0f999fc); the stability map records it "
                "(benchmarks/RESULTS.md, 'Stability map', and stability_limits.PARTICLE_UNSTABLE); the virtual-mass "
                "stabilisation (numerics.virtual_mass) removes it")


@pytest.mark.slow
@pytest.mark.parametrize("density, virtual_mass, coupling", [
    pytest.param(1.05, 0.0, {}, marks=pytest.mark.xfail(strict=True, reason=RUNAWAY_1_05)),
    pytest.param(1.05, 1.0, {}),
    pytest.param(1.1, 0.0, {}, marks=pytest.mark.ci),
    pytest.param(1.1, 0.0, {"spacing": 1.4, "n_sub": 2}),
], ids=["1.05", "1.05-virtual-mass", "1.1", "1.1-coarse-bed-coupling"])
def test_light_sphere_settles_stably(density, virtual_mass, coupling):
    """ρ_p/ρ = 1.05 and 1.1 at Galileo ≈ 37: stable, monotone approach to a terminal velocity, 2·10⁴ steps.
    1.05 without the virtual mass is a known failure of the regularized operator at d = 6 (RUNAWAY_1_05).
    "coarse-bed-coupling" is the cheaper bed setting of the CPU Derksen scenes: markers 1.4Δ apart, 2
    solid-fraction sub-samples."""
    d, nu = 6.0, 0.01
    g = (37 * nu) ** 2 / ((density - 1) * d**3)
    config, params, state = _sphere_sim((24, 24, 48), d, (12, 12, 40), density=density, tau=0.5 + 3 * nu,
                                        gravity=(0, 0, -g), collision=Regularized(), dtype=jnp.float32,
                                        virtual_mass=virtual_mass, **coupling)
    w = []
    for _ in range(40):
        state = run_steps(state, params, config, 500)
        w.append(-float(state.particles.velocity[0, 2]))
    w = np.array(w)
    assert np.all(np.isfinite(w)) and w[-1] > 0
    assert np.all(np.diff(w[:30]) > -1e-3 * w[-1])  # monotone rise (to 0.1% of the terminal value)
    assert abs(w[-1] - w[-5]) < 0.02 * w[-1]  # settled to a terminal velocity


def _spin_history(collision, density, steps=500, every=50, d=6.0, virtual_mass=0.0):
    """ω_y of a free sphere (τ = 0.53, float32) spun at 10⁻³ in a quiescent periodic 24³ box."""
    import equinox as eqx

    config, params, state = _sphere_sim((24, 24, 24), d, (12, 12, 12), density=density, tau=0.53,
                                        collision=collision, dtype=jnp.float32, virtual_mass=virtual_mass)
    state = eqx.tree_at(lambda s: s.particles.omega, state, jnp.asarray([[0.0, 1e-3, 0.0]], jnp.float32))
    out = []
    for _ in range(steps // every):
        state = run_steps(state, params, config, every)
        out.append(float(state.particles.omega[0, 1]))
    return np.array(out)


@pytest.mark.parametrize("collision, density, d, virtual_mass", [
    (Regularized(), 1.5, 6.0, 0.0), (BGK(), 1.05, 6.0, 0.0),
    pytest.param(Regularized(), 1.05, 6.0, 0.0, marks=pytest.mark.xfail(strict=True, reason=RUNAWAY_1_05)),
    (Regularized(), 1.05, 6.0, 1.0), (Regularized(), 0.7, 6.0, 1.0), (Regularized(), 1.5, 4.0, 1.0),
], ids=["regularized-1.5", "bgk-1.05", "regularized-1.05", "regularized-1.05-virtual-mass",
        "regularized-0.7-virtual-mass", "regularized-1.5-d4-virtual-mass"])
def test_light_sphere_spin_down(collision, density, d, virtual_mass):
    """A spinning free sphere in quiescent fluid slows down monotonically (viscous torque); the mode that
    makes the regularized 1.05 sphere run away is this rotation (its ω grows and changes sign). With the
    virtual mass (C_V = 1) it spins down at 1.05, at 0.7 (lighter than the fluid) and at d = 4, where
    1.5 blows up without it (stability map)."""
    w = _spin_history(collision, density, d=d, virtual_mass=virtual_mass)
    assert np.all(np.isfinite(w)) and np.all(w > 0) and np.all(np.diff(w) < 0), w
    assert w[-1] < 0.1e-3, w


def test_virtual_mass_leaves_a_stable_spin_down_unchanged():
    """At ρ_p/ρ = 1.5 (stable without it) the virtual mass changes the spin-down history by < 1 %: it
    only filters the hydrodynamic load over ≈ c = C_V ρ/ρ_p steps, a steady load passes unchanged."""
    plain = _spin_history(Regularized(), 1.5)
    stabilised = _spin_history(Regularized(), 1.5, virtual_mass=1.0)
    assert np.max(np.abs(stabilised / plain - 1)) < 0.01, (plain, stabilised)


def test_stabilised_loads_solve_the_virtual_mass_equation():
    """F̃ = (F + c F̃_prev)/(1 + c) is (1 + c) m a = F + c m a_prev with m a_prev = F̃_prev; a constant load
    is a fixed point, and the relaxation towards it is geometric with factor c/(1 + c)."""
    from jaxbed.particles.hydro import Coupling, stabilised_loads

    density = jnp.asarray([1.05, 2.0])
    load = jnp.asarray([[1.0, -2.0, 0.5], [0.0, 3.0, 1.0]])
    zero = jnp.zeros_like(load)
    applied = Coupling(zero, zero, zero, zero)
    c = 0.5 / np.asarray(density)[:, None]
    for k in range(1, 30):
        f, t = stabilised_loads(load, 2 * load, applied, density, 0.5)
        np.testing.assert_allclose(f, load * (1 - (c / (1 + c)) ** k), rtol=1e-6)
        np.testing.assert_allclose(t, 2 * f, rtol=1e-6)
        applied = Coupling(zero, zero, f, t)
    previous = jnp.asarray([[0.3, 0.1, -0.2], [1.0, 0.0, 2.0]])
    f, _ = stabilised_loads(load, load, Coupling(zero, zero, previous, previous), density, 0.5)
    np.testing.assert_allclose((1 + c) * f, load + c * previous, rtol=1e-6)


def _settling(shape, d, galileo, tau, n_records, every, dtype=jnp.float64):
    """Free sphere (ρ_p/ρ = 2) settling from rest at Galileo number `galileo`, net weight balanced on the
    fluid: (Re, travel) per record, Re = U d/ν with U = w − ⟨u_z⟩ the superficial slip velocity (the
    box mean includes the fluid inside the sphere, which moves with it) and travel = distance fallen."""
    from jaxbed.rollout import rollout

    nu = (tau - 0.5) / 3
    g = (galileo * nu) ** 2 / d**3
    config, params, state = _sphere_sim(shape, d, (shape[0] / 2, shape[1] / 2, 0.75 * shape[2]), density=2.0,
                                        tau=tau, gravity=(0, 0, -g), collision=Regularized(), dtype=dtype)

    def save(s, p, c):
        _, u = macroscopic(s, p, c)
        return s.particles.velocity[0, 2] - jnp.mean(u[2]), s.particles.velocity[0, 2]

    _, (slip, w) = jax.jit(lambda s, p: rollout(s, p, config, n_records, every, save))(state, params)
    return -np.asarray(slip) * d / nu, -np.cumsum(np.asarray(w)) * every


def test_stokes_settling_in_a_periodic_cube():
    """Ga = 1 (Re ≈ 0.036): the terminal Re of a free sphere, d = 8 cells, in a periodic cube L = 32
    (d/L = 0.25) against the Stokes limit of Schiller–Naumann, C_D = 24/Re, with the periodic correction of
    Sangani & Acrivos: Re = Ga²/(18 K(d/L)), K = 1.530. Schiller–Naumann's inertial term would be 1 % here,
    but in an ordered array the first inertial correction is O(Re²) (Hill, Koch & Ladd 2001), so the
    Stokes value is the reference. Tolerance 3 % (the fixed-sphere array drag at d = 8 is within 1 %)."""
    re, _ = _settling((32, 32, 32), 8.0, 1.0, 1.0, 15, 100)
    expected = 1.0 / (18.0 * sangani_acrivos(0.25))
    assert abs(re[-1] - re[-3]) < 2e-3 * re[-1]  # terminal
    assert abs(re[-1] / expected - 1) < 0.03, (re[-1], expected)


@pytest.mark.slow
def test_settling_reynolds_schiller_naumann_periodic():
    """Ga = 28, d = 6 cells, τ = 0.55, periodic 8d × 8d × 16d box (float32): Re ≈ 18 against
    Schiller–Naumann with the box's Stokes periodic factor K = 1.163 (Sangani & Acrivos at the same solids
    fraction). K and the inertial term combine additively (Re = 18.97) or multiplicatively (Re = 17.92),
    neither exact at finite Re, so the accepted band is [multiplicative, additive] widened by Schiller–
    Naumann's ±5 %. Re is averaged while the sphere has fallen 0.5–0.95 box heights: after the start-up,
    before it enters its own periodic wake (which drafts it faster, by ≈ 10 % later on; RESULTS.md)."""
    from jaxbed.reference import SCHILLER_NAUMANN_ACCURACY as tol
    from jaxbed.reference import settling_reynolds

    d, lateral, height = 6.0, 48, 96
    re, travel = _settling((lateral, lateral, height), d, 28.0, 0.55, 25, 100, dtype=jnp.float32)
    window = (travel > 0.5 * height) & (travel < 0.95 * height)
    assert window.sum() >= 5 and np.all(np.isfinite(re))
    k = sangani_acrivos((d**3 / (lateral**2 * height)) ** (1 / 3))
    low, high = settling_reynolds(28.0, k, "multiplicative"), settling_reynolds(28.0, k, "additive")
    measured = float(np.mean(re[window]))
    assert (1 - tol) * low < measured < (1 + tol) * high, (measured, low, high)


@pytest.mark.parametrize("virtual_mass", [0.0, 1.0])
def test_gradients_of_settling_velocity(virtual_mass):
    """d(velocity after 40 steps)/d(particle density) and /d(ω) by grad and jvp match central FD (1e-5),
    without and with the virtual mass (whose c = C_V ρ/ρ_p depends on the density)."""
    config, params, state = _sphere_sim((12, 12, 12), 4.0, (6.0, 6.0, 6.0), density=1.5, tau=0.8,
                                        gravity=(0, 0, -1e-4), collision=Regularized(), virtual_mass=virtual_mass)

    def velocity(density, omega):
        props = params.particles
        p = Params(omega, params.body_force, params.gravity,
                   ParticleProperties(props.kind, props.diameter, props.length, density[None], props.fixed,
                                      props.group), params.markers)
        return advance(state, p, config, 40).particles.velocity[0, 2]

    f = jax.jit(velocity)
    x0 = (jnp.float64(1.5), jnp.float64(1 / 0.8))
    grad = jax.jit(jax.grad(velocity, argnums=(0, 1)))(*x0)
    for i, h in enumerate([1e-5, 1e-6]):
        e = [0.0, 0.0]
        e[i] = h
        fd = (float(f(x0[0] + e[0], x0[1] + e[1])) - float(f(x0[0] - e[0], x0[1] - e[1]))) / (2 * h)
        _, tangent = jax.jvp(f, x0, (jnp.float64(e[0] / h), jnp.float64(e[1] / h)))
        assert abs(fd) > 0 and np.isfinite(float(grad[i]))
        assert abs(float(grad[i]) / fd - 1) < 1e-5, (i, float(grad[i]), fd)
        assert abs(float(tangent) / fd - 1) < 1e-5, (i, float(tangent), fd)


def test_float32_scene_stays_float32_under_x64():
    """Lattice constants must not promote a float32 run to float64 when the caller enables x64."""
    config, params, state = _sphere_sim((12, 12, 12), 4.0, (6.0, 6.0, 6.0), density=1.5, tau=0.8,
                                        gravity=(0, 0, -1e-4), body_force=(1e-6, 0, 0), dtype=jnp.float32)
    out = run_steps(state, params, config, 2)
    dtypes = {x.dtype for x in jax.tree.leaves(out) if jnp.issubdtype(x.dtype, jnp.floating)}
    assert dtypes == {jnp.dtype("float32")}


def test_free_sphere_in_shear_rotates_at_half_the_shear_rate():
    """Neutrally buoyant free sphere midway between walls moving at ±U: ω_y → γ̇/2 (Stokes limit), 5 %."""
    h, wall_u, d = 24, 0.005, 6.0
    z = np.arange(h) + 0.5
    u0 = np.zeros((3, 24, 12, h))
    u0[0] = (wall_u * (2 * z / h - 1))[None, None, :]  # start from the linear shear profile
    walls = (Periodic(), Periodic(), NoSlip(velocity_low=(-wall_u, 0, 0), velocity_high=(wall_u, 0, 0)))
    config, params, state = _sphere_sim((24, 12, h), d, (12.0, 6.0, h / 2), boundaries=walls, u0=u0)
    state = run_steps(state, params, config, 4000)
    shear_rate = 2 * wall_u / h
    omega_y = float(state.particles.omega[0, 1])
    assert abs(omega_y / (0.5 * shear_rate) - 1) < 0.05, (omega_y, 0.5 * shear_rate)  # measured −1.2 %
    assert float(jnp.max(jnp.abs(state.particles.velocity))) < 1e-3 * wall_u  # stays on the centre line


def test_force_continuous_across_periodic_boundary():
    """A settling sphere crossing the periodic z boundary: no step-to-step jump in the hydrodynamic force
    larger than 1 % of its mean (measured 0.09 % at the wrap, 0.13 % elsewhere)."""
    from jaxbed.rollout import rollout

    config, params, state = _sphere_sim((16, 16, 32), 6.0, (8.0, 8.0, 1.2), density=1.5, tau=0.6,
                                        gravity=(0, 0, -2e-4), collision=Regularized())
    save = lambda s, p, c: (s.particles.position[0, 2], s.coupling.force[0, 2])  # noqa: E731
    _, (z, fz) = jax.jit(lambda s, p: rollout(s, p, config, 1500, 1, save))(state, params)
    z, fz = np.asarray(z), np.asarray(fz)
    wraps = np.flatnonzero(np.diff(z) > 10) + 1
    assert len(wraps) == 1 and 400 < wraps[0] < 1400  # it did cross, once, after the start-up transient
    i = wraps[0]
    mean = np.mean(np.abs(fz[i - 200:i + 50]))
    assert np.max(np.abs(np.diff(fz[i - 50:i + 50]))) < 0.01 * mean


def _cluster_centres(shape, d, overlap):
    """Centres (3, 3) of three spheres of diameter d overlapping pairwise by `overlap` d near the box centre."""
    c, sep = np.array(shape) / 2 + 0.13, d * (1.0 - overlap)
    return np.array([c - [0, sep / 2, 0], c + [0, sep / 2, 0], c + [0, 0, sep * 3**0.5 / 2]])


def _cluster_flow(overlap_limit, iterations=1, steps=300, tau=1.0, g=1e-5):
    """Flow driven by a body force through three fixed spheres (d = 6) overlapping pairwise by 0.2 d, in a
    periodic 24 × 16 × 16 box: (largest |u| over the run, mean u_x at the end), lattice units, float64."""
    from jaxbed.config import Config
    from jaxbed.particles import ParticleState
    from jaxbed.state import initial_state
    from jaxbed.system import add_particles

    shape, d = (24, 16, 16), 6.0
    config = Config(shape, collision=Regularized(), body_force=True, precision="float64")
    params = Params.create(tau, body_force=(g, 0.0, 0.0), dtype=jnp.float64)
    centres = _cluster_centres(shape, d, 0.2)
    props = ParticleProperties.create([0] * 3, d, fixed=True, dtype=jnp.float64)
    config, params, state = add_particles(config, params, initial_state(config), props,
                                          ParticleState.create(jnp.asarray(centres), dtype=jnp.float64),
                                          iterations=iterations, overlap_limit=overlap_limit)

    def body(s, _):
        s = step(s, params, config)
        return s, jnp.max(jnp.linalg.norm(streamed_fields(s, params, config)[2], axis=0))

    final, speeds = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(state)
    speeds = np.asarray(speeds)
    return (float(np.max(speeds)) if np.all(np.isfinite(speeds)) else np.inf,
            float(jnp.mean(macroscopic(final, params, config)[1][0])))


def test_overlapping_shells_are_stable_with_the_overlap_limit():
    """Where marker shells of overlapping particles cross, one direct-forcing pass per step is unstable
    (ibm.forcing: the slip grows when the forcing operator's spectral radius exceeds 1). Three fixed spheres
    overlapping by 0.2 d under a driven flow blow up within 300 steps without the limit (measured: step 83);
    with θ = 0.9 the flow stays slow and its mean velocity is within 10 % of three multi-direct-forcing
    passes (stable up to radius 2; measured 6 %, the usual one-pass slip)."""
    unlimited, _ = _cluster_flow(0.0)
    assert unlimited > 0.3
    limited, u_limited = _cluster_flow(0.9)
    _, u_reference = _cluster_flow(0.0, iterations=3)
    assert limited < 0.01
    assert abs(u_limited / u_reference - 1) < 0.10


def test_coupled_rollout_gradient_with_the_overlap_limit_acting():
    """Ten coupled steps of three free spheres (ρ_p/ρ = 1.5, d = 6) overlapping by 0.3 d, where the limit scales
    many markers' forces: d(Σ particle velocity²)/d(displacement along a direction) by forward and reverse mode
    agree to 1e-10 and with central differences to 1e-5 (float64)."""
    import equinox as eqx

    from jaxbed.config import Config
    from jaxbed.ibm import build_stencil
    from jaxbed.ibm.forcing import (
        forcing_row_sums,
        marker_kinematics,
        overlap_relaxation,
    )
    from jaxbed.particles import ParticleState
    from jaxbed.state import initial_state
    from jaxbed.system import add_particles

    shape, d = (20, 20, 20), 6.0
    config = Config(shape, collision=Regularized(), body_force=True, precision="float64")
    params = Params.create(0.8, body_force=(1e-5, 0.0, 0.0), gravity=(0.0, 0.0, -1e-5), dtype=jnp.float64)
    centres = _cluster_centres(shape, d, 0.3)
    props = ParticleProperties.create([0] * 3, d, density=1.5, dtype=jnp.float64)
    config, params, state = add_particles(config, params, initial_state(config), props,
                                          ParticleState.create(jnp.asarray(centres), dtype=jnp.float64),
                                          overlap_limit=0.9)
    direction = jnp.asarray(np.random.default_rng(5).standard_normal((3, 3)))
    p0 = state.particles
    x_m = marker_kinematics(p0.position, p0.quaternion, p0.velocity, p0.omega, params.markers)[0]
    stencil = build_stencil(x_m, config.particles.kernel, shape, config.boundaries)
    rows = forcing_row_sums(stencil, params.markers.volume, shape)
    assert float(jnp.mean(overlap_relaxation(rows, 0.9) < 1.0)) > 0.1  # the limit acts on many markers

    def loss(s):
        start = eqx.tree_at(lambda st: st.particles.position, state, state.particles.position + s * direction)
        final = jax.lax.fori_loop(0, 10, lambda i, st: step(st, params, config), start)
        return jnp.sum(final.particles.velocity**2) * 1e8

    loss = jax.jit(loss)
    s0, h = 0.02, 1e-5
    fd = (loss(s0 + h) - loss(s0 - h)) / (2 * h)
    _, tangent = jax.jvp(loss, (s0,), (1.0,))
    grad = jax.grad(loss)(s0)
    assert np.isfinite(float(grad)) and abs(float(fd)) > 1e-8
    np.testing.assert_allclose(float(grad), float(tangent), rtol=1e-10)
    np.testing.assert_allclose(float(tangent), float(fd), rtol=1e-5)
