"""A collision operator written outside the package from its documented interface
(`fluid.collision.CollisionOperator`; docs/extending.md) runs in the step unchanged and is validated
against the analytic decay of a shear wave, u_x = A sin(k z) e^{−ν k² t}."""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed.config import Config
from jaxbed.fluid.collision import BGK, CollisionOperator
from jaxbed.fluid.equilibrium import equilibrium_q
from jaxbed.fluid.forcing import dot3
from jaxbed.params import Params
from jaxbed.rollout import run_steps
from jaxbed.state import initial_state
from jaxbed.step import macroscopic


@dataclass(frozen=True)
class UserBGK(CollisionOperator):
    """Single relaxation time, no body force: f*_q = f_q − ω (f_q − f^eq_q) (Bhatnagar, Gross & Krook 1954)."""

    name: str = "user_bgk"

    def __call__(self, f, drho, u, force, omega, lattice):
        assert force is None, "this example has no forcing term"
        usq = dot3(u, u)
        return tuple(f[q] - omega * (f[q] - equilibrium_q(lattice, q, drho, u, usq)) for q in range(lattice.q))


def _shear_wave(collision, tau=0.8, n=64, amplitude=1e-3, steps=1600):
    config = Config((4, 4, n), collision=collision, precision="float64")
    params = Params.create(tau, dtype=jnp.float64)
    z = np.arange(n) + 0.5
    k = 2 * math.pi / n
    u = np.zeros((3, 4, 4, n))
    u[0] = amplitude * np.sin(k * z)[None, None, :]
    state = run_steps(initial_state(config, u=jnp.asarray(u)), params, config, steps)
    _, u_end = macroscopic(state, params, config)
    ux = np.asarray(u_end[0, 0, 0])
    measured = 2.0 / n * float(np.sum(ux * np.sin(k * z)))  # the mode's amplitude
    nu = (tau - 0.5) / 3.0
    return measured, amplitude * math.exp(-nu * k * k * steps), np.asarray(jax.tree.leaves(state.f)[0])


def test_a_user_operator_decays_a_shear_wave_at_its_viscosity_and_matches_bgk():
    measured, analytic, f_user = _shear_wave(UserBGK())
    assert abs(measured / analytic - 1.0) < 5e-3, (measured, analytic)  # O((kΔx)²) lattice error: 0.9 % at n = 32
    _, _, f_bgk = _shear_wave(BGK())
    np.testing.assert_allclose(f_user, f_bgk, rtol=0, atol=1e-15)
