"""Bed preparation, its last stage (docs/design.md §2): settle a grown packing dry under gravity, with damping.

`settle_dry` runs the dry simulation (`jaxbed.contacts.dry_simulation`: net gravity (ρ_p − 1)V g,
the contact laws and velocity damping −γ m u, −γ L) in jitted chunks of `chunk` steps, re-run with
larger neighbour capacities on overflow (`run_chunk`), until the largest free-particle speed |u| at
the end of a chunk is below `speed_tol` (default 10⁻³·√(g d), d the volume-equivalent diameter of
the free particles). Optional horizontal shaking adds a_x = A g sin(2π t/T) to the gravity inside
the scan (A in units of g, T in units of √(d/g)); the shaking phase runs first and the bed then
settles unshaken.

`settle_wet` settles through the liquid instead (the coupled step, no damping; faithful, slower).

`prepare_bed` is the whole of docs/design.md §2 "Bed preparation": grow (`grow_packing`),
place on the floor z = 0 of the domain, fix the bottom layer, settle, measure (z_bs, bulk φ,
coordination), optionally cached on disk keyed by a hash of every parameter.

Time step Δt = 1 (leapfrog). With the paper's stiffness (a contact compressed 0.6 δ₀ under one bed
particle's net weight W, `paper_stiffness`) the contact frequency of two bed particles is
ω_c = √(k/m*) = √(2W/(0.6 δ₀ m_b)) = √(2 (ρ_b − 1) g/(0.6 δ₀ ρ_b)), independent of d_b:
ω_c ≈ 0.032 per step (period ≈ 200 steps) at the base case g = 3.36·10⁻⁴, ρ_b = 1.1. The default
damping γ = 2ζ ω_c with ζ = 0.3 (γ ≈ 0.019 per step there) damps each contact oscillation at 30 %
of critical; the integration is stable while ω_c ≪ 2 (it is ≈ 0.03–0.1 for g up to 3·10⁻³).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config
from ..contacts import ContactParams, paper_stiffness, run_chunk
from ..fluid import FreeSlip, Periodic
from ..fluid.collision import make_collision
from ..params import Params
from ..particles.rigid import CYLINDER, SPHERE, ParticleProperties, ParticleState
from ..particles.solid_fraction import SOLID_FRACTION_SAMPLES
from ..scene_schema import MARKER_SPACING_RANGE, SOLID_FRACTION_SAMPLES_RANGE
from ..state import initial_state
from ..step import step
from ..system import add_contacts, add_particles, dry_simulation
from .metrics import bulk_packing_fraction, coordination_number, surface_height
from .packing import (
    cylinder_bed_sphere_diameter,
    equal_volume_cylinder_diameter,
    fixed_bottom_layer,
    grow_packing,
    random_quaternions,
)
from .store import load_bed, save_bed

__all__ = ["BedPreparationError", "BedSpec", "PreparedBed", "SettleResult", "Shake", "contact_frequency",
           "prepare_bed", "settle_dry", "settle_wet"]

_CACHE_VERSION = "settle-1"
PROGRESS_EVERY_S = 20.0
"""Seconds between two progress lines of the settling (the first and the last chunk are always reported)."""


class BedPreparationError(RuntimeError):
    """A bed could not be prepared (the growth jammed, or the settling blew up); the message says what to
    change. `jaxbed run` reports it as an error line, without a traceback."""


@dataclasses.dataclass(frozen=True)
class Shake:
    """Horizontal sinusoidal shaking a_x(t) = amplitude·g·sin(2π t/T), T = period·√(d/g).

    amplitude in units of |g|, period in units of √(d/|g|) (d: volume-equivalent diameter of the free
    particles), cycles: how many periods are shaken before the bed settles unshaken. The paper's
    shaken cylinder bed: amplitude g, period ≈ 20√(d_b/g).
    """

    amplitude: float = 1.0
    period: float = 20.0
    cycles: float = 5.0

    def __post_init__(self):
        if not (self.amplitude >= 0 and self.period > 0 and self.cycles >= 0):
            raise ValueError(f"Shake needs amplitude >= 0, period > 0, cycles >= 0; got {self}")


@dataclasses.dataclass(frozen=True)
class SettleResult:
    """Outcome of `settle_dry`.

    particles  final ParticleState
    steps      time steps taken (a multiple of the chunk length)
    max_speed  (n_chunks,) largest free-particle speed |u| at the end of each chunk (lattice units)
    converged  the last max_speed is below speed_tol
    speed_tol  the tolerance used
    seconds    wall-clock time, compilation included
    state, config, params  the dry simulation at the end (to continue it or to inspect the contacts)
    """

    particles: ParticleState
    steps: int
    max_speed: np.ndarray
    converged: bool
    speed_tol: float
    seconds: float
    state: object = None
    config: object = None
    params: object = None


def contact_frequency(d_b, density_ratio, stiffness) -> float:
    """ω_c = √(k/m*) of two equal spheres of diameter d_b, m* = m_b/2 = ρ_b π d_b³/12 (per Δt, lattice units).

    The contact lasts ≈ π/ω_c steps; leapfrog is stable for ω_c < 2 and accurate for ω_c ≲ 0.3.
    """
    m_star = 0.5 * density_ratio * math.pi * d_b**3 / 6.0
    return math.sqrt(float(stiffness) / m_star)


def _reference_diameter(props: ParticleProperties) -> float:
    """Volume-equivalent sphere diameter (6V̄/π)^⅓ of the free particles (of all, if none is free)."""
    free = ~np.asarray(props.fixed)
    vol = np.asarray(props.volume, np.float64)
    vol = vol[free] if free.any() else vol
    return float((6.0 * vol.mean() / math.pi) ** (1.0 / 3.0))


@partial(jax.jit, static_argnames=("config", "n_steps"))
def _chunk(state, params, config, drive, n_steps):
    """n_steps steps with gravity g + drive[0]·sin(2π t/drive[1]) e_x; (state, (max free speed, finite))."""
    base = params.gravity
    ex = jnp.zeros_like(base).at[0].set(1.0)

    def body(s, _):
        t = s.step.astype(base.dtype)
        g = base + drive[0] * jnp.sin(2.0 * jnp.pi * t / drive[1]) * ex
        return step(s, dataclasses.replace(params, gravity=g), config), None

    state = jax.lax.scan(body, state, None, length=n_steps)[0]
    p = state.particles
    speed = jnp.where(params.particles.fixed, 0.0, jnp.sqrt(jnp.sum(p.velocity**2, axis=-1)))
    finite = jnp.all(jnp.isfinite(p.position)) & jnp.all(jnp.isfinite(p.velocity))
    return state, (jnp.max(speed), finite)


def settle_dry(props: ParticleProperties, particles: ParticleState, box_shape, contact_params: ContactParams,
               gravity, *, max_steps: int, chunk: int = 500, speed_tol=None, progress: bool = False,
               shake: Shake | None = None, boundaries=None, lubrication=None, friction: bool = True,
               skin: float = 1.0) -> SettleResult:
    """Settle bodies dry under `gravity` (3-vector, or a scalar g meaning (0, 0, −|g|)) until at rest.

    props, particles: the bodies (fixed ones never move); box_shape (n_x, n_y, n_z) the domain;
    contact_params: the laws, with `damping` γ > 0 for settling (see the module docstring);
    boundaries: as for `dry_simulation` (default periodic x, y and walls at z = 0, n_z);
    max_steps: upper bound (rounded up to whole chunks); chunk: steps per jitted call, after each
    of which the largest free-particle speed is checked against speed_tol (default 10⁻³·√(|g| d));
    shake: a `Shake` run first (its steps rounded up to whole chunks), then the bed settles unshaken;
    lubrication: compile the lubrication law (default: only if contact_params.viscosity > 0).
    Raises RuntimeError with the step number if positions or velocities become non-finite.
    """
    t0 = time.perf_counter()
    g = _gravity_vector(gravity, "settle_dry")
    g_mag = float(np.linalg.norm(g))
    d_ref = _reference_diameter(props)
    if speed_tol is None:
        speed_tol = 1e-3 * math.sqrt(g_mag * d_ref)
    if lubrication is None:
        lubrication = float(contact_params.viscosity) > 0
    dtype = particles.position.dtype
    precision = "float64" if dtype == jnp.float64 else "float32"
    config, params, state = dry_simulation(tuple(box_shape), props, particles, contact_params, gravity=tuple(g),
                                           boundaries=boundaries, precision=precision, lubrication=lubrication,
                                           friction=friction, skin=skin)
    return _settle(config, params, state, d_ref, g_mag, speed_tol, max_steps, chunk, progress, shake, t0, "settle_dry")


def settle_wet(props: ParticleProperties, particles: ParticleState, box_shape, contact_params: ContactParams,
               gravity, *, tau: float, collision: str = "regularized", max_steps: int, chunk: int = 500,
               speed_tol=None, progress: bool = False, friction: bool = True, skin: float = 1.0,
               marker_spacing: float = 0.6, solid_fraction_samples: int = SOLID_FRACTION_SAMPLES,
               virtual_mass: float = 0.0) -> SettleResult:
    """Settle bodies through the liquid (the faithful preparation of docs/design.md §2): the coupled step —
    lattice Boltzmann fluid at relaxation time `tau` with `collision`, immersed boundaries, the
    internal-fluid momentum, lubrication with the fluid's ν = (τ − ½)/3 and the contact laws — from
    rest, until the largest free-particle speed is below speed_tol (default 10⁻³·√(|g| d)). No
    artificial damping (`contact_params.damping` acts in dry runs only). Domain periodic in x, y with
    free-slip walls at z = 0, n_z; gravity as for `settle_dry`. The coupling: markers `marker_spacing`
    cells apart, `solid_fraction_samples` sub-samples per cell axis, the virtual mass C_V = `virtual_mass`
    (`jaxbed.system.add_particles`), the rest of the coupling at its defaults (the Roma kernel, one
    direct-forcing iteration, no overlap limit); a Derksen scene passes the marker spacing, sub-samples and
    virtual mass its run gives the bed.
    The light bed particles need ≳ 6 cells per diameter with the regularized operator at ρ_b/ρ = 1.1, and
    C_V = 1 at τ ≲ 0.515 (`jaxbed bench stability`; benchmarks/RESULTS.md, the reduced-scale reproduction).
    Raises RuntimeError with the step number if the bodies' state becomes non-finite.
    """
    t0 = time.perf_counter()
    g = _gravity_vector(gravity, "settle_wet")
    g_mag = float(np.linalg.norm(g))
    d_ref = _reference_diameter(props)
    speed_tol = 1e-3 * math.sqrt(g_mag * d_ref) if speed_tol is None else speed_tol
    dtype = particles.position.dtype
    config = Config(tuple(int(v) for v in box_shape), collision=make_collision(collision),
                    boundaries=(Periodic(), Periodic(), FreeSlip()),
                    precision="float64" if dtype == jnp.float64 else "float32")
    params = Params.create(tau, gravity=tuple(g), dtype=dtype)
    config, params, state = add_particles(config, params, initial_state(config), props, particles,
                                          spacing=marker_spacing, n_sub=solid_fraction_samples,
                                          virtual_mass=virtual_mass)
    config, params, state = add_contacts(config, params, state, contact_params, friction=friction, skin=skin)
    return _settle(config, params, state, d_ref, g_mag, speed_tol, max_steps, chunk, progress, None, t0, "settle_wet")


def _gravity_vector(gravity, name):
    g = np.asarray(gravity, np.float64)
    g = np.array([0.0, 0.0, -abs(float(g))]) if g.ndim == 0 else g
    if g.shape != (3,):
        raise ValueError(f"{name}: gravity must be a scalar or a 3-vector, got {gravity!r}")
    return g


def _settle(config, params, state, d_ref, g_mag, speed_tol, max_steps, chunk, progress, shake, t0, name):
    """The chunk loop of `settle_dry`/`settle_wet`: shaking first (if any), then until at rest."""
    if chunk < 1 or max_steps < 1:
        raise ValueError(f"{name}: chunk = {chunk} and max_steps = {max_steps} must be >= 1")
    dtype = state.particles.position.dtype
    no_drive = jnp.asarray([0.0, 1.0], dtype)
    shake_steps = 0
    drive = no_drive
    if shake is not None and shake.cycles > 0 and shake.amplitude > 0:
        period = shake.period * math.sqrt(d_ref / g_mag)
        shake_steps = int(math.ceil(shake.cycles * period / chunk)) * chunk
        drive = jnp.asarray([shake.amplitude * g_mag, period], dtype)

    steps, history, converged, last_print = 0, [], False, -math.inf
    while steps < max_steps or steps < shake_steps:
        shaking = steps < shake_steps
        fn = lambda s, p, c, d=(drive if shaking else no_drive): _chunk(s, p, c, d, chunk)  # noqa: E731
        config, state, (vmax, finite) = run_chunk(fn, state, params, config)
        steps += chunk
        vmax = float(vmax)
        history.append(vmax)
        if not bool(finite):
            raise BedPreparationError(f"{name}: non-finite particle positions or velocities by step {steps}")
        done = not shaking and vmax < speed_tol
        last = not (steps < max_steps or steps < shake_steps)
        now = time.perf_counter()
        if progress and (done or last or now - last_print >= PROGRESS_EVERY_S):
            last_print = now
            print(f"{name}: step {steps:7d}  max |u| = {vmax:.3e} (tol {speed_tol:.1e})"
                  f"{'  shaking' if shaking else ''}  {now - t0:.1f} s", file=sys.stderr, flush=True)
        if done:
            converged = True
            break
    return SettleResult(state.particles, steps, np.asarray(history), converged, float(speed_tol),
                        time.perf_counter() - t0, state, config, params)


@dataclasses.dataclass(frozen=True)
class PreparedBed:
    """A settled bed (lattice units), fresh from `prepare_bed` or read from its cache.

    positions (n, 3), quaternions (n, 4) (w, x, y, z; identity for spheres), fixed (n,) bool, kind
    "sphere" | "cylinder", diameter and length of the bed particles (length = diameter for spheres
    in the stored file, 0 in `properties()`), density ρ_b/ρ, box (n_x, n_y, n_z) the domain.
    Metrics: z_bs (`surface_height`), phi_bulk (spheres: `bulk_packing_fraction`; cylinders: centres
    in the same slab counted whole), coordination (mean number of pairs with a surface gap below
    the contact range δ₀; NaN for cylinders). steps, converged, seconds of the settling (as when the
    bed was made); settle the `SettleResult` (None when read from the cache); path the cache file.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    fixed: np.ndarray
    kind: str
    diameter: float
    length: float
    density: float
    box: tuple
    z_bs: float
    phi_bulk: float
    coordination: float
    steps: int
    converged: bool
    seconds: float
    settle: SettleResult | None = None
    path: str | None = None

    @property
    def n(self) -> int:
        return len(self.positions)

    def properties(self, dtype=jnp.float32, group: int = 0) -> ParticleProperties:
        kind = CYLINDER if self.kind == "cylinder" else SPHERE
        length = self.length if self.kind == "cylinder" else 0.0
        return ParticleProperties.create(np.full(self.n, kind), self.diameter, length, self.density, self.fixed,
                                         group, dtype)

    def state(self, dtype=jnp.float32) -> ParticleState:
        return ParticleState.create(self.positions, self.quaternions, dtype=dtype)


