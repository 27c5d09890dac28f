"""Parameters a calibration fits: names that address fields of `Params`, bounds and transforms.

A fitted value x lives in a box (lower, upper); the optimiser works on an unconstrained θ with

    x = lower + (upper − lower) σ(θ)     both bounds       (σ the logistic function)
    x = lower + softplus(θ)              lower bound only  (e.g. μ ≥ 0, k > 0)
    x = θ                                no bounds

so that every iterate is physical (positivity by a transform).

Names (lattice units where a unit applies; groups are the scene's particle groups, "wall" the walls):

    friction:A-B         μ of one group pair (symmetric); friction:A-wall for a group and the walls
    stiffness_scale      factor on the normal and tangential spring stiffness of the scene (k, k_t)
    lubrication_range    δ_d, the gap below which lubrication acts (Δx)

and the aliases a scenario plug-in declares (`Scenario.fit_parameters`, `jaxbed.scene.fit_parameter_aliases`),
each one μ for several group pairs. The Derksen scenario's:

    mu_bb                μ between bed particles and between the bed and the walls
    mu_ab                μ between the alien cylinder and the bed, and between the alien and the walls
    mu                   one μ for both (μ_bb = μ_ab: the paper's single-μ series of the horizontal cylinder)
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp

from ..params import Params
from ..scene import fit_parameter_aliases

GENERIC_NAMES = ("friction:A-B", "stiffness_scale", "lubrication_range")


@dataclasses.dataclass(frozen=True)
class FitParameter:
    """One fitted parameter: its name (see the module docstring), start value and bounds."""

    name: str
    initial: float
    lower: float | None = None
    upper: float | None = None

    def __post_init__(self):
        _check_name(self.name)
        lo, hi, x0 = self.lower, self.upper, self.initial
        if lo is not None and hi is not None and not lo < hi:
            raise ValueError(f"parameter {self.name}: lower = {lo} must be < upper = {hi}")
        if (lo is not None and not x0 > lo) or (hi is not None and not x0 < hi):
            raise ValueError(f"parameter {self.name}: initial = {x0} must lie strictly inside ({lo}, {hi})")
        if self.upper is not None and self.lower is None:
            raise ValueError(f"parameter {self.name}: an upper bound needs a lower bound too")

    def to_unconstrained(self, x: float) -> float:
        """θ of a physical value x (host float)."""
        lo, hi = self.lower, self.upper
        if lo is None:
            return float(x)
        if hi is None:
            y = x - lo
            return float(y + math.log(-math.expm1(-y)))  # softplus⁻¹
        p = (x - lo) / (hi - lo)
        return float(math.log(p / (1.0 - p)))

    def to_physical(self, theta):
        """x of an unconstrained θ (traced)."""
        lo, hi = self.lower, self.upper
        if lo is None:
            return theta
        if hi is None:
            return lo + jax.nn.softplus(theta)
        return lo + (hi - lo) * jax.nn.sigmoid(theta)


def names() -> tuple[str, ...]:
    """Every fit parameter name: the scenarios' friction aliases and the generic ones."""
    return (*fit_parameter_aliases(), *GENERIC_NAMES)


def friction_pairs(name: str) -> tuple[tuple[str, str], ...]:
    """The (group, group) pairs whose μ the parameter `name` sets; () for one that sets no friction."""
    aliases = fit_parameter_aliases()
    if name in aliases:
        return aliases[name]
    if name.startswith("friction:"):
        return (tuple(name.split(":", 1)[1].split("-")),)
    return ()


def _check_name(name: str):
    if name in ("stiffness_scale", "lubrication_range") or name in fit_parameter_aliases():
        return
    if name.startswith("friction:") and len(name.split(":", 1)[1].split("-")) == 2:
        return
    raise ValueError(f"fit parameter name {name!r} is not known; valid: {', '.join(names())} "
                     "(A, B: particle groups, or 'wall')")


def _group(groups: tuple, name: str, parameter: str) -> int:
    if name not in groups:
        raise ValueError(f"fit parameter {parameter!r}: group {name!r} is not in the scene; groups: {list(groups)}")
    return groups.index(name)


def _set_pair(cp, groups: tuple, a: str, b: str, value, parameter: str):
    """μ of the pair (a, b) of group names, either of which may be "wall"."""
    if a == "wall" and b == "wall":
        raise ValueError(f"fit parameter {parameter!r}: wall-wall has no contacts")
    if "wall" in (a, b):
        i = _group(groups, b if a == "wall" else a, parameter)
        return eqx.tree_at(lambda c: c.wall_friction, cp, cp.wall_friction.at[i].set(value))
    i, j = _group(groups, a, parameter), _group(groups, b, parameter)
    mu = cp.friction.at[i, j].set(value).at[j, i].set(value)
    return eqx.tree_at(lambda c: c.friction, cp, mu)


def apply_parameter(params: Params, groups: tuple, name: str, value) -> Params:
    """`params` with the fitted parameter `name` set to `value` (traced); `groups` the scene's group names."""
    cp = params.contacts
    if cp is None:
        raise ValueError(f"fit parameter {name!r} needs contacts, but the simulation has none")
    value = jnp.asarray(value, cp.stiffness.dtype)
    if pairs := friction_pairs(name):
        for a, b in pairs:
            cp = _set_pair(cp, groups, a, b, value, name)
    elif name == "stiffness_scale":
        cp = eqx.tree_at(lambda c: (c.stiffness, c.tangential_stiffness), cp,
                         (cp.stiffness * value, cp.tangential_stiffness * value))
    elif name == "lubrication_range":
        cp = eqx.tree_at(lambda c: c.lubrication_range, cp, value)
    else:
        _check_name(name)
    return eqx.tree_at(lambda p: p.contacts, params, cp)


def current_value(params: Params, groups: tuple, name: str) -> float:
    """The value of fit parameter `name` in `params` (host float; for a pair, its (i, j) entry; for an alias,
    the entry of its first pair, all its pairs holding the one fitted value)."""
    cp = params.contacts
    if pairs := friction_pairs(name):
        a, b = pairs[0]  # an alias sets all its pairs to one value: the first tells it
        if "wall" in (a, b):
            return float(cp.wall_friction[_group(groups, b if a == "wall" else a, name)])
        return float(cp.friction[_group(groups, a, name), _group(groups, b, name)])
    if name == "stiffness_scale":
        return 1.0
    return float(cp.lubrication_range)
