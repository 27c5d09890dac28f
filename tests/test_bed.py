"""Bed preparation (jaxbed.bed): growth to φ ≈ 0.6, metrics against hand numbers, HDF5 round trip."""

import math

import numpy as np
import pytest

from jaxbed.bed import (
    GrowthControls,
    bond_order_q6,
    box_for,
    bulk_packing_fraction,
    coordination_number,
    cylinder_bed_sphere_diameter,
    equal_volume_cylinder_diameter,
    fixed_bottom_layer,
    grow_packing,
    load_bed,
    max_overlap,
    packing_fraction,
    random_placement,
    random_quaternions,
    replace_by_cylinders,
    save_bed,
    surface_height,
)

WALLS = (True, True, False)
ALL_PERIODIC = (True, True, True)


def brute_force_max_overlap(pos, d, box, periodic):
    """Largest pair overlap / d and wall overlap / d by all-pairs distances (independent of cKDTree)."""
    dx = pos[:, None, :] - pos[None, :, :]
    per = np.array(periodic)
    dx -= np.where(per, box * np.round(dx / box), 0.0)
    dist = np.linalg.norm(dx, axis=-1)
    np.fill_diagonal(dist, np.inf)
    worst = (d - dist.min()) / d
    for a in np.flatnonzero(~per):
        worst = max(worst, (0.5 * d - pos[:, a].min()) / d, (pos[:, a].max() - (box[a] - 0.5 * d)) / d)
    return worst


