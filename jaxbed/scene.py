"""Scene files (docs/design.md §4): read a TOML scene, validate it before anything is traced, and
resolve it into a frozen `Scene` with its lattice figures (cells, Δx, Δt, τ, predicted Mach, steps).

Every bad input raises `SceneError` naming the dotted field (`numerics.tau`, `particle[2].length`),
the bad value and the valid range or options. All inputs are SI (m, s, kg/m³, m²/s).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.resources
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Mapping, NamedTuple

import numpy as np

from . import stability_limits
from .contacts.laws import paper_stiffness
from .reference import settling_reynolds
from .scene_schema import (
    LATTICE_Q,
    MARKER_SPACING_RANGE,
    SOLID_FRACTION_SAMPLES_RANGE,
    ContactSpec,
    FluidInitial,
    FluidSpec,
    NumericsSpec,
    ParticleSpec,
    RunSpec,
    SceneError,
    Table,
    Vec3,
    dumps,
    option_names,
    read_options,
    fail,
    format_value,
)
from .units import LatticeUnits

__all__ = ["Scene", "SceneError", "Scenario", "load_scene", "preview_scene", "builtin_scenes", "apply_overrides",
           "register_scenario", "scenarios", "scenario_of_run", "fit_parameter_aliases", "settling_speed"]

AXES = ("x", "y", "z")
BOUNDARY_KINDS = ("periodic", "free_slip", "no_slip")
WALL_SIDES = ("x_low", "x_high", "y_low", "y_high", "z_low", "z_high")
DEFAULT_CHUNK_TARGET = 1000  # steps per jitted chunk when run.chunk_steps is not given (rounded to records)

TOP_KEYS = ("name", "description", "scenario", "origin", "domain", "fluid", "numerics", "particle", "contact", "run")
DOMAIN_KEYS = ("size", "boundaries", "wall_velocity")
FLUID_KEYS = ("enabled", "density", "viscosity", "gravity", "body_force", "initial")
INITIAL_KEYS = ("kind", "amplitude", "velocity")
NUMERICS_KEYS = ("dx", "cells_per_diameter", "tau", "dt") + option_names(NumericsSpec) + ("groups",)
GROUP_NUMERICS_KEYS = ("marker_spacing", "solid_fraction_samples")  # [numerics.groups.<group>]
PARTICLE_KEYS = ("shape", "diameter", "length", "density", "position", "orientation", "velocity", "omega",
                 "fixed", "group")
CONTACT_KEYS = ("enabled", "friction_pairs", "stiffness") + option_names(ContactSpec)
RUN_KEYS = ("duration", "record_interval", "field_interval", "chunk_steps") + option_names(RunSpec) + ("track",)
_GROUP_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Scene:
    """A validated, resolved scene (SI inputs plus lattice figures). `tau`/`nu_lattice` are None for a
    dry run. `wall_velocity` has an entry (m/s) for each side of every no_slip axis. `origin` names the
    scenario plug-in that produced the scene ("" for one written by hand): its outcome metrics and figures
    apply to runs of it (`scenario_of_run`). `raw` is the merged input dict and is not part of equality."""

    name: str
    description: str
    scenario: str
    domain_size: Vec3
    boundaries: dict[str, str]
    wall_velocity: dict[str, Vec3]
    fluid: FluidSpec
    numerics: NumericsSpec
    particles: tuple[ParticleSpec, ...]
    contact: ContactSpec
    run: RunSpec
    units: LatticeUnits
    shape: tuple[int, int, int]
    tau: float | None
    nu_lattice: float | None
    n_steps: int
    record_every: int
    field_every: int | None
    velocity_scale: float
    velocity_source: str
    mach: float
    warnings: tuple[str, ...]
    origin: str = ""
    raw: dict = field(compare=False, repr=False, default_factory=dict)

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    @property
    def tracked(self) -> tuple[int, ...]:
        """Indices of the particles in the groups of `run.track` (written every step)."""
        return tuple(i for i, p in enumerate(self.particles) if p.group in self.run.track)

    def chunk_plan(self, start: int = 0) -> list[tuple[int, int]]:
        """(n_records, save_every) blocks of `run.chunk_steps` at most from step `start` to the end, the
        last record on the last step: how the driver runs the scene."""
        every, chunk = self.record_every, self.run.chunk_steps
        plan, step = [], start
        while step < self.n_steps:
            n = min(chunk, self.n_steps - step)
            if n >= every:
                n -= n % every
                plan.append((n // every, every))
            else:
                plan.append((1, n))
            step += n
        return plan

    def chunk_shapes(self) -> list[tuple[int, int]]:
        """The distinct blocks of `chunk_plan()`, in order: a run compiles each once (again after a
        neighbour-list enlargement)."""
        return list(dict.fromkeys(self.chunk_plan()))

    def particle_groups(self) -> list[str]:
        """Group names in order of first appearance; a particle's group index points into this list."""
        return list(dict.fromkeys(p.group for p in self.particles))

    def contact_stiffness(self) -> float:
        """Normal spring stiffness in lattice units, contact.stiffness_factor times either contact.stiffness
        (N/m) converted or the weight rule of docs/design.md §1: 0.6 δ₀ compression under the net weight of one
        particle of the most numerous group, from that particle's own shape and volume (a sphere's
        (π/6) d³, a cylinder's (π/4) d² ℓ; `contacts.paper_stiffness`, the bed preparation's rule)."""
        c, units = self.contact, self.units
        if c.stiffness != "weight_rule":
            return c.stiffness_factor * units.stiffness_to_lattice(c.stiffness)
        g = math.hypot(*units.acceleration_to_lattice(self.fluid.gravity))
        names = self.particle_groups()
        counts = [sum(p.group == name for p in self.particles) for name in names]
        ref = next(p for p in self.particles if p.group == names[counts.index(max(counts))])
        density_ratio = ref.density / self.fluid.density
        if g == 0 or density_ratio == 1.0:
            raise SceneError(f"contact.stiffness = 'weight_rule' needs a net weight of a {ref.group!r} particle, "
                             f"but gravity = {list(self.fluid.gravity)} m/s^2 and density ratio = "
                             f"{density_ratio:g}; give contact.stiffness in N/m")
        length = None if ref.shape == "sphere" else units.length_to_lattice(ref.length)
        return c.stiffness_factor * paper_stiffness(units.length_to_lattice(ref.diameter), density_ratio, g,
                                                    c.spring_range, c.stiffness_rule_prefactor, length=length)

    def marker_pair_estimate(self, d_cells: float, n_free: int | None = None) -> tuple[int, int]:
        """(K, marker pairs evaluated per step) of the marker-pair mode, (0, 0) in the analytic one: K ≈
        1.25 n_s π R r_c markers of each body near a touching equal sphere of radius R (n_s = 1/0.6² per cell²,
        r_c = √(δ_d² + λ²)), K² per body pair, ≈ 3 body pairs per free particle in a bed (`n_free`, default: the
        scene's free particles)."""
        c = self.contact
        if c.mode != "marker_pair":
            return 0, 0
        r_c = math.hypot(c.lubrication_range if c.lubrication else c.spring_range, c.lateral_range)
        k = c.markers_per_pair or math.ceil(1.25 * math.pi * 0.5 * d_cells * r_c / 0.36)
        free = sum(not p.fixed for p in self.particles) if n_free is None else n_free
        return k, 3 * free * k * k

    def contact_mode_line(self, d_cells: float, n_free: int | None = None) -> str:
        """The contact mode and, for marker pairs, the estimate of `marker_pair_estimate`."""
        c = self.contact
        if c.mode != "marker_pair":
            return "analytic (one contact per body pair)"
        k, pairs = self.marker_pair_estimate(d_cells, n_free)
        return (f"marker_pair (pairing {c.pairing}, lateral range {c.lateral_range:g} cells, K = {k} markers per "
                f"body per pair{'' if c.markers_per_pair else ' (estimated)'}; ≈ {pairs:.3g} marker "
                "pairs per step)")

    @property
    def population_bytes(self) -> int:
        """Memory of the populations: 2 copies × Q × cells × bytes per value."""
        return 2 * LATTICE_Q[self.numerics.lattice] * self.n_cells * (4 if self.numerics.precision == "float32" else 8)

    def to_toml(self) -> str:
        """The resolved scene as TOML text (defaults filled in); `load_scene` of it gives an equal Scene."""
        n = self.numerics
        numerics = {"cells_per_diameter": n.cells_per_diameter} if n.cells_per_diameter is not None else {"dx": n.dx}
        numerics[n.time_step_from] = n.tau if n.time_step_from == "tau" else n.dt
        numerics.update({k: getattr(n, k) for k in NUMERICS_KEYS[4:]})
        fl = self.fluid
        data = {
            "name": self.name, "description": self.description, "scenario": self.scenario,
            "origin": self.origin or None,
            "domain": {"size": list(self.domain_size), "boundaries": dict(self.boundaries),
                       "wall_velocity": {k: list(v) for k, v in self.wall_velocity.items()} or None},
            "fluid": {"enabled": fl.enabled, "density": fl.density, "viscosity": fl.viscosity,
                      "gravity": list(fl.gravity), "body_force": list(fl.body_force),
                      "initial": {"kind": fl.initial.kind, "amplitude": fl.initial.amplitude,
                                  "velocity": list(fl.initial.velocity)}},
            "numerics": numerics,
            "particle": [{k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(p).items()}
                         for p in self.particles] or None,
            "contact": {**vars(self.contact), "friction_pairs": dict(self.contact.friction_pairs)},
            "run": {**vars(self.run), "track": list(self.run.track)},
        }
        header = (f"jaxbed resolved scene: cells {self.shape[0]}x{self.shape[1]}x{self.shape[2]}, "
                  f"dx = {n.dx:.6g} m, dt = {n.dt:.6g} s, tau = {self.tau}, Mach = {self.mach:.4g}, "
                  f"steps = {self.n_steps}")
        return dumps(data, header)

    def summary(self) -> str:
        """Human-readable summary of the scene and its lattice figures."""
        n, fl, r = self.numerics, self.fluid, self.run
        b = ", ".join(f"{a}={self.boundaries[a]}" for a in AXES)
        size = " x ".join(f"{v:.4g}" for v in self.domain_size)
        lines = [f"scene {self.name!r}" + (f": {self.description}" if self.description else ""),
                 f"  domain     {size} m; boundaries {b}",
                 f"  lattice    {n.lattice}, {self.shape[0]} x {self.shape[1]} x {self.shape[2]} = "
                 f"{self.n_cells} cells, dx = {n.dx:.6g} m, dt = {n.dt:.6g} s, {n.precision}"]
        if fl.enabled:
            lines += [f"  fluid      rho = {fl.density:g} kg/m^3, nu = {fl.viscosity:g} m^2/s, collision "
                      f"{n.collision}, initial {fl.initial.kind}",
                      f"  relaxation τ (tau) = {self.tau:.6g}, ν_lattice = {self.nu_lattice:.6g}",
                      f"  Mach       {self.mach:.4g} predicted (limit {n.mach_limit:g}, warn {n.mach_warn:g}); "
                      f"velocity scale {self.velocity_scale:.4g} m/s from {self.velocity_source}"]
        else:
            lines.append(f"  fluid      disabled (dry run); Mach not checked ({self.mach:.4g} from particle speeds)")
        records = self.n_steps // self.record_every
        fields = f", field snapshot every {self.field_every} steps" if self.field_every else ""
        lines += [f"  steps      {self.n_steps} ({r.duration:g} s), {records} records every {self.record_every} "
                  f"steps{fields}, {r.chunk_steps} steps per chunk",
                  (f"  memory     populations 2 x {LATTICE_Q[n.lattice]} x {self.n_cells} x "
                   f"{4 if n.precision == 'float32' else 8} B = {self.population_bytes / 2**20:.4g} MiB"
                   if fl.enabled else "  memory     no populations (dry run)")]
        if self.particles:
            shapes = {s: sum(p.shape == s for p in self.particles) for s in ("sphere", "cylinder")}
            dmin = min(p.diameter for p in self.particles)
            lines.append(f"  particles  {len(self.particles)} ({shapes['sphere']} spheres, {shapes['cylinder']} "
                         f"cylinders); smallest diameter {dmin:g} m = {dmin / n.dx:.4g} cells"
                         + (f"; virtual mass C_V = {n.virtual_mass:g}" if n.virtual_mass else ""))
            c = self.contact
            if c.enabled:
                pairs = "".join(f", {k} {v:g}" for k, v in c.friction_pairs.items())
                stiff = c.stiffness if isinstance(c.stiffness, str) else f"{c.stiffness:g} N/m"
                lines.append(f"  contacts   mu {c.friction:g}{pairs}; lubrication {'on' if c.lubrication else 'off'} "
                             f"(range {c.lubrication_range:g} cells); spring range {c.spring_range:g} cells, "
                             f"stiffness {stiff}")
                lines.append("  contacts   mode " + self.contact_mode_line(dmin / n.dx))
            else:
                lines.append("  contacts   off (no [contact] table)")
        else:
            lines.append("  particles  none")
        lines += ["  warnings:"] + [f"    - {w}" for w in self.warnings] if self.warnings else ["  warnings   none"]
        return "\n".join(lines)


