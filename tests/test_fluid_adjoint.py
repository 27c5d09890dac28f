"""The hand-written adjoint of the regularized collision (`jaxbed.fluid.adjoint`): the same cotangents as
JAX's own differentiation of `Regularized`, and the memory it saves in a checkpointed backward pass.
float64; lattice units."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.fluid import NoSlip, Periodic, Regularized
from jaxbed.fluid.adjoint import RegularizedAdjoint
from jaxbed.lattice import D3Q19, D3Q27
from jaxbed.params import Params
from jaxbed.rollout import CheckpointedChunks, CheckpointedStep, PlainScan, advance
from jaxbed.state import initial_state

jax.config.update("jax_enable_x64", True)


def _inputs(lattice, with_force, shape=(4, 5, 3), seed=1):
    rng = np.random.default_rng(seed)
    f = tuple(jnp.asarray(0.01 * rng.standard_normal(shape)) for _ in range(lattice.q))
    drho = jnp.asarray(0.01 * rng.standard_normal(shape))
    u = jnp.asarray(0.05 * rng.standard_normal((3,) + shape))
    force = jnp.asarray(1e-3 * rng.standard_normal((3,) + shape)) if with_force else None
    return (f, drho, u, force, jnp.float64(1.0 / 0.53)), tuple(jnp.asarray(rng.standard_normal(shape))
                                                              for _ in range(lattice.q))


@pytest.mark.parametrize("lattice", [D3Q19, D3Q27], ids=lambda v: v.name)
@pytest.mark.parametrize("with_force", [False, True], ids=["no force", "force"])
def test_hand_adjoint_equals_autodiff_of_the_regularized_collision(lattice, with_force):
    """Random populations, density, velocity (|u| ~ 0.05), force and cotangent: every input's cotangent (f_q,
    δρ, u, F, ω) agrees with `jax.vjp` of `Regularized` to 1e-12 of its largest entry, and the forward
    values to round-off."""
    args, g = _inputs(lattice, with_force)
    (y_ref, vjp_ref), (y, vjp) = (jax.vjp(lambda *a: op(*a, lattice), *args)
                                  for op in (Regularized(), RegularizedAdjoint()))
    for a, b in zip(y_ref, y):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-15)
    ref, got = jax.tree.leaves(vjp_ref(g)), jax.tree.leaves(vjp(g))
    assert len(ref) == len(got) == lattice.q + 3 + with_force  # f_q, δρ, u, ω and F
    for i, (a, b) in enumerate(zip(ref, got)):
        scale = float(jnp.max(jnp.abs(a)))
        # the rest population (c = 0) has no second moment: its cotangent is zero; every other one is not
        assert scale > 0 or i == 0, i
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * scale)


SHAPE = (16, 16, 24)


def _fluid_backward_states(policy, n_steps=4, stored=None):
    """Compiled temporaries of the reverse-mode gradient of Σ f² after `n_steps` checkpointed steps of a sheared,
    forced channel (regularized collision), minus the `stored` States (default one per step): the backward pass
    of one step."""
    config = Config(SHAPE, precision="float64", boundaries=(Periodic(), Periodic(), NoSlip()), body_force=True)
    z = jnp.arange(SHAPE[2], dtype=jnp.float64)
    u = jnp.zeros((3,) + SHAPE).at[0].set(0.02 * jnp.sin(jnp.pi * (z + 0.5) / SHAPE[2]))
    state = initial_state(config, u=u)
    state_bytes = sum(fq.nbytes for fq in state.f)

    def loss(omega, s):
        params = Params(omega=omega, body_force=jnp.asarray([1e-6, 0.0, 0.0]), gravity=jnp.zeros(3))
        return sum(jnp.sum(fq * fq) for fq in advance(s, params, config, n_steps, policy).f)

    compiled = jax.jit(jax.grad(loss)).lower(jnp.float64(1.0 / 0.52), state).compile()
    grad = float(compiled(jnp.float64(1.0 / 0.52), state))
    held = compiled.memory_analysis().temp_size_in_bytes / state_bytes
    return held - (n_steps if stored is None else stored), grad


def test_hand_adjoint_shrinks_the_backward_pass_of_a_step():
    """The backward pass of one checkpointed fluid step holds ≈ 16 States with JAX's differentiation of the
    collision and ≈ 4 with the hand-written adjoint (3.7 of them the stream's; benchmarks/RESULTS.md, measured on
    the wet twin's 24 × 24 × 60 lattice); here bounded by 6 against more than 10, for the same gradient."""
    lean, grad_lean = _fluid_backward_states(CheckpointedStep())
    plain, grad_plain = _fluid_backward_states(CheckpointedStep(hand_adjoint=False))
    assert lean <= 6.0 < 10.0 < plain, (lean, plain)
    assert grad_lean == pytest.approx(grad_plain, rel=1e-12)


def test_nested_chunks_hold_their_live_states_plus_one_step():
    """24 fluid steps with every step checkpointed (24 States), one level of chunks (4: 6 + 4 States), two levels
    (2 grouped by 3: 4 + 3 + 2) and two levels with a remainder (5 grouped by 2: 2 + 2 + 5, the last 4 steps
    one level down): beyond `live_states`, each holds the same one step's backward pass, within 1 State of the
    first, and gives the same gradient (rel 1e-12)."""
    policies = (CheckpointedStep(), CheckpointedChunks(4), CheckpointedChunks((2, 3)), CheckpointedChunks((5, 2)))
    assert [p.live_states(24) for p in policies[1:]] == [10, 9, 9]
    beyond, grads = zip(*(_fluid_backward_states(p, 24, 24 if i == 0 else p.live_states(24))
                          for i, p in enumerate(policies)))
    assert all(abs(b - beyond[0]) <= 1.0 for b in beyond) and beyond[0] <= 6.0, beyond
    assert all(g == pytest.approx(grads[0], rel=1e-12) for g in grads), grads


def test_forward_mode_through_checkpointed_steps_needs_the_autodiff_collision():
    """A `custom_vjp` has no forward-mode derivative: `jax.jvp` through the hand adjoint fails loudly, and with
    `hand_adjoint=False` the checkpointed rollout's tangent equals the one of the plain scan."""
    config = Config((6, 6, 6), precision="float64", body_force=True)
    state = initial_state(config, u=jnp.full((3, 6, 6, 6), 0.01))

    def kinetic(omega, policy):
        params = Params(omega=omega, body_force=jnp.asarray([1e-5, 0.0, 0.0]), gravity=jnp.zeros(3))
        return sum(jnp.sum(fq * fq) for fq in advance(state, params, config, 3, policy).f)

    om = (jnp.float64(1.6),)
    with pytest.raises(TypeError, match="custom_vjp"):
        jax.jvp(partial(kinetic, policy=CheckpointedStep()), om, (jnp.float64(1.0),))
    _, t_plain = jax.jvp(partial(kinetic, policy=PlainScan()), om, (jnp.float64(1.0),))
    _, t_ckpt = jax.jvp(partial(kinetic, policy=CheckpointedStep(hand_adjoint=False)), om, (jnp.float64(1.0),))
    assert float(t_ckpt) == pytest.approx(float(t_plain), rel=1e-12) and float(t_plain) != 0.0
