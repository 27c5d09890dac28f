"""A scenario plug-in added from outside the package: registered, validated, previewed and resolved
through the generic scene layer, without editing it (docs/design.md §3)."""

from __future__ import annotations

import pytest

import jaxbed.scene as scene_module
from jaxbed.scene import (
    _PLUGINS,  # the registry, to leave it as found
    Scenario,
    Scene,
    SceneError,
    load_scene,
    preview_scene,
    register_scenario,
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


def _generic(spec: dict) -> dict:
    side = spec["box"] * spec["diameter"]
    return {"name": spec["name"],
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


SPHERE_BOX = Scenario("sphere_box", _read, lambda spec, scale: _Preview(spec),
                      lambda spec: load_scene(_generic(spec)))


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
