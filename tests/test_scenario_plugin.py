"""A scenario plug-in added from outside the package: registered, validated, previewed and resolved
through the generic scene layer, and its runs measured, drawn and fitted by its own outcome, figure and
fit alias, without editing the generic layers (docs/design.md §3)."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import jaxbed.scene as scene_module
from jaxbed.calibration.parameters import friction_pairs, names
from jaxbed.driver import run_scene
from jaxbed.io import read_run
from jaxbed.plot import plot_run
from jaxbed.plots import Figure
from jaxbed.scene import (
    _PLUGINS,  # the registry, to leave it as found
    Scenario,
    Scene,
    SceneError,
    fit_parameter_aliases,
    load_scene,
    preview_scene,
    register_scenario,
    scenario_of_run,
    scenarios,
)


def _read(data: dict, default_name: str) -> dict:
    """The plug-in's own keys: a fixed sphere of `diameter` (m) in a periodic water cube of `box` diameters."""
    spec = dict(data.get("sphere_box", {}))
    unknown = set(spec) - {"diameter", "box"}
    if unknown:
        raise SceneError(f"sphere_box.{sorted(unknown)[0]}: unknown key; valid: diameter, box")
    d, box = float(spec.get("diameter", 1e-3)), int(spec.get("box", 4))
    if not 2 <= box <= 16:
        raise SceneError(f"sphere_box.box = {box}: must be in [2, 16]")
    return {"name": data.get("name", default_name), "diameter": d, "box": box}


def _generic(spec: dict, origin: bool = True) -> dict:
    side = spec["box"] * spec["diameter"]
    return {"name": spec["name"], **({"origin": "sphere_box"} if origin else {}),
            "domain": {"size": [side] * 3, "boundaries": {"x": "periodic", "y": "periodic", "z": "periodic"}},
            "fluid": {"density": 1000.0, "viscosity": 1e-6},
            "numerics": {"cells_per_diameter": 6, "tau": 0.8},
            "particle": [{"shape": "sphere", "diameter": spec["diameter"], "density": 1000.0, "fixed": True,
                          "position": [side / 2] * 3}],
            "run": {"duration": 0.1, "record_interval": 0.05}}


class _Preview:
    def __init__(self, spec):
        self.spec = spec

    def summary(self) -> str:
        return f"sphere_box {self.spec['name']}: box {self.spec['box']} d"

    def to_toml(self) -> str:
        return f'scenario = "sphere_box"\n[sphere_box]\ndiameter = {self.spec["diameter"]}\nbox = {self.spec["box"]}\n'


def _outcome(run: dict) -> dict:
    """The run's duration in viscous times of the sphere, t ν/d²."""
    d = float(run["particles"]["diameter"][0])
    return {"viscous_times": float(run["time"][-1]) * 1e-6 / d**2}


def _figures(run, out_dir, stem, run_path=None, times=None):
    fig = Figure(figsize=(3, 2))
    fig.subplots().plot(run["time"], run["diagnostics"]["kinetic_energy"])
    path = out_dir / f"{stem}_sphere_box.png"
    fig.savefig(path)
    return [path]


def _recognizes(run: dict) -> bool:
    return run["attrs"].get("scene", "").startswith("# jaxbed resolved scene") and \
        'name = "box-by-hand"' in run["attrs"]["scene"]


SPHERE_BOX = Scenario("sphere_box", _read, lambda spec, scale: _Preview(spec),
                      lambda spec: load_scene(_generic(spec)), outcome=_outcome, figures=_figures,
                      recognizes=_recognizes, fit_parameters={"mu_box": (("box", "wall"), ("box", "box"))})


@pytest.fixture
def registered():
    before = dict(_PLUGINS)
    register_scenario(SPHERE_BOX)
    yield
    _PLUGINS.clear()
    _PLUGINS.update(before)


