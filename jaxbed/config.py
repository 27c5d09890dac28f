"""Static configuration: shapes, lattice, operators, which physics are on. Hashable; changing it recompiles."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from .contacts.assemble import ContactConfig
from .fluid.boundary import Boundary, Periodic
from .fluid.collision import CollisionOperator, Regularized
from .ibm.kernels import DeltaKernel, Roma3
from .lattice import D3Q19, VelocitySet
from .particles.solid_fraction import SOLID_FRACTION_SAMPLES, SolidGroup


@dataclass(frozen=True)
class ParticleConfig:
    """Static description of the immersed particles (no particles: `Config.particles = None`).

    n_particles     N
    kernel          delta kernel of interpolation and spreading
    iterations      direct-forcing passes per step (1 = Uhlmann 2005; more = multi-direct forcing)
    overlap_limit   θ ∈ [0, 1): scale a marker's force by min(1, θ/a_l) where overlapping shells make the
                    forcing operator's row sum a_l exceed θ, which keeps one pass stable (`ibm.forcing`);
                    0 = off
    box             cells per axis of the static solid-fraction box around each particle
    n_sub           sub-samples per cell axis for solid fractions
    has_cylinders   whether any particle is a cylinder (spheres-only scenes compile no cylinder code)
    solid_groups    (`SolidGroup`, ...): particles whose solid fractions share a box size, shape code
                    and sub-sampling; empty = one group of all particles with `box` and `n_sub`. A bed
                    of small spheres and one long cylinder then evaluates the big box for the cylinder
                    only, and a bed may take fewer sub-samples than the intruder. Fixed particles are
                    in no group (they need no internal-fluid momentum).
    balance_weight  apply the particles' net weight, with opposite sign, as a uniform force on the fluid
                    along periodic axes: without walls to carry it, the net weight would otherwise
                    accelerate the whole periodic box and settling would never reach a terminal velocity
    virtual_mass    C_V ≥ 0 of the virtual-mass stabilisation of light particles (Schwarz, Kempe &
                    Fröhlich 2015, J. Comput. Phys. 281; `particles.hydro.stabilised_loads`); 0 = off,
                    1 cancels the explicit internal-fluid lag (benchmarks/RESULTS.md)
    """

    n_particles: int
    kernel: DeltaKernel = Roma3()
    iterations: int = 1
    overlap_limit: float = 0.0
    box: int = 8
    n_sub: int = SOLID_FRACTION_SAMPLES
    has_cylinders: bool = False
    balance_weight: bool = True
    solid_groups: tuple = ()
    virtual_mass: float = 0.0

    def groups(self) -> tuple:
        """The solid-fraction groups (`SolidGroup`, ...)."""
        return self.solid_groups or (SolidGroup(None, self.box, self.has_cylinders, self.n_sub),)


@dataclass(frozen=True)
class Config:
    """Everything the compiled step depends on structurally.

    shape       lattice cells (nx, ny, nz)
    lattice     velocity set (D3Q19 default)
    collision   collision operator object
    boundaries  one `Boundary` per axis (x, y, z)
    precision   "float32" or "float64" (float64 needs the caller's `jax_enable_x64`)
    body_force  compile the Guo forcing term for a uniform fluid body force
    particles   `ParticleConfig`, or None for a fluid-only scene
    contacts    `contacts.ContactConfig`, or None for a scene without close-range interactions
    fluid       False: a dry run — no populations, bodies move under gravity and contacts only
                (bed preparation); `shape` still gives the domain
    """

    shape: tuple[int, int, int]
    lattice: VelocitySet = D3Q19
    collision: CollisionOperator = Regularized()
    boundaries: tuple[Boundary, Boundary, Boundary] = (Periodic(), Periodic(), Periodic())
    precision: str = "float32"
    body_force: bool = False
    particles: ParticleConfig | None = None
    contacts: ContactConfig | None = None
    fluid: bool = True

    def __post_init__(self):
        if len(self.shape) != 3 or min(self.shape) < 1:
            raise ValueError(f"Config.shape = {self.shape} must be three positive cell counts")
        if self.precision not in ("float32", "float64"):
            raise ValueError(f"Config.precision = {self.precision!r}; valid: 'float32', 'float64'")
        if self.precision == "float64" and not jax.config.read("jax_enable_x64"):
            raise ValueError("Config.precision = 'float64' needs 64-bit JAX: call "
                             "jax.config.update('jax_enable_x64', True) before building (jaxbed never sets it; "
                             "`jaxbed run`/`jaxbed calibrate` do it for float64 scenes), or use 'float32'")
        if not self.fluid and self.particles is None:
            raise ValueError("Config.fluid = False (a dry run) needs particles")
        for axis, b in zip("xyz", self.boundaries):
            if b.is_wall and self.shape["xyz".index(axis)] < 2:
                raise ValueError(f"a {b.name} wall on axis {axis} needs at least 2 cells")

    @property
    def dtype(self):
        return jnp.float32 if self.precision == "float32" else jnp.float64

    @property
    def periodic(self) -> tuple[bool, bool, bool]:
        return tuple(not b.is_wall for b in self.boundaries)

    @property
    def n_cells(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz


def precision_scope(precision: str):
    """A context with 64-bit JAX for "float64" work (`jax.enable_x64`, scoped: no global setting is
    changed) and a no-op for "float32"; used by the CLI and the benchmarks."""
    return jax.enable_x64(True) if precision == "float64" else contextlib.nullcontext()