# ------------------------------------------------------------------------------ sources, overrides
def _scenario_dir():
    return importlib.resources.files(__package__) / "scenarios"


def _builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in _scenario_dir().iterdir() if p.name.endswith(".toml"))


def _parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"{where} is not valid TOML: {err}") from None


def builtin_scenes() -> dict[str, str]:
    """Built-in scene name → its one-line `description`."""
    out = {}
    for name in _builtin_names():
        data = _parse_toml((_scenario_dir() / f"{name}.toml").read_text(encoding="utf-8"), f"built-in {name!r}")
        out[name] = str(data.get("description", "")).strip().splitlines()[0] if data.get("description") else ""
    return out


def _read_source(source) -> tuple[dict, str]:
    """(data, default name) from a path, a built-in name, TOML text or a dict."""
    if isinstance(source, dict):
        return copy.deepcopy(source), "scene"
    if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source and (
            source.endswith(".toml") or os.path.isfile(source)) and source not in _builtin_names()):
        path = Path(source)
        if not path.is_file():
            raise SceneError(f"scene file {str(path)!r} does not exist")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as err:
            raise SceneError(f"scene file {str(path)!r} is not UTF-8 text (byte {err.object[err.start]:#04x} at "
                             f"position {err.start}); scene files are TOML, which is UTF-8 — re-save it as "
                             "UTF-8 (or is it a run file or checkpoint?)") from None
        return _parse_toml(text, f"scene file {str(path)!r}"), path.stem
    if isinstance(source, str):
        names = _builtin_names()
        if source in names:
            return _parse_toml((_scenario_dir() / f"{source}.toml").read_text(encoding="utf-8"),
                               f"built-in scene {source!r}"), source
        if "=" in source or "[" in source:
            return _parse_toml(source, "scene text"), "scene"
        raise SceneError(f"scene {source!r} is not a file, a built-in scene (valid: {', '.join(names)}) or TOML text")
    raise SceneError(f"cannot read a scene from a {type(source).__name__}: give a path, a name, TOML text or a dict")


