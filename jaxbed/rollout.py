"""Rollouts: `lax.scan` over steps, with a save function and a differentiation policy.

The rollout never keeps full fields per step: a `save(state, params, config) -> pytree` is applied
every `save_every` steps and only its output is stacked.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import operator
from dataclasses import dataclass
from functools import lru_cache, partial
from itertools import accumulate
from typing import Callable

import jax
from jax import lax

from .config import Config
from .fluid.adjoint import reverse_mode_operator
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
    collision = reverse_mode_operator(config.collision)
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
    """Nested checkpointing for long reverse-mode horizons (Griewank & Walther, *Evaluating Derivatives*,
    2nd ed. 2008, ch. 12): an outer scan over blocks of steps, each block rematerialised in the backward
    pass, each step inside it checkpointed too.

    `chunk` is the number of steps per chunk, or a tuple of group sizes, innermost first: `(c,)` (or `c`) =
    chunks of c steps; `(c, g)` = chunks of c steps, checkpointed in groups of g chunks (blocks of c·g
    steps); and so on. Reverse mode then holds at most `live_states(n)` = ⌊n/B⌋ + Σ c checkpoint States
    at once for n >= B (B the outermost block's length: the outer boundaries, plus one block's boundaries
    at every level below while it is replayed), and the linearization of the one step being differentiated
    (≈ 14 States in the coupled twin, ≈ 4 for the fluid alone, benchmarks/RESULTS.md). Each level replays
    the horizon once more (about one forward run of time per level); the States held fall from ≈ 2√n with
    one level to ≈ 3∛n with two and ≈ (L + 1)·n^(1/(L+1)) with L. `for_states(n, k)` picks the fewest
    levels that hold at most k States. `hand_adjoint` as in `CheckpointedStep`.
    """

    chunk: int | tuple[int, ...]
    hand_adjoint: bool = True

    MAX_LEVELS = 4

    def __post_init__(self):
        if isinstance(self.chunk, list):
            object.__setattr__(self, "chunk", tuple(self.chunk))
        if not self.levels or any(c < 1 for c in self.levels):
            raise ValueError(f"CheckpointedChunks.chunk = {self.chunk}; every size must be >= 1")

    @property
    def levels(self) -> tuple[int, ...]:
        """The group sizes, innermost first."""
        return tuple(int(c) for c in self.chunk) if isinstance(self.chunk, tuple) else (int(self.chunk),)

    def live_states(self, n_steps: int) -> int:
        """The most checkpoint States reverse mode holds at once over `n_steps` steps (the one step's
        linearization not counted)."""
        return _live(int(n_steps), _block_lengths(self.levels))

    @staticmethod
    def for_states(n_steps: int, stored_states: int, hand_adjoint: bool = True) -> "CheckpointedChunks":
        """The policy holding at most `stored_states` checkpoint States at once over `n_steps` steps: the
        fewest levels that fit (each costs one more replay of the horizon); among those, sizes that divide
        the horizon (a remainder compiles the step once more), then the fewest States. ValueError naming
        the smallest number that fits if no layout of up to `MAX_LEVELS` levels does."""
        n, k = int(n_steps), int(stored_states)
        for depth in range(1, CheckpointedChunks.MAX_LEVELS + 1):
            fitting = [lay for lay in _layouts(n, depth) if lay[1] <= k]
            if fitting:
                sizes = min(fitting)[2]
                return CheckpointedChunks(sizes[0] if len(sizes) == 1 else sizes, hand_adjoint)
        fewest = min(f for d in range(1, CheckpointedChunks.MAX_LEVELS + 1)
                     if (f := CheckpointedChunks.fewest_states(n, d)) is not None)
        raise ValueError(f"stored_states = {k} is too few for {n} steps: nested checkpointing of up to "
                         f"{CheckpointedChunks.MAX_LEVELS} levels holds at least {fewest} States; give "
                         f"stored_states >= {fewest}, or none for one State per step")

    @staticmethod
    def fewest_states(n_steps: int, depth: int, exact: bool = False) -> int | None:
        """The fewest checkpoint States a layout of `depth` levels holds over `n_steps` steps (`exact`: among
        sizes that divide `n_steps`; None if there are none)."""
        lives = [live for remainder, live, _ in _layouts(int(n_steps), int(depth)) if not (exact and remainder)]
        return min(lives, default=None)

    def wrap(self, body):
        return jax.checkpoint(body)

    def configure(self, config):
        return _reverse_mode_config(config, self.hand_adjoint)

    def scan(self, body, state, n_steps):
        return _nested_scan(jax.checkpoint(body), state, int(n_steps), _block_lengths(self.levels))


def _block_lengths(sizes) -> tuple[int, ...]:
    """Steps per block at each level, innermost first: c_1, c_1 c_2, …"""
    return tuple(accumulate(sizes, operator.mul))


def _live(n: int, blocks: tuple[int, ...]) -> int:
    """Checkpoint States `_nested_scan` holds at once over n steps: the q = n // B boundaries of its outer
    scan, plus the most held while one block, or the remainder after the q blocks, is reversed."""
    if not blocks:
        return n                                        # every step checkpointed: one State per step
    q, r = divmod(n, blocks[-1])
    return q + max(_live(blocks[-1], blocks[:-1]) if q else 0, _live(r, blocks[:-1]) if r else 0)


def _nested_scan(inner, state, n: int, blocks: tuple[int, ...]):
    """n steps of the checkpointed step `inner`: n // B checkpointed blocks of B = blocks[-1] steps, each
    the same nesting one level down, then the remainder one level down."""
    if not blocks:
        return lax.scan(inner, state, None, length=n)[0] if n else state
    q, r = divmod(n, blocks[-1])
    if q:
        @jax.checkpoint
        def one_block(s, _):
            return _nested_scan(inner, s, blocks[-1], blocks[:-1]), None

        state = lax.scan(one_block, state, None, length=q)[0]
    return _nested_scan(inner, state, r, blocks[:-1]) if r else state


@lru_cache(maxsize=64)
def _layouts(n: int, depth: int) -> list:
    """(leaves a remainder, States held, sizes) of every candidate layout of `depth` levels over n steps."""
    return [(n % math.prod(s) != 0, _live(n, _block_lengths(s)), s) for s in _candidate_sizes(n, depth)]


def _candidate_sizes(n: int, depth: int):
    """Group sizes of `depth` levels, innermost first: every factorisation of n into depth + 1 factors
    (the last one the number of outer blocks) with sizes >= 2, near-uniform sizes ≈ n^(1/(depth+1)) that
    need not divide n, and, with one level, a single chunk of all n steps."""
    small = [d for d in range(1, math.isqrt(n) + 1) if n % d == 0]
    divisors = sorted(set(small + [n // d for d in small]))

    def factorisations(m, parts):
        if parts == 1:
            yield (m,)
            return
        for d in (d for d in divisors if d <= m and m % d == 0):
            for rest in factorisations(m // d, parts - 1):
                yield (d,) + rest

    base = max(2, math.floor(n ** (1.0 / (depth + 1))))
    uniform = [tuple(c + 1 if i < extra else c for i in range(depth))
               for c in (base, base + 1) for extra in range(depth)]
    candidates = [f[:-1] for f in factorisations(n, depth + 1)] + uniform
    valid = {s for s in candidates if min(s) >= 2 and math.prod(s) <= n} | ({(n,)} if depth == 1 else set())
    return sorted(valid)


def advance(state: State, params: Params, config: Config, n_steps: int, policy: GradientPolicy = PlainScan()):
    """`n_steps` steps with no output; returns the final State."""
    config = policy.configure(config)

    def body(s, _):
        return step(s, params, config), None

    return policy.scan(body, state, n_steps)


def advance_probed(state: State, params: Params, config: Config, n_steps: int,
                   probe: Callable[[State, Params, Config], object], policy: GradientPolicy = PlainScan()):
    """`n_steps` steps, returning (final State, `probe(state)` after every step, stacked (n_steps, ...)).
    The policy's step wrapper applies; nested-checkpoint policies scan the steps in one level here."""
    config = policy.configure(config)

    def body(s, _):
        s = step(s, params, config)
        return s, probe(s, params, config)

    return lax.scan(policy.wrap(body), state, None, length=n_steps)


def rollout(
    state: State,
    params: Params,
    config: Config,
    n_records: int,
    save_every: int,
    save: Callable[[State, Params, Config], object],
    policy: GradientPolicy = PlainScan(),
    probe: Callable[[State, Params, Config], object] | None = None,
):
    """`n_records · save_every` steps, returning (final State, stacked `save` outputs (n_records, ...)).

    The record is taken after each block of `save_every` steps. With a `probe` (a small pytree per
    step, e.g. one body's pose), the outputs are (records, probes), probes stacked (n_records, save_every, ...).
    """

    def block(s, _):
        if probe is None:
            s = advance(s, params, config, save_every, policy)
            return s, save(s, params, config)
        s, dense = advance_probed(s, params, config, save_every, probe, policy)
        return s, (save(s, params, config), dense)

    return lax.scan(block, state, None, length=n_records)


@partial(jax.jit, static_argnames=("config", "n_steps"))
def run_steps(state: State, params: Params, config: Config, n_steps: int) -> State:
    """Jitted convenience: advance `n_steps` steps."""
    return advance(state, params, config, n_steps)