def fcc_lattice(m, a):
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.stack(np.meshgrid(*[np.arange(m)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return ((cells[:, None, :] + base[None]) * a).reshape(-1, 3), np.full(3, m * a)


def hcp_lattice(mx, my, mz, d):
    """ABAB stacking of triangular layers (spacing d), orthorhombic cell d × √3 d × 2·√(2/3) d."""
    layer = np.array([[0.0, 0.0], [0.5, math.sqrt(3) / 2]]) * d
    shift_b = np.array([0.5, math.sqrt(3) / 6]) * d
    h = math.sqrt(2.0 / 3.0) * d
    pts = []
    for ix in range(mx):
        for iy in range(my):
            for iz in range(2 * mz):
                xy = layer + np.array([ix * d, iy * math.sqrt(3) * d]) + (shift_b if iz % 2 else 0.0)
                pts.append(np.column_stack([xy, np.full(2, iz * h)]))
    return np.concatenate(pts), np.array([mx * d, my * math.sqrt(3) * d, 2 * mz * h])


# --- growth ---------------------------------------------------------------------------------------


def test_random_placement_no_overlap_inside_walls():
    box = np.array([10.0, 10.0, 12.0])
    pos = random_placement(300, 1.0, box, WALLS, np.random.default_rng(3))
    assert pos.shape == (300, 3)
    assert brute_force_max_overlap(pos, 1.0, box, WALLS) <= 0.0
    assert np.all((pos[:, :2] >= 0) & (pos[:, :2] < box[:2]))


def test_box_for_hand_number():
    # 1000 spheres d = 2 fill φ = 0.5 of 10 × 10 × Lz: Lz = 1000·(4π/3)/(0.5·100)
    assert box_for(1000, 2.0, 0.5, (10.0, 10.0)) == pytest.approx(1000 * 4 * math.pi / 3 / 50, rel=1e-12)


def check_packing(res, n, d, target, tol):
    assert res.converged
    assert res.positions.shape == (n, 3)
    assert res.diameter == d
    assert res.phi == pytest.approx(target, abs=tol)
    assert n * math.pi * d**3 / 6 / np.prod(res.box) == pytest.approx(res.phi, rel=1e-12)
    # no overlap above 1e-3 d, checked by all-pairs distances (periodic x, y; walls in z)
    assert brute_force_max_overlap(res.positions, d, res.box, WALLS) < 1e-3
    assert res.max_overlap < 1e-3


def test_grow_packing_small_fast():
    """200 spheres to φ = 0.55 (looser than the bed's 0.60)."""
    d = 16.0
    res = grow_packing(200, d, target_phi=0.55, lateral=(5 * d, 5 * d), seed=1)
    check_packing(res, 200, d, 0.55, 0.01)


def test_grow_packing_1000_spheres_phi_060():
    """1000 spheres d = 16 to φ = 0.60 ± 0.02 (total), random: Q6 below 0.2.

    0.2 is far below the crystals (FCC 0.575, HCP 0.485) and above the ≈ 0.05–0.1 of a random bed
    between flat walls (the wall layers add a little order in z), so a bed that crystallised fails.
    """
    d = 16.0
    res = grow_packing(1000, d, target_phi=0.60, lateral=(8 * d, 8 * d), seed=0)
    check_packing(res, 1000, d, 0.60, 0.02)
    assert res.box[:2] == pytest.approx([8 * d, 8 * d])  # box from box_for: no rescaling
    assert bond_order_q6(res.positions, d, res.box, WALLS) < 0.2
    # away from the walls φ is at least the total one, and still below random close packing
    assert res.phi - 0.005 <= res.phi_bulk < 0.645
    assert res.phi_bulk == pytest.approx(bulk_packing_fraction(res.positions, d, res.box))


def test_grow_packing_rescales_given_box():
    """Growth in a box that does not match the diameter: positions and box are scaled to it."""
    res = grow_packing(100, 2.0, box=(5.0, 5.0, 5.0), target_phi=0.5, seed=2)
    assert res.converged and res.phi == pytest.approx(0.5, abs=0.005)
    ratio = res.box / 5.0
    assert ratio == pytest.approx(np.full(3, ratio[0]))
    assert brute_force_max_overlap(res.positions, 2.0, res.box, WALLS) < 1e-3


def test_grow_packing_uniform_rule_small():
    """The literal rule (all grow by half the packing's smallest gap): fine for few spheres."""
    res = grow_packing(60, 1.0, lateral=(4.0, 4.0), target_phi=0.35, seed=0,
                       controls=GrowthControls(growth="uniform"))
    check_packing(res, 60, 1.0, 0.35, 0.005)


JAMMED_SEEDS = (3, 4, 5)  # 85 spheres of the derksen_twin bed: growth jammed with a caged sphere before


def _twin_growth(seed):
    """The derksen_twin bed's growth: 85 spheres of d_b + 0.4 δ₀ = 6.04 cells in 24 × 24 cells, φ = 0.6."""
    return grow_packing(85, 6.04, lateral=(24.0, 24.0), target_phi=0.60, seed=seed)


@pytest.mark.parametrize("seed", JAMMED_SEEDS)
def test_a_jammed_growth_is_unjammed_and_reaches_the_target_diameter(seed):
    """Seeds that jammed with one sphere caged at 0.91 of the target now converge: the caged sphere is
    moved to a roomier hole or the top wall rises (by at most 5 %, so φ ≥ 0.6/1.05), nothing overlaps."""
    res = _twin_growth(seed)
    assert res.converged, (res.iterations, res.max_overlap)
    assert res.relocations >= 1 or res.height_growth > 0
    assert 0.0 <= res.height_growth <= 0.05 + 1e-12
    check_packing(res, 85, 6.04, 0.60, 0.6 * 0.05)
    assert res.phi == pytest.approx(0.60 / (1.0 + res.height_growth), rel=1e-9)


def test_growth_that_never_jams_is_unchanged():
    """Seeds 0 and 7 of the twin bed converged before the jam handling existed; they take no
    relocation and no wall rise, so the beds built from them (and cached) stay the same."""
    for seed in (0, 7):
        res = _twin_growth(seed)
        assert res.converged and res.relocations == 0 and res.height_growth == 0.0


def test_without_room_to_rise_a_jammed_growth_is_reported_not_converged():
    """max_height_growth = 0 forbids the rise: the jammed seed stops at max_iter, not converged, at a
    diameter below the target (prepare_bed then refuses it with a message)."""
    res = grow_packing(85, 6.04, lateral=(24.0, 24.0), target_phi=0.60, seed=3,
                       controls=GrowthControls(max_height_growth=0.0, max_iter=12_000))
    assert not res.converged and res.height_growth == 0.0
    assert res.phi < 0.60


@pytest.mark.slow
@pytest.mark.parametrize("n, lateral", [(47, 24.0), (85, 24.0), (303, 48.0), (606, 48.0)])
def test_every_seed_of_the_small_builtin_beds_grows(n, lateral):
    """20 seeds of each built-in bed size below the paper's (derksen_mini, derksen_twin,
    reduced_base_case, reduced_deep_bed at 6 cells per d_b) reach φ = 0.6 (≈ 10 min in all)."""
    failed = [seed for seed in range(20)
              if not grow_packing(n, 6.04, lateral=(lateral, lateral), target_phi=0.60, seed=seed).converged]
    assert not failed, f"{n} spheres: growth did not converge for seeds {failed}"


@pytest.mark.slow
def test_grow_packing_paper_bed_size():
    """The paper's bed: 4850 spheres, 16 × 16 d_b lateral, φ = 0.60 (≈ 10 s)."""
    res = grow_packing(4850, 1.0, lateral=(16.0, 16.0), target_phi=0.60, seed=0)
    assert res.converged and res.phi == pytest.approx(0.60, abs=0.02) and res.max_overlap < 1e-3
    assert bond_order_q6(res.positions, 1.0, res.box, WALLS) < 0.2


# --- metrics --------------------------------------------------------------------------------------


def test_q6_fcc_hcp_reference_values():
    pos, box = fcc_lattice(4, math.sqrt(2.0))  # nearest neighbours at distance 1
    assert bond_order_q6(pos, 1.0, box, ALL_PERIODIC) == pytest.approx(0.575, abs=0.01)
    pos, box = hcp_lattice(6, 4, 3, 1.0)
    assert bond_order_q6(pos, 1.0, box, ALL_PERIODIC) == pytest.approx(0.485, abs=0.01)
    # rotating the crystal leaves the (rotation-invariant) Q6 unchanged: use a non-periodic cluster
    pos, box = fcc_lattice(6, math.sqrt(2.0))
    c, s = math.cos(0.7), math.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    q_plain = bond_order_q6(pos, 1.0, box * 3, (False,) * 3)
    q_rot = bond_order_q6(pos @ rot.T + 20.0, 1.0, box * 3, (False,) * 3)
    assert q_rot == pytest.approx(q_plain, rel=1e-9)


def test_coordination_simple_cubic_is_6():
    m, a = 6, 1.0
    pos = np.stack(np.meshgrid(*[np.arange(m) * a] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert coordination_number(pos, 1.0, np.full(3, m * a), ALL_PERIODIC) == pytest.approx(6.0)
    # spacing 1.05 d: no contact within 2 % of d
    assert coordination_number(pos * 1.05, 1.0, np.full(3, m * 1.05), ALL_PERIODIC) == 0.0


def test_max_overlap_hand_numbers_and_periodic_image():
    box = np.array([10.0, 10.0, 10.0])
    # two pairs: 0.1 d apart in z, and 0.25 d pressed together across the periodic x edge
    pos = np.array([[5.0, 5.0, 2.0], [5.0, 5.0, 3.1], [0.3, 2.0, 7.0], [9.55, 2.0, 7.0]])
    assert max_overlap(pos, 1.0, box) == pytest.approx(0.25, rel=1e-12)
    assert max_overlap(pos, 1.0, box, periodic=(False, False, False)) == 0.0  # 9.25 apart without the image
    assert max_overlap(pos[:2], 1.0, box) == 0.0
    assert max_overlap(pos[:2], 2.0, box) == pytest.approx(0.45, rel=1e-12)  # d = 2: 1.1 apart
    pos[1, 0] = np.nan
    assert math.isnan(max_overlap(pos, 1.0, box))


def test_packing_fraction_hand_computed():
    box = np.array([10.0, 10.0, 10.0])
    r = 1.0
    pos = np.array([
        [5.0, 5.0, 4.0],   # wholly inside the slab 2 ≤ z ≤ 6: 4π/3
        [2.0, 9.5, 6.0],   # cut in half by z = 6: 2π/3 (and it straddles the periodic y edge)
        [8.0, 1.0, 6.5],   # cap of height 0.5 below z = 6: π·0.5²·(3 − 0.5)/3
        [1.0, 1.0, 9.0],   # outside
    ])
    solid = 4 * math.pi / 3 + 2 * math.pi / 3 + math.pi * 0.25 * 2.5 / 3
    assert packing_fraction(pos, 2 * r, box, (2.0, 6.0)) == pytest.approx(solid / (100 * 4.0), rel=1e-12)
    # per-particle diameters: the outside one's size is irrelevant, the first one now d = 1
    dia = np.array([1.0, 2.0, 2.0, 5.0])
    solid = math.pi / 6 + 2 * math.pi / 3 + math.pi * 0.25 * 2.5 / 3
    assert packing_fraction(pos[:3], dia[:3], box, (2.0, 6.0)) == pytest.approx(solid / 400, rel=1e-12)


def test_surface_height_synthetic():
    pos = np.zeros((20, 3))
    pos[:, 2] = np.random.default_rng(0).permutation(np.arange(20.0))
    assert surface_height(pos) == pytest.approx(np.mean(np.arange(10.0, 20.0)))
    free = pos[:, 2] < 18  # the two highest (z = 18, 19) fixed: the next ten are z = 8..17
    assert surface_height(pos, free) == pytest.approx(12.5)
    assert surface_height(pos, n_top=3) == pytest.approx(18.0)


def test_fixed_bottom_layer_rule():
    z = np.array([0.5, 1.2, 1.49, 1.51, 3.0])
    pos = np.column_stack([np.zeros(5), np.zeros(5), z])
    # bed resting on z = 0 (lowest centre at d/2): centres below 1.5 d are fixed
    assert fixed_bottom_layer(pos, 1.0).tolist() == [True, True, True, False, False]
    # the same bed lifted by 2: the layer follows the lowest particle
    assert fixed_bottom_layer(pos + [0, 0, 2.0], 1.0).tolist() == [True, True, True, False, False]
    assert fixed_bottom_layer(pos + [0, 0, 2.0], 1.0, bottom=0.0).sum() == 0
    assert fixed_bottom_layer(pos, 1.0, thickness=1.0).tolist() == [True, False, False, False, False]


# --- cylinder beds --------------------------------------------------------------------------------


def test_replace_by_cylinders_hand_numbers():
    d_b = 16.0
    d_s = cylinder_bed_sphere_diameter(d_b)
    assert d_s == pytest.approx(math.sqrt(2) * (2 / 3) ** (1 / 3) * 16, rel=1e-12)  # 19.76…
    pos = np.random.default_rng(0).uniform(0, 100, (50, 3))
    cyl = replace_by_cylinders(pos, d_s, np.random.default_rng(1))
    assert cyl.diameter == pytest.approx(13.9772, abs=1e-4)  # (2/3)^⅓ · 16
    assert cyl.diameter == cyl.length == pytest.approx(equal_volume_cylinder_diameter(d_b))
    # equal volume to the bed sphere d_b, and circumscribed by the grown sphere √2 d_c
    assert math.pi * cyl.diameter**2 * cyl.length / 4 == pytest.approx(math.pi * d_b**3 / 6, rel=1e-12)
    assert math.hypot(cyl.diameter, cyl.length) == pytest.approx(d_s, rel=1e-12)
    np.testing.assert_array_equal(cyl.centres, pos)
    assert cyl.quaternions.shape == (50, 4)


def test_random_quaternions_unit_and_uniform():
    n = 20000
    q = random_quaternions(n, np.random.default_rng(5))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    w, x, y, z = q.T
    axis = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])  # R·e_z
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, atol=1e-12)
    # uniform on the sphere: mean 0 (σ of the mean √(1/3n) ≈ 0.004) and ⟨a_k²⟩ = 1/3
    assert np.all(np.abs(axis.mean(axis=0)) < 0.02)
    np.testing.assert_allclose(np.mean(axis**2, axis=0), 1 / 3, atol=0.02)
    # the vertical component is uniform in [−1, 1] (Archimedes): quartiles at ±½
    assert np.quantile(axis[:, 2], [0.25, 0.75]) == pytest.approx([-0.5, 0.5], abs=0.03)


# --- store ----------------------------------------------------------------------------------------


def test_hdf5_round_trip_spheres(tmp_path):
    rng = np.random.default_rng(7)
    pos = rng.uniform(0, 50, (40, 3))
    box = np.array([50.0, 50.0, 60.0])
    fixed = pos[:, 2] < 10
    path = tmp_path / "bed.h5"
    save_bed(path, pos, 16.0, box, fixed=fixed, attrs={"seed": 3, "phi_bulk": 0.61})
    bed = load_bed(path)
    np.testing.assert_array_equal(bed.positions, pos)
    np.testing.assert_array_equal(bed.diameter, np.full(40, 16.0))
    np.testing.assert_array_equal(bed.box, box)
    np.testing.assert_array_equal(bed.fixed, fixed)
    assert bed.kind.tolist() == ["sphere"] * 40 and bed.quaternions is None
    assert bed.attrs["units"] == "lattice" and bed.attrs["seed"] == 3 and bed.attrs["phi_bulk"] == 0.61
    assert bed.attrs["diameter"] == 16.0 and bed.attrs["n"] == 40
    assert bed.attrs["phi"] == pytest.approx(40 * math.pi * 16**3 / 6 / np.prod(box), rel=1e-12)


def test_hdf5_round_trip_cylinders_replaces_group(tmp_path):
    rng = np.random.default_rng(8)
    pos = rng.uniform(0, 50, (30, 3))
    box = np.array([50.0, 50.0, 60.0])
    cyl = replace_by_cylinders(pos, 10.0, rng)
    path = tmp_path / "bed.h5"
    save_bed(path, pos, 1.0, box)  # overwritten below
    save_bed(path, cyl.centres, cyl.diameter, box, quaternions=cyl.quaternions, length=cyl.length)
    bed = load_bed(path)
    np.testing.assert_array_equal(bed.positions, cyl.centres)
    np.testing.assert_array_equal(bed.quaternions, cyl.quaternions)
    np.testing.assert_array_equal(bed.length, np.full(30, cyl.length))
    assert bed.kind.tolist() == ["cylinder"] * 30 and not bed.fixed.any()
    assert bed.attrs["phi"] == pytest.approx(30 * math.pi * cyl.diameter**3 / 4 / np.prod(box), rel=1e-12)
    with pytest.raises(ValueError, match="kind"):
        save_bed(path, pos, 1.0, box, kind="cube")