def _override_path(key: str, item: str) -> list:
    path = []
    for part in key.split("."):
        m = re.fullmatch(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)", part.strip())
        if not m:
            raise SceneError(f"override {item!r} is invalid: bad key segment {part!r} (use section.key[=value], "
                             f"particle[0].diameter)")
        path.append(int(m[1]) if m[1].isdigit() else m[1])
        path += [int(i) for i in re.findall(r"\[(\d+)\]", m[2])]
    return path


def apply_overrides(data: dict, overrides) -> dict:
    """A copy of `data` with "section.key=value" overrides applied (value parsed as TOML, else a bare
    string). Missing tables are created; list items are addressed as `particle[0].x` or `particle.0.x`."""
    data = copy.deepcopy(data)
    for item in [overrides] if isinstance(overrides, str) else overrides:
        if "=" not in item:
            raise SceneError(f"override {item!r} is invalid: expected section.key=value")
        key, text = (s.strip() for s in item.split("=", 1))
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        path, node = _override_path(key, item), data
        for depth, seg in enumerate(path):
            here = ".".join(map(str, path[:depth])) or "the scene"
            last = depth == len(path) - 1
            if isinstance(seg, int):
                if not isinstance(node, list) or seg >= len(node):
                    raise SceneError(f"override {item!r} is invalid: {here} has no item [{seg}]")
            elif not isinstance(node, dict):
                raise SceneError(f"override {item!r} is invalid: {here} = {format_value(node)} is not a table")
            elif not last and seg not in node:
                node[seg] = [] if isinstance(path[depth + 1], int) else {}
            if last:
                node[seg] = value
            else:
                node = node[seg]
    return data


def load_scene(source, overrides=()) -> Scene:
    """Read, override, validate and resolve a scene.

    source: a path to a .toml file, a built-in scene name (see `builtin_scenes`), TOML text or a dict.
    overrides: iterable of "section.key=value" strings (the CLI's --set).
    """
    data, default_name = _read_source(source)
    return resolve_scene(apply_overrides(data, overrides), default_name)


def preview_scene(source, overrides=(), scale: float = 1.0):
    """Like `load_scene`, but a scenario scene is validated and counted without being built (no bed):
    a generic scene gives its `Scene`, a scenario scene its plug-in's preview (for derksen a
    `scenarios.derksen.DerksenPreview`); both have `summary()` and `to_toml()`. `scale` rescales
    the scenario's run-time estimate."""
    data, default_name = _read_source(source)
    data = apply_overrides(data, overrides)
    plugin = _scenario(data)
    if plugin is not None:
        return plugin.preview(plugin.read(data, default_name), scale)
    return resolve_scene(data, default_name)


# ------------------------------------------------------------------------------ scenario plug-ins
class Scenario(NamedTuple):
    """A scenario plug-in: a family of scenes described by its own keys, built into a generic scene, and
    what its runs are measured and drawn by.

    A scene file selects it with `scenario = "<name>"`; everything else in that file is the plug-in's.
    The generic scene it resolves to records `origin = "<name>"`, so that a run file of it finds the
    plug-in again (`scenario_of_run`).

    name            the value of the scene's `scenario` key
    read            (data: dict, default_name: str) -> spec: validate the scenario's keys (raise SceneError
                    naming field, value and valid range) without building anything costly
    preview         (spec, scale: float) -> an object with `summary()` and `to_toml()` (`jaxbed show`)
    resolve         (spec) -> Scene: the generic scene it stands for (a prepared bed included), with
                    `origin` = name
    outcome         optional (run: dict of `jaxbed.read_run`) -> dict | None: the scenario's outcome
                    metrics of a finished run (SI or the scenario's own dimensionless units), stored in the
                    run file's results by `run_scene`; None when the run lacks what they need
    figures         optional (run, out_dir: Path, stem: str, run_path=None, times=None) -> list[Path]: the
                    scenario's figures of a run, written by `jaxbed plot` beside the generic ones
    recognizes      optional (run) -> bool: whether a run file without an `origin` (written by hand, or by
                    an older version) is one of this scenario's
    fit_parameters  group-pair aliases a calibration may fit: {name: ((group_a, group_b), ...)}, each
                    setting the Coulomb μ of every listed pair ("wall" for the walls)

    Register one with `register_scenario`, or from another package through the entry-point group
    "jaxbed.scenarios" (an entry point naming a `Scenario`), which is read the first time a scene
    names a scenario that is not registered.
    """

    name: str
    read: Callable[[dict, str], Any]
    preview: Callable[[Any, float], Any]
    resolve: Callable[[Any], Any]
    outcome: Callable[[dict], dict | None] | None = None
    figures: Callable[..., list] | None = None
    recognizes: Callable[[dict], bool] | None = None
    fit_parameters: Mapping[str, tuple[tuple[str, str], ...]] = MappingProxyType({})


SCENARIO_NAME = r"[a-z][a-z0-9_]*"
RESERVED_FIT_NAMES = ("stiffness_scale", "lubrication_range")
"""The calibration's own fit parameters (`jaxbed.calibration.parameters`), which no scenario alias may shadow."""
_PLUGINS: dict[str, Scenario] = {}


