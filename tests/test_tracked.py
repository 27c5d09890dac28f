"""The every-step series of tracked bodies ([run] track) and first contact placed to the step."""

from __future__ import annotations

import numpy as np
import pytest

from jaxbed import metrics
from jaxbed.calibration import TWIN_CASE, dry_scene
from jaxbed.driver import run_scene
from jaxbed.io import read_run, read_segments
from jaxbed.scenarios.derksen import DerksenCase, derksen_scene
from jaxbed.scene import SceneError, load_scene

RECORD_EVERY = 50


@pytest.fixture(scope="module")
def dry_twin(tmp_path_factory):
    """The dry twin (no lattice fluid) for 600 steps, recorded every 50 steps: the cylinder falls h = 2 d_b
    and reaches the bed after ≈ 390 steps, between two records."""
    folder = tmp_path_factory.mktemp("tracked")
    data = dry_scene(derksen_scene(DerksenCase(**TWIN_CASE), cache_dir=folder))
    dt = load_scene(data).units.dt
    scene = load_scene(data, [f"run.duration={600 * dt}", f"run.record_interval={RECORD_EVERY * dt}"])
    report = run_scene(scene, folder / "dry.h5", progress=False)
    assert report.ok, report.message
    return scene, report, read_run(folder / "dry.h5", load_fields=False), folder


def test_the_alien_is_tracked_every_step_and_its_records_agree(dry_twin):
    scene, _, run, _ = dry_twin
    tr = run["tracked"]
    alien = [i for i, p in enumerate(scene.particles) if p.group == "alien"]
    assert scene.run.track == ("alien",) and tr["index"].tolist() == alien
    dt = scene.units.dt
    steps = np.rint(tr["time"] / dt).astype(int)
    np.testing.assert_array_equal(steps, np.arange(scene.n_steps + 1))
    at_records = np.rint(run["time"] / dt).astype(int)
    for name in ("position", "velocity", "quaternion"):  # the same state seen by both series
        np.testing.assert_array_equal(tr[name][at_records, 0], run["series_particles"][name][:, alien[0]])


def test_the_tracked_gap_is_the_exact_gap_to_the_bed(dry_twin):
    """Against `metrics.bed_gaps` (sphere–cylinder distance to every bed sphere, no neighbour list) at the
    records: equal where the neighbour list holds a pair of the alien, and beyond the list's reach where not."""
    scene, _, run, _ = dry_twin
    parts, series = run["particles"], run["series_particles"]
    group = np.asarray(parts["group"]).astype(str)
    a, bed = int(np.nonzero(group == "alien")[0][0]), group == "bed"
    size = np.asarray(run["attrs"]["shape"], float) * float(run["attrs"]["dx"])
    exact = metrics.bed_gaps(series["position"][:, a], series["quaternion"][:, a], 0.5 * parts["diameter"][a],
                             0.5 * parts["length"][a], series["position"][:, bed], 0.5 * parts["diameter"][bed][0],
                             lateral=size[:2])
    at_records = np.rint(run["time"] / scene.units.dt).astype(int)
    tracked = run["tracked"]["gap"][at_records, 0]
    listed = np.isfinite(tracked)
    assert listed.any() and not listed.all()
    np.testing.assert_allclose(tracked[listed], exact[listed], rtol=1e-5, atol=1e-4 * scene.numerics.dx)
    assert np.all(exact[~listed] > scene.contact.lubrication_range * scene.numerics.dx)


def test_first_contact_and_impact_reynolds_come_from_the_step(dry_twin):
    scene, report, run, _ = dry_twin
    tr, res = run["tracked"], report.results
    dx, dt = scene.numerics.dx, scene.units.dt
    k = int(np.nonzero(tr["gap"][:, 0] < scene.contact.spring_range * dx)[0][0])
    a = tr["index"][0]
    d_a, nu = scene.particles[a].diameter, scene.fluid.viscosity
    assert res["first_contact_time"] == pytest.approx(tr["time"][k], rel=1e-12)
    assert res["impact_reynolds"] == pytest.approx(abs(tr["velocity"][k, 0, 2]) * d_a / nu, rel=1e-9)
    record = int(np.searchsorted(run["time"], tr["time"][k]))  # the first record at or past the contact
    assert res["impact_reynolds_record"] == pytest.approx(
        abs(run["series_particles"]["velocity"][record, a, 2]) * d_a / nu, rel=1e-9)
    assert 0 <= run["time"][record] - tr["time"][k] < RECORD_EVERY * dt
    assert tr["gap"][k - 1, 0] >= scene.contact.spring_range * dx


def test_a_resumed_run_continues_the_tracked_series(dry_twin):
    scene, _, whole, folder = dry_twin
    half = load_scene(scene.to_toml(), [f"run.duration={300 * scene.units.dt}"])
    first = run_scene(half, folder / "part1.h5", checkpoint=folder / "ck.h5", progress=False)
    second = run_scene(scene, folder / "part2.h5", resume=folder / "ck.h5", progress=False)
    assert first.ok and second.ok, (first.message, second.message)
    joined = read_segments([folder / "part1.h5", folder / "part2.h5"])["tracked"]
    np.testing.assert_array_equal(np.rint(joined["time"] / scene.units.dt), np.arange(scene.n_steps + 1))
    np.testing.assert_allclose(joined["position"], whole["tracked"]["position"], rtol=0, atol=1e-6 * scene.numerics.dx)
    np.testing.assert_allclose(joined["gap"], whole["tracked"]["gap"], rtol=0, atol=1e-6 * scene.numerics.dx)


def test_an_unknown_track_group_is_refused():
    with pytest.raises(SceneError, match=r"run.track.*no particle has the group 'rock'"):
        load_scene("settling_sphere", ["run.track=['rock']"])
