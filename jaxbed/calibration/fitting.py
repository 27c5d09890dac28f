"""Gradient-based calibration: fit Params so that simulated outcomes match measured ones, by Levenberg–Marquardt
(the default) or Gauss–Newton on the residuals' Jacobian, or by an optax first-order optimiser.

The loss of targets k (realizations, scenes) with normalised residuals r_k = (simulated − measured)/σ is

    L(θ) = ½ Σ_k |r_k(θ)|²,      ∇_θ L = Σ_k J_kᵀ r_k,      J_k = ∂r_k/∂θ

with θ the unconstrained parameters (`FitParameter`). The result is the iterate with the lowest loss
(an optimiser with momentum may pass the minimum and come back); there the Gauss–Newton curvature
H = Σ J_xᵀ J_x in the physical parameters x gives the covariance H⁻¹ and the quoted uncertainty
√diag(H⁻¹) — the linearised one of a least-squares fit with the targets' σ.

Every evaluation is a forward run of every target with its tangent (forward mode) or adjoint (reverse mode):
the unit of cost. A least-squares step needs one evaluation and uses its Jacobian J directly (the curvature
JᵀJ is free), which is why it arrives in a handful of evaluations where a first-order method takes tens.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from ..system import check_compatible
from .gradients import AutoMode, ForwardMode, GradientMode
from .parameters import FitParameter, apply_parameter
from .targets import Target, residuals, simulated


def physical_values(parameters, theta):
    """x (P,) of the unconstrained θ (P,)."""
    return jnp.stack([p.to_physical(theta[i]) for i, p in enumerate(parameters)])


def fitted_params(theta, target: Target, parameters: tuple):
    """The target's Params with the fitted values x(θ) written in."""
    x = physical_values(parameters, theta)
    params = target.params
    for i, p in enumerate(parameters):
        params = apply_parameter(params, target.groups, p.name, x[i])
    return params


def target_residuals(theta, target: Target, parameters: tuple, mode: GradientMode):
    """r(θ) of one target: the fitted values written into its Params, its rollout, its misfits."""
    return residuals(target, fitted_params(theta, target, parameters), mode.scan_policy(target.n_steps))


def _evaluate(theta, target: Target, parameters: tuple, mode: GradientMode):
    return mode.residuals_and_jacobian(lambda t: target_residuals(t, target, parameters, mode), theta)


def _anonymous(target: Target) -> Target:
    """The target without its (static) name, so that realizations share one compilation."""
    return dataclasses.replace(target, name="")


_evaluate_jit = eqx.filter_jit(_evaluate)
_batch_jit = eqx.filter_jit(lambda theta, targets, parameters, mode: jax.vmap(
    lambda tg: _evaluate(theta, tg, parameters, mode))(targets))
_residuals_jit = eqx.filter_jit(lambda theta, target, parameters: target_residuals(theta, target, parameters,
                                                                                  ForwardMode()))
_observables_jit = eqx.filter_jit(lambda theta, target, parameters: simulated(
    target, fitted_params(theta, target, parameters)))


def evaluate(theta, target: Target, parameters: tuple, mode: GradientMode):
    """(r, J) of one target at θ, jitted (compiled once per Config, horizon and parameter set; targets
    that differ only in their bodies, measurements or names share it)."""
    return _evaluate_jit(theta, _anonymous(target), tuple(parameters), mode)


def evaluate_batch(theta, targets: Target, parameters: tuple, mode: GradientMode):
    """(r, J) of realizations stacked along a leading axis (same Config), by `jax.vmap`.

    Under vmap the neighbour-list `lax.cond` becomes a select: the rebuild branch runs every step.
    """
    return _batch_jit(theta, _anonymous(targets), tuple(parameters), mode)


def evaluate_residuals(theta, target: Target, parameters: tuple):
    """r of one target at θ without derivatives (plain scan), jitted."""
    return _residuals_jit(theta, _anonymous(target), tuple(parameters))


def evaluate_observables(theta, target: Target, parameters: tuple):
    """The simulated observables {depth, angle[, curve]} of one target at θ, jitted."""
    return _observables_jit(theta, _anonymous(target), tuple(parameters))