def register_scenario(scenario: Scenario) -> None:
    """Make `scenario = "<scenario.name>"` scenes resolvable (a second registration replaces the first)."""
    if scenario.name == "generic" or not re.fullmatch(SCENARIO_NAME, scenario.name):
        raise ValueError(f"scenario name {scenario.name!r}: use lower-case letters, digits and _ (not 'generic')")
    for alias, pairs in scenario.fit_parameters.items():
        unordered = [frozenset(p) for p in pairs]
        if (not re.fullmatch(SCENARIO_NAME, alias) or alias in RESERVED_FIT_NAMES or not pairs
                or not all(len(p) == 2 for p in pairs) or len(set(unordered)) < len(unordered)):
            raise ValueError(f"scenario {scenario.name!r}: fit parameter {alias!r} = {pairs!r}; expected a lower-case "
                             f"name other than {RESERVED_FIT_NAMES} and a non-empty tuple of distinct (group, group) "
                             "pairs")
        for other in _PLUGINS.values():
            theirs = other.fit_parameters.get(alias)
            if other.name != scenario.name and theirs is not None and {frozenset(p) for p in theirs} != set(unordered):
                raise ValueError(f"scenario {scenario.name!r}: fit parameter {alias!r} is defined by the scenario "
                                 f"{other.name!r} with the pairs {theirs}")
    _PLUGINS[scenario.name] = scenario


def scenarios() -> tuple[str, ...]:
    """The scenario names a scene may give: "generic" and every registered plug-in."""
    _load_entry_points()
    return ("generic", *sorted(_PLUGINS))


def _load_entry_points() -> None:
    for point in entry_points(group="jaxbed.scenarios"):
        if point.name not in _PLUGINS:
            register_scenario(point.load())


def _scenario(data) -> Scenario | None:
    """The plug-in of a scene dict, None for a generic scene."""
    name = data.get("scenario", "generic") if isinstance(data, dict) else "generic"
    if name == "generic":
        return None
    if name not in _PLUGINS:
        _load_entry_points()
    if name not in _PLUGINS:
        fail("scenario", name, f"scenario {name!r} is not available; valid: {', '.join(scenarios())}")
    return _PLUGINS[name]


def scenario_of_run(run: dict) -> Scenario | None:
    """The plug-in whose scene a run file (dict of `jaxbed.read_run`) ran: the one its resolved scene names
    as `origin`, else (no origin, or one not installed here) the first registered one that `recognizes` it;
    None for a generic run."""
    text = run.get("attrs", {}).get("scene")
    origin = tomllib.loads(str(text)).get("origin", "") if text is not None else ""
    _load_entry_points()
    if origin in _PLUGINS:
        return _PLUGINS[origin]
    return next((p for p in _PLUGINS.values() if p.recognizes is not None and p.recognizes(run)), None)


def fit_parameter_aliases() -> dict[str, tuple[tuple[str, str], ...]]:
    """Every registered plug-in's group-pair fit parameters, {name: ((group_a, group_b), ...)}; a name two
    plug-ins define with different pairs is refused."""
    _load_entry_points()
    out: dict[str, tuple[tuple[str, str], ...]] = {}
    for plugin in _PLUGINS.values():
        for alias, pairs in plugin.fit_parameters.items():
            pairs = tuple(tuple(p) for p in pairs)
            if out.get(alias, pairs) != pairs:
                raise ValueError(f"fit parameter {alias!r} is defined by two scenarios with different pairs")
            out[alias] = pairs
    return out


# ------------------------------------------------------------------------------ sections
def _domain(top: dict):
    if "domain" not in top:
        raise SceneError(f"[domain] is required (keys {', '.join(DOMAIN_KEYS)})")
    t = Table(top["domain"], "domain", DOMAIN_KEYS)
    size = t.vector("size", unit="m")
    if min(size) <= 0:
        fail("domain.size", list(size), "every length must be > 0 m")
    bt = t.table("boundaries", AXES)
    boundaries = {a: bt.choice(a, BOUNDARY_KINDS, "periodic") for a in AXES}
    wt = t.table("wall_velocity", WALL_SIDES)
    walls = {}
    for k, axis in enumerate(AXES):
        for side in (f"{axis}_low", f"{axis}_high"):
            if boundaries[axis] != "no_slip":
                if wt.has(side):
                    fail(wt.field(side), wt.data[side], f"a wall velocity needs domain.boundaries.{axis} = "
                                                        f"'no_slip' (it is {boundaries[axis]!r})")
                continue
            v = wt.vector(side, _ZERO3, unit="m/s")
            if v[k] != 0.0:
                fail(wt.field(side), list(v), f"a wall velocity must be tangential: its {axis} component must be 0")
            walls[side] = v
    return size, boundaries, walls


def _fluid(top: dict) -> FluidSpec:
    t = Table(top.get("fluid", {}), "fluid", FLUID_KEYS)
    it = t.table("initial", INITIAL_KEYS)
    kind = it.choice("kind", ("rest", "uniform", "taylor_green", "shear_wave"), "rest")
    initial = FluidInitial(kind, it.number("amplitude", 0.0, unit="m/s"), it.vector("velocity", _ZERO3, unit="m/s"))
    if kind in ("rest", "uniform") and initial.amplitude != 0.0:
        fail(it.field("amplitude"), initial.amplitude, f"kind = {kind!r} has no amplitude (use taylor_green or shear_wave)")
    if kind == "rest" and any(initial.velocity):
        fail(it.field("velocity"), list(initial.velocity), "kind = 'rest' starts at zero velocity (use 'uniform')")
    fluid = FluidSpec(t.boolean("enabled", True), t.number("density", 1000.0, gt=0, unit="kg/m^3"),
                      t.number("viscosity", 1e-6, gt=0, unit="m^2/s"), t.vector("gravity", _ZERO3, unit="m/s^2"),
                      t.vector("body_force", _ZERO3, unit="m/s^2"), initial)
    if not fluid.enabled and any(fluid.body_force):
        fail("fluid.body_force", list(fluid.body_force), "a dry run (fluid.enabled = false) has no fluid to drive")
    if not fluid.enabled and kind != "rest":
        fail(it.field("kind"), kind, "a dry run (fluid.enabled = false) has no initial flow; valid: 'rest'")
    return fluid


def _orientation(t: Table) -> tuple[float, float, float, float]:
    if not t.has("orientation"):
        return (1.0, 0.0, 0.0, 0.0)
    value = t.data["orientation"]
    if isinstance(value, str):
        kind = t.choice("orientation", ("vertical", "horizontal"))
        return (1.0, 0.0, 0.0, 0.0) if kind == "vertical" else (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)
    if not isinstance(value, list) or len(value) != 4:
        fail(t.field("orientation"), value, "expected a unit quaternion [w, x, y, z] or 'vertical'/'horizontal'")
    q = t.vector("orientation", n=4)
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > 1e-6:
        fail(t.field("orientation"), list(q), f"quaternion norm is {norm:.9g}; it must be 1 within 1e-6 "
                                              "(a unit quaternion [w, x, y, z]) or 'vertical'/'horizontal'")
    return q if abs(norm - 1.0) <= 1e-14 else tuple(c / norm for c in q)


