"""One rigid sphere in a lattice box: the set-up of the single-particle validations and benchmarks.

Used by the Stokes-array drag, the settling-sphere checks (Schiller–Naumann, Uhlmann & Dušek), the
stability map and the speed–accuracy trade-off, which differ only in the numbers passed here.
Lattice units throughout (Δx = Δt = 1, ρ = 1).
"""

from __future__ import annotations

import jax.numpy as jnp


def one_sphere(shape, diameter: float, position, *, tau: float, density: float = 1.0, fixed: bool = False,
               gravity=(0.0, 0.0, 0.0), body_force=None, collision=None, kernel=None, boundaries=None,
               precision: str = "float64", u0=None, iterations: int = 1, spacing: float = 0.6,
               virtual_mass: float = 0.0, n_sub: int = 4):
    """(Config, Params, State) of a fluid at rest (or at velocity `u0`, (3, nx, ny, nz)) with one sphere.

    shape       lattice nodes (nx, ny, nz)
    diameter    sphere diameter d (cells); `position` its centre (cells)
    tau         BGK-equivalent relaxation time, ν = (τ − ½)/3
    density     ρ_p/ρ; `fixed` holds the sphere in place
    gravity     g (lattice units); the net weight (ρ_p − ρ)V g of a free sphere is balanced on the fluid
                (`ParticleConfig.balance_weight`) along periodic axes
    body_force  uniform fluid body force (compiles the Guo forcing term) or None
    collision, kernel, boundaries   operator, IBM delta kernel and per-axis boundaries (defaults:
                `Config`'s collision, Roma 3-point, periodic box)
    virtual_mass  C_V of the light-particle stabilisation (`ParticleConfig.virtual_mass`; 0 = off)
    spacing, n_sub  marker spacing (cells) and solid-fraction sub-samples per cell axis
    """
    from ..config import Config
    from ..fluid import Periodic
    from ..params import Params
    from ..state import initial_state
    from .coupling import add_particles
    from .rigid import ParticleProperties, ParticleState

    extra = {} if collision is None else {"collision": collision}
    config = Config(tuple(int(n) for n in shape), precision=precision, body_force=body_force is not None,
                    boundaries=boundaries or (Periodic(),) * 3, **extra)
    dtype = config.dtype
    params = Params.create(tau, body_force=body_force or (0.0, 0.0, 0.0), gravity=gravity, dtype=dtype)
    props = ParticleProperties.create(0, float(diameter), density=density, fixed=fixed, dtype=dtype)
    bodies = ParticleState.create(jnp.asarray([position], dtype), dtype=dtype)
    return add_particles(config, params, initial_state(config, u=u0), props, bodies, kernel=kernel,
                         iterations=iterations, spacing=spacing, virtual_mass=virtual_mass, n_sub=n_sub)