def check_structure(theta, targets, parameters: tuple) -> None:
    """Raise ValueError if the fitted values at θ no longer fit a target's static Config (e.g. a
    lubrication range beyond its neighbour grid's reach: `system.check_compatible`). Host-side, cheap."""
    for i, target in enumerate(targets):
        try:
            check_compatible(target.config, fitted_params(theta, target, parameters))
        except ValueError as err:
            x = np.asarray(physical_values(parameters, theta)).tolist()
            raise ValueError(f"fit: target {target.name or i!r} at the values {x}: {err}") from None


def check_capacity(theta, targets, parameters: tuple, where: str = "") -> None:
    """Raise RuntimeError if a target's rollout at θ overflows its neighbour list (pairs missed: inside a
    differentiated rollout nothing reallocates). One forward run per target."""
    for i, target in enumerate(targets):
        if bool(evaluate_observables(theta, target, parameters)["overflow"]):
            x = np.asarray(physical_values(parameters, theta)).tolist()
            raise RuntimeError(
                f"fit: target {target.name or i!r}: the neighbour list overflowed during its rollout{where} "
                f"(values {x}); contacts were missed. Build the target from a simulation with more pair capacity "
                f"(`config, state = jaxbed.contacts.reallocate(state, params, config)`, or a larger "
                f"`capacity` in `add_contacts`) and fit again")


def _batches(targets, batch: bool):
    """Groups of target indices that can share one vmapped evaluation (same tree and leaf shapes)."""
    if not batch:
        return [[i] for i in range(len(targets))]
    groups: dict = {}
    for i, t in enumerate(targets):
        leaves, tree = jax.tree_util.tree_flatten(_anonymous(t))
        key = (tree, tuple((np.shape(v), str(np.asarray(v).dtype)) for v in leaves))
        groups.setdefault(key, []).append(i)
    return list(groups.values())


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg–Marquardt on the unconstrained θ (Levenberg 1944; Marquardt 1963; the diagonal scaling of
    Moré 1978): from the last accepted point, the step δ solves (JᵀJ + λ min(1, |r|) D) δ = −Jᵀr with
    D = diag(JᵀJ) (floored at 10⁻¹² of its largest entry); a step that lowers the loss is accepted and λ
    shrinks by `decrease`, otherwise it is rejected and λ grows by `increase`. `damping` is λ's start value.
    The factor min(1, |r|) on the normalised residuals (|r| = 1 is one standard deviation of the targets)
    leaves the damping as it is away from the optimum and lets it vanish with the residual near a
    zero-residual optimum, which makes the convergence there quadratic (Yamashita & Fukushima 2001;
    Fan & Yuan 2005, who take λ_k ∝ |r_k|); with λ alone it is linear at a rate ≈ λ.

    Two safeguards for residuals whose local derivative is a poor guide to their trend (a bed's depth against
    friction: rough on the scale of a few per cent of μ) and for the logit transform of a bounded parameter,
    whose Jacobian vanishes towards the bounds: every step is shortened to |δ| ≤ `max_step` (a trust radius
    on θ; 2 moves a parameter in the middle of its range by ≈ 40 % of the range), and a rejected step raises λ
    to at least 1, where the scaled damping first shortens the step (to half the Gauss–Newton step or less),
    instead of by `increase` from a λ too small to change it.

    Stops when an accepted step lowers the loss by less than `loss_rtol` of it, or moves θ by less than
    `step_rtol` (|θ| + `step_rtol`), or when λ exceeds 10¹⁰ (no step lowers the loss). `damping = 0` with
    `adaptive = False` is plain Gauss–Newton, whose rejected steps are halved instead (`gauss_newton`)."""

    damping: float = 1e-3
    increase: float = 4.0
    decrease: float = 1.0 / 3.0
    loss_rtol: float = 1e-6
    step_rtol: float = 1e-6
    adaptive: bool = True
    max_step: float = 2.0

    name = "levenberg_marquardt"

    def step(self, j, r, lam):
        """δ (P,) at the accepted point's Jacobian j (R, P) and residuals r (R,), damping λ."""
        a, g = j.T @ j, j.T @ r
        d = np.maximum(np.diag(a), 1e-12 * max(float(np.max(np.diag(a))), 1e-300))
        lam = lam * min(1.0, float(np.linalg.norm(r)))
        delta = -np.linalg.lstsq(a + lam * np.diag(d), g, rcond=None)[0]
        length = float(np.linalg.norm(delta))
        return delta * (self.max_step / length) if length > self.max_step else delta

    def converged(self, previous_loss, loss, delta, theta) -> bool:
        small_gain = previous_loss - loss <= self.loss_rtol * previous_loss
        small_step = np.linalg.norm(delta) <= self.step_rtol * (np.linalg.norm(theta) + self.step_rtol)
        return bool(small_gain or small_step)

    def start(self):
        """The iteration's memory before the first evaluation: (accepted point (θ, r, J, loss) or None, λ)."""
        return None, self.damping

    def accepts(self, memory, loss) -> bool:
        """Whether an evaluation with this loss becomes the accepted point (the first always does)."""
        return memory[0] is None or loss < memory[0][3]

    def next_point(self, memory, theta, r, j, loss):
        """(the next θ to evaluate, or None to stop; memory) after evaluating residuals r and their
        Jacobian j at θ (host arrays, float64). Pure: the caller owns the evaluations, so the same
        iteration runs a calibration (`fit`) or any other residual function."""
        accepted_point, lam = memory
        if self.accepts(memory, loss):
            previous, accepted_point = accepted_point, (theta, r, j, loss)
            if previous is not None and self.converged(previous[3], loss, theta - previous[0], theta):
                return None, (accepted_point, lam)
            lam *= self.decrease if self.adaptive else 1.0
            delta = self.step(j, r, lam)
        else:  # rejected: a more damped (or, Gauss–Newton, a halved) step from the accepted point
            if self.adaptive:
                lam = max(lam * self.increase, 1.0)
                delta = self.step(accepted_point[2], accepted_point[1], lam)
            else:
                delta = 0.5 * (theta - accepted_point[0])
            tiny = np.linalg.norm(delta) <= self.step_rtol * (np.linalg.norm(accepted_point[0]) + self.step_rtol)
            if lam > 1e10 or tiny:
                return None, (accepted_point, lam)
        return accepted_point[0] + delta, (accepted_point, lam)