WALL_OVERLAP = 0.05
"""The largest overlap of a free particle with a wall, in particle diameters, that a scene accepts: a contact
compressed under a bed's weight (a settled cylinder bed's bottom layer overlaps the floor by ≈ 0.03 d). Fixed
particles are obstacles and may overlap a wall by more: a cylinder bed settles with every cylinder free before
its bottom layer is fixed, and the column above presses those into the floor (up to 0.11 d, 0.57 cells, in the
twin's 85-cylinder bed at 6 cells per d_b)."""


def _particle(i: int, data, size: Vec3, boundaries: dict[str, str]) -> ParticleSpec:
    t = Table(data, f"particle[{i}]", PARTICLE_KEYS)
    shape = t.choice("shape", ("sphere", "cylinder"))
    diameter = t.number("diameter", gt=0, unit="m")
    if shape == "cylinder":
        if not t.has("length"):
            raise SceneError(f"{t.field('length')} is required for shape = 'cylinder' (length in m, > 0)")
        length = t.number("length", gt=0, unit="m")
    elif t.has("length"):
        fail(t.field("length"), t.data["length"], "length is only for cylinders (shape = 'sphere')")
    else:
        length = None
    group = t.string("group", "particle")
    if group == "wall":
        fail(t.field("group"), group, "'wall' is reserved for the domain walls; choose another group name")
    if not _GROUP_NAME.match(group):
        fail(t.field("group"), group, "group names use letters, digits and '_' only (pairs are keyed 'a-b')")
    p = ParticleSpec(shape, diameter, length, t.number("density", gt=0, unit="kg/m^3"), t.vector("position", unit="m"),
                     _orientation(t), t.vector("velocity", _ZERO3, unit="m/s"),
                     t.vector("omega", _ZERO3, unit="rad/s"), t.boolean("fixed", False), group)
    if p.fixed and (any(p.velocity) or any(p.omega)):
        fail(t.field("velocity" if any(p.velocity) else "omega"), list(p.velocity if any(p.velocity) else p.omega),
             "a fixed particle keeps zero velocity and omega")
    axis = p.axis
    for k, name in enumerate(AXES):
        x, length_k = p.position[k], size[k]
        if not 0.0 <= x <= length_k:
            fail(t.field("position"), list(p.position), f"{name} = {x:g} m is outside the domain [0, {length_k:g}] m")
        if boundaries[name] == "periodic" or p.fixed:
            continue
        half = 0.5 * diameter if shape == "sphere" else (
            0.5 * length * abs(axis[k]) + 0.5 * diameter * math.sqrt(max(0.0, 1.0 - axis[k] ** 2)))
        # a particle resting on a wall overlaps it by its contact spring's compression (a settled bed's bottom
        # layer: up to a few tenths of a cell); more than WALL_OVERLAP of its diameter is a placement error
        tol = max(1e-9 * length_k, WALL_OVERLAP * diameter)
        if x - half < -tol or x + half > length_k + tol:
            fail(t.field("position"), list(p.position), f"the particle spans {name} = [{x - half:g}, {x + half:g}] m "
                                                        f"and sticks out of the {boundaries[name]} walls at 0 and {length_k:g} m "
                                                        f"by more than {WALL_OVERLAP:g} of its diameter")
    return p


def _contact(top: dict, groups: set[str]) -> ContactSpec:
    t = Table(top.get("contact", {}), "contact", CONTACT_KEYS)
    pairs_data = t.data.get("friction_pairs", {})
    pt = Table(pairs_data, "contact.friction_pairs", tuple(pairs_data) if isinstance(pairs_data, dict) else ())
    valid = sorted(groups) + ["wall"]
    pairs, seen = {}, {}
    for key in pt.data:
        parts = key.split("-")
        if len(parts) != 2 or not all(g in valid for g in parts) or parts == ["wall", "wall"]:
            fail(pt.field(key), pt.data[key], f"key must be 'groupA-groupB' with groups among {', '.join(valid)}")
        canon = tuple(sorted(parts))
        if canon in seen:
            fail(pt.field(key), pt.data[key], f"the same pair is already given as {seen[canon]!r}")
        seen[canon], pairs[key] = key, pt.number(key, ge=0)
    stiffness = t.data.get("stiffness", "weight_rule")
    if isinstance(stiffness, str):
        if stiffness != "weight_rule":
            fail("contact.stiffness", stiffness, "expected a stiffness in N/m (> 0) or 'weight_rule'")
    else:
        stiffness = t.number("stiffness", gt=0, unit="N/m")
    values = read_options(t, ContactSpec)
    spring_range = values["spring_range"]
    if values["lubrication_range"] < spring_range:
        fail("contact.lubrication_range", values["lubrication_range"],
             f"must be >= contact.spring_range = {spring_range:g} cells")
    if values["contact_width"] > 0.5 * spring_range:
        fail("contact.contact_width", values["contact_width"],
             f"contact_width must be <= {0.5 * spring_range:g} cells (contact.spring_range / 2)")
    if values["restitution"] < 1 and values["mode"] != "analytic":
        fail("contact.restitution", values["restitution"],
             "a normal dashpot (e < 1) is implemented for contact.mode = 'analytic' only")
    return ContactSpec(enabled=t.boolean("enabled", "contact" in top), friction_pairs=pairs, stiffness=stiffness,
                       **values)


def _numerics(top: dict, fluid: FluidSpec, particles) -> tuple[NumericsSpec, LatticeUnits]:
    if "numerics" not in top:
        raise SceneError("[numerics] is required (dx or cells_per_diameter, and tau or dt)")
    t = Table(top["numerics"], "numerics", NUMERICS_KEYS)

    def exactly_one(a, b, what):
        if t.has(a) == t.has(b):
            got = f"both {t.field(a)} = {format_value(t.data[a])} and {t.field(b)} = {format_value(t.data[b])}" \
                if t.has(a) else "neither"
            raise SceneError(f"numerics: give exactly one of {a} or {b} ({what}); got {got}")

    exactly_one("dx", "cells_per_diameter", "lattice spacing")
    cpd = t.number("cells_per_diameter", None, gt=0)
    if cpd is not None and not particles:
        fail("numerics.cells_per_diameter", cpd, "needs at least one [[particle]]; give numerics.dx instead")
    dx = t.number("dx", gt=0, unit="m") if cpd is None else min(p.diameter for p in particles) / cpd
    if not fluid.enabled:
        if t.has("tau"):
            fail("numerics.tau", t.data["tau"], "a dry run (fluid.enabled = false) takes numerics.dt, not tau")
        units, tau, source = LatticeUnits.from_dt(dx, t.number("dt", gt=0, unit="s"), fluid.density), None, "dt"
    else:
        exactly_one("tau", "dt", "time step")
        if t.has("tau"):
            tau, source = t.number("tau"), "tau"
            if tau <= 0.5:
                fail("numerics.tau", tau, "tau must be > 0.5 (lattice viscosity (tau-0.5)/3 must be positive)")
            units = LatticeUnits.from_tau(dx, tau, fluid.viscosity, fluid.density)
        else:
            units, source = LatticeUnits.from_dt(dx, t.number("dt", gt=0, unit="s"), fluid.density), "dt"
            tau = units.tau(fluid.viscosity)
            if tau <= 0.5:
                fail("numerics.dt", units.dt, f"it gives tau = {tau!r}; tau must be > 0.5 (lattice viscosity "
                                              "(tau-0.5)/3 must be positive)")
    spec = NumericsSpec(dx, units.dt, tau, cpd, source, **read_options(t, NumericsSpec),
                        groups=_group_numerics(t.data.get("groups", {}), {p.group for p in particles}))
    if spec.mach_warn > spec.mach_limit:
        fail("numerics.mach_warn", spec.mach_warn, f"must be <= numerics.mach_limit = {spec.mach_limit:g}")
    return spec, units