def _slab_fraction_by_centres(positions, volume, box, free_mask, d, margin=2.0) -> float:
    """Solid fraction of the slab of `bulk_packing_fraction`, each particle counted whole by its centre."""
    z = positions[:, 2]
    z0 = z.min() + margin * d
    z1 = surface_height(positions, free_mask) - margin * d
    if z1 - z0 < d:
        return float("nan")
    inside = (z >= z0) & (z < z1)
    return float(inside.sum() * volume / (box[0] * box[1] * (z1 - z0)))


def _cache_path(cache_dir, key_params):
    blob = json.dumps(key_params, sort_keys=True)
    digest = hashlib.sha256(blob.encode()).hexdigest()[:16]
    return os.path.join(cache_dir, f"bed_{key_params['shape']}_{key_params['n']}_{digest}.h5"), blob, digest


def _from_file(path) -> PreparedBed:
    bed = load_bed(path)
    a = bed.attrs
    quats = bed.quaternions if bed.quaternions is not None else np.tile([1.0, 0.0, 0.0, 0.0], (bed.n, 1))
    return PreparedBed(bed.positions, quats, bed.fixed, str(bed.kind[0]), float(bed.diameter[0]),
                       float(bed.length[0]), float(a["density"]), tuple(int(round(b)) for b in bed.box),
                       float(a["z_bs"]), float(a["phi_bulk"]), float(a["coordination"]), int(a["steps"]),
                       bool(a["converged"]), float(a["seconds"]), None, path)


