"""Rollouts: `lax.scan` over steps, with a save function and a differentiation policy.

The rollout never keeps full fields per step: a `save(state, params, config) -> pytree` is applied
every `save_every` steps and only its output is stacked (STYLE.md §9).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from functools import partial
from typing import Callable

import jax
from jax import lax

from .config import Config
from .params import Params
from .state import State
from .step import step


class GradientPolicy(abc.ABC):
    """How a rollout is differentiated: wraps the step body (and may nest scans)."""

    @abc.abstractmethod
    def wrap(self, body: Callable) -> Callable:
        """Return the scan body used for one block of steps."""


@dataclass(frozen=True)
class PlainScan(GradientPolicy):
    """Differentiate through `lax.scan` directly: reverse mode stores every step's residuals.
    Fine for forward mode (`jax.jvp`) and for short horizons."""

    def wrap(self, body):
        return body


@dataclass(frozen=True)
class CheckpointedStep(GradientPolicy):
    """Rematerialise each step in the backward pass (`jax.checkpoint` on the step body): reverse
    mode stores one State per step instead of every intermediate of the step."""

    def wrap(self, body):
        return jax.checkpoint(body)


def advance(state: State, params: Params, config: Config, n_steps: int, policy: GradientPolicy = PlainScan()):
    """`n_steps` steps with no output; returns the final State."""

    def body(s, _):
        return step(s, params, config), None

    return lax.scan(policy.wrap(body), state, None, length=n_steps)[0]


def rollout(
    state: State,
    params: Params,
    config: Config,
    n_records: int,
    save_every: int,
    save: Callable[[State, Params, Config], object],
    policy: GradientPolicy = PlainScan(),
):
    """`n_records · save_every` steps, returning (final State, stacked `save` outputs (n_records, ...)).

    The record is taken after each block of `save_every` steps.
    """

    def block(s, _):
        s = advance(s, params, config, save_every, policy)
        return s, save(s, params, config)

    return lax.scan(block, state, None, length=n_records)


@partial(jax.jit, static_argnames=("config", "n_steps"))
def run_steps(state: State, params: Params, config: Config, n_steps: int) -> State:
    """Jitted convenience: advance `n_steps` steps."""
    return advance(state, params, config, n_steps)
