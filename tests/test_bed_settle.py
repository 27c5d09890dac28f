"""Dry settling of beds (jaxbed.bed.settle): rest, overlaps, fixed layer, φ, shaking, angle of repose.

Lattice units; d_b = 4 throughout, float32 particles (the library default for bed preparation).
Spring scale: `paper_stiffness` compresses a contact by 0.6 δ₀ (δ₀ = 0.1) under one particle's net
weight W, independent of d_b and g; a contact at depth h below the surface of a bed with Z ≈ 6
carries on average about (h/d_b) W / 2 (stress p = φ(ρ_b − 1) g h shared by the contacts), the
largest few times that (force chains).
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

from jaxbed.bed import (
    BedSpec,
    Shake,
    bulk_packing_fraction,
    cylinder_bed_sphere_diameter,
    fixed_bottom_layer,
    grow_packing,
    prepare_bed,
    settle_dry,
    settle_wet,
    surface_height,
)
from jaxbed.contacts import ContactParams, paper_stiffness
from jaxbed.fluid.boundary import FreeSlip, Periodic
from jaxbed.particles import SPHERE, ParticleProperties, ParticleState

D = 4.0
DELTA0 = 0.1
COMPRESSION_PER_WEIGHT = 0.6 * DELTA0  # the stiffness rule (paper_stiffness)
F32 = jnp.float32


def pair_gaps(pos, d, box, periodic=(True, True, False)):
    """Surface gaps of all pairs with centres closer than 1.2 d (cKDTree, minimum image): (pairs, gap)."""
    box = np.asarray(box, float)
    per = np.array(periodic)
    size = np.where(per, box, 1e9)
    pairs = cKDTree(np.where(per, np.mod(pos, box), pos), boxsize=size).query_pairs(1.2 * d, output_type="ndarray")
    dx = pos[pairs[:, 1]] - pos[pairs[:, 0]]
    dx -= np.where(per, box * np.round(dx / box), 0.0)
    return pairs, np.linalg.norm(dx, axis=1) - d


def small_bed(n=200, lateral=20.0, seed=0, g=1e-3, rho=1.1, mu=0.25):
    """A grown packing (d = D + 0.4 δ₀, the resting gap) on the floor, bottom 1.5 d fixed, and its contact laws."""
    pk = grow_packing(n, D + 0.4 * DELTA0, lateral=(lateral, lateral), target_phi=0.6, seed=seed)
    assert pk.converged
    fixed = fixed_bottom_layer(pk.positions, D, 1.5, bottom=0.0)
    props = ParticleProperties.create(np.full(n, SPHERE), D, 0.0, rho, fixed, dtype=F32)
    k = paper_stiffness(D, rho, g)
    omega_c = math.sqrt(k / (0.5 * rho * math.pi * D**3 / 6))  # pair contact frequency, per step
    cp = ContactParams.create(stiffness=k, friction=mu, damping=0.6 * omega_c, dtype=F32)  # 30 % of critical
    box = (int(lateral), int(lateral), int(math.ceil(pk.box[2] + 2 * D)))
    return pk, props, cp, box


def test_small_dry_bed_comes_to_rest_without_deep_overlaps():
    n, g = 200, 1e-3
    pk, props, cp, box = small_bed(n, g=g)
    result = settle_dry(props, ParticleState.create(pk.positions, dtype=F32), box, cp, g, max_steps=20_000)
    pos = np.asarray(result.particles.position, np.float64)
    vel = np.asarray(result.particles.velocity, np.float64)
    fixed = np.asarray(props.fixed)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    # at rest: the largest free-particle speed below the tolerance 1e-3·√(g d)
    assert result.converged and result.speed_tol == pytest.approx(1e-3 * math.sqrt(g * D))
    assert np.max(np.linalg.norm(vel[~fixed], axis=1)) < result.speed_tol
    assert result.max_speed[-1] < result.speed_tol and result.max_speed[0] > result.speed_tol  # it did settle
    # fixed particles never moved
    assert fixed.sum() > 20
    np.testing.assert_array_equal(pos[fixed], np.asarray(jnp.asarray(pk.positions, F32), np.float64)[fixed])
    assert np.all(vel[fixed] == 0)
    # surface: finite, below the grown packing's top, above the fixed layer
    z_bs = surface_height(pos, ~fixed)
    assert np.isfinite(z_bs) and 1.5 * D < z_bs < pk.positions[:, 2].max()
    # spring compressions c = δ₀ − gap (in contact: gap < δ₀)
    pairs, gap = pair_gaps(pos, D, box)
    touching = gap < DELTA0
    free_pair = ~(fixed[pairs[:, 0]] & fixed[pairs[:, 1]])
    c = (DELTA0 - gap)[touching & free_pair]
    depth_db = (z_bs - pos[:, 2].min()) / D + 1.0
    # deepest contact: at most 2 × the mean load at the bottom (depth_db/2 weights) × a force-chain factor 3
    assert c.max() < 3.0 * depth_db * COMPRESSION_PER_WEIGHT, (c.max(), depth_db)
    # contacts between top-layer particles (centres above z_bs − d/2) carry about one weight
    top = (pos[pairs[:, 0], 2] > z_bs - 0.5 * D) & (pos[pairs[:, 1], 2] > z_bs - 0.5 * D) & touching
    assert top.sum() >= 3
    assert 0.2 < np.median(DELTA0 - gap[top]) / COMPRESSION_PER_WEIGHT < 2.0
    # every free particle rests on something: a contact or the floor spring
    n_contacts = np.bincount(pairs[touching, 0], minlength=n) + np.bincount(pairs[touching, 1], minlength=n)
    assert np.all(n_contacts[~fixed] >= 1)


def test_prepare_bed_metrics_and_cache(tmp_path):
    kw = dict(lateral_db=(5, 5), gravity=1e-3, seed=0, max_steps=20_000)
    bed = prepare_bed(BedSpec(200, D, **kw), cache_dir=tmp_path)
    assert bed.settle is not None and bed.converged and bed.path is not None
    assert bed.box[:2] == (20, 20) and bed.box[2] >= bed.positions[:, 2].max() + 0.5 * D
    # fixed: centres below 1.5 d_b before settling; the free ones above it came down by the bed's compression only
    assert np.all(bed.positions[bed.fixed, 2] < 1.5 * D) and 20 < bed.fixed.sum() < 100
    assert np.all(bed.positions[~bed.fixed, 2] > 1.5 * D - 0.5)
    assert bed.z_bs == pytest.approx(surface_height(bed.positions, ~bed.fixed))
    assert 0.5 < bed.phi_bulk < 0.75 and 4.0 < bed.coordination < 8.0
    again = prepare_bed(BedSpec(200, D, **kw), cache_dir=tmp_path)  # read back, not re-run
    assert again.settle is None and again.path == bed.path
    np.testing.assert_array_equal(again.positions, bed.positions)
    np.testing.assert_array_equal(again.fixed, bed.fixed)
    assert (again.z_bs, again.phi_bulk, again.coordination, again.steps) == (bed.z_bs, bed.phi_bulk,
                                                                            bed.coordination, bed.steps)
    props, state = again.properties(), again.state()
    assert props.n == 200 and bool(jnp.all(props.fixed == jnp.asarray(bed.fixed)))
    assert state.position.shape == (200, 3)
    with pytest.raises(ValueError, match="shape"):
        BedSpec(200, D, shape="cube", **kw)
    with pytest.raises(ValueError, match="tau > 0.5"):
        BedSpec(200, D, settling="wet", **kw)
    with pytest.raises(TypeError, match="BedSpec"):
        prepare_bed(200)


def test_shaking_adds_a_sinusoidal_horizontal_acceleration():
    """One sphere resting on a frictionless floor, undamped: u_x(N) = (ρ−1)/ρ Σ_{t<N} A g sin(2π t/T) exactly."""
    g, rho, amp, period_units = 2e-3, 2.0, 0.5, 4.0
    props = ParticleProperties.create([SPHERE], D, 0.0, rho, dtype=F32)
    k = paper_stiffness(D, rho, g)
    z0 = 0.5 * D + DELTA0 - (rho - 1) * math.pi * D**3 / 6 * g / k  # resting compression under the net weight
    cp = ContactParams.create(stiffness=k, friction=0.0, wall_friction=0.0, damping=0.0, dtype=F32)
    period = period_units * math.sqrt(D / g)  # steps
    chunk = 100
    shake = Shake(amplitude=amp, period=period_units, cycles=0.4)
    n_steps = int(math.ceil(0.4 * period / chunk)) * chunk
    result = settle_dry(props, ParticleState.create([[8.0, 8.0, z0]], dtype=F32), (16, 16, 16), cp, g,
                        max_steps=1, chunk=chunk, shake=shake)
    assert result.steps == n_steps
    t = np.arange(n_steps)
    expected = (rho - 1) / rho * amp * g * np.sum(np.sin(2 * math.pi * t / period))
    u = np.asarray(result.particles.velocity, np.float64)[0]
    assert abs(u[0] / expected - 1) < 1e-3, (u[0], expected)
    assert abs(u[1]) < 1e-9 and abs(u[2]) < 1e-3 * abs(expected)  # resting on the floor


@pytest.mark.slow
def test_dry_bed_of_2000_spheres_rests_with_random_packing_fraction():
    """φ of a random packing under gravity: 0.58–0.64 (Derksen: 0.62), after removing the soft-contact overlap.

    The nominal φ counts the overlapping volume of compressed contacts twice; at d_b = 4 the mean
    compression in the bulk slab is a few per cent of d_b, so φ is also measured at the mean centre
    distance d_eff of the contacting pairs there, where those contacts would just touch.
    """
    bed = prepare_bed(BedSpec(2000, D, (16, 16), gravity=1e-3, seed=1, max_steps=40_000))
    print(f"\n2000 spheres: z_bs = {bed.z_bs / D:.2f} d_b, phi_bulk = {bed.phi_bulk:.4f}, Z = {bed.coordination:.2f}, "
          f"steps = {bed.steps}, {bed.seconds:.1f} s, converged {bed.converged}")
    assert bed.converged
    vel = np.asarray(bed.settle.particles.velocity)
    assert np.max(np.linalg.norm(vel[~bed.fixed], axis=1)) < bed.settle.speed_tol
    pos = bed.positions
    pairs, gap = pair_gaps(pos, D, bed.box)
    zc = 0.5 * (pos[pairs[:, 0], 2] + pos[pairs[:, 1], 2])
    z0, z1 = pos[:, 2].min() + 2 * D, bed.z_bs - 2 * D
    slab = (zc > z0) & (zc < z1) & (gap < DELTA0)
    d_eff = D + np.mean(gap[slab])
    phi_eff = bulk_packing_fraction(pos, d_eff, bed.box, ~bed.fixed)
    print(f"   mean gap of bulk contacts {np.mean(gap[slab]):.4f}, phi at d_eff = {d_eff:.4f}: {phi_eff:.4f}")
    assert 0.58 < phi_eff < 0.64
    assert bed.phi_bulk == pytest.approx(phi_eff * (D / d_eff) ** 3, rel=2e-3)  # same slab, volume ∝ d³
    assert 5.0 < bed.coordination < 7.5  # mechanically stable frictional packings: 4 (μ → ∞) to 6 (μ = 0)...


def pile_angle(mu, d=D, g=2e-3, rho=2.0, width_db=5, height_db=10, length_db=40, ly_db=5, seed=0, max_steps=60_000):
    """Angle of repose (degrees) of a column of spheres collapsing on a rough floor against a frictionless wall.

    Domain walls at x = 0, L_x (frictionless: the wall at x = 0 is a mirror plane of a symmetric pile),
    periodic in y, floor of fixed spheres (square grid, spacing 1.2 d, jittered). The column
    (width_db × height_db, φ ≈ 0.58) is released at x ∈ [0, width]; after it settles the free surface,
    the highest centre per 1 d bin in x, is fitted by a line over the bins between 20 % and 80 % of the
    pile height.
    """
    rng = np.random.default_rng(seed)
    lx, ly = length_db * d, ly_db * d
    spacing = 1.2 * d
    gx, gy = np.meshgrid(np.arange(0.5 * d, lx - 0.5 * d, spacing), np.arange(0.5 * spacing, ly, spacing),
                         indexing="ij")
    floor = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.5 * d)], axis=1)
    floor[:, :2] += rng.uniform(-0.08, 0.08, (len(floor), 2)) * d
    floor[:, 2] += rng.uniform(0.0, 0.15, len(floor)) * d
    w = width_db * d
    n_col = int(round(w * ly * height_db * d * 0.58 / (math.pi * d**3 / 6)))
    col = grow_packing(n_col, d + 0.04, lateral=(w, ly), target_phi=0.58, periodic=(False, True, False), seed=seed)
    assert col.converged
    column = col.positions + np.array([0.0, 0.0, floor[:, 2].max() + 0.5 * d + 0.2])
    pos = np.concatenate([floor, column])
    fixed = np.arange(len(pos)) < len(floor)
    nz = int(math.ceil(column[:, 2].max() + 2 * d))
    props = ParticleProperties.create(np.full(len(pos), SPHERE), d, 0.0, rho, fixed, dtype=F32)
    k = paper_stiffness(d, rho, g)
    omega_c = math.sqrt(k / (0.5 * rho * math.pi * d**3 / 6))
    cp = ContactParams.create(stiffness=k, friction=mu, wall_friction=0.0, damping=0.2 * omega_c, dtype=F32)
    result = settle_dry(props, ParticleState.create(pos, dtype=F32), (int(lx), int(ly), nz), cp, g,
                        max_steps=max_steps, chunk=1000, boundaries=(FreeSlip(), Periodic(), FreeSlip()))
    p = np.asarray(result.particles.position, np.float64)[~fixed]
    assert np.all(np.isfinite(p))
    base = floor[:, 2].max() + 0.5 * d
    bins = np.floor(p[:, 0] / d).astype(int)
    xs, tops = [], []
    for b in np.unique(bins):
        xs.append((b + 0.5) * d)
        tops.append(p[bins == b, 2].max() - base)
    xs, tops = np.array(xs), np.array(tops)
    h = tops.max()
    sel = (tops > 0.2 * h) & (tops < 0.8 * h)
    slope = np.polyfit(xs[sel], tops[sel], 1)[0]
    reach = p[:, 0].max() / d
    return math.degrees(math.atan(-slope)), result, reach


@pytest.mark.slow
def test_angle_of_repose_rises_with_friction():
    """No rolling resistance, so both angles are low (VALIDATION.md); the ordering is what is asserted."""
    angles = {}
    for mu in (0.1, 0.5):
        angle, result, reach = pile_angle(mu)
        angles[mu] = angle
        print(f"\nmu = {mu}: angle of repose {angle:.1f} deg, runout {reach:.1f} d, {result.steps} steps, "
              f"{result.seconds:.1f} s, converged {result.converged}")
        assert result.converged
    assert 0.0 < angles[0.1] < angles[0.5] - 3.0, angles


@pytest.mark.slow
def test_cylinder_bed_comes_to_rest():
    """36 cylinders (d_c = ℓ_c, d_b = 4), damped dry settling: no NaN, compacted, and at rest — the largest
    speed below the settling threshold 10⁻³√(g d_b) within 6000 steps. (With the deepest-marker contact
    point and normal the bed kept jittering at 3–7·10⁻⁴, ten times the threshold, after 3·10⁴ steps.)"""
    g = 1e-3
    bed = prepare_bed(BedSpec(36, D, (4, 4), phi=0.55, gravity=g, shape="cylinder", seed=0, max_steps=6000))
    res = bed.settle
    print(f"\n36 cylinders: z_bs = {bed.z_bs / D:.2f} d_b, {bed.steps} steps, {bed.seconds:.1f} s, final max |u| "
          f"{res.max_speed[-1]:.2e} (tol {res.speed_tol:.1e}), converged {bed.converged}")
    assert bed.kind == "cylinder" and np.all(np.isfinite(bed.positions)) and np.all(np.isfinite(bed.quaternions))
    np.testing.assert_allclose(np.linalg.norm(bed.quaternions, axis=1), 1.0, atol=1e-5)
    assert bed.diameter == pytest.approx((2 / 3) ** (1 / 3) * D) and bed.length == bed.diameter
    # the loose packing of circumscribed spheres compacted: the surface came down by a good fraction of d_b
    grown = grow_packing(36, cylinder_bed_sphere_diameter(D) + 0.04, lateral=(16.0, 16.0), target_phi=0.55, seed=0)
    assert bed.z_bs < surface_height(grown.positions) - 0.2 * D
    assert bed.converged and res.max_speed[-1] < res.speed_tol == pytest.approx(1e-3 * math.sqrt(g * D))
    # centres inside the domain and above the floor by at least the half-thickness of a flat cylinder
    assert bed.positions[:, 2].min() > 0.5 * bed.diameter - 0.3


def test_wet_settling_through_the_liquid_comes_to_rest_like_the_dry_bed():
    """47 spheres d_b = 6, ρ_b/ρ = 1.1 (the paper's; ≥ 6 cells per d_b is the stable side of the stability
    map), the paper's g at this resolution, released with the free ones lifted by 0.2 d_b: settled
    through the liquid (regularized, τ = 0.6, no damping) they come to rest — the largest free speed
    below 10⁻³√(g d) — below where they started, with no overlap deeper than 0.05 d_b, and the bed
    surface z_bs within 0.1 d_b of the same start settled dry (damped)."""
    d, g, rho = 6.0, 3.357e-4 * (16 / 6) ** 3, 1.1
    pk = grow_packing(47, d + 0.4 * DELTA0, lateral=(24.0, 24.0), target_phi=0.6, seed=0)
    assert pk.converged
    fixed = fixed_bottom_layer(pk.positions, d, 1.5, bottom=0.0)
    start = np.array(pk.positions)
    start[~fixed, 2] += 0.2 * d
    props = ParticleProperties.create(np.full(47, SPHERE), d, 0.0, rho, fixed, dtype=F32)
    k = paper_stiffness(d, rho, g)
    omega_c = math.sqrt(k / (0.5 * rho * math.pi * d**3 / 6))
    cp = ContactParams.create(stiffness=k, friction=0.25, damping=0.6 * omega_c, dtype=F32)
    box = (24, 24, 36)
    wet = settle_wet(props, ParticleState.create(start, dtype=F32), box, cp, g, tau=0.6, max_steps=20_000)
    dry = settle_dry(props, ParticleState.create(start, dtype=F32), box, cp, g, max_steps=20_000)
    assert wet.converged and dry.converged, (wet.steps, wet.max_speed[-3:])
    pos = np.asarray(wet.particles.position, float)
    assert np.all(np.isfinite(pos))
    assert np.mean(pos[~fixed, 2] - start[~fixed, 2]) < -0.1 * d  # it fell through the liquid
    _, gaps = pair_gaps(pos, d, box)
    assert gaps.min() > -0.05 * d, gaps.min()
    z_wet = surface_height(pos, ~fixed)
    z_dry = surface_height(np.asarray(dry.particles.position, float), ~fixed)
    assert abs(z_wet - z_dry) < 0.1 * d, (z_wet / d, z_dry / d)


def test_wet_settling_uses_the_coupling_it_is_given_and_caches_it_only_when_not_the_default():
    """`settle_wet` builds its coupled step with the given marker spacing, solid-fraction sub-samples and virtual
    mass (two spheres, one step); `BedSpec` keys a wet bed by them only when they differ from the defaults, so the
    wet beds cached before keep their keys, and refuses values out of range."""
    from jaxbed.ibm.markers import MARKER_RETRACTION, marker_count

    props = ParticleProperties.create(np.full(2, SPHERE), 6.0, 0.0, 1.1, dtype=F32)
    start = ParticleState.create(np.array([[6.0, 6.0, 4.0], [6.0, 6.0, 11.0]]), dtype=F32)
    cp = ContactParams.create(stiffness=1.0, friction=0.25, dtype=F32)
    out = settle_wet(props, start, (12, 12, 16), cp, 1e-4, tau=0.6, max_steps=1, chunk=1, marker_spacing=1.4,
                     solid_fraction_samples=2, virtual_mass=1.0)
    assert out.config.particles.virtual_mass == 1.0 and out.config.particles.n_sub == 2
    per_sphere = marker_count("sphere", 6.0, None, spacing=1.4, retraction=MARKER_RETRACTION)
    assert out.params.markers.owner.shape == (2 * per_sphere,) and per_sphere < marker_count("sphere", 6.0, None,
                                                                                            retraction=MARKER_RETRACTION)
    kw = dict(settling="wet", tau=0.6)
    plain = BedSpec(20, D, **kw).cache_key()
    assert "marker_spacing" not in plain and plain == BedSpec(20, D, marker_spacing=0.6, **kw).cache_key()
    cheap = BedSpec(20, D, marker_spacing=1.4, solid_fraction_samples=2, virtual_mass=1.0, **kw).cache_key()
    assert (cheap["marker_spacing"], cheap["solid_fraction_samples"], cheap["virtual_mass"]) == (1.4, 2, 1.0)
    assert {k: v for k, v in cheap.items() if k not in plain} == {"marker_spacing": 1.4, "solid_fraction_samples": 2,
                                                                  "virtual_mass": 1.0}
    with pytest.raises(ValueError, match="marker_spacing"):
        BedSpec(20, D, marker_spacing=0.0, **kw)
