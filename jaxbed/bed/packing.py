"""Bed preparation, its first two stages (docs/design.md §2): random placement and hard-sphere growth.

Host-side numpy/scipy preprocessing (done once, then cached with `jaxbed.bed.store`), lattice units.
The domain is periodic along the axes flagged in `periodic` (x, y by default) and bounded by flat
walls at 0 and L along the others (z by default); spheres stay inside the walls (centre ≥ r away).

Growth (`grow_packing`) is a time-stepped Lubachevsky–Stillinger-type hard-sphere granular gas,
e = 1 and μ = 0 (Lubachevsky & Stillinger 1990, J. Stat. Phys. 60, 561; the procedure Derksen uses):

1. each step every sphere moves ballistically, x += v Δt, and reflects specularly from the walls;
2. touching or overlapping pairs that approach exchange their normal relative velocity (equal masses,
   elastic, frictionless), and every overlap is removed positionally along the line of centres — an
   approaching pair is mirrored to the gap it would have had after an elastic collision inside the
   step, a receding one is pushed back to contact;
3. diameters grow by half the smallest surface gap (to neighbours and walls): by default each sphere
   by half its own smallest gap ("per_sphere"), optionally all by half the packing's smallest gap
   ("uniform", the literal reading, which is far too slow for 10³ spheres: see `grow_packing`).
   Either way growth never creates an overlap; the kinetic energy is rescaled to its initial value;

cycling until every diameter has reached the target, then an overlap-relaxation pass.

Jams. In a small box the growth can jam before the target: one or a few spheres end up caged by
neighbours already at the target diameter (rattlers), and no step lets them grow (85 spheres in
4 × 4 d_b at φ = 0.6: 6 of seeds 0–9 jammed, the caged sphere at 0.91 of the target, and one more
reached it with overlaps it could not relax). When the smallest diameter has not grown by 2·10⁻⁴ of
the target over `stall_steps` steps, each caged sphere is moved, at its present size, into the largest hole of the packing if one is roomier than its cage (the
best of `hole_samples` random points, measured to the other surfaces and the walls); otherwise — the
usual case in a dense packing — the top wall rises by 0.5 % of the height, and the gas rearranges in
the room made. A packing that reaches the target but whose overlaps the relaxation cannot remove
(frustrated, just above its jamming density) gets the same 0.5 % rises. The rises are bounded by
`max_height_growth` of the height (beyond it the packing is reported as not converged); φ in
`PackingResult` is the fraction reached, target_phi/(1 + height_growth).
The bed is settled under gravity afterwards, so the top wall does not shape the bed.

It is not event-driven: collisions are resolved once per step on a Verlet pair list, so a step can leave small
overlaps that later steps and the final pass remove. The compression rate is set by how far a sphere
travels per step (`step_fraction`): slow compression (much travel) lets the bed crystallise from the
walls (Q6 ≈ 0.3 measured at step_fraction = 0.05), the default 0.005 gives a random packing.

Sizes: the packing is grown in the given box to target_phi and then positions and box are scaled so
that the diameter equals the requested one. `box_for` gives the height that makes n spheres of a
diameter fill φ; with box=None this is used and the scale is 1. Use `PackingResult.box`.

Cylinder beds (docs/design.md §2): a sphere bed of diameter √2·d_c is built and every sphere replaced by a
randomly oriented cylinder d_c = ℓ_c, which fits inside its sphere (the circumscribed sphere of a
cylinder d = ℓ has diameter √(d² + ℓ²) = √2·d_c), so the cylinders do not overlap. The paper's
cylinders have the volume of a bed sphere d_b: π d_c³/4 = π d_b³/6, d_c = (2/3)^⅓ d_b, so their
sphere bed has diameter √2·(2/3)^⅓·d_b ≈ 1.235 d_b.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from scipy.spatial import cKDTree

from .metrics import bulk_packing_fraction

__all__ = [
    "PackingResult",
    "box_for",
    "cylinder_bed_sphere_diameter",
    "equal_volume_cylinder_diameter",
    "fixed_bottom_layer",
    "grow_packing",
    "random_placement",
    "random_quaternions",
    "replace_by_cylinders",
    "CylinderBed",
]


def _check_box(box, periodic):
    box = np.array(box, dtype=np.float64)  # a copy: the growth may raise the top wall
    if box.shape != (3,) or np.any(box <= 0):
        raise ValueError(f"box must be three positive lengths (Lx, Ly, Lz), got {box!r}")
    periodic = tuple(bool(p) for p in periodic)
    if len(periodic) != 3:
        raise ValueError(f"periodic must have three flags, got {periodic!r}")
    return box, np.array(periodic)


def _tree(positions, box, periodic, cutoff):
    """cKDTree with periodic images on the periodic axes; wall axes get a box too large to wrap."""
    size = np.where(periodic, box, 2.0 * box + 4.0 * cutoff)
    return cKDTree(np.where(periodic, np.mod(positions, box), positions), boxsize=size)


def _minimum_image(dx, box, periodic):
    return dx - np.where(periodic, box * np.round(dx / box), 0.0)


def box_for(n: int, diameter: float, phi: float, lateral=(None, None)) -> float:
    """Height L_z such that n spheres of `diameter` fill a fraction `phi` of Lx·Ly·L_z (lattice units)."""
    lx, ly = lateral
    if lx is None or ly is None:
        raise ValueError("box_for needs lateral=(Lx, Ly)")
    return n * math.pi * diameter**3 / 6.0 / (phi * lx * ly)


def random_placement(n, diameter, box, periodic=(True, True, False), rng=None, max_iter=10_000):
    """n non-overlapping spheres of `diameter` placed uniformly in `box`, as an (n, 3) array.

    Centres are drawn uniformly (at ≥ r from every wall); of each overlapping pair the sphere of
    higher index is drawn again, vectorised, until none overlaps. Meant for a small diameter
    (φ ≲ 0.1–0.2); raises RuntimeError when it does not finish within `max_iter` redraws.
    """
    box, per = _check_box(box, periodic)
    rng = np.random.default_rng(rng)
    r = 0.5 * diameter
    lo = np.where(per, 0.0, r)
    hi = np.where(per, box, box - r)
    if np.any(hi <= lo):
        raise ValueError(f"diameter {diameter} does not fit between the walls of box {box.tolist()}")
    pos = rng.uniform(lo, hi, size=(n, 3))
    for _ in range(max_iter):
        pairs = _tree(pos, box, per, diameter).query_pairs(diameter, output_type="ndarray")
        if len(pairs) == 0:
            return pos
        redo = np.unique(pairs.max(axis=1))
        pos[redo] = rng.uniform(lo, hi, size=(len(redo), 3))
    raise RuntimeError(f"random_placement: overlaps remain after {max_iter} redraws (φ too high?)")


@dataclasses.dataclass(frozen=True)
class PackingResult:
    """Outcome of `grow_packing` (lattice units).

    positions (n, 3) centres; diameter the achieved (requested) diameter; box (3,) the box the
    positions live in; phi total solid volume / box volume; phi_bulk φ in the slab
    `bulk_packing_fraction` chooses (walls lower φ near them); iterations growth steps taken;
    max_overlap largest pair or wall overlap divided by the diameter (after the relaxation pass);
    converged whether every sphere reached the target diameter with max_overlap ≤ overlap_tol;
    seconds wall-clock time; relocations caged spheres moved into holes; height_growth the relative
    rise of the top wall (module docstring, "Jams").
    """

    positions: np.ndarray
    diameter: float
    box: np.ndarray
    phi: float
    phi_bulk: float
    iterations: int
    max_overlap: float
    converged: bool
    seconds: float
    relocations: int = 0
    height_growth: float = 0.0


def _largest_hole(pos, dia, box, per, moving: int, rng, samples: int):
    """(centre (3,), radius, radius of the cage it sits in now) of the largest sphere that fits among
    the others and the walls, searched over `samples` random points (the sphere `moving` left out)."""
    others = np.delete(np.arange(len(pos)), moving)
    points = np.vstack([pos[moving][None], rng.random((samples, 3)) * box])
    k = min(8, len(others))
    dist, idx = _tree(pos[others], box, per, 0.0).query(np.where(per, np.mod(points, box), points), k=k)
    dist, idx = dist.reshape(len(points), k), idx.reshape(len(points), k)
    clearance = np.min(dist - 0.5 * dia[others][idx], axis=1)
    for a in np.flatnonzero(~per):
        clearance = np.minimum(clearance, np.minimum(points[:, a], box[a] - points[:, a]))
    best = 1 + int(np.argmax(clearance[1:]))
    return points[best], float(clearance[best]), float(clearance[0])


def _relax_overlaps(pos, d, box, per, tol, max_iter=2000):
    """Remove pair and wall overlaps positionally (Jacobi sweeps); returns positions, max overlap/d."""
    r = 0.5 * d
    lo, hi = np.where(per, -np.inf, r), np.where(per, np.inf, box - r)
    worst = 0.0
    for _ in range(max_iter):
        pos = np.clip(pos, lo, hi)
        pairs = _tree(pos, box, per, d).query_pairs(d * (1.0 - 1e-12), output_type="ndarray")
        if len(pairs) == 0:
            return pos, 0.0
        i, j = pairs[:, 0], pairs[:, 1]
        dx = _minimum_image(pos[j] - pos[i], box, per)
        dist = np.linalg.norm(dx, axis=1)
        ov = d - dist
        worst = ov.max() / d
        if worst <= tol:
            return pos, worst
        push = (0.5 * (ov + 1e-3 * tol * d) / np.maximum(dist, 1e-300))[:, None] * dx
        delta = np.zeros_like(pos)
        for a in range(3):
            delta[:, a] -= np.bincount(i, push[:, a], minlength=len(pos))
            delta[:, a] += np.bincount(j, push[:, a], minlength=len(pos))
        pos = pos + 0.5 * delta  # under-relaxed: a sphere with several overlaps is not overshot
    return pos, worst


def _scatter3(index, values, n):
    """Per-particle sums of (m, 3) `values` at `index` (m,)."""
    return np.stack([np.bincount(index, values[:, a], n) for a in range(3)], axis=1)


@dataclasses.dataclass(frozen=True)
class GrowthControls:
    """How `grow_packing` runs (the packing it aims at is given by its arguments).

    growth: "per_sphere" — each sphere's diameter grows by half its own smallest surface gap (to
      neighbours and walls), capped at the target, so spheres are briefly unequal and all end at the
      target; "uniform" — all diameters grow by half the smallest gap of the whole packing (the
      literal reading of the rule; the smallest of ~10⁴ gaps in a gas is tiny, so it crawls: for
      1000 spheres φ ≈ 0.49 after 5.6·10⁴ steps, where "per_sphere" reaches 0.60 in a thirtieth of the time).
    start_phi: φ of the initial random placement; skin: Verlet skin in target diameters;
      step_fraction: time step as the fraction of a target diameter that an rms-speed sphere
      travels per step.
    overlap_tol: the final relaxation pass brings the largest overlap below overlap_tol·d.
    max_iter, max_seconds: stop early (converged = False; diameter = the smallest one reached).
    stall_steps, hole_samples, max_height_growth: the handling of jams (module docstring, "Jams").
    """

    growth: str = "per_sphere"
    start_phi: float = 0.08
    skin: float = 0.3
    step_fraction: float = 0.005
    overlap_tol: float = 1e-4
    max_iter: int = 200_000
    max_seconds: float | None = None
    stall_steps: int = 4000
    hole_samples: int = 20000
    max_height_growth: float = 0.05

    def __post_init__(self):
        if self.growth not in ("per_sphere", "uniform"):
            raise ValueError(f"GrowthControls.growth must be 'per_sphere' or 'uniform', got {self.growth!r}")
        for name in ("start_phi", "skin", "step_fraction", "overlap_tol", "max_iter", "stall_steps", "hole_samples"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GrowthControls.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_height_growth < 0:
            raise ValueError(f"GrowthControls.max_height_growth must be >= 0, got {self.max_height_growth!r}")


def grow_packing(n, diameter, box=None, target_phi=0.60, periodic=(True, True, False), seed=0, lateral=None,
                 controls: GrowthControls = GrowthControls()) -> PackingResult:
    """Grow n equal spheres to solid fraction `target_phi` by a hard-sphere gas (module docstring).

    n, diameter: number and final diameter (lattice units) of the spheres.
    box: (Lx, Ly, Lz); if None, `lateral` = (Lx, Ly) (default 8·d each) and Lz = `box_for(...)`.
      Growth runs in this box to target_phi; positions and box are then scaled so that the diameter
      equals `diameter` (scale 1 when the box came from `box_for`).
    target_phi: total solid volume / box volume to reach (walls make the bulk a little denser).
    periodic: per-axis flags; non-periodic axes have walls at 0 and L.
    seed: for the placement and the initial velocities (numpy default_rng).
    controls: the algorithm's settings (`GrowthControls`).
    """
    t0 = time.perf_counter()
    c = controls
    growth, max_iter, start_phi, skin, step_fraction = c.growth, c.max_iter, c.start_phi, c.skin, c.step_fraction
    overlap_tol, max_seconds, stall_steps = c.overlap_tol, c.max_seconds, c.stall_steps
    hole_samples, max_height_growth = c.hole_samples, c.max_height_growth
    if box is None:
        lx, ly = lateral if lateral is not None else (8.0 * diameter, 8.0 * diameter)
        box = (lx, ly, box_for(n, diameter, target_phi, (lx, ly)))
    box, per = _check_box(box, periodic)
    if not 0.0 < target_phi < 0.7:
        raise ValueError(f"target_phi must lie in (0, 0.7), got {target_phi}")
    rng = np.random.default_rng(seed)
    vol = float(np.prod(box))
    d_target = (6.0 * target_phi * vol / (math.pi * n)) ** (1.0 / 3.0)
    d0 = d_target * (min(start_phi, 0.9 * target_phi) / target_phi) ** (1.0 / 3.0)
    pos = random_placement(n, d0, box, per, rng)
    dia = np.full(n, d0)
    vel = rng.standard_normal((n, 3))
    vel -= vel.mean(axis=0)
    v_rms = math.sqrt(3.0)
    vel *= v_rms / math.sqrt(np.mean(np.sum(vel**2, axis=1)))
    dt = step_fraction * d_target / v_rms
    walls = np.flatnonzero(~per)
    s = skin * d_target

    def build(pos, dia):
        cut = dia.max() + s
        pairs = _tree(pos, box, per, cut).query_pairs(cut, output_type="ndarray")
        return pairs[:, 0], pairs[:, 1], pos.copy(), dia.max()

    def separation(pos):
        dx = _minimum_image(pos[j] - pos[i], box, per)
        return dx, np.sqrt(np.einsum("ij,ij->i", dx, dx))

    i, j, pos_ref, dmax_ref = build(pos, dia)
    it, relocations, height0 = 0, 0, float(box[2])
    top = 2 if not per[2] else None  # the wall that rises to unjam (none in a fully periodic box)
    last_min = dia.min()

    def rise():
        """Raise the top wall by 0.5 % of the height; False once max_height_growth is used up."""
        if top is None or box[top] * 1.005 > height0 * (1.0 + max_height_growth) + 1e-12:
            return False
        box[top] *= 1.005
        return True

    while it < max_iter and dia.min() < d_target:
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            break
        it += 1
        if it % stall_steps == 0:
            if dia.min() - last_min < 2e-4 * d_target:  # jammed: move the caged spheres into holes
                for k in np.argsort(dia)[: max(1, int(np.sum(dia < d_target)))][:5]:
                    centre, radius, cage = _largest_hole(pos, dia, box, per, int(k), rng, hole_samples)
                    if radius > max(cage, 0.5 * dia[k]) + 1e-3 * d_target:  # a roomier hole than its cage
                        pos[k], relocations = centre, relocations + 1
                    elif not rise():
                        break
                pos = np.where(per, np.mod(pos, box), pos)
                i, j, pos_ref, dmax_ref = build(pos, dia)
            last_min = dia.min()
        r = 0.5 * dia
        pos += vel * dt
        for a in walls:  # specular reflection from the walls
            low, high = pos[:, a] < r, pos[:, a] > box[a] - r
            pos[low, a] = 2 * r[low] - pos[low, a]
            pos[high, a] = 2 * (box[a] - r[high]) - pos[high, a]
            vel[low, a] = np.abs(vel[low, a])
            vel[high, a] = -np.abs(vel[high, a])
            np.clip(pos[:, a], r, box[a] - r, out=pos[:, a])
        # elastic frictionless collisions (equal masses) on the Verlet list
        dx, dist = separation(pos)
        sig = 0.5 * (dia[i] + dia[j])
        hit = dist < sig
        if np.any(hit):
            hi_, hj = i[hit], j[hit]
            nrm = dx[hit] / dist[hit, None]
            un = np.einsum("ij,ij->i", vel[hj] - vel[hi_], nrm)  # < 0: approaching
            appr = un < 0
            ov = sig[hit] - dist[hit]
            dv = np.where(appr, un, 0.0)[:, None] * nrm  # exchange of the normal velocities
            sep = np.where(appr, ov, 0.5 * ov)[:, None] * nrm  # mirror approaching pairs, else contact
            count = np.maximum(np.bincount(hi_, minlength=n) + np.bincount(hj, minlength=n), 1)
            vel += _scatter3(hi_, dv, n) - _scatter3(hj, dv, n)
            # a sphere hit by several neighbours in one step gets the mean of its corrections
            pos += (_scatter3(hj, sep, n) - _scatter3(hi_, sep, n)) / count[:, None]
            for a in walls:
                np.clip(pos[:, a], r, box[a] - r, out=pos[:, a])
            dx, dist = separation(pos)
        # growth by half the smallest surface gap (pairs, walls, and the Verlet margin), capped
        moved = math.sqrt(np.max(np.sum(_minimum_image(pos - pos_ref, box, per) ** 2, axis=1)))
        margin = s - 2 * moved - (dia.max() - dmax_ref)
        gap_pair = dist - 0.5 * (dia[i] + dia[j])
        gap = np.full(n, margin)
        np.minimum.at(gap, i, gap_pair)
        np.minimum.at(gap, j, gap_pair)
        for a in walls:
            gap = np.minimum(gap, np.minimum(pos[:, a] - r, box[a] - r - pos[:, a]))
        gap = np.maximum(gap, 0.0)
        if growth == "uniform":
            gap[:] = gap.min()
        dia = np.minimum(dia + 0.5 * gap, d_target)
        # thermostat: restore the kinetic energy (growth and corrections change it)
        vel *= v_rms / math.sqrt(np.mean(np.sum(vel**2, axis=1)))
        if 2 * moved + (dia.max() - dmax_ref) > 0.8 * s:  # the pair list may be missing pairs soon
            pos = np.where(per, np.mod(pos, box), pos)
            i, j, pos_ref, dmax_ref = build(pos, dia)
    d_reached = float(dia.min())
    pos = np.where(per, np.mod(pos, box), pos)
    pos, worst = _relax_overlaps(pos, d_reached, box, per, overlap_tol)
    while d_reached >= d_target and worst > overlap_tol and rise():  # frustrated: a little more room
        pos, worst = _relax_overlaps(pos, d_reached, box, per, overlap_tol)
    pos = np.where(per, np.mod(pos, box), pos)
    scale = diameter / d_reached
    pos, box_out = pos * scale, box * scale
    phi = n * math.pi * diameter**3 / 6.0 / float(np.prod(box_out))
    try:
        phi_bulk = bulk_packing_fraction(pos, diameter, box_out)
    except ValueError:  # box too low for a bulk slab
        phi_bulk = float("nan")
    converged = bool(d_reached >= d_target and worst <= overlap_tol)
    return PackingResult(pos, float(diameter), box_out, float(phi), float(phi_bulk), it, float(worst),
                         converged, time.perf_counter() - t0, relocations, float(box[2] / height0 - 1.0))


def fixed_bottom_layer(positions, diameter, thickness: float = 1.5, bottom=None) -> np.ndarray:
    """(n,) bool mask of the particles held fixed: those whose centre lies in the bottom layer.

    Rule: z_centre < bottom + thickness·d, with `bottom` the lowest point of the lowest particle,
    min(z) − d/2, unless given (e.g. 0.0 for the floor). For a bed resting on the floor z = 0 this is
    z_centre < 1.5 d_b: the fixed bottom layer of the paper's beds (docs/design.md §1).
    """
    z = np.asarray(positions, dtype=np.float64)[:, 2]
    d = float(np.mean(diameter))
    if bottom is None:
        bottom = z.min() - 0.5 * d
    return z < bottom + thickness * d


def random_quaternions(n: int, rng=None) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z), uniform on SO(3) (Haar measure), w ≥ 0.

    A 4-D standard normal vector normalised is uniform on S³, which double-covers SO(3) uniformly.
    """
    rng = np.random.default_rng(rng)
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(q[:, :1] < 0, -q, q)


