"""Rollouts: `lax.scan` over steps, with a save function and a differentiation policy.

The rollout never keeps full fields per step: a `save(state, params, config) -> pytree` is applied
every `save_every` steps and only its output is stacked (STYLE.md §9).
"""

from __future__ import annotations

import abc
import dataclasses
import math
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

    def scan(self, body: Callable, state, n_steps: int):
        """Run `body(state, None) -> (state, None)` `n_steps` times; returns the final state."""
        return lax.scan(self.wrap(body), state, None, length=n_steps)[0]

    def configure(self, config: Config) -> Config:
        """The configuration the steps run with under this policy (the given one unless overridden)."""
        return config


def _reverse_mode_config(config: Config, hand_adjoint: bool) -> Config:
    """`config` with its collision's hand-written reverse-mode adjoint (`fluid.adjoint`), if asked and it has one."""
    if not hand_adjoint or not config.fluid:
        return config
    collision = config.collision.for_reverse_mode()
    return config if collision is config.collision else dataclasses.replace(config, collision=collision)


@dataclass(frozen=True)
class PlainScan(GradientPolicy):
    """Differentiate through `lax.scan` directly: reverse mode stores every step's residuals.
    Fine for forward mode (`jax.jvp`) and for short horizons."""

    def wrap(self, body):
        return body


@dataclass(frozen=True)
class CheckpointedStep(GradientPolicy):
    """Rematerialise each step in the backward pass (`jax.checkpoint` on the step body): reverse
    mode stores one State per step instead of every intermediate of the step.

    `hand_adjoint` (default on) runs the collision with its hand-written adjoint where it has one
    (`fluid.adjoint`: a fluid step's backward pass then holds ≈ 4 States instead of ≈ 16).
    That operator has no forward-mode derivative: pass `hand_adjoint=False` to `jax.jvp` through a
    checkpointed rollout (forward mode needs no checkpoints; `PlainScan` is its policy)."""

    hand_adjoint: bool = True

    def wrap(self, body):
        return jax.checkpoint(body)

    def configure(self, config):
        return _reverse_mode_config(config, self.hand_adjoint)


@dataclass(frozen=True)
class CheckpointedChunks(GradientPolicy):
    """Nested checkpointing for long reverse-mode horizons: an outer scan over chunks of `chunk`
    steps, each chunk rematerialised in the backward pass, each step inside it checkpointed too.

    Reverse mode then stores ⌈n/chunk⌉ States at the chunk boundaries plus `chunk` States while one
    chunk is replayed, instead of one per step, and the linearization of the one step being
    differentiated (≈ 14 States in the coupled twin, ≈ 4 for the fluid alone, benchmarks/RESULTS.md):
    `chunk` ≈ √n minimises the sum; a smaller number of stored boundary States (larger `chunk`) costs
    no extra time (every step is recomputed once either way) but more memory during the replay.
    `for_states(n, k)` picks `chunk` for k boundary States. `hand_adjoint` as in `CheckpointedStep`.
    """

    chunk: int
    hand_adjoint: bool = True

    def __post_init__(self):
        if int(self.chunk) < 1:
            raise ValueError(f"CheckpointedChunks.chunk = {self.chunk}; must be >= 1")

    @staticmethod
    def for_states(n_steps: int, stored_states: int, hand_adjoint: bool = True) -> "CheckpointedChunks":
        """The policy that keeps about `stored_states` chunk-boundary States over `n_steps` steps; a chunk
        that divides `n_steps` (up to twice as long) is preferred, which avoids compiling a remainder scan."""
        chunk = max(1, math.ceil(n_steps / max(1, int(stored_states))))
        exact = next((c for c in range(chunk, 2 * chunk + 1) if n_steps % c == 0), None)
        return CheckpointedChunks(exact or chunk, hand_adjoint)

    def wrap(self, body):
        return jax.checkpoint(body)

    def configure(self, config):
        return _reverse_mode_config(config, self.hand_adjoint)

    def scan(self, body, state, n_steps):
        inner = jax.checkpoint(body)
        n_chunks, rest = divmod(int(n_steps), int(self.chunk))

        @jax.checkpoint
        def one_chunk(s, _):
            return lax.scan(inner, s, None, length=self.chunk)[0], None

        state = lax.scan(one_chunk, state, None, length=n_chunks)[0]
        return lax.scan(inner, state, None, length=rest)[0] if rest else state


def advance(state: State, params: Params, config: Config, n_steps: int, policy: GradientPolicy = PlainScan()):
    """`n_steps` steps with no output; returns the final State."""
    config = policy.configure(config)

    def body(s, _):
        return step(s, params, config), None

    return policy.scan(body, state, n_steps)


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