def _group_numerics(data, groups: set[str]) -> dict:
    """[numerics.groups.<group>]: per-group marker spacing and solid-fraction samples, {group: {key: value}}."""
    top = Table(data, "numerics.groups", tuple(sorted(groups)))
    out = {}
    for name in top.data:
        t = Table(top.data[name], f"numerics.groups.{name}", GROUP_NUMERICS_KEYS)
        entry = {"marker_spacing": t.number("marker_spacing", None, ge=MARKER_SPACING_RANGE[0],
                                            le=MARKER_SPACING_RANGE[1], unit="cells"),
                 "solid_fraction_samples": t.integer("solid_fraction_samples", None, ge=SOLID_FRACTION_SAMPLES_RANGE[0],
                                                     le=SOLID_FRACTION_SAMPLES_RANGE[1])}
        out[name] = {k: v for k, v in entry.items() if v is not None}
    return out


def _grid(size: Vec3, n: NumericsSpec) -> tuple[int, int, int]:
    shape = []
    origin = "numerics.dx" if n.cells_per_diameter is None else \
        f"dx from numerics.cells_per_diameter = {n.cells_per_diameter:g}"
    for axis, length in zip(AXES, size):
        cells = length / n.dx
        k = max(1, round(cells))
        if abs(cells - k) > 1e-6 * cells:
            fail("domain.size", list(size), f"along {axis}, {length:g} m / dx {n.dx:.6g} m ({origin}) = {cells:.6g} "
                                            f"cells is not a whole number; nearest valid: dx = {length / k:.9g} m "
                                            f"or size {axis} = {k * n.dx:.9g} m ({k} cells)")
        shape.append(k)
    return tuple(shape)


LONG_RUN_STEPS = 10**7
"""Runs longer than this many steps get a warning (a τ or dt mistake is the usual cause)."""