def equal_volume_cylinder_diameter(sphere_diameter):
    """d_c = ℓ_c of a cylinder with the volume of a sphere of diameter d_b: (2/3)^⅓ d_b."""
    return (2.0 / 3.0) ** (1.0 / 3.0) * sphere_diameter


def cylinder_bed_sphere_diameter(d_b):
    """Diameter √2·d_c of the spheres to grow for a bed of cylinders equal in volume to spheres d_b."""
    return math.sqrt(2.0) * equal_volume_cylinder_diameter(d_b)


@dataclasses.dataclass(frozen=True)
class CylinderBed:
    """Cylinders replacing a sphere bed: centres (n, 3), quaternions (n, 4) (w, x, y, z) taking the
    body z axis (the cylinder axis) to the world frame, diameter d_c and length ℓ_c = d_c."""

    centres: np.ndarray
    quaternions: np.ndarray
    diameter: float
    length: float


def replace_by_cylinders(positions, sphere_diameter, rng=None) -> CylinderBed:
    """Replace each sphere by a randomly oriented cylinder d_c = ℓ_c = sphere_diameter/√2.

    The cylinder's circumscribed sphere, diameter √(d_c² + ℓ_c²) = √2 d_c, is the sphere it replaces,
    so a non-overlapping sphere bed gives non-overlapping cylinders. For the paper's bed of cylinders
    of equal volume to spheres d_b, grow the sphere bed at `cylinder_bed_sphere_diameter(d_b)`; then
    d_c = (2/3)^⅓ d_b. Centres are the sphere centres (copied); orientations from `random_quaternions`.
    """
    pos = np.array(positions, dtype=np.float64)
    d_c = float(sphere_diameter) / math.sqrt(2.0)
    return CylinderBed(pos, random_quaternions(len(pos), rng), d_c, d_c)