def test_a_registered_scenario_resolves_through_the_generic_layer(registered):
    assert "sphere_box" in scenarios() and "derksen" in scenarios()
    data = {"name": "plug", "scenario": "sphere_box", "sphere_box": {"diameter": 2e-3, "box": 5}}
    scene = load_scene(data)
    assert isinstance(scene, Scene) and scene.name == "plug"
    assert scene.shape == (30, 30, 30)  # 5 diameters of 6 cells
    assert len(scene.particles) == 1 and scene.particles[0].fixed
    preview = preview_scene(data)
    assert preview.summary() == "sphere_box plug: box 5 d"
    assert 'scenario = "sphere_box"' in preview.to_toml()


def test_the_plugin_validates_its_own_keys(registered):
    with pytest.raises(SceneError, match=r"sphere_box.box = 40: must be in \[2, 16\]"):
        load_scene({"scenario": "sphere_box", "sphere_box": {"box": 40}})
    with pytest.raises(SceneError, match="sphere_box.size: unknown key"):
        preview_scene({"scenario": "sphere_box", "sphere_box": {"size": 3}})


def test_an_unknown_scenario_names_the_registered_ones():
    with pytest.raises(SceneError, match="scenario 'nope' is not available; valid: generic, derksen"):
        load_scene({"scenario": "nope"})


def test_a_scenario_needs_a_plain_name():
    with pytest.raises(ValueError, match="lower-case"):
        register_scenario(Scenario("Generic Box", _read, None, None))
    with pytest.raises(ValueError, match="not 'generic'"):
        register_scenario(Scenario("generic", _read, None, None))


def test_an_installed_package_provides_a_scenario_through_its_entry_point(monkeypatch):
    """A scene naming an unregistered scenario reads the "jaxbed.scenarios" entry points first."""
    class Point:  # what importlib.metadata.entry_points(group=...) yields for an installed plug-in
        name = "sphere_box"

        def load(self):
            return SPHERE_BOX

    groups = []
    monkeypatch.setattr(scene_module, "entry_points", lambda group: groups.append(group) or [Point()])
    before = dict(_PLUGINS)
    try:
        assert load_scene({"scenario": "sphere_box", "sphere_box": {"box": 3}}).shape == (18, 18, 18)
        assert groups == ["jaxbed.scenarios"]
    finally:
        _PLUGINS.clear()
        _PLUGINS.update(before)


def test_a_run_of_the_plugins_scene_is_measured_drawn_and_fitted_by_the_plugin(registered, tmp_path):
    """The resolved scene records the plug-in as its origin; `run_scene` stores the plug-in's outcome (the run's
    duration in viscous times: the 36 steps of Δt = 0.1 Δx²/ν with Δx = d/6 are t ν/d² = 36/360);
    `plot_run` draws its figure beside the generic ones; a run file without an origin is found through
    `recognizes`; the plug-in's fit alias is a calibration parameter name that sets its pairs."""
    scene = load_scene({"name": "plug", "scenario": "sphere_box", "sphere_box": {"diameter": 1e-3, "box": 2}})
    assert scene.origin == "sphere_box" and 'origin = "sphere_box"' in scene.to_toml()
    assert load_scene(tomllib.loads(scene.to_toml())) == scene
    report = run_scene(scene, tmp_path / "plug.h5", progress=False)
    assert report.status == "completed" and scene.n_steps == 36
    run = read_run(tmp_path / "plug.h5", load_fields=False)
    assert scenario_of_run(run) is SPHERE_BOX
    assert math.isclose(run["results"]["viscous_times"], 36 / 360, rel_tol=1e-9)
    made = plot_run(tmp_path / "plug.h5")
    assert tmp_path / "plug_sphere_box.png" in made and (tmp_path / "plug_sphere_box.png").stat().st_size > 0
    by_hand = load_scene({**_generic({"name": "box-by-hand", "diameter": 1e-3, "box": 2}, origin=False),
                          "run": {"duration": 0.0278}})
    assert by_hand.origin == ""
    run_scene(by_hand, tmp_path / "hand.h5", progress=False)
    hand = read_run(tmp_path / "hand.h5", load_fields=False)
    assert scenario_of_run(hand) is SPHERE_BOX and "viscous_times" in hand["results"]
    assert "mu_box" in names() and fit_parameter_aliases()["mu_box"] == (("box", "wall"), ("box", "box"))
    assert friction_pairs("mu_box") == (("box", "wall"), ("box", "box"))
    assert friction_pairs("mu_ab") == (("alien", "bed"), ("alien", "wall"))  # the Derksen plug-in's, beside it


