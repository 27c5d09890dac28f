"""Conversion between SI units and lattice units.

Lattice units set the lattice spacing Δx, the time step Δt and the fluid density ρ to one. A
quantity with SI dimension m^a s^b kg^c is divided by Δx^a Δt^b (ρΔx³)^c, e.g.

    u_lat  = u Δt/Δx                 velocity          (m/s)
    a_lat  = a Δt²/Δx                acceleration      (m/s²)
    ν_lat  = ν Δt/Δx²                kinematic viscosity (m²/s)
    F_lat  = F Δt²/(ρ Δx⁴)           force             (N)
    m_lat  = m/(ρ Δx³)               mass              (kg)
    k_lat  = k Δt²/(ρ Δx³)           spring stiffness  (N/m)

The BGK relaxation time follows from the lattice viscosity, ν_lat = c_s²(τ − ½) = (τ − ½)/3, and the
Mach number of a speed u is u_lat/c_s = √3 u_lat. Pure Python/numpy, no JAX: conversions multiply by
a float, so numpy arrays (and JAX arrays, untouched) pass through; lists and tuples become numpy
arrays; Python scalars come back as floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CS = 1.0 / math.sqrt(3.0)
"""Lattice speed of sound c_s = 1/√3 (lattice units, Δx/Δt)."""


def _scale(value, factor: float):
    """value·factor; scalars give a float, lists/tuples a numpy array, arrays keep their type."""
    if isinstance(value, (list, tuple)):
        return np.asarray(value, dtype=np.float64) * factor
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return float(value) * factor
    return value * factor


def _positive(name: str, value) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} = {value!r} is invalid: must be a finite number > 0")
    return value


@dataclass(frozen=True)
class LatticeUnits:
    """SI ↔ lattice conversion for lattice spacing `dx` (m), time step `dt` (s), density `rho` (kg/m³)."""

    dx: float
    dt: float
    rho: float

    def __post_init__(self):
        for name in ("dx", "dt", "rho"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))

    # ----------------------------------------------------------------------------- factories
    @classmethod
    def from_tau(cls, dx: float, tau: float, viscosity: float, rho: float) -> "LatticeUnits":
        """Units with Δt fixed by the relaxation time: ν_lat = (τ − ½)/3, Δt = ν_lat Δx²/ν.

        dx in m, viscosity ν (kinematic) in m²/s, rho in kg/m³; τ must exceed ½.
        """
        tau = float(tau)
        if not (math.isfinite(tau) and tau > 0.5):
            raise ValueError(f"tau = {tau!r} is invalid: must be > 0.5 (lattice viscosity (tau-0.5)/3 > 0)")
        dx = _positive("dx", dx)
        viscosity = _positive("viscosity", viscosity)
        nu_lattice = (tau - 0.5) / 3.0
        return cls(dx=dx, dt=nu_lattice * dx * dx / viscosity, rho=rho)

    @classmethod
    def from_dt(cls, dx: float, dt: float, rho: float) -> "LatticeUnits":
        """Units from Δx (m), Δt (s) and ρ (kg/m³) directly."""
        return cls(dx=dx, dt=dt, rho=rho)

    # ----------------------------------------------------------------------------- kinematics
    def velocity_to_lattice(self, u):
        """u (m/s) → u Δt/Δx."""
        return _scale(u, self.dt / self.dx)

    def velocity_to_si(self, u_lattice):
        """u_lat → u_lat Δx/Δt (m/s)."""
        return _scale(u_lattice, self.dx / self.dt)

    def angular_velocity_to_lattice(self, omega):
        """ω (rad/s) → ω Δt."""
        return _scale(omega, self.dt)

    def angular_velocity_to_si(self, omega_lattice):
        """ω_lat → ω_lat/Δt (rad/s)."""
        return _scale(omega_lattice, 1.0 / self.dt)

    def acceleration_to_lattice(self, a):
        """a (m/s²) → a Δt²/Δx."""
        return _scale(a, self.dt**2 / self.dx)

    def acceleration_to_si(self, a_lattice):
        """a_lat → a_lat Δx/Δt² (m/s²)."""
        return _scale(a_lattice, self.dx / self.dt**2)

    def viscosity_to_lattice(self, nu):
        """Kinematic viscosity ν (m²/s) → ν Δt/Δx²."""
        return _scale(nu, self.dt / self.dx**2)

    def viscosity_to_si(self, nu_lattice):
        """ν_lat → ν_lat Δx²/Δt (m²/s)."""
        return _scale(nu_lattice, self.dx**2 / self.dt)

    def length_to_lattice(self, length):
        """Length (m) → length/Δx (cells)."""
        return _scale(length, 1.0 / self.dx)

    def length_to_si(self, length_lattice):
        """Length in cells → length·Δx (m)."""
        return _scale(length_lattice, self.dx)

    def time_to_lattice(self, t):
        """Time (s) → t/Δt steps (a float, not rounded)."""
        return _scale(t, 1.0 / self.dt)

    def time_to_si(self, steps):
        """Steps → steps·Δt (s)."""
        return _scale(steps, self.dt)

    # ----------------------------------------------------------------------------- dynamics
    def density_to_lattice(self, rho_p):
        """Density (kg/m³) → ρ_p/ρ."""
        return _scale(rho_p, 1.0 / self.rho)

    def density_to_si(self, rho_lattice):
        """ρ_lat → ρ_lat·ρ (kg/m³)."""
        return _scale(rho_lattice, self.rho)

    def force_to_lattice(self, force):
        """Force (N) → F Δt²/(ρ Δx⁴)."""
        return _scale(force, self.dt**2 / (self.rho * self.dx**4))

    def force_to_si(self, force_lattice):
        """F_lat → F_lat ρ Δx⁴/Δt² (N)."""
        return _scale(force_lattice, self.rho * self.dx**4 / self.dt**2)

    def torque_to_lattice(self, torque):
        """Torque (N·m) → T Δt²/(ρ Δx⁵)."""
        return _scale(torque, self.dt**2 / (self.rho * self.dx**5))

    def torque_to_si(self, torque_lattice):
        """T_lat → T_lat ρ Δx⁵/Δt² (N·m)."""
        return _scale(torque_lattice, self.rho * self.dx**5 / self.dt**2)

    def mass_to_lattice(self, mass):
        """Mass (kg) → m/(ρ Δx³)."""
        return _scale(mass, 1.0 / (self.rho * self.dx**3))

    def mass_to_si(self, mass_lattice):
        """m_lat → m_lat ρ Δx³ (kg)."""
        return _scale(mass_lattice, self.rho * self.dx**3)

    def stiffness_to_lattice(self, stiffness):
        """Spring stiffness (N/m) → k Δt²/(ρ Δx³)."""
        return _scale(stiffness, self.dt**2 / (self.rho * self.dx**3))

    def stiffness_to_si(self, stiffness_lattice):
        """k_lat → k_lat ρ Δx³/Δt² (N/m)."""
        return _scale(stiffness_lattice, self.rho * self.dx**3 / self.dt**2)

    # ----------------------------------------------------------------------------- LB figures
    def tau(self, viscosity: float) -> float:
        """Relaxation time for kinematic viscosity ν (m²/s): τ = 3 ν Δt/Δx² + ½."""
        return 3.0 * float(self.viscosity_to_lattice(float(viscosity))) + 0.5

    def mach(self, speed_si: float) -> float:
        """Mach number of a speed (m/s): |u| Δt/Δx / c_s = √3 |u_lat|."""
        return abs(float(self.velocity_to_lattice(float(speed_si)))) / CS
