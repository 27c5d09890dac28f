"""Gradient policies of a calibration: how the Jacobian of the residuals is obtained.

A calibration needs J = ∂r/∂θ of the normalised residuals r (R,) with respect to the P fitted
parameters: the gradient of the loss ½|r|² is Jᵀr and the Gauss–Newton curvature JᵀJ.

    ForwardMode   P forward-mode passes (`jax.jacfwd`, vmapped tangents) through a plain scan:
                  the memory of about P + 1 forward runs and no stored history. The default for a
                  handful of parameters.
    ReverseMode   R reverse-mode passes (`jax.jacrev`) through a checkpointed rollout: every step
                  rematerialised, and at most `stored_states` States held at once at the boundaries
                  of nested chunks (`CheckpointedChunks.for_states`: the fewest levels that fit;
                  None: one State per step, `CheckpointedStep`; `checkpoint=False`: a plain scan
                  storing every intermediate, for short horizons and for checking the checkpointed
                  ones). Memory ≈ (stored_states + one step's linearization) States. For many
                  parameters and few residuals.
                  The checkpointed policies run the regularized collision with its hand-written
                  adjoint (`fluid.adjoint`; `hand_adjoint=False`: JAX's own differentiation).
    AutoMode      forward mode while P ≤ R, else reverse mode: resolved by `fit` from the targets.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable

import jax

from ..rollout import CheckpointedChunks, CheckpointedStep, GradientPolicy, PlainScan


class GradientMode(abc.ABC):
    """How (r, J) of a residual function θ ↦ r is computed, and which scan policy the rollout uses."""

    @abc.abstractmethod
    def scan_policy(self, n_steps: int) -> GradientPolicy:
        """The rollout policy for a horizon of `n_steps` steps."""

    @abc.abstractmethod
    def residuals_and_jacobian(self, fn: Callable, theta):
        """(r (R,), J (R, P)) of the residual function `fn` at θ (P,); `fn` runs its rollout with
        `scan_policy`."""


def _residuals_and(jacobian, fn, theta):
    """(r, J) with one evaluation of fn: the residuals ride along as the Jacobian's auxiliary output."""
    jac, r = jacobian(lambda t: (lambda v: (v, v))(fn(t)), has_aux=True)(theta)
    return r, jac


@dataclass(frozen=True)
class ForwardMode(GradientMode):
    """Forward mode: one tangent per parameter, all in one vmapped pass."""

    def scan_policy(self, n_steps):
        return PlainScan()

    def residuals_and_jacobian(self, fn, theta):
        return _residuals_and(jax.jacfwd, fn, theta)


@dataclass(frozen=True)
class ReverseMode(GradientMode):
    """Reverse mode through a checkpointed rollout; `stored_states` the most checkpoint States held at once
    (`rollout.CheckpointedChunks.for_states`; too few for the horizon is a ValueError naming the fewest that
    fit), `hand_adjoint` whether the collision uses its hand-written adjoint (`rollout.CheckpointedStep`)."""

    stored_states: int | None = None
    checkpoint: bool = True
    hand_adjoint: bool = True

    def __post_init__(self):
        if self.stored_states is not None and int(self.stored_states) < 1:
            raise ValueError(f"ReverseMode.stored_states = {self.stored_states}; must be >= 1 (or None)")

    def scan_policy(self, n_steps):
        if not self.checkpoint:
            return PlainScan()
        if self.stored_states is None or int(self.stored_states) >= n_steps:  # one State per step fits
            return CheckpointedStep(self.hand_adjoint)
        return CheckpointedChunks.for_states(n_steps, self.stored_states, self.hand_adjoint)

    def residuals_and_jacobian(self, fn, theta):
        return _residuals_and(jax.jacrev, fn, theta)


@dataclass(frozen=True)
class AutoMode(GradientMode):
    """The cheaper of the two for the problem at hand, chosen by `fit` once the targets are known
    (`resolve`): forward mode while the P parameters are no more than the R residuals (P tangent
    passes against R adjoint passes, each about one forward run), reverse mode (with `stored_states`)
    otherwise. Until then it answers as the reverse mode would, so that a stored-States budget too small
    for a horizon is refused before anything runs."""

    stored_states: int | None = None

    def resolve(self, n_parameters: int, n_residuals: int) -> GradientMode:
        return ForwardMode() if n_parameters <= n_residuals else ReverseMode(self.stored_states)

    def scan_policy(self, n_steps):
        return ReverseMode(self.stored_states).scan_policy(n_steps)

    def residuals_and_jacobian(self, fn, theta):
        raise TypeError("AutoMode: resolve(n_parameters, n_residuals) to a forward or reverse mode first")


MODES = {"auto": AutoMode, "forward": ForwardMode, "reverse": ReverseMode}


def make_mode(name: str, stored_states: int | None = None) -> GradientMode:
    """A mode by its name in a calibration file: "auto" (forward while the parameters are no more than
    the residuals, else reverse), "forward" or "reverse" (reverse and auto with `stored_states`)."""
    if name not in MODES:
        raise ValueError(f"gradient.mode = {name!r}; valid: {', '.join(MODES)}")
    if name == "forward":
        return ForwardMode()
    return ReverseMode(stored_states) if name == "reverse" else AutoMode(stored_states)
