"""Contacts through the scene file and the driver: a dry run, a wet sphere landing on a wall, and the
driver's re-run of a chunk after a neighbour-list overflow. SI inputs; lattice figures stated."""

import h5py
import numpy as np
import pytest

import sys

from jaxbed.build import build
from jaxbed.driver import run_scene
from jaxbed.scene import SceneError, load_scene

DRY = """
name = "dry_pair"
[domain]
size = [0.04, 0.032, 0.032]                 # m: 40 x 32 x 32 cells of 1 mm
boundaries = { x = "periodic", y = "periodic", z = "free_slip" }
[fluid]
enabled = false
gravity = [0.0, 0.0, 0.0]
[numerics]
dx = 1e-3
dt = 1e-3
[contact]
friction = 0.0
lubrication = false
stiffness = 1.2                             # N/m: k dt²/(rho dx³) = 1.2 in lattice units
[[particle]]
shape = "sphere"
diameter = 8e-3
density = 2000.0
position = [0.012, 0.016, 0.016]
velocity = [0.01, 0.0, 0.0]                 # m/s: 0.01 cells/step
[[particle]]
shape = "sphere"
diameter = 8e-3
density = 2000.0
position = [0.0205, 0.016, 0.016]
velocity = [-0.01, 0.0, 0.0]
[run]
duration = 0.3
record_interval = 0.01
"""


def test_dry_scene_runs_a_head_on_collision(tmp_path):
    scene = load_scene(DRY)
    assert scene.contact.enabled and scene.tau is None
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.ok, report.message
    with h5py.File(tmp_path / "run.h5") as f:
        v = f["series/particles/velocity"][()]
        pairs = f["series/diagnostics/contact_pairs"][()]
        assert np.all(f["series/diagnostics/mass"][()] == 0.0)
    assert pairs.max() >= 1
    np.testing.assert_allclose(v[-1, :, 0], [-0.01, 0.01], rtol=0.02)  # rebound, e = 1 within 2 %


def test_contacts_are_off_without_a_contact_table_and_weight_rule_needs_weight():
    wet = load_scene("jaxbed/scenarios/settling_sphere.toml")
    assert not wet.contact.enabled and build(wet).config.contacts is None
    with pytest.raises(SceneError, match="weight_rule"):  # no gravity, no net weight: refused as it resolves
        load_scene(DRY, overrides=["contact.stiffness=weight_rule"])
    with pytest.raises(SceneError, match="lubrication_range"):
        load_scene(DRY, overrides=["contact.lubrication_range=0.05"])


WET = """
name = "sphere_lands_on_wall"
[domain]
size = [0.024, 0.024, 0.032]                # m: 24 x 24 x 32 cells of 1 mm
boundaries = { x = "periodic", y = "periodic", z = "no_slip" }
[fluid]
viscosity = 1e-4                            # m^2/s: tau = 0.8 with dx = 1 mm, dt = 1 ms
gravity = [0.0, 0.0, -1.0]
[numerics]
dx = 1e-3
tau = 0.8
[contact]
friction = 0.25
[[particle]]
shape = "sphere"
diameter = 6e-3
density = 3000.0
position = [0.012, 0.012, 0.006]
[run]
duration = 1.5
record_interval = 0.05
"""


def test_wet_sphere_settles_onto_the_bottom_wall_and_rests_on_the_spring(tmp_path):
    """Gravity 1e-3 cells/step², ρ_p/ρ = 3: the sphere falls 2.9 cells to the wall, lubrication slows the
    approach, and it comes to rest with its gap at δ₀ − W/k (the weight rule: W/k = 0.6 δ₀ = 0.06 cells)."""
    scene = load_scene(WET)
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.ok, report.message
    with h5py.File(tmp_path / "run.h5") as f:
        z = f["series/particles/position"][:, 0, 2] / 1e-3  # cells
        w = f["series/particles/velocity"][:, 0, 2] / 1e-3 * 1e-3  # cells/step
    gap = z - 3.0
    assert abs(gap[-1] - (0.1 - 0.06)) < 0.01, gap[-1]
    assert abs(w[-1]) < 1e-5 and np.all(np.isfinite(z))


def test_driver_reruns_a_chunk_after_overflow(tmp_path, monkeypatch):
    build_module = sys.modules["jaxbed.build"]  # the package re-exports a function of the same name
    real = build_module.add_contacts

    def tiny(*args, **kwargs):
        kwargs["capacity"] = 1
        return real(*args, **kwargs)

    monkeypatch.setattr(build_module, "add_contacts", tiny)
    data = dict(load_scene(DRY).raw)  # three spheres in a row: two pairs, capacity 1
    data["particle"] = list(data["particle"]) + [dict(data["particle"][1], position=[0.029, 0.016, 0.016],
                                                      velocity=[0.0, 0.0, 0.0])]
    scene = load_scene(data)
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.ok, report.message
    assert report.state.contacts.pairs.i.shape[0] >= 2 and not bool(report.state.contacts.pairs.overflow)


def test_the_weight_rule_without_a_net_weight_is_refused_when_the_scene_resolves():
    """A neutrally buoyant particle (ρ_p = ρ) has no net weight to set the weight-rule stiffness: the scene
    is refused by load_scene (milliseconds, before anything is built), naming the fix."""
    with pytest.raises(SceneError, match=r"weight_rule' needs a net weight.*density ratio = 1; give contact.stiffness"):
        load_scene("settling_sphere", ["particle[0].density=1000.0", "contact.friction=0.1"])
    scene = load_scene("settling_sphere", ["particle[0].density=1000.0", "contact.friction=0.1",
                                           "contact.stiffness=0.05"])
    assert scene.contact_stiffness() > 0