def gauss_newton(**kw) -> LevenbergMarquardt:
    """Undamped Gauss–Newton, δ = −(JᵀJ)⁻¹Jᵀr (least squares), a rejected step halved, no trust radius."""
    return LevenbergMarquardt(**{"damping": 0.0, "adaptive": False, "max_step": math.inf, **kw})


LEAST_SQUARES = ("levenberg_marquardt", "gauss_newton")


@dataclasses.dataclass
class FitResult:
    """Outcome of `fit`: the values of the best iterate (lowest loss) with their Gauss–Newton
    uncertainty, its loss and normalised residuals, and the history of every evaluation."""

    names: tuple
    values: dict
    sigma: dict
    covariance: np.ndarray
    loss: float
    history: list
    iterations: int
    best_iteration: int
    wall_s: float
    residuals: np.ndarray
    warnings: tuple = ()

    @property
    def evaluations(self) -> int:
        """Forward runs with their derivatives, over every target: the unit of a calibration's cost."""
        return len(self.history)

    def summary(self) -> str:
        lines = [f"calibration: {self.evaluations} evaluations (forward + derivative runs), best at evaluation "
                 f"{self.best_iteration} with loss {self.loss:.4g}, {self.wall_s:.1f} s"]
        for n in self.names:
            lines.append(f"  {n:20s} = {self.values[n]:.5g} ± {self.sigma[n]:.2g}  (Gauss–Newton, 1σ)")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)


def _check(targets, parameters, mode):
    if not targets:
        raise ValueError("fit: give at least one target")
    if not parameters:
        raise ValueError("fit: give at least one parameter to fit")
    names = [p.name for p in parameters]
    if len(set(names)) != len(names):
        raise ValueError(f"fit: parameters {names} repeat a name")
    for t in targets:  # a stored-States budget too small for a horizon fails here, before anything is traced
        try:
            mode.scan_policy(t.n_steps)
        except ValueError as err:
            raise ValueError(f"fit: gradient mode {mode}, target {t.name!r} ({t.n_steps} steps): {err}") from None
    for p in parameters:
        if p.name != "lubrication_range":
            continue
        for t in targets:
            reach = t.config.contacts.grid.reach + t.config.contacts.grid.skin
            if p.upper is None or p.upper > reach:
                raise ValueError(f"parameter lubrication_range: upper = {p.upper} must be <= the neighbour reach "
                                 f"{reach:g} cells of target {t.name!r} (lubrication range + skin of the scene)")


