"""Stability at τ → 1/2 (docs/design.md §5 extremes): 3D Taylor–Green vortex, 32³, Mach 0.1, float64.

Measured outcome on this project's CPU machine (energy E/E₀ after each 500 steps):
  τ = 0.5005: BGK and TRT(Λ=3/16) blow up (NaN) within 1000 steps; regularized decays smoothly
              (0.88, 0.44, 0.29, 0.25, 0.20, 0.14 over 3000 steps).
  τ = 0.505:  all three stay bounded and agree to a few percent.
The regularized operator is what keeps the paper's τ = 0.53 (and lower) stable.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.fluid import BGK, TRT, Regularized
from jaxbed.params import Params
from jaxbed.rollout import run_steps
from jaxbed.state import initial_state
from jaxbed.step import kinetic_energy

from .flows import taylor_green_3d

MACH = 0.1


def _energy_history(collision, tau, n_blocks, block=500, n=32):
    config = Config((n, n, n), collision=collision, precision="float64")
    params = Params.create(tau, dtype=jnp.float64)
    rho, u = taylor_green_3d(n, MACH / np.sqrt(3))
    state = initial_state(config, rho, u)
    e0 = float(kinetic_energy(state, params, config))
    out = []
    for _ in range(n_blocks):
        state = run_steps(state, params, config, block)
        out.append(float(kinetic_energy(state, params, config)) / e0)
    return np.array(out)


def _bounded(history):
    return bool(np.all(np.isfinite(history)) and np.all((history > 0) & (history <= 1.0)) and np.all(np.diff(history) <= 0))


def test_regularized_survives_tau_05005():
    assert _bounded(_energy_history(Regularized(), 0.5005, 2))


@pytest.mark.parametrize("collision", [BGK(), TRT()], ids=lambda c: c.name)
def test_bgk_and_trt_blow_up_at_tau_05005(collision):
    """Records the limit: these operators are not usable at τ = 0.5005 on this flow."""
    assert not _bounded(_energy_history(collision, 0.5005, 2))


@pytest.mark.slow
@pytest.mark.ci
def test_regularized_long_run_tau_05005():
    history = _energy_history(Regularized(), 0.5005, 6)
    assert _bounded(history)
    assert history[-1] < 0.5  # the vortex really decays (no frozen or spurious state)


@pytest.mark.slow
@pytest.mark.parametrize("collision", [BGK(), TRT(), Regularized()], ids=lambda c: c.name)
def test_all_operators_stable_at_tau_0505(collision):
    assert _bounded(_energy_history(collision, 0.505, 4))
