"""Per-record diagnostics computed inside the jitted rollout, and their host-side checks."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .config import Config
from .contacts import bounding_radius, nearest_gaps
from .lattice import CS2
from .params import Params
from .state import State
from .step import streamed_fields
from .units import LatticeUnits

NAMES = ("mass", "mass_drift", "max_speed", "max_mach", "kinetic_energy", "max_particle_speed", "max_surface_speed",
         "particle_mach", "contact_pairs")
"""Diagnostics written to /series/diagnostics (SI units: kg, 1, m/s, 1, J, m/s, m/s, 1, count). A dry run has
no fluid: its fluid entries are zero. `max_surface_speed` is the largest |ω| R of a particle (R its bounding
radius), `particle_mach` the larger of it and the largest particle speed over the lattice sound speed (0 in a
dry run):
a particle the coupling has spun or thrown off (light bodies near ρ_p/ρ = 1) is stopped by the Mach limit
like the fluid. `contact_pairs` counts the listed neighbour pairs."""


def fluid_diagnostics(state: State, params: Params, config: Config) -> dict:
    """Lattice-unit diagnostics of one state: excess mass Σ(ρ − 1), max |u|, kinetic energy ½Σρ|u|².

    The mass is summed as the deviation δρ = ρ − 1, so float32 resolves drifts far below 1e-7.
    A dry run (no fluid) reports zeros.
    """
    if not config.fluid:
        zero = jnp.zeros((), config.dtype)
        return {"mass_excess": zero, "max_speed": zero, "kinetic_energy": zero}
    _, drho, u, _ = streamed_fields(state, params, config)
    speed2 = jnp.sum(u * u, axis=0)
    return {
        "mass_excess": jnp.sum(drho),
        "max_speed": jnp.sqrt(jnp.max(speed2)),
        "kinetic_energy": 0.5 * jnp.sum((1.0 + drho) * speed2),
    }


def record(state: State, params: Params, config: Config) -> dict:
    """What the driver saves per record: fluid diagnostics and, with particles, their pose/velocities."""
    out = {"fluid": fluid_diagnostics(state, params, config)}
    zero = jnp.zeros((), config.dtype)
    out["fluid"].update(max_particle_speed=zero, max_surface_speed=zero, particle_mach=zero,
                        contact_pairs=jnp.zeros((), jnp.int32))
    if state.contacts is not None:
        out["fluid"]["contact_pairs"] = state.contacts.pairs.count
    if state.particles is not None:
        p = state.particles
        out["fluid"]["max_particle_speed"] = jnp.sqrt(jnp.max(jnp.sum(p.velocity**2, axis=-1)))
        spin = jnp.sqrt(jnp.sum(p.omega**2, axis=-1)) * bounding_radius(params.particles)
        out["fluid"]["max_surface_speed"] = jnp.max(spin)
        if config.fluid:  # a dry run has no lattice sound speed
            fastest = jnp.maximum(out["fluid"]["max_particle_speed"], out["fluid"]["max_surface_speed"])
            out["fluid"]["particle_mach"] = fastest / math.sqrt(CS2)
        out["particles"] = {"position": p.position, "velocity": p.velocity, "quaternion": p.quaternion,
                            "omega": p.omega}
    return out


def tracked(state: State, params: Params, config: Config, bodies: tuple[int, ...], capacity: int) -> dict:
    """One step's pose, velocity and smallest surface gap to another body (`contacts.nearest_gaps`; +inf
    without contacts) of the bodies `bodies`: the per-step probe that places first contact to the step."""
    p, idx = state.particles, jnp.asarray(bodies, jnp.int32)
    if state.contacts is None:
        gap = jnp.full((len(bodies),), jnp.inf, p.position.dtype)
    else:
        gap = nearest_gaps(p, params.particles, params.contacts, state.contacts, config.contacts, bodies, capacity)
    return {"position": p.position[idx], "velocity": p.velocity[idx], "quaternion": p.quaternion[idx], "gap": gap}


def tracked_to_si(records: dict, units: LatticeUnits) -> dict:
    """Stacked lattice tracked series (k, K, ·) to SI: m, m/s, 1, m."""
    return {**_pose_to_si(records, units), "gap": units.length_to_si(np.asarray(records["gap"], np.float64))}


def particles_to_si(records: dict, units: LatticeUnits) -> dict:
    """Stacked lattice particle series (k, N, ·) to SI: m, m/s, 1, rad/s."""
    return {**_pose_to_si(records, units), "omega": np.asarray(records["omega"], np.float64) / units.dt}


def _pose_to_si(records: dict, units: LatticeUnits) -> dict:
    """Position (m), velocity (m/s) and quaternion of stacked lattice records."""
    return {"position": units.length_to_si(np.asarray(records["position"], np.float64)),
            "velocity": units.velocity_to_si(np.asarray(records["velocity"], np.float64)),
            "quaternion": np.asarray(records["quaternion"], np.float64)}


def to_si(records: dict, units: LatticeUnits, n_cells: int, mass_excess0: float) -> dict:
    """Convert stacked lattice diagnostics (k,) to the run file's SI series."""
    excess = np.asarray(records["mass_excess"], np.float64)
    speed = np.asarray(records["max_speed"], np.float64)
    return {
        "mass": units.mass_to_si(n_cells + excess),
        "mass_drift": (excess - mass_excess0) / max(n_cells, 1),
        "max_speed": units.velocity_to_si(speed),
        "max_mach": speed / math.sqrt(CS2),
        "kinetic_energy": np.asarray(records["kinetic_energy"], np.float64) * units.rho * units.dx**5 / units.dt**2,
        "max_particle_speed": units.velocity_to_si(np.asarray(records["max_particle_speed"], np.float64)),
        "max_surface_speed": units.velocity_to_si(np.asarray(records["max_surface_speed"], np.float64)),
        "particle_mach": np.asarray(records["particle_mach"], np.float64),
        "contact_pairs": np.asarray(records["contact_pairs"], np.float64),
    }


