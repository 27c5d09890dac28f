"""Analytic references for the built-in fluid scenes, evaluated at the end of a run (SI units).

- Taylor–Green vortex (periodic x, y): kinetic energy decays as exp(−2ν(k_x² + k_y²)t).
- Plane Poiseuille flow (body force along a periodic axis, no-slip walls on one other axis):
  u(z) = g z (H − z)/(2ν) with the walls at z = 0 and H.
"""

from __future__ import annotations

import math

import numpy as np

from ..step import macroscopic


def taylor_green_decay(scene, series) -> dict:
    """Fitted energy decay rate (1/s) against 2ν(k_x² + k_y²), from the second record on."""
    lx, ly, _ = scene.domain_size
    expected = 2 * scene.fluid.viscosity * ((2 * math.pi / lx) ** 2 + (2 * math.pi / ly) ** 2)
    t, e = series["time"][1:], series["kinetic_energy"][1:]
    if len(t) < 2 or np.any(e <= 0):
        return {}
    measured = -np.polyfit(t, np.log(e), 1)[0]
    return {"decay_rate": measured, "decay_rate_analytic": expected, "decay_rate_error": measured / expected - 1}


def poiseuille_velocity(z, acceleration: float, height: float, viscosity: float):
    """Plane Poiseuille profile u(z) = g z (H − z)/(2ν) between no-slip walls at z = 0 and H (SI)."""
    z = np.asarray(z, float)
    return acceleration * z * (height - z) / (2.0 * viscosity)


def poiseuille_setup(scene: dict):
    """(flow axis, wall axis, g) of a resolved scene dict driven by a body force along one periodic axis
    between no-slip walls on one other axis; None for any other scene."""
    fluid, boundaries = scene.get("fluid", {}), scene.get("domain", {}).get("boundaries", {})
    g = np.asarray(fluid.get("body_force", (0.0, 0.0, 0.0)), float)
    if not np.any(g) or np.count_nonzero(g) != 1:
        return None
    flow = int(np.flatnonzero(g)[0])
    walls = [a for a in range(3) if boundaries.get("xyz"[a]) == "no_slip" and a != flow]
    return (flow, walls[0], float(g[flow])) if len(walls) == 1 else None


def poiseuille_profile(scene, sim, state) -> dict:
    """Relative L2 error of the final velocity profile against the parabola (and the peak speeds, m/s)."""
    g = np.asarray(scene.fluid.body_force, float)
    flow_axis = int(np.argmax(np.abs(g)))
    walls = [a for a in range(3) if scene.boundaries["xyz"[a]] == "no_slip" and a != flow_axis]
    if len(walls) != 1 or any(g[a] for a in range(3) if a != flow_axis):
        return {}
    wall = walls[0]
    units = sim.units
    _, u = macroscopic(state, sim.params, sim.config)
    u = units.velocity_to_si(np.asarray(u[flow_axis], float))
    others = tuple(a for a in range(3) if a != wall)
    profile = u.mean(axis=others)
    height = scene.domain_size[wall]
    z = (np.arange(scene.shape[wall]) + 0.5) * units.dx
    exact = poiseuille_velocity(z, g[flow_axis], height, scene.fluid.viscosity)
    return {"profile_error": float(np.linalg.norm(profile - exact) / np.linalg.norm(exact)),
            "max_velocity": float(profile.max()), "max_velocity_analytic": float(exact.max())}


def evaluate(scene, sim, state, series) -> dict:
    """The analytic comparison that applies to this scene, or {}."""
    periodic_xy = scene.boundaries["x"] == scene.boundaries["y"] == "periodic"
    if scene.fluid.initial.kind == "taylor_green" and periodic_xy and not any(scene.fluid.body_force):
        return taylor_green_decay(scene, series)
    if scene.fluid.initial.kind == "rest" and any(scene.fluid.body_force):
        return poiseuille_profile(scene, sim, state)
    return {}
