"""SI ↔ lattice unit conversion: hand-computed values, round trips, dimensional consistency."""

import math

import numpy as np
import pytest

from jaxbed.units import CS, LatticeUnits

PAIRS = ["velocity", "angular_velocity", "acceleration", "viscosity", "length", "time", "density", "force",
         "torque", "mass", "stiffness"]


@pytest.fixture
def units():
    return LatticeUnits(dx=1e-4, dt=1e-3, rho=1000.0)


def test_from_tau_hand_computed():
    # nu_lat = (0.8 - 0.5)/3 = 0.1; dt = 0.1 * (1e-4)^2 / 1e-6 = 1e-3 s
    u = LatticeUnits.from_tau(dx=1e-4, tau=0.8, viscosity=1e-6, rho=1000.0)
    assert u.dt == pytest.approx(1e-3, rel=1e-12)
    assert u.tau(1e-6) == pytest.approx(0.8, rel=1e-12)
    assert u.viscosity_to_lattice(1e-6) == pytest.approx(0.1, rel=1e-12)


def test_tau_from_dt_hand_computed():
    # nu_lat = 2e-6 * 5e-4 / (2e-4)^2 = 0.025 -> tau = 3 * 0.025 + 0.5 = 0.575
    u = LatticeUnits.from_dt(dx=2e-4, dt=5e-4, rho=998.0)
    assert u.tau(2e-6) == pytest.approx(0.575, rel=1e-12)


def test_sound_speed():
    assert CS**2 == pytest.approx(1.0 / 3.0, rel=1e-15)


def test_hand_computed_conversions(units):
    # dx = 1e-4 m, dt = 1e-3 s, rho = 1000 kg/m^3
    assert units.velocity_to_lattice(0.1) == pytest.approx(1.0)            # 0.1 * 1e-3 / 1e-4
    assert units.acceleration_to_lattice(9.81) == pytest.approx(0.0981)    # 9.81 * 1e-6 / 1e-4
    assert units.length_to_lattice(3.2e-3) == pytest.approx(32.0)
    assert units.time_to_lattice(0.5) == pytest.approx(500.0)
    assert units.density_to_lattice(2500.0) == pytest.approx(2.5)
    assert units.force_to_lattice(1e-6) == pytest.approx(1e-6 * 1e-6 / (1000.0 * 1e-16))  # = 1e7
    assert units.mass_to_lattice(1000.0 * 1e-12) == pytest.approx(1.0)     # one cell of fluid
    assert units.stiffness_to_lattice(1.0) == pytest.approx(1e-6 / (1000.0 * 1e-12))  # = 1e3
    assert units.mach(0.1) == pytest.approx(math.sqrt(3.0))


@pytest.mark.parametrize("quantity", PAIRS)
def test_round_trip_scalar_and_array(units, quantity):
    to_lat, to_si = getattr(units, f"{quantity}_to_lattice"), getattr(units, f"{quantity}_to_si")
    assert to_si(to_lat(0.37)) == pytest.approx(0.37, rel=1e-13)
    assert isinstance(to_lat(2), float)
    values = np.array([[1e-3, -2.0], [3.5, 0.0]])
    back = to_si(to_lat(values))
    assert isinstance(back, np.ndarray) and back.shape == values.shape
    np.testing.assert_allclose(back, values, rtol=1e-13)
    assert isinstance(to_lat([1.0, 2.0, 3.0]), np.ndarray)


def test_dimensional_consistency(units):
    # Each check combines different conversion factors, so a wrong exponent in one of them fails.
    m, a, length, k, t = 2e-9, 3.0, 5e-4, 7.0, 0.2
    assert units.force_to_lattice(m * a) == pytest.approx(units.mass_to_lattice(m) * units.acceleration_to_lattice(a))
    assert units.force_to_lattice(k * length) == pytest.approx(
        units.stiffness_to_lattice(k) * units.length_to_lattice(length))
    assert units.torque_to_lattice(m * a * length) == pytest.approx(
        units.force_to_lattice(m * a) * units.length_to_lattice(length))
    assert units.viscosity_to_lattice(length**2 / t) == pytest.approx(
        units.length_to_lattice(length) ** 2 / units.time_to_lattice(t))
    assert units.velocity_to_lattice(length / t) == pytest.approx(
        units.length_to_lattice(length) / units.time_to_lattice(t))
    assert units.mass_to_lattice(2500.0 * length**3) == pytest.approx(
        units.density_to_lattice(2500.0) * units.length_to_lattice(length) ** 3)


def test_mach_matches_lattice_speed(units):
    speed = 0.05 * CS / (units.dt / units.dx)  # a lattice speed of 0.05 c_s
    assert units.mach(speed) == pytest.approx(0.05)
    assert units.mach(-speed) == pytest.approx(0.05)


@pytest.mark.parametrize("tau", [0.5, 0.3, float("nan")])
def test_from_tau_rejects_nonpositive_viscosity(tau):
    with pytest.raises(ValueError, match="tau"):
        LatticeUnits.from_tau(dx=1e-4, tau=tau, viscosity=1e-6, rho=1000.0)


@pytest.mark.parametrize("field", ["dx", "dt", "rho"])
def test_rejects_nonpositive_scales(field):
    kwargs = {"dx": 1e-4, "dt": 1e-3, "rho": 1000.0, field: 0.0}
    with pytest.raises(ValueError, match=field):
        LatticeUnits(**kwargs)
