"""Differentiability of the fluid step: AD against central finite differences (float64).

Loss: kinetic energy after 50 steps of a decaying Taylor–Green flow with a uniform body force
along x — it depends on both the relaxation rate ω (viscous decay) and the body force (acceleration).
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.fluid import BGK, TRT, FreeSlip, NoSlip, Periodic, Regularized
from jaxbed.params import Params
from jaxbed.rollout import CheckpointedChunks, CheckpointedStep, PlainScan, advance
from jaxbed.state import initial_state
from jaxbed.step import kinetic_energy

from .flows import taylor_green

SHAPE = (8, 8, 6)
N_STEPS = 50


def _setup(collision, boundaries):
    config = Config(SHAPE, collision=collision, precision="float64", body_force=True, boundaries=boundaries)
    rho, u, _ = taylor_green(SHAPE, 0.02)
    return config, initial_state(config, rho, u)


def _loss(omega, force_x, config, state, policy=PlainScan()):
    params = Params(omega=omega, body_force=jnp.stack([force_x, 0.0, 0.0]), gravity=jnp.zeros(3))
    final = advance(state, params, config, N_STEPS, policy)
    return kinetic_energy(final, params, config)


CASES = [
    (BGK(), (Periodic(),) * 3),
    pytest.param(TRT(), (Periodic(), Periodic(), NoSlip()), marks=pytest.mark.slow),
    (Regularized(), (Periodic(), Periodic(), FreeSlip())),
]


@pytest.mark.parametrize("collision,boundaries", CASES, ids=lambda x: getattr(x, "name", "walls"))
def test_grad_and_jvp_match_finite_differences(collision, boundaries):
    config, state = _setup(collision, boundaries)
    loss = jax.jit(partial(_loss, config=config, state=state))
    x0 = (jnp.float64(1.0 / 0.8), jnp.float64(1e-5))
    grad = jax.grad(loss, argnums=(0, 1))(*x0)
    for i, h in enumerate([1e-5, 1e-9]):
        e = [0.0, 0.0]
        e[i] = h
        plus = loss(x0[0] + e[0], x0[1] + e[1])
        minus = loss(x0[0] - e[0], x0[1] - e[1])
        fd = float(plus - minus) / (2 * h)
        tangent = (jnp.float64(e[0] / h), jnp.float64(e[1] / h))
        _, jvp = jax.jvp(loss, x0, tangent)
        assert np.isfinite(float(grad[i])) and abs(fd) > 0
        assert abs(float(grad[i]) / fd - 1) < 1e-6, (i, float(grad[i]), fd)
        assert abs(float(jvp) / fd - 1) < 1e-6, (i, float(jvp), fd)


def test_checkpointed_gradient_equals_plain():
    config, state = _setup(Regularized(), (Periodic(), Periodic(), FreeSlip()))
    x0 = (jnp.float64(1.0 / 0.7), jnp.float64(1e-5))
    plain = jax.grad(partial(_loss, config=config, state=state, policy=PlainScan()), argnums=(0, 1))(*x0)
    for policy in (CheckpointedStep(), CheckpointedChunks(7), CheckpointedChunks.for_states(50, 12),
                   CheckpointedChunks((2, 3))):
        ckpt = jax.grad(partial(_loss, config=config, state=state, policy=policy), argnums=(0, 1))(*x0)
        np.testing.assert_allclose(np.array(ckpt), np.array(plain), rtol=1e-12, err_msg=str(policy))


def test_for_states_holds_at_most_the_stored_states_with_the_fewest_levels():
    """`for_states(n, k)` never holds more than k States, uses a deeper nesting only when the shallower ones
    cannot fit (each level replays the horizon once more), prefers sizes that divide n, and names the fewest
    States that fit when k is too few. The counts are those of the nesting, worked by hand for n = 200:
    one level at best 10 + 20 = 30 exactly (28 with a remainder), two levels 8 + 5 + 5 = 18."""
    assert CheckpointedChunks(20).live_states(200) == 30 and CheckpointedChunks((5, 5)).live_states(200) == 18
    assert CheckpointedChunks((3, 3)).live_states(200) == 22 + 3 + 3  # 22 blocks of 9, then 2 steps
    assert CheckpointedChunks.for_states(200, 30).levels in ((10,), (20,))
    assert CheckpointedChunks.for_states(200, 18).levels == (5, 5)
    for n, k in ((200, 14), (200, 29), (60, 12), (3000, 50), (7, 5), (1, 2), (199, 20)):
        policy = CheckpointedChunks.for_states(n, k)
        depth = len(policy.levels)
        assert policy.live_states(n) <= k, (n, k, policy)
        assert depth == 1 or CheckpointedChunks.fewest_states(n, depth - 1) > k, (n, k, policy)
    with pytest.raises(ValueError, match=r"stored_states = 4 is too few for 50 steps.*>= 10"):
        CheckpointedChunks.for_states(50, 4)
    with pytest.raises(ValueError, match=r"too few for 10 steps.*>= 6"):  # some depths have no layout at all
        CheckpointedChunks.for_states(10, 5)
    from jaxbed.calibration import ReverseMode  # a budget of one State per step needs no chunks

    assert ReverseMode(stored_states=60).scan_policy(60) == CheckpointedStep()
    with pytest.raises(ValueError, match="chunk"):
        CheckpointedChunks((3, 0))