def fit(targets, parameters, *, optimiser=None, iterations: int = 30, mode: GradientMode = ForwardMode(),
        batch: bool = False, tolerance: float = 0.0, log=None, progress: bool = True, callback=None) -> FitResult:
    """Fit `parameters` (FitParameter, ...) to the measured outcomes of `targets` (Target, ...).

    optimiser  `LevenbergMarquardt()` (the default; `gauss_newton()` undamped), or an optax
               GradientTransformation on θ (e.g. `optax.adam(0.1)`, for many parameters)
    iterations the most steps (the loss is evaluated at most iterations + 1 times); a least-squares
               optimiser stops earlier by its own rules (`LevenbergMarquardt.converged`)
    mode       ForwardMode() (default), ReverseMode(stored_states=...), or AutoMode(stored_states=...):
               forward while the parameters are no more than the residuals, else reverse
    batch      vmap realizations that share a Config (memory × realizations; see `evaluate_batch`)
    tolerance  stop early once the loss is below it
    log        a CSV path: one row per evaluation (iteration, loss, wall time, values, gradients)
    callback   called with each history row (a dict)
    """
    targets, parameters = tuple(targets), tuple(parameters)
    _check(targets, parameters, mode)
    if isinstance(mode, AutoMode):
        mode = mode.resolve(len(parameters), sum(t.n_residuals for t in targets))
    dtype = targets[0].config.dtype
    theta = jnp.asarray([p.to_unconstrained(p.initial) for p in parameters], dtype)
    check_capacity(theta, targets, parameters, " at the start values")
    if optimiser is None:
        optimiser = LevenbergMarquardt()
    least_squares = isinstance(optimiser, LevenbergMarquardt)
    opt_state = None if least_squares else optimiser.init(theta)
    memory = optimiser.start() if least_squares else None
    groups = _batches(targets, batch)
    stacked = {tuple(g): jax.tree_util.tree_map(lambda *v: jnp.stack(v), *[_anonymous(targets[i]) for i in g])
               for g in groups if len(g) > 1}
    history, start, best = [], time.perf_counter(), None
    writer = _CsvLog(log, [p.name for p in parameters]) if log else None
    bar = tqdm(total=iterations + 1, unit="eval", disable=not progress, dynamic_ncols=True, desc="calibrate")
    try:
        for it in range(iterations + 1):
            check_structure(theta, targets, parameters)
            r_all, j_all = [], []
            for g in groups:
                if len(g) == 1:
                    r, j = evaluate(theta, targets[g[0]], parameters, mode)
                else:
                    r, j = evaluate_batch(theta, stacked[tuple(g)], parameters, mode)
                    r, j = r.reshape(-1), j.reshape(-1, len(parameters))
                r_all.append(np.asarray(r, np.float64))
                j_all.append(np.asarray(j, np.float64))
            r, j_theta = np.concatenate(r_all), np.concatenate(j_all)
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(j_theta))):
                raise FloatingPointError(f"fit: non-finite residuals or Jacobian at iteration {it} "
                                         f"(values {np.asarray(physical_values(parameters, theta)).tolist()})")
            loss = 0.5 * float(r @ r)
            grad_theta = j_theta.T @ r
            dx_dtheta = np.asarray([float(jax.grad(p.to_physical)(theta[i])) for i, p in enumerate(parameters)])
            x = np.asarray(physical_values(parameters, theta), np.float64)
            accepted = not least_squares or optimiser.accepts(memory, loss)
            row = {"iteration": it, "loss": loss, "wall_s": time.perf_counter() - start, "accepted": int(accepted),
                   **{p.name: float(x[i]) for i, p in enumerate(parameters)},
                   **{f"dloss/d{p.name}": float(grad_theta[i] / dx_dtheta[i]) for i, p in enumerate(parameters)}}
            history.append(row)
            if best is None or loss < best[0]:
                best = (loss, x, j_theta, dx_dtheta, r, it, theta)
            if writer:
                writer.write(row)
            if callback:
                callback(row)
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.3g}", **{p.name: f"{x[i]:.4g}" for i, p in enumerate(parameters)})
            if it == iterations or loss < tolerance:
                break
            if not least_squares:
                updates, opt_state = optimiser.update(jnp.asarray(grad_theta, dtype), opt_state, theta)
                theta = optax.apply_updates(theta, updates)
                continue
            theta_next, memory = optimiser.next_point(memory, np.asarray(theta, np.float64), r, j_theta, loss)
            if theta_next is None:
                break
            theta = jnp.asarray(theta_next, dtype)
    finally:
        bar.close()
        if writer:
            writer.close()
    loss, x, j_theta, dx_dtheta, r, it_best, theta_best = best
    check_capacity(theta_best, targets, parameters, f" at the best iterate {it_best} (the log is kept)")
    j_x = j_theta / dx_dtheta[None, :]
    curvature = j_x.T @ j_x
    cov = np.linalg.pinv(curvature)
    # a parameter the residuals do not depend on is not identified: infinite, not zero, uncertainty
    sigma = np.where(np.diag(curvature) > 0, np.sqrt(np.clip(np.diag(cov), 0.0, None)), np.inf)
    names = tuple(p.name for p in parameters)
    return FitResult(names, {n: float(x[i]) for i, n in enumerate(names)},
                     {n: float(sigma[i]) for i, n in enumerate(names)}, cov, loss, history, it, it_best,
                     time.perf_counter() - start, r, fit_warnings(parameters, x, j_x))