@dataclasses.dataclass(frozen=True)
class BedSpec:
    """What `prepare_bed` builds: a bed of n spheres (or cylinders) of diameter d_b (lattice units), every value
    checked here, before anything runs.

    Geometry: lateral_db (L_x, L_y) in d_b (rounded to whole lattice cells, periodic); height_db the domain
    height n_z in d_b (None: the grown packing's height plus 2 d_b); phi the packing fraction the growth aims
    for; fixed_thickness the bottom layer held fixed, in d_b; seed of the random packing (and orientations).
    shape: "sphere", or "cylinder": spheres of √2·d_c (+ 0.4 δ₀), d_c = ℓ_c = (2/3)^⅓ d_b (the equal-volume
    cylinder), grown to `phi`, each replaced by a randomly oriented cylinder (it fits inside its sphere),
    settled with all free (the sphere packing is loose, φ_cyl ≈ 0.53 φ), then the bottom layer is fixed and
    the rest settles again (both within max_steps together).
    Physics: density_ratio ρ_b/ρ; gravity g (along −z, lattice units); mu the friction coefficient between
    particles and with the walls; the stiffness is the paper's weight rule for the bed particle's own
    volume (`stiffness`), × stiffness_factor, with the contact range δ₀ = contact_range (cells; the paper's
    0.1Δx by default) — both the run's own, so that the bed starts at the overlaps of the run's springs.
    Settling: settling "dry" (`settle_dry`, damped: fast) or "wet" (`settle_wet`: through the liquid at
    relaxation time `tau` with `collision` and the immersed-boundary coupling marker_spacing (cells),
    solid_fraction_samples and virtual_mass of `settle_wet`, no damping: faithful, slower); shake False, True (the paper's
    amplitude g, period 20√(d_b/g), 5 cycles) or a `Shake` (dry only); damping γ per step (None:
    2·damping_ratio·ω_c, `contact_frequency`); the settling stops once the fastest free particle is below
    speed_tol (None: 10⁻³·√(g d)) at the end of a chunk of `chunk` steps, or after max_steps; dtype of the
    simulation.

    In dry settling a particle out of contact falls at the damping's terminal speed g(1 − ρ/ρ_b)/γ
    (1.27·10⁻³ at the twin's g = 2.14·10⁻⁴, γ = 0.0153), so a loose packing (the cylinders that replace their
    spheres) needs at least its collapse height divided by that speed in steps before it can come to rest: the
    twin's 85 cylinders in a 4·4 d_b box, collapsing by 14–22 cells, took 36 000 steps in all.
    """

    n: int
    d_b: float
    lateral_db: tuple = (8.0, 8.0)
    height_db: float | None = None
    density_ratio: float = 1.1
    gravity: float = 3.36e-4
    mu: float = 0.25
    stiffness_rule: str = "text"
    phi: float = 0.6
    fixed_thickness: float = 1.5
    seed: int = 0
    shape: str = "sphere"
    shake: bool | Shake = False
    damping: float | None = None
    damping_ratio: float = 0.3
    max_steps: int = 200_000
    chunk: int = 500
    speed_tol: float | None = None
    dtype: str = "float32"
    settling: str = "dry"
    tau: float | None = None
    collision: str = "regularized"
    stiffness_factor: float = 1.0
    contact_range: float = 0.1
    marker_spacing: float = 0.6
    solid_fraction_samples: int = SOLID_FRACTION_SAMPLES
    virtual_mass: float = 0.0

    def __post_init__(self):
        if self.settling not in ("dry", "wet"):
            raise ValueError(f"BedSpec: settling must be 'dry' or 'wet', got {self.settling!r}")
        if self.settling == "wet" and (self.tau is None or not self.tau > 0.5):
            raise ValueError(f"BedSpec: settling = 'wet' needs the fluid relaxation time tau > 0.5, got {self.tau!r}")
        if self.settling == "wet" and self.shake:
            raise ValueError("BedSpec: shaking is implemented for dry settling only (settling = 'dry')")
        if self.shape not in ("sphere", "cylinder"):
            raise ValueError(f"BedSpec: shape must be 'sphere' or 'cylinder', got {self.shape!r}")
        if self.n < 11:
            raise ValueError(f"BedSpec: n = {self.n}; need more than 10 particles (z_bs uses the 10 highest)")
        if not self.stiffness_factor > 0:
            raise ValueError(f"BedSpec: stiffness_factor must be > 0, got {self.stiffness_factor!r}")
        if not self.contact_range > 0:
            raise ValueError(f"BedSpec: contact_range = {self.contact_range!r} must be > 0 (cells)")
        if self.chunk < 1 or self.max_steps < 1:
            raise ValueError(f"BedSpec: chunk = {self.chunk} and max_steps = {self.max_steps} must be >= 1")
        lo, hi = MARKER_SPACING_RANGE
        if not lo <= self.marker_spacing <= hi:
            raise ValueError(f"BedSpec: marker_spacing = {self.marker_spacing!r} must lie in [{lo}, {hi}] cells")
        lo, hi = SOLID_FRACTION_SAMPLES_RANGE
        if isinstance(self.solid_fraction_samples, bool) or self.solid_fraction_samples not in range(lo, hi + 1):
            raise ValueError(f"BedSpec: solid_fraction_samples = {self.solid_fraction_samples!r} must be a whole "
                             f"number in [{lo}, {hi}]")
        if not self.virtual_mass >= 0:
            raise ValueError(f"BedSpec: virtual_mass = {self.virtual_mass!r} must be >= 0")
        object.__setattr__(self, "dtype", jnp.dtype(self.dtype).name)
        object.__setattr__(self, "lateral_db", tuple(float(v) for v in self.lateral_db))

    @property
    def cylinder(self) -> bool:
        """Whether the bed is of cylinders (d_c = ℓ_c = (2/3)^⅓ d_b)."""
        return self.shape == "cylinder"

    @property
    def shake_spec(self) -> Shake | None:
        """The `Shake` to apply, or None."""
        return Shake() if self.shake is True else (None if self.shake is False else self.shake)

    @property
    def stiffness(self) -> float:
        """k: the paper's weight rule (`paper_stiffness`) for the bed particle's own volume × stiffness_factor."""
        d_c = equal_volume_cylinder_diameter(self.d_b)
        return paper_stiffness(d_c if self.cylinder else self.d_b, self.density_ratio, self.gravity,
                               self.contact_range, rule=self.stiffness_rule,
                               length=d_c if self.cylinder else None) * self.stiffness_factor

    @property
    def damping_rate(self) -> float:
        """γ per step: `damping`, or 2·damping_ratio·ω_c."""
        if self.damping is not None:
            return float(self.damping)
        return 2.0 * self.damping_ratio * contact_frequency(self.d_b, self.density_ratio, self.stiffness)

    def cache_key(self) -> dict:
        """The parameters a cached bed is stored under (`prepare_bed`'s cache)."""
        shake = self.shake_spec
        key = dict(version=_CACHE_VERSION, n=int(self.n), d_b=float(self.d_b), lateral_db=list(self.lateral_db),
                   height_db=None if self.height_db is None else float(self.height_db),
                   density_ratio=float(self.density_ratio), gravity=float(self.gravity), mu=float(self.mu),
                   stiffness_rule=self.stiffness_rule, phi=float(self.phi), fixed_thickness=float(self.fixed_thickness),
                   seed=int(self.seed), shape=self.shape, shake=None if shake is None else dataclasses.asdict(shake),
                   damping=self.damping_rate, max_steps=int(self.max_steps), chunk=int(self.chunk),
                   speed_tol=None if self.speed_tol is None else float(self.speed_tol), dtype=self.dtype,
                   **({} if self.stiffness_factor == 1.0 else {"stiffness_factor": float(self.stiffness_factor)}),
                   **({} if self.contact_range == 0.1 else {"contact_range": float(self.contact_range)}))
        if self.settling == "wet":  # dry keys stay as they were, so existing caches remain valid
            key.update(settling="wet", tau=float(self.tau), collision=self.collision)
            coupling = dict(marker_spacing=float(self.marker_spacing),
                            solid_fraction_samples=int(self.solid_fraction_samples),
                            virtual_mass=float(self.virtual_mass))
            if coupling != dict(marker_spacing=0.6, solid_fraction_samples=SOLID_FRACTION_SAMPLES, virtual_mass=0.0):
                key.update(coupling)  # the defaults add nothing, so wet caches made before them remain valid
        return key