def test_a_generic_run_has_no_plugin_and_a_bad_alias_is_refused(tmp_path):
    """A hand-written scene none recognizes has no plug-in (no outcome in its results); an alias needs a plain
    name and (group, group) pairs; an origin must be a plain name."""
    scene = load_scene({**_generic({"name": "plain", "diameter": 1e-3, "box": 2}, origin=False),
                        "run": {"duration": 0.0278}})
    run_scene(scene, tmp_path / "plain.h5", progress=False)
    run = read_run(tmp_path / "plain.h5", load_fields=False)
    assert scenario_of_run(run) is None and "viscous_times" not in run["results"]
    assert np.isfinite(run["time"][-1])
    with pytest.raises(ValueError, match="fit parameter 'mu box'"):
        register_scenario(SPHERE_BOX._replace(name="other", fit_parameters={"mu box": (("a", "b"),)}))
    with pytest.raises(ValueError, match="fit parameter 'mu_x'"):
        register_scenario(SPHERE_BOX._replace(name="other", fit_parameters={"mu_x": (("a",),)}))
    with pytest.raises(ValueError, match="fit parameter 'stiffness_scale'"):  # the calibration's own name
        register_scenario(SPHERE_BOX._replace(name="other", fit_parameters={"stiffness_scale": (("a", "b"),)}))
    with pytest.raises(ValueError, match="distinct"):  # one pair twice, the second written the other way round
        register_scenario(SPHERE_BOX._replace(name="other", fit_parameters={"mu_x": (("a", "b"), ("b", "a"))}))
    with pytest.raises(ValueError, match="defined by the scenario 'derksen'"):
        register_scenario(SPHERE_BOX._replace(name="other", fit_parameters={"mu_bb": (("a", "b"),)}))
    with pytest.raises(SceneError, match="origin"):
        load_scene({**_generic({"name": "plain", "diameter": 1e-3, "box": 2}), "origin": "Not A Name"})


def test_an_origin_not_installed_falls_back_to_recognition_and_a_derksen_copy_without_its_groups_draws_nothing(
        registered, tmp_path):
    """A run whose scene names a plug-in that is not installed here is recognized like one without an origin; a
    scene that keeps `origin = "derksen"` but has no alien cylinder and bed gets no Derksen figures."""
    import jaxbed.scenarios.derksen as derksen

    by_hand = {**_generic({"name": "box-by-hand", "diameter": 1e-3, "box": 2}, origin=False), "origin": "elsewhere"}
    run_scene(load_scene(by_hand), tmp_path / "hand.h5", progress=False)
    run = read_run(tmp_path / "hand.h5", load_fields=False)
    assert scenario_of_run(run) is SPHERE_BOX
    copy = {**_generic({"name": "copy", "diameter": 1e-3, "box": 2}, origin=False), "origin": "derksen"}
    run_scene(load_scene(copy), tmp_path / "copy.h5", progress=False)
    run = read_run(tmp_path / "copy.h5", load_fields=False)
    assert scenario_of_run(run) is derksen.SCENARIO and "penetration_depth" not in run["results"]
    assert derksen.SCENARIO.figures(run, tmp_path, "copy") == []
    assert not list(tmp_path.glob("copy_derksen_*.png"))
