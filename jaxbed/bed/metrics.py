"""Bed metrics (docs/design.md §2 "Outcome metrics"): surface height z_bs, slab and bulk φ, contacts, Q6.

Host-side numpy/scipy, lattice units. Positions are (n, 3) centres; a `diameter` is a scalar or an
(n,) array; `box` is (Lx, Ly, Lz); `periodic` flags the periodic axes (x, y by default).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special
from scipy.spatial import cKDTree

__all__ = [
    "bond_order_q6",
    "bulk_packing_fraction",
    "coordination_number",
    "max_overlap",
    "packing_fraction",
    "surface_height",
]


def surface_height(positions, free_mask=None, n_top: int = 10) -> float:
    """z_bs: mean centre height of the `n_top` highest free particles (Derksen: the 10 highest).

    `free_mask` (n,) bool selects the free (not fixed) particles; None means all.
    """
    z = np.asarray(positions, dtype=np.float64)[:, 2]
    if free_mask is not None:
        z = z[np.asarray(free_mask, dtype=bool)]
    if len(z) < n_top:
        raise ValueError(f"surface_height needs at least n_top={n_top} free particles, got {len(z)}")
    return float(np.mean(np.partition(z, len(z) - n_top)[len(z) - n_top:]))


def _cap_volume(h, r):
    """Volume of the part of a sphere of radius r below a plane at height h above its lowest point."""
    h = np.clip(h, 0.0, 2.0 * r)
    return math.pi * h * h * (3.0 * r - h) / 3.0


def packing_fraction(positions, diameter, box, z_range) -> float:
    """Solid fraction of spheres in the horizontal slab z0 ≤ z ≤ z1 of the box.

    Exact sphere–slab intersection volumes (difference of two spherical caps, V(h) = π h²(3r − h)/3)
    summed and divided by Lx·Ly·(z1 − z0). Laterally each sphere counts whole (periodic x, y, or
    spheres inside the side walls).
    """
    pos = np.asarray(positions, dtype=np.float64)
    r = 0.5 * np.broadcast_to(np.asarray(diameter, dtype=np.float64), (len(pos),))
    z0, z1 = map(float, z_range)
    if not z1 > z0:
        raise ValueError(f"z_range must be increasing, got {z_range!r}")
    bottom = pos[:, 2] - r
    inside = _cap_volume(z1 - bottom, r) - _cap_volume(z0 - bottom, r)
    return float(inside.sum() / (box[0] * box[1] * (z1 - z0)))


def bulk_packing_fraction(positions, diameter, box, free_mask=None, margin: float = 2.0) -> float:
    """φ away from the bottom and the surface: the slab from `margin`·d above the lowest centre to
    `margin`·d below z_bs (`surface_height`, 10 highest free particles). d is the mean diameter.

    Raises ValueError when the bed is too thin for such a slab (under 2·margin·d + one d).
    """
    pos = np.asarray(positions, dtype=np.float64)
    d = float(np.mean(diameter))
    z0 = pos[:, 2].min() + margin * d
    z1 = surface_height(pos, free_mask, n_top=min(10, len(pos))) - margin * d
    if z1 - z0 < d:
        raise ValueError(f"bed too thin for a bulk slab: {z0:.3g}..{z1:.3g} (d = {d:.3g})")
    return packing_fraction(pos, diameter, box, (z0, z1))


def _pairs(positions, box, periodic, cutoff):
    """Pairs (i, j) within `cutoff` and their minimum-image separation vectors x_j − x_i."""
    pos = np.asarray(positions, dtype=np.float64)
    box = np.asarray(box, dtype=np.float64)
    per = np.array([bool(p) for p in periodic])
    size = np.where(per, box, 2.0 * box + 4.0 * cutoff)
    data = np.where(per, np.mod(pos, box), pos)
    pairs = cKDTree(data, boxsize=size).query_pairs(cutoff, output_type="ndarray")
    dx = data[pairs[:, 1]] - data[pairs[:, 0]]
    dx -= np.where(per, box * np.round(dx / box), 0.0)
    return pairs, dx


def coordination_number(positions, diameter, box, periodic=(True, True, False), tol: float = 0.02) -> float:
    """Mean number of contacts per particle, a contact being a surface gap below tol·d (equal spheres)."""
    d = float(diameter)
    pairs, _ = _pairs(positions, box, periodic, d * (1.0 + tol))
    return 2.0 * len(pairs) / len(positions)


def max_overlap(positions, diameter, box, periodic=(True, True, False)) -> float:
    """Largest overlap of two equal spheres, max(d − |x_j − x_i|, 0), in units of d. With the soft contact
    spring, it measures how far a load (the bed's own weight, an intruder resting on it) presses the
    spheres into each other; 0 when no pair overlaps, NaN when a position is not finite (a failed run)."""
    d = float(diameter)
    if not np.all(np.isfinite(positions)):
        return float("nan")
    _, dx = _pairs(positions, box, periodic, d)
    return float(max(0.0, 1.0 - np.linalg.norm(dx, axis=-1).min() / d)) if len(dx) else 0.0


def _sph_harm(l, m, polar, azimuth):
    """Y_l^m(polar, azimuth) for either scipy API (sph_harm_y ≥ 1.15, or the older sph_harm)."""
    if hasattr(special, "sph_harm_y"):
        return special.sph_harm_y(l, m, polar, azimuth)
    return special.sph_harm(m, l, azimuth, polar)  # pragma: no cover - scipy < 1.15


def bond_order_q6(positions, diameter, box, periodic=(True, True, False), cutoff: float = 1.2) -> float:
    """Global Steinhardt bond-orientational order Q6 (Steinhardt, Nelson & Ronchetti 1983, PRB 28, 784).

    Bonds join centres closer than cutoff·d; Q̄_6m = ⟨Y_6m(bond direction)⟩ over all bonds and
    Q6 = (4π/13 Σ_m |Q̄_6m|²)^½. Reference values: perfect FCC 0.575, HCP 0.485, a random packing
    ≈ 0 (finite samples: ≈ 0.01–0.05, the noise of a finite number of bonds plus wall layering).
    """
    pairs, dx = _pairs(positions, box, periodic, cutoff * float(diameter))
    if len(pairs) == 0:
        raise ValueError("bond_order_q6: no bonds within the cutoff")
    dist = np.linalg.norm(dx, axis=1)
    polar = np.arccos(np.clip(dx[:, 2] / dist, -1.0, 1.0))
    azimuth = np.arctan2(dx[:, 1], dx[:, 0])
    total = sum(abs(np.mean(_sph_harm(6, m, polar, azimuth))) ** 2 for m in range(-6, 7))
    return float(math.sqrt(4.0 * math.pi / 13.0 * total))