def prepare_bed(spec: BedSpec, *, cache_dir=None, progress: bool = False) -> PreparedBed:
    """Grow, place, fix and settle (dry or wet) the bed of `spec` (`BedSpec`), measure it and optionally cache it.

    Spheres: grown (`grow_packing`, target φ) at diameter d_b + 0.4 δ₀ — the resting gap under one
    weight — so that the springs start near equilibrium; placed on the floor z = 0; those with centres
    below fixed_thickness·d_b held fixed; settled (`settle_dry` or `settle_wet`). Cylinders: as `BedSpec`
    says. Wet settling costs every step the fluid: 39 s against 7 s dry for 47 spheres at 6 cells per d_b
    on the 2-core CPU.
    cache_dir: if given, the bed is stored there as HDF5 (`save_bed`) under a hash of `spec.cache_key()`
    and read back (`load_bed`) on a later call with the same spec.
    progress: report the settling on stderr (every `PROGRESS_EVERY_S` seconds).
    """
    if not isinstance(spec, BedSpec):
        raise TypeError(f"prepare_bed takes a BedSpec, got {type(spec).__name__}")
    n, d_b, density_ratio, gravity, cylinder = spec.n, spec.d_b, spec.density_ratio, spec.gravity, spec.cylinder
    dtype, contact_range = jnp.dtype(spec.dtype), spec.contact_range
    d_c = equal_volume_cylinder_diameter(d_b)
    path = None
    if cache_dir is not None:
        path, blob, digest = _cache_path(cache_dir, spec.cache_key())
        if os.path.exists(path):
            return _from_file(path)

    lx, ly = (float(round(v * d_b)) for v in spec.lateral_db)
    d_sphere = (cylinder_bed_sphere_diameter(d_b) if cylinder else d_b) + 0.4 * contact_range
    packing = grow_packing(n, d_sphere, lateral=(lx, ly), target_phi=spec.phi, seed=spec.seed)
    if not packing.converged:
        raise BedPreparationError(
            f"prepare_bed: grow_packing did not reach phi = {spec.phi} for {n} spheres of {d_sphere:.3g} in a "
            f"{lx:g}×{ly:g} box after {packing.iterations} steps (max overlap {packing.max_overlap:.1e} d, "
            f"{packing.relocations} caged spheres moved, top wall raised {100 * packing.height_growth:.1f} %); "
            "try another seed (run.seed) or a lower phi")
    pos = np.array(packing.positions)
    nz = packing.box[2] + 2.0 * d_b if spec.height_db is None else spec.height_db * d_b
    nz = int(math.ceil(nz - 1e-9))
    if packing.box[2] > nz:
        raise ValueError(f"prepare_bed: the packing is {packing.box[2] / d_b:.2f} d_b high, more than the domain "
                         f"height_db = {spec.height_db}")
    box = (int(lx), int(ly), nz)
    rng = np.random.default_rng(spec.seed + 1)
    quats = random_quaternions(n, rng) if cylinder else np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    kinds = np.full(n, CYLINDER if cylinder else SPHERE)
    diameter, length = (d_c, d_c) if cylinder else (d_b, 0.0)
    cp = ContactParams.create(stiffness=spec.stiffness, friction=spec.mu, wall_friction=spec.mu,
                              contact_range=contact_range, damping=spec.damping_rate, dtype=dtype)
    fixed = np.zeros(n, bool) if cylinder else fixed_bottom_layer(pos, d_b, spec.fixed_thickness, bottom=0.0)
    props = ParticleProperties.create(kinds, diameter, length, density_ratio, fixed, dtype=dtype)
    opts = dict(max_steps=spec.max_steps, chunk=spec.chunk, speed_tol=spec.speed_tol, progress=progress)
    wet = partial(settle_wet, tau=spec.tau, collision=spec.collision, marker_spacing=spec.marker_spacing,
                  solid_fraction_samples=spec.solid_fraction_samples, virtual_mass=spec.virtual_mass)
    settle = wet if spec.settling == "wet" else partial(settle_dry, shake=spec.shake_spec)
    result = settle(props, ParticleState.create(pos, quats, dtype=dtype), box, cp, gravity, **opts)
    pos = np.asarray(result.particles.position, np.float64)
    quats = np.asarray(result.particles.quaternion, np.float64)
    if cylinder:  # fix the bottom layer of the settled bed and let the rest come to rest again
        fixed = fixed_bottom_layer(pos, d_b, spec.fixed_thickness, bottom=0.0)
        props = ParticleProperties.create(kinds, diameter, length, density_ratio, fixed, dtype=dtype)
        opts["max_steps"] = max(spec.chunk, spec.max_steps - result.steps)
        again = (wet if spec.settling == "wet" else settle_dry)(props, result.particles, box, cp, gravity, **opts)
        result = dataclasses.replace(again, steps=result.steps + again.steps, seconds=result.seconds + again.seconds,
                                     max_speed=np.concatenate([result.max_speed, again.max_speed]))
        pos = np.asarray(result.particles.position, np.float64)
        quats = np.asarray(result.particles.quaternion, np.float64)
    free = ~fixed
    z_bs = surface_height(pos, free)
    volume = float(np.asarray(props.volume, np.float64)[0])
    if cylinder:
        phi_bulk = _slab_fraction_by_centres(pos, volume, box, free, d_b)
        coordination = float("nan")
    else:
        try:
            phi_bulk = bulk_packing_fraction(pos, d_b, box, free)
        except ValueError:  # bed too thin for a bulk slab
            phi_bulk = float("nan")
        coordination = coordination_number(pos, d_b, box, tol=contact_range / d_b)
    bed = PreparedBed(pos, quats, fixed, spec.shape, float(diameter), float(d_c if cylinder else d_b), float(density_ratio),
                      box, float(z_bs), float(phi_bulk), float(coordination), int(result.steps),
                      bool(result.converged), float(result.seconds), result, path)
    if path is not None:
        os.makedirs(cache_dir, exist_ok=True)
        tmp = f"{path}.tmp{os.getpid()}"
        save_bed(tmp, pos, diameter, box, quaternions=quats if cylinder else None, fixed=fixed, kind=spec.shape,
                 length=bed.length, attrs=dict(density=float(density_ratio), z_bs=bed.z_bs, phi_bulk=bed.phi_bulk,
                                               coordination=bed.coordination, steps=bed.steps,
                                               converged=bed.converged, seconds=bed.seconds, key=digest,
                                               parameters=blob, stiffness=float(spec.stiffness)))
        os.replace(tmp, path)
    return bed