class InstabilityError(RuntimeError):
    """A run stopped by a failed diagnostic; the message names the step and the diagnostic."""

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


def check(series: dict, steps: np.ndarray, *, mach_limit: float, max_mass_drift: float) -> None:
    """Raise InstabilityError at the first record that is non-finite, too fast or drifting in mass."""
    for i, step in enumerate(steps):
        for name in NAMES:
            if not np.isfinite(series[name][i]):
                raise InstabilityError(f"step {step}: diagnostic {name} is {series[name][i]} (NaN/Inf) — the "
                                       "run went unstable; lower the Mach number (smaller dt) or raise tau, or "
                                       "use collision = 'regularized'", int(step))
        if series["particle_mach"][i] > mach_limit:
            raise InstabilityError(f"step {step}: a particle moves at Mach {series['particle_mach'][i]:.4g} (speed "
                                   f"{series['max_particle_speed'][i]:.4g} m/s, surface speed from its spin "
                                   f"{series['max_surface_speed'][i]:.4g} m/s), above numerics.mach_limit = "
                                   f"{mach_limit:g}: the coupling has run away (light particles near ρ_p/ρ = 1 need "
                                   "numerics.virtual_mass = 1, or more cells per diameter)", int(step))
        if series["max_mach"][i] > mach_limit:
            raise InstabilityError(f"step {step}: max_mach = {series['max_mach'][i]:.4g} exceeds "
                                   f"numerics.mach_limit = {mach_limit:g} (max_speed = "
                                   f"{series['max_speed'][i]:.4g} m/s); reduce dt or the driving", int(step))
        if abs(series["mass_drift"][i]) > max_mass_drift:
            raise InstabilityError(f"step {step}: mass_drift = {series['mass_drift'][i]:.3g} exceeds "
                                   f"run.max_mass_drift = {max_mass_drift:g}", int(step))
