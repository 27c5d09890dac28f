"""Scene options declared once (`scene_schema.option`): read, checked, listed and written back from the spec
dataclass alone."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from jaxbed.scene import CONTACT_KEYS, NUMERICS_KEYS, RUN_KEYS, load_scene
from jaxbed.scene_schema import ContactSpec, NumericsSpec, RunSpec, SceneError, Table, option, option_names, read_options


@dataclasses.dataclass(frozen=True)
class SpongeSpec:
    """A section of a scene that does not exist: a damping layer, to show what declaring an option gives."""

    thickness: float = option(4.0, gt=0, le=32, unit="cells")
    passes: int = option(1, "integer", ge=1)
    enabled: bool = option(False, "boolean")
    profile: str = option("quadratic", "choice", choices=("linear", "quadratic"))


def test_a_declared_option_is_read_with_its_default_and_checked_against_its_range():
    got = read_options(Table({"thickness": 8, "profile": "linear"}, "sponge", option_names(SpongeSpec)), SpongeSpec)
    assert SpongeSpec(**got) == SpongeSpec(thickness=8.0, passes=1, enabled=False, profile="linear")
    with pytest.raises(SceneError, match=r"sponge.thickness = 40.0 is invalid: thickness must be > 0 and <= 32 cells"):
        read_options(Table({"thickness": 40}, "sponge", option_names(SpongeSpec)), SpongeSpec)
    with pytest.raises(SceneError, match=r"sponge.profile = \"cubic\" is invalid: valid options are 'linear', 'quadratic'"):
        read_options(Table({"profile": "cubic"}, "sponge", option_names(SpongeSpec)), SpongeSpec)
    with pytest.raises(SceneError, match=r"sponge.passes = 1.5 is invalid: expected an integer"):
        read_options(Table({"passes": 1.5}, "sponge", option_names(SpongeSpec)), SpongeSpec)
    with pytest.raises(SceneError, match="unknown key sponge.width"):
        Table({"width": 1.0}, "sponge", option_names(SpongeSpec))
    # a default that depends on the scene replaces the declared one
    assert read_options(Table({}, "sponge", option_names(SpongeSpec)), SpongeSpec, passes=3)["passes"] == 3


MINIMAL = {"domain": {"size": [1e-3, 1e-3, 1e-3]}, "fluid": {"density": 1000.0, "viscosity": 1e-6},
           "numerics": {"dx": 1e-4, "tau": 0.8}, "contact": {}, "run": {"duration": 1e-3}}
"""A scene that sets none of the declared options."""


@pytest.mark.parametrize("spec, section", [(NumericsSpec, "numerics"), (ContactSpec, "contact"), (RunSpec, "run")])
def test_every_declared_option_is_a_key_of_its_section_resolves_to_its_default_and_is_written_back(spec, section):
    keys = {"numerics": NUMERICS_KEYS, "contact": CONTACT_KEYS, "run": RUN_KEYS}[section]
    names = option_names(spec)
    assert names and set(names) <= set(keys)
    scene = load_scene(MINIMAL)
    resolved = getattr(scene, section)
    written = tomllib.loads(scene.to_toml())[section]
    for f in dataclasses.fields(spec):
        if "option" in f.metadata:
            assert getattr(resolved, f.name) == f.default, f.name
            assert written.get(f.name) == f.default, f.name  # None (velocity_scale) is left out and reads back None
