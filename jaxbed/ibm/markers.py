"""Body-frame marker templates for the immersed boundary (numpy, built once on the host).

A template is the set of Lagrangian marker points X_l on a particle surface, in the body frame
(centre of the body at the origin; a cylinder's axis along body z), and the surface area ΔA_l each
marker represents (lattice units, Δx = 1). Markers are spaced ≈ `spacing` apart (docs/design.md §2:
0.6 Δx), so that the kernel supports of neighbouring markers overlap and no fluid leaks between them.

Retraction. The marker shell may be moved inward by `retraction` (Breugem 2012 retracts it by a
fraction of Δx so the effective diameter of the diffuse interface matches the nominal one). The
points then lie on the retracted surface (radius d/2 − retraction; cylinder half-length
ℓ/2 − retraction), but the areas refer to the *nominal* surface: ΔA_l is the patch of the nominal
surface that marker l stands for, Σ ΔA_l = π d² (sphere) or π d ℓ + π d²/2 (cylinder). The direct
forcing's marker force density f_l is a force per unit volume (`jaxbed.ibm.forcing`), spread with the
shell volume ΔV_l = ΔA_l Δx; the marker's force is f_l ΔV_l.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
"""Azimuthal increment of the Fibonacci (golden-spiral) lattice, 2π(1 − 1/φ) rad."""


MARKER_RETRACTION = 0.4
"""Default inward shift of the markers (cells), calibrated on the Stokes drag of a periodic sphere array
(Sangani & Acrivos 1982) — see benchmarks/RESULTS.md, "hydrodynamic radius"."""


class MarkerTemplate(NamedTuple):
    """Marker points (M, 3) in the body frame and their nominal surface areas (M,)."""

    points: np.ndarray
    areas: np.ndarray


def _check(name, value, positive=True):
    if not np.isfinite(value) or (value <= 0.0 if positive else value < 0.0):
        raise ValueError(f"{name} = {value} must be {'positive' if positive else 'non-negative'}")


def sphere_markers(diameter: float, spacing: float = 0.6, retraction: float = 0.0) -> MarkerTemplate:
    """Fibonacci-lattice markers on a sphere (González 2010, Math. Geosci. 42, 49).

    M = round(π d_eff²/h²) points, d_eff = d − 2·retraction, h = spacing, so each covers h² of
    the retracted sphere; point l sits at height z_l = r(1 − (2l + 1)/M) and azimuth l·(golden
    angle) — equal-area bands, nearly uniform, no poles clustering. Every marker carries the nominal
    area ΔA = π d²/M (see the module docstring).
    """
    _check("diameter", diameter)
    _check("spacing", spacing)
    _check("retraction", retraction, positive=False)
    radius = 0.5 * diameter - retraction
    if radius <= 0.0:
        raise ValueError(f"retraction {retraction} leaves no sphere of diameter {diameter}")
    m = max(1, int(round(np.pi * (2.0 * radius) ** 2 / spacing**2)))
    idx = np.arange(m, dtype=np.float64)
    z = 1.0 - (2.0 * idx + 1.0) / m
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    theta = GOLDEN_ANGLE * idx
    points = radius * np.stack([rho * np.cos(theta), rho * np.sin(theta), z], axis=1)
    areas = np.full(m, np.pi * diameter**2 / m)
    return MarkerTemplate(points, areas)


def _ring(radius: float, count: int, z: float, phase: float) -> np.ndarray:
    theta = phase + 2.0 * np.pi * np.arange(count) / count
    return np.stack([radius * np.cos(theta), radius * np.sin(theta), np.full(count, z)], axis=1)


def _ring_count(radius: float, spacing: float) -> int:
    """Points on a ring: circumference / spacing, at least 3."""
    return max(3, int(round(2.0 * np.pi * radius / spacing)))


def cylinder_markers(
    diameter: float, length: float, spacing: float = 0.6, retraction: float = 0.0
) -> MarkerTemplate:
    """Markers on a closed circular cylinder, axis along body z, centred at the origin.

    With R = d/2 − retraction, H = ℓ/2 − retraction and h = spacing:
    - side: n_z + 1 rings at z_k = −H + 2H k/n_z, n_z = max(1, round(2H/h)), each with
      n_θ = round(2πR/h) points, alternate rings rotated by half a step (staggered);
      rings k = 0 and k = n_z lie exactly on the two edges (the rims);
    - caps (z = ±H): a centre point and rings at ρ_j = R j/n_r, j = 1 … n_r − 1,
      n_r = max(1, round(R/h)), with round(2πρ_j/h) points; the outermost ring ρ = R is the rim,
      shared with the side, so no point is duplicated.
    Areas are the patches each marker stands for — side rings cover [z_k ∓ Δz/2] ∩ [−H, H], cap
    rings the annulus [ρ_j ∓ Δρ/2] ∩ [0, R], split equally over the ring's points (a rim point gets
    both its side half-band and its cap annulus) — scaled part by part to the nominal surface:
    Σ ΔA = π d ℓ (side) + 2 · π d²/4 (caps).
    """
    _check("diameter", diameter)
    _check("length", length)
    _check("spacing", spacing)
    _check("retraction", retraction, positive=False)
    radius = 0.5 * diameter - retraction
    half = 0.5 * length - retraction
    if radius <= 0.0 or half <= 0.0:
        raise ValueError(
            f"retraction {retraction} leaves no cylinder of diameter {diameter}, length {length}"
        )
    # Nominal area per unit retracted area, side and caps separately.
    side_scale = (np.pi * diameter * length) / (2.0 * np.pi * radius * 2.0 * half)
    cap_scale = (0.25 * np.pi * diameter**2) / (np.pi * radius**2)

    n_theta = _ring_count(radius, spacing)
    n_z = max(1, int(round(2.0 * half / spacing)))
    dz = 2.0 * half / n_z
    n_r = max(1, int(round(radius / spacing)))
    dr = radius / n_r
    rim_cap_area = np.pi * (radius**2 - (radius - 0.5 * dr) ** 2)

    points, areas = [], []
    for k in range(n_z + 1):  # host-side template construction, not traced
        z = -half + k * dz
        band = dz if 0 < k < n_z else 0.5 * dz
        area = 2.0 * np.pi * radius * band * side_scale
        if k in (0, n_z):
            area = area + rim_cap_area * cap_scale
        points.append(_ring(radius, n_theta, z, phase=np.pi * (k % 2) / n_theta))
        areas.append(np.full(n_theta, area / n_theta))
    for z in (-half, half):
        points.append(np.array([[0.0, 0.0, z]]))
        areas.append(np.array([np.pi * (0.5 * dr) ** 2 * cap_scale]))
        for j in range(1, n_r):
            rho = j * dr
            count = _ring_count(rho, spacing)
            annulus = 2.0 * np.pi * rho * dr  # π((ρ + Δρ/2)² − (ρ − Δρ/2)²)
            points.append(_ring(rho, count, z, phase=np.pi * (j % 2) / count))
            areas.append(np.full(count, annulus * cap_scale / count))
    return MarkerTemplate(np.concatenate(points), np.concatenate(areas))


SHAPES = ("sphere", "cylinder")


def marker_template(
    shape: str, diameter: float, length: float | None = None, spacing: float = 0.6, retraction: float = 0.0
) -> MarkerTemplate:
    """Template for a named shape ("sphere" ignores `length`; "cylinder" needs it)."""
    if shape == "sphere":
        return sphere_markers(diameter, spacing, retraction)
    if shape == "cylinder":
        if length is None:
            raise ValueError("a cylinder template needs its length")
        return cylinder_markers(diameter, length, spacing, retraction)
    raise ValueError(f"particle shape {shape!r} is not known; valid: {list(SHAPES)}")


def marker_count(
    shape: str, diameter: float, length: float | None = None, spacing: float = 0.6, retraction: float = 0.0
) -> int:
    """Number of markers M of a template: the static marker capacity per particle."""
    return int(marker_template(shape, diameter, length, spacing, retraction).areas.shape[0])
