"""Solid-fraction groups: a bed of small spheres and one long cylinder evaluates the cylinder's large
box for the cylinder only, with the same internal-fluid momenta as one box for all (float64)."""

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxbed.config import Config
from jaxbed.fluid.boundary import FreeSlip, Periodic
from jaxbed.params import Params
from jaxbed.particles import (
    CYLINDER,
    SPHERE,
    ParticleProperties,
    ParticleState,
    quaternion,
)
from jaxbed.particles.hydro import internal_momenta
from jaxbed.state import initial_state
from jaxbed.system import add_particles


def _internal(rho, u, particles, params, config):
    """Internal-fluid momenta (N, 3) of every particle group of `config`, from ρ and u."""
    pc = config.particles
    return internal_momenta(rho[None] * u, particles, params.particles, pc.groups(), pc.n_particles, config.shape,
                            config.periodic)

def test_grouped_internal_momentum_equals_one_box_for_all():
    rng = np.random.default_rng(0)
    shape = (40, 40, 40)
    u = rng.normal(0, 0.01, (3, *shape))
    config = Config(shape, precision="float64", boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.6, dtype=jnp.float64)
    state = initial_state(config, u=jnp.asarray(u))
    kinds = [SPHERE] * 6 + [CYLINDER]
    props = ParticleProperties.create(kinds, [4.0] * 6 + [5.0], [0.0] * 6 + [16.0], density=1.1, dtype=jnp.float64)
    x = np.column_stack([rng.uniform(8, 32, 7), rng.uniform(8, 32, 7), rng.uniform(12, 28, 7)])
    q = quaternion.from_axis_angle(jnp.array([1.0, 0.3, 0.0]), 0.7)
    ps = ParticleState.create(x, quaternion=np.tile(np.asarray(q), (7, 1)), dtype=jnp.float64)
    config, params, state = add_particles(config, params, state, props, ps)
    pc = config.particles
    assert len(pc.solid_groups) == 2 and pc.solid_groups[0][1] == 6 and pc.solid_groups[1][1] == 19
    rho = jnp.ones(shape, jnp.float64)
    grouped = _internal(rho, jnp.asarray(u), state.particles, params, config)
    single = dataclasses.replace(config, particles=dataclasses.replace(pc, solid_groups=()))
    reference = _internal(rho, jnp.asarray(u), state.particles, params, single)
    for a, b in zip(grouped, reference):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_fixed_particles_skip_internal_momentum():
    """Fixed particles are in no solid-fraction group: their internal-fluid momentum is not evaluated
    (zero), the free ones' equals the all-evaluated reference, and a coupled step moves the free
    bodies exactly as when the fixed ones' internal momentum is evaluated (it only entered their own,
    discarded, Newton–Euler update)."""
    from jaxbed.rollout import run_steps
    from jaxbed.system import attach_particles

    rng = np.random.default_rng(1)
    shape = (24, 24, 24)
    u = rng.normal(0, 0.01, (3, *shape))
    config = Config(shape, precision="float64", boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.6, gravity=(0.0, 0.0, -1e-4), dtype=jnp.float64)
    state = initial_state(config, u=jnp.asarray(u))
    fixed = [True, True, False, True, False]
    props = ParticleProperties.create([SPHERE] * 5, 4.0, density=1.5, fixed=fixed, dtype=jnp.float64)
    x = np.array([[4.0, 4, 4], [10, 4, 4], [16, 12, 12], [4, 16, 4], [8, 16, 16]])
    ps = ParticleState.create(x, dtype=jnp.float64)
    config, params, state = add_particles(config, params, state, props, ps)
    pc = config.particles
    assert [g[0] for g in pc.solid_groups] == [(2, 4)]
    ref_config = dataclasses.replace(config, particles=dataclasses.replace(pc, solid_groups=()))
    rho = jnp.ones(shape, jnp.float64)
    p_int, l_int = _internal(rho, jnp.asarray(u), state.particles, params, config)
    p_ref, l_ref = _internal(rho, jnp.asarray(u), state.particles, params, ref_config)
    free = ~np.asarray(fixed)
    assert np.all(np.asarray(p_int)[~free] == 0) and np.all(np.asarray(l_int)[~free] == 0)
    assert float(jnp.max(jnp.abs(p_ref[~free]))) > 0  # the skipped values were not trivially zero
    np.testing.assert_allclose(np.asarray(p_int)[free], np.asarray(p_ref)[free], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(l_int)[free], np.asarray(l_ref)[free], rtol=1e-12, atol=1e-15)
    ref_state = attach_particles(state, state.particles, params, ref_config)  # coupling memory of all five
    a = run_steps(state, params, config, 5).particles
    b = run_steps(ref_state, params, ref_config, 5).particles
    np.testing.assert_allclose(np.asarray(a.position), np.asarray(b.position), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(a.velocity), np.asarray(b.velocity), rtol=0, atol=1e-13)
    assert float(jnp.max(jnp.abs(a.velocity[free]))) > 0