def fit_warnings(parameters, x, j_x, bound_rtol: float = 1e-3, rank_rtol: float = 1e-8) -> tuple[str, ...]:
    """What the result cannot be trusted for: a value within `bound_rtol` of its box's width from a bound (the
    fit may want to go past it), and parameters the targets do not identify — a zero column of the Jacobian
    J_x (R, P), or a direction whose singular value is below `rank_rtol` of the largest (rank-deficient)."""
    out = []
    for i, p in enumerate(parameters):
        if p.lower is None:
            continue
        width = (p.upper - p.lower) if p.upper is not None else max(abs(p.lower), abs(float(x[i])), 1.0)
        for bound, side in ((p.lower, "lower"), (p.upper, "upper")):
            if bound is not None and abs(float(x[i]) - bound) <= bound_rtol * width:
                out.append(f"{p.name} = {float(x[i]):.6g} ended at its {side} bound {bound:g}: the best fit may lie "
                           "beyond it")
    norms = np.linalg.norm(j_x, axis=0)
    for i, p in enumerate(parameters):
        if norms[i] == 0:
            out.append(f"{p.name} is not identified: no target's residual depends on it (zero Jacobian column); "
                       "add an observation that does (e.g. the final angle for μ_ab)")
    singular = np.linalg.svd(j_x, compute_uv=False) if j_x.size else np.zeros(0)
    rank = int(np.sum(singular > rank_rtol * (singular.max() if singular.size else 0.0)))
    if singular.size and rank < len(parameters) and not np.any(norms == 0):
        out.append(f"the Jacobian has rank {rank} < {len(parameters)} parameters: a combination of "
                   f"{', '.join(p.name for p in parameters)} is not identified by the targets")
    return tuple(out)


class _CsvLog:
    """Append-and-flush CSV log: a fit that stops early keeps every row written so far."""

    def __init__(self, path, names):
        self.columns = ["iteration", "loss", "wall_s", "accepted", *names, *[f"dloss/d{n}" for n in names]]
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.file = open(path, "w", encoding="utf-8")
        self.file.write(",".join(self.columns) + "\n")

    def write(self, row):
        self.file.write(",".join(repr(row[c]) if isinstance(row[c], float) else str(row[c]) for c in self.columns)
                        + "\n")
        self.file.flush()

    def close(self):
        self.file.close()


def read_log(path) -> dict:
    """The CSV log of a fit as {column: array}."""
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}


def theta_of(parameters, x, dtype=jnp.float64):
    """Unconstrained θ of physical values x."""
    return jnp.asarray([p.to_unconstrained(v) for p, v in zip(parameters, x)], dtype)


def finite_difference(target: Target, parameters, x, index: int, step: float):
    """Central difference (R,) of the residuals of `target` with respect to physical parameter `index` at x."""
    parameters = tuple(parameters)

    def at(value):
        return np.asarray(evaluate_residuals(theta_of(parameters, value, target.config.dtype), target, parameters),
                          np.float64)

    plus, minus = list(x), list(x)
    plus[index] += step
    minus[index] -= step
    return (at(plus) - at(minus)) / (2.0 * step)


__all__ = ["FitParameter", "FitResult", "LEAST_SQUARES", "LevenbergMarquardt", "evaluate", "gauss_newton", "evaluate_observables", "evaluate_residuals", "finite_difference", "fit", "read_log",
           "theta_of"]