def default_chunk(n_steps: int, record_every: int, field_every: int | None) -> int:
    """Steps per jitted chunk: a multiple of the record interval near `DEFAULT_CHUNK_TARGET` and no longer
    than the run, dividing the field interval (every snapshot ends a chunk), and the run too when a divisor
    at least half as long as the longest candidate does (no tail chunk of another length to compile)."""
    most = max(1, min(n_steps, DEFAULT_CHUNK_TARGET) // record_every)
    lengths = [k * record_every for k in range(1, most + 1)]
    if field_every:
        lengths = [c for c in lengths if field_every % c == 0] or [record_every]
    dividing = [c for c in lengths if n_steps % c == 0]
    return max(dividing) if dividing and 2 * max(dividing) >= max(lengths) else max(lengths)


def _run(top: dict, dt: float, warnings: list[str], groups: set[str]):
    if "run" not in top:
        raise SceneError("[run] is required (duration in s)")
    t = Table(top["run"], "run", RUN_KEYS)
    duration = t.number("duration", gt=0, unit="s")
    n_steps = max(1, round(duration / dt))

    def every(key, interval):
        if interval is None:
            return None
        if interval > duration:
            fail(t.field(key), interval, f"must be <= run.duration = {duration:g} s")
        if interval < dt:
            warnings.append(f"{t.field(key)} = {interval:g} s is shorter than dt = {dt:.6g} s; using every step")
        return max(1, round(interval / dt))

    record_interval = t.number("record_interval", duration / 200.0, gt=0, unit="s")
    field_interval = t.number("field_interval", None, gt=0, unit="s")
    record_every, field_every = every("record_interval", record_interval), every("field_interval", field_interval)
    near = [k for k in range(max(1, math.ceil(0.75 * record_every)), math.floor(1.25 * record_every) + 1)
            if n_steps % k == 0]
    if n_steps % record_every and near:  # a record interval within 25 % that divides the run: the run is kept
        snapped = min(near, key=lambda k: (abs(k - record_every), k))
        warnings.append(f"{t.field('record_interval')} = {record_interval:g} s is {record_every} steps, which do not "
                        f"divide the run's {n_steps}; a record every {snapped} steps")
        record_every = snapped
    if n_steps % record_every:  # the run ends on a record, and no short tail chunk is compiled for the rest
        rounded = -(-n_steps // record_every) * record_every
        warnings.append(f"run.duration = {duration:g} s is {n_steps} steps, not a whole number of record intervals "
                        f"({record_every} steps); running {rounded} steps ({rounded * dt:.6g} s)")
        n_steps = rounded
    if field_every is not None and field_every % record_every:  # snapshots fall on records (chunk ends)
        snapped = max(1, round(field_every / record_every)) * record_every
        warnings.append(f"run.field_interval = {field_interval:g} s is {field_every} steps, not a whole number of "
                        f"record intervals ({record_every} steps); a snapshot every {snapped} steps")
        field_every = snapped
    if n_steps > LONG_RUN_STEPS:
        warnings.append(f"the run has {n_steps:.3g} steps (run.duration / dt); check dt (or tau) and the duration")
    chunk = t.integer("chunk_steps", None, ge=1)
    if chunk is None:
        chunk = default_chunk(n_steps, record_every, field_every)
    elif chunk % record_every or (field_every and field_every % chunk):
        fail("run.chunk_steps", chunk, f"must be a multiple of the record interval, {record_every} steps"
                                       + (f", and divide the field interval, {field_every} steps (every snapshot "
                                          "ends a chunk)" if field_every else ""))
    track = t.strings("track", ())
    if unknown := [g for g in track if g not in groups]:
        fail("run.track", list(track), f"no particle has the group {unknown[0]!r}; the groups are "
                                       f"{sorted(groups) or 'none (no particles)'}")
    spec = RunSpec(duration, record_interval, field_interval, chunk, track=track, **read_options(t, RunSpec))
    return spec, n_steps, record_every, field_every


# ------------------------------------------------------------------------------ velocity scale
def settling_speed(diameter: float, particle_density: float, fluid_density: float, viscosity: float,
                   gravity: float) -> float:
    """Terminal settling speed (m/s) of a sphere of `diameter` (m) under |gravity| (m/s²).

    Balance (π/6)d³|ρ_p − ρ|g = C_D (ρ/2)u² (π/4)d² with Schiller–Naumann C_D = 24/Re (1 + 0.15 Re^0.687),
    solved as Re φ(Re) = Ga²/18 (`jaxbed.reference.settling_reynolds`, unbounded), u = Re ν/d.
    """
    g_net = abs(particle_density - fluid_density) / fluid_density * abs(gravity)
    if g_net == 0.0:
        return 0.0
    galileo = math.sqrt(g_net * diameter**3) / viscosity
    return settling_reynolds(galileo) * viscosity / diameter


def _norm(v) -> float:
    return math.sqrt(sum(c * c for c in v))


def _velocity_scale(fluid, particles, size, boundaries, walls, duration, warnings) -> tuple[float, str]:
    """Largest expected speed (m/s) and where it comes from (see module docs of the brief rules)."""
    init = fluid.initial
    found = [(abs(init.amplitude) + _norm(init.velocity),
              f"fluid.initial (|amplitude| {abs(init.amplitude):g} + |velocity| {_norm(init.velocity):g} m/s)")]
    found += [(_norm(v), f"domain.wall_velocity.{side}") for side, v in walls.items()]
    g = _norm(fluid.gravity)
    for i, p in enumerate(particles):
        found.append((_norm(p.velocity), f"particle[{i}].velocity"))
        reach = 0.5 * (p.diameter if p.shape == "sphere" else math.hypot(p.diameter, p.length))
        found.append((_norm(p.omega) * reach, f"particle[{i}].omega (surface speed)"))
        if fluid.enabled and g > 0 and not p.fixed:
            d_eq = (6.0 * p.volume / math.pi) ** (1.0 / 3.0)
            found.append((settling_speed(d_eq, p.density, fluid.density, fluid.viscosity, g),
                          f"particle[{i}] settling speed (Schiller-Naumann)"))
    gb = _norm(fluid.body_force)
    if fluid.enabled and gb > 0:
        no_slip = [k for k, a in enumerate(AXES) if boundaries[a] == "no_slip"]
        if no_slip:
            across = [k for k in no_slip if abs(fluid.body_force[k]) <= 1e-12 * gb] or no_slip
            gap = min(size[k] for k in across)
            u = min(gb * gap**2 / (8.0 * fluid.viscosity), gb * duration)
            found.append((u, f"fluid.body_force (Poiseuille g H^2/(8 nu), H = {gap:g} m, capped at g*duration)"))
        else:
            warnings.append(f"fluid.body_force = {format_value(list(fluid.body_force))} acts with no no_slip wall: "
                            f"the flow accelerates without bound; Mach estimated from |g| * run.duration")
            found.append((gb * duration, "fluid.body_force (|g| * duration, no no_slip wall)"))
    return max(found, key=lambda item: item[0]) if max(s for s, _ in found) > 0 else (0.0, "nothing (fluid at rest)")


# ------------------------------------------------------------------------------ resolution
def image_contact_angle(length: float, diameter: float, period: float) -> float | None:
    """Smallest angle Ψ (deg) between a cylinder's axis and the plane normal to a periodic axis of period L
    at which the cylinder ℓ × d spans that period, ℓ sin Ψ + d cos Ψ ≥ L, i.e. touches its own image; None
    if it never does. Example: the paper's ℓ_a = 8 d_b, d_a = 2 d_b, upright in its smallest lateral box
    L = 8 d_b, leaning 61.9° from the vertical."""
    reach = math.hypot(length, diameter)  # the widest projection, at Ψ = atan(ℓ/d)
    if reach < period:
        return None
    return max(0.0, math.degrees(math.asin(period / reach) - math.atan2(diameter, length)))


def _periodic_image_warnings(particles, size, boundaries, reach: float) -> list[str]:
    """A free cylinder that can reach its own image across a periodic axis (contacts with one's own image
    are not modelled, and the solid fraction sees only the part within half a period of the centre), or
    touch one neighbour through two of its periodic images at once (the contact model sees the nearer
    one only). Both happen past a lean angle from `image_contact_angle`: the second with the period less
    the neighbour's widest extent w and twice the interaction range δ_d (`reach`, m), ℓ sin Ψ + d cos Ψ
    + w + 2δ_d ≥ L."""
    out = []
    widths = [p.diameter if p.shape != "cylinder" else math.hypot(p.length, p.diameter) for p in particles]
    order = sorted(range(len(widths)), key=widths.__getitem__)[-2:]  # the two widest bodies
    widest_other = lambda i: next((widths[j] for j in reversed(order) if j != i), 0.0)  # noqa: E731
    plane_of = {"x": "y–z", "y": "x–z", "z": "x–y"}
    for axis, period in zip("xyz", size):
        if boundaries[axis] != "periodic":
            continue
        own = pair = None
        for i, p in enumerate(particles):
            if p.shape != "cylinder" or p.fixed:
                continue
            angle = image_contact_angle(p.length, p.diameter, period)
            if own is None and angle is not None:
                own = (f"particle[{i}]: a cylinder of length {p.length:g} m and diameter {p.diameter:g} m spans "
                       f"the periodic {axis} extent {period:g} m, touching its own image (not modelled), once its "
                       f"axis leans more than {angle:.1f}° out of the {plane_of[axis]} plane")
            w = widest_other(i)
            angle = image_contact_angle(p.length, p.diameter, period - w - 2.0 * reach) if w > 0 else None
            if pair is None and angle is not None:
                pair = (f"particle[{i}]: a cylinder of length {p.length:g} m and diameter {p.diameter:g} m can touch "
                        f"a neighbour {w:g} m wide through two of its periodic {axis} images at once (the contact "
                        f"model sees the nearer one only), once its axis leans more than {angle:.1f}° out of the "
                        f"{plane_of[axis]} plane")
        out += [line for line in (own, pair) if line is not None]  # one line of each kind per axis
    return out


OVERLAP_TOLERANCE = 0.3
"""Largest initial overlap accepted between two bodies, in units of the smaller one's diameter. A bed at rest
overlaps by a few δ₀ at the paper's stiffness in units of d_b (≈ 0.01–0.03 d_b), but the paper's 4850-sphere bed
settled at 6 cells per d_b with the stiffness in lattice units (`stiffness_scaling = "lattice"`) presses its
lowest free spheres 0.21 d_b into the fixed layer; coincident or half-overlapping bodies are refused."""


def _check_placement(particles, size, boundaries) -> None:
    """Refuse a body at least as wide as a periodic period it spans (it would touch itself), and two bodies
    that overlap by more than `OVERLAP_TOLERANCE` of the smaller diameter: spheres by their exact distance,
    pairs with a cylinder when even their inscribed spheres (radius min(d, ℓ)/2) overlap that much (minimum
    image on periodic axes)."""
    if not particles:
        return
    periodic = np.array([boundaries[a] == "periodic" for a in AXES])
    period = np.asarray(size, float)
    for i, p in enumerate(particles):
        extent = p.diameter if p.shape != "cylinder" else min(p.diameter, p.length)
        for axis, per, length in zip(AXES, periodic, period):
            if per and extent >= length:
                fail(f"particle[{i}].diameter", p.diameter, f"the body is at least as wide as the periodic {axis} "
                                                            f"extent {length:g} m: it would touch its own image")
    x = np.array([p.position for p in particles], float)
    inner = np.array([0.5 * (p.diameter if p.shape != "cylinder" else min(p.diameter, p.length)) for p in particles])
    sphere = np.array([p.shape != "cylinder" for p in particles])
    for start in range(0, len(x), 512):  # rows in blocks: 512 × N distances at a time
        rows = slice(start, start + 512)
        d = x[None, :, :] - x[rows, None, :]
        d = np.where(periodic, d - period * np.round(d / period), d)
        overlap = inner[rows, None] + inner[None, :] - np.sqrt(np.sum(d * d, axis=-1))
        limit = OVERLAP_TOLERANCE * 2.0 * np.minimum(inner[rows, None], inner[None, :])
        bad = (overlap > limit) & (np.arange(len(x))[None, :] > np.arange(len(x))[rows, None])
        if bad.any():
            a, b = (int(v) for v in np.argwhere(bad)[0])
            a += start
            kind = "spheres" if sphere[a] and sphere[b] else "bodies (their inscribed spheres)"
            fail(f"particle[{b}].position", list(particles[b].position),
                 f"the {kind} particle[{a}] and particle[{b}] overlap by {overlap[a - start, b]:.3g} m, more than "
                 f"{OVERLAP_TOLERANCE:g} of the smaller diameter; move them apart")


def resolve_scene(data: dict, default_name: str = "scene") -> Scene:
    """Validate a scene dict (after overrides) and resolve it; raises SceneError.

    A scenario scene (`scenario = "derksen"`, `Scenario`) is built into its generic scene by its
    plug-in first — for derksen the bed included (minutes at full size the first time, then cached)."""
    plugin = _scenario(data)
    if plugin is not None:
        return plugin.resolve(plugin.read(data, default_name))
    top = Table(data, "", TOP_KEYS)
    scenario = top.string("scenario", "generic")
    origin = top.string("origin", "")
    if origin and not re.fullmatch(SCENARIO_NAME, origin):
        fail("origin", origin, "the name of the scenario plug-in that produced the scene: lower-case letters, digits "
                               "and _")
    name, description = top.string("name", default_name), top.string("description", "")
    size, boundaries, walls = _domain(data)
    fluid = _fluid(data)
    plist = data.get("particle", [])
    if not isinstance(plist, list):
        fail("particle", plist, "expected an array of tables [[particle]]")
    particles = tuple(_particle(i, p, size, boundaries) for i, p in enumerate(plist))
    _check_placement(particles, size, boundaries)
    contact = _contact(data, {p.group for p in particles})
    numerics, units = _numerics(data, fluid, particles)
    shape = _grid(size, numerics)
    for axis, cells in zip(AXES, shape):
        if boundaries[axis] != "periodic" and cells < 2:
            fail("domain.size", list(size), f"along {axis} the {boundaries[axis]} walls enclose {cells} cell; walls "
                                            "need at least 2 cells between them (or make the axis periodic)")
    warnings: list[str] = []
    run, n_steps, record_every, field_every = _run(data, units.dt, warnings, {p.group for p in particles})
    if numerics.velocity_scale is not None:
        velocity, source = numerics.velocity_scale, "numerics.velocity_scale"
    else:
        velocity, source = _velocity_scale(fluid, particles, size, boundaries, walls, run.duration, warnings)
    mach = units.mach(velocity)
    tau = numerics.tau
    if fluid.enabled:
        if mach > numerics.mach_limit:
            raise SceneError(
                f"predicted Mach {mach:.4g} exceeds numerics.mach_limit = {numerics.mach_limit:g}: velocity scale "
                f"{velocity:.4g} m/s from {source} is {units.velocity_to_lattice(velocity):.4g} in lattice units "
                f"(dx = {units.dx:.6g} m, dt = {units.dt:.6g} s, tau = {tau:.6g}); lower the speed, lower tau "
                f"(or dt), or refine dx")
        if mach > numerics.mach_warn:
            warnings.append(f"predicted Mach {mach:.4g} > numerics.mach_warn = {numerics.mach_warn:g} (velocity "
                            f"scale {velocity:.4g} m/s from {source}); compressibility errors grow as Mach^2")
        if numerics.collision == "bgk" and tau < 0.51:
            warnings.append(f"numerics.tau = {tau:.6g} < 0.51 with numerics.collision = 'bgk' is prone to "
                            f"instability; use collision = \"regularized\" (or 'trt')")
        kind = fluid.initial.kind
        if kind == "taylor_green" and (boundaries["x"] != "periodic" or boundaries["y"] != "periodic"):
            warnings.append("fluid.initial.kind = 'taylor_green' is periodic in x and y but the boundaries are not")
        if kind == "shear_wave" and boundaries["z"] != "periodic":
            warnings.append("fluid.initial.kind = 'shear_wave' is periodic in z but domain.boundaries.z is not")
    if particles and (dmin := min(p.diameter for p in particles)) / numerics.dx < 4:
        warnings.append(f"smallest particle diameter {dmin:g} m is only {dmin / numerics.dx:.3g} cells (< 4)")
    reach = ((contact.lubrication_range if contact.lubrication else contact.spring_range) * numerics.dx
             if contact.enabled else 0.0)  # δ_d (m), how far apart two bodies interact
    warnings += _periodic_image_warnings(particles, size, boundaries, reach)
    scene = Scene(
        name=name, description=description, scenario=scenario, domain_size=size, boundaries=boundaries,
        wall_velocity=walls, fluid=fluid, numerics=numerics, particles=particles, contact=contact, run=run,
        units=units, shape=shape, tau=tau, nu_lattice=None if tau is None else (tau - 0.5) / 3.0,
        n_steps=n_steps, record_every=record_every, field_every=field_every, velocity_scale=velocity,
        velocity_source=source, mach=mach, warnings=tuple(warnings), origin=origin, raw=data)

    if contact.enabled and particles:
        scene.contact_stiffness()  # the weight rule needs a net weight: refused here, not after building
    return dataclasses.replace(scene, warnings=scene.warnings + stability_limits.check(scene))
