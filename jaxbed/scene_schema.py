"""Building blocks of the scene schema: the resolved section dataclasses, checked readers for
TOML tables (each failure a `SceneError` naming the dotted field, the value and the valid range),
and a small TOML writer (the standard library can only read TOML).

A key that takes one number, integer, boolean or choice is declared once, as an `option` field of its
section's dataclass (default, kind, range, unit); `read_options` reads and checks every such field of a
section, and `option_names` gives the section's keys (docs/extending.md, "A scene option").

All quantities are SI: lengths m, times s, velocities m/s, densities kg/m³, viscosity m²/s.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, fields
from typing import Any, NoReturn

from .config import SOLID_FRACTION_SAMPLES
from .ibm.forcing import IBM_OVERLAP_LIMIT
from .ibm.markers import MARKER_RETRACTION

Vec3 = tuple[float, float, float]


class SceneError(ValueError):
    """Invalid scene input; the message names the field, the bad value and the valid range/options."""


# ------------------------------------------------------------------------------ declared options
@dataclass(frozen=True)
class Option:
    """How one scene key is read and checked (`read_options`): the reader `kind` ("number", "integer",
    "boolean" or "choice"), the bounds gt/ge/lt/le, the `unit` of a number, the `choices` of a choice."""

    kind: str = "number"
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    unit: str = ""
    choices: tuple[str, ...] = ()


def option(default, kind: str = "number", *, gt=None, ge=None, lt=None, le=None, unit: str = "", choices=()):
    """A field of a section's spec that is also a key of its scene table, declared once: the field's default is
    the key's, and `read_options` reads and checks it (its kind, range, unit, options) for the scene reader, the
    error messages and the generated scene-file reference alike."""
    if kind not in ("number", "integer", "boolean", "choice"):
        raise ValueError(f"option kind {kind!r}")
    return field(default=default, metadata={"option": Option(kind, gt, ge, lt, le, unit, tuple(choices))})


def option_names(spec_cls) -> tuple[str, ...]:
    """The scene keys declared as `option` fields of a spec dataclass, in declaration order."""
    return tuple(f.name for f in fields(spec_cls) if "option" in f.metadata)


# ------------------------------------------------------------------------------ resolved sections
LATTICE_Q = {"D3Q19": 19, "D3Q27": 27}
"""The velocity sets of numerics.lattice and their populations per node."""
MARKER_SPACING_RANGE = (0.2, 1.5)
"""Valid marker spacings (cells), for the scene and for each particle group."""
SOLID_FRACTION_SAMPLES_RANGE = (2, 8)
"""Valid solid-fraction sub-samples per cell axis; the smoothing width 1/n_sub must be <= 1/2."""


@dataclass(frozen=True)
class FluidInitial:
    """Initial fluid velocity: `kind` in rest | uniform | taylor_green | shear_wave, amplitude A (m/s),
    background `velocity` (m/s). taylor_green: u_x = A sin(2πx/Lx) cos(2πy/Ly), u_y from continuity;
    shear_wave: u_x = A sin(2πz/Lz); both plus the background velocity."""

    kind: str = "rest"
    amplitude: float = 0.0
    velocity: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FluidSpec:
    """Fluid density (kg/m³), kinematic viscosity (m²/s), gravity on particles and body-force
    acceleration on the fluid (m/s²)."""

    enabled: bool
    density: float
    viscosity: float
    gravity: Vec3
    body_force: Vec3
    initial: FluidInitial


@dataclass(frozen=True)
class NumericsSpec:
    """Resolved numerics. `dx` (m), `dt` (s) and `tau` are always set; `cells_per_diameter` is the
    given resolution spec (None when `dx` was given) and `time_step_from` says which of "tau"/"dt"
    the scene gave (the other one is derived). `tau` is None for a dry run (no fluid).
    `velocity_scale` (m/s), when given, is the expected largest speed and replaces the automatic
    estimate of the Mach prediction (scenario builders that know their flow set it).
    `virtual_mass` is C_V of the light-particle stabilisation (`config.ParticleConfig`; 0 = off).
    `ibm_overlap_limit` is θ of the direct forcing where marker shells overlap (`ibm.forcing`; 0 = off),
    applied in scenes of two or more particles. `solid_fraction_samples` is n_sub, the sub-samples per
    cell axis of the particles' solid fractions (`particles.solid_fraction`). `groups` maps a particle
    group to its own `marker_spacing` and/or `solid_fraction_samples` (a dense bed may take coarser
    markers and fewer sub-samples than the intruder); `marker_spacing_of`/`solid_fraction_samples_of`
    resolve them."""

    dx: float
    dt: float
    tau: float | None
    cells_per_diameter: float | None
    time_step_from: str
    lattice: str = option("D3Q19", "choice", choices=tuple(LATTICE_Q))
    collision: str = option("regularized", "choice", choices=("bgk", "trt", "regularized"))
    trt_magic: float = option(3 / 16, gt=0)
    precision: str = option("float32", "choice", choices=("float32", "float64"))
    ibm_kernel: str = option("roma3", "choice", choices=("2point", "roma3", "peskin4"))
    ibm_iterations: int = option(1, "integer", ge=1)
    ibm_overlap_limit: float = option(IBM_OVERLAP_LIMIT, ge=0.0, lt=1.0)
    marker_spacing: float = option(0.6, ge=MARKER_SPACING_RANGE[0], le=MARKER_SPACING_RANGE[1], unit="cells")
    marker_retraction: float = option(MARKER_RETRACTION, ge=0.0, le=1.5, unit="cells")
    mach_limit: float = option(0.3, gt=0)
    mach_warn: float = option(0.15, gt=0)  # and <= mach_limit (`scene._numerics`)
    velocity_scale: float | None = option(None, gt=0, unit="m/s")
    virtual_mass: float = option(0.0, ge=0.0, le=2.0)
    solid_fraction_samples: int = option(SOLID_FRACTION_SAMPLES, "integer", ge=SOLID_FRACTION_SAMPLES_RANGE[0],
                                         le=SOLID_FRACTION_SAMPLES_RANGE[1])
    groups: dict = field(default_factory=dict)

    def marker_spacing_of(self, group: str) -> float:
        """Marker spacing (cells) of the particles of `group`."""
        return self.groups.get(group, {}).get("marker_spacing", self.marker_spacing)

    def solid_fraction_samples_of(self, group: str) -> int:
        """Solid-fraction sub-samples per cell axis of the particles of `group`."""
        return self.groups.get(group, {}).get("solid_fraction_samples", self.solid_fraction_samples)


@dataclass(frozen=True)
class ParticleSpec:
    """One rigid particle: diameter/length (m), density (kg/m³), centre position (m), orientation
    as a unit quaternion (w, x, y, z) taking the body z axis (cylinder axis) to the world frame,
    velocity (m/s), angular velocity omega (rad/s)."""

    shape: str
    diameter: float
    length: float | None
    density: float
    position: Vec3
    orientation: tuple[float, float, float, float]
    velocity: Vec3
    omega: Vec3
    fixed: bool
    group: str

    @property
    def volume(self) -> float:
        """Particle volume (m³)."""
        if self.shape == "sphere":
            return math.pi / 6.0 * self.diameter**3
        return math.pi / 4.0 * self.diameter**2 * self.length

    @property
    def axis(self) -> Vec3:
        """Unit vector of the body z axis (cylinder axis) in the world frame."""
        w, x, y, z = self.orientation
        return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


CONTACT_MODES = ("analytic", "marker_pair")
"""Values of contact.mode (`jaxbed.contacts.assemble.MODES`)."""
CONTACT_PAIRINGS = ("all", "nearest")
"""Values of contact.pairing (`jaxbed.contacts.marker_pairs.PAIRINGS`)."""


@dataclass(frozen=True)
class ContactSpec:
    """Contact model: `enabled` (default: whether the scene has a [contact] table), Coulomb friction μ
    for every pair, per-group-pair overrides keyed "a-b" (symmetric; "wall" is the domain walls),
    lubrication on/off, normal stiffness in N/m or "weight_rule" (docs/design.md §1) with its prefactor choice
    "text" (the net weight of the particle's own volume: π/6 d³ a sphere, π/4 d²ℓ a cylinder) or "formula"
    ((2/3) d_e³, d_e the volume-equivalent diameter), a factor on either k (default 1); spring range δ₀ and
    lubrication range δ_d (cells), the neighbour-list skin (cells), velocity damping for dry runs (1/s), the Coulomb smoothing width
    (0 = the paper's hard switch) and the smoothing width of the spring onset (cells; 0 = hard), and the
    coefficient of restitution e of a normal dashpot (1, the paper's: none; analytic mode only).
    `mode`: "analytic" (one contact per body pair at the exact closest points) or "marker_pair" (the paper's
    Eqs. 1–3 between surface markers, `jaxbed.contacts.marker_pairs`), with its `pairing` ("all" | "nearest"),
    lateral range λ (cells) and markers kept per body pair (0: derived from the templates)."""

    enabled: bool = False
    friction: float = option(0.25, ge=0)
    friction_pairs: dict[str, float] = field(default_factory=dict)
    lubrication: bool = option(True, "boolean")
    stiffness: float | str = "weight_rule"
    stiffness_rule_prefactor: str = option("text", "choice", choices=("text", "formula"))
    spring_range: float = option(0.1, gt=0, unit="cells")
    lubrication_range: float = option(1.0, gt=0, unit="cells")  # and >= spring_range (`scene._contact`)
    skin: float = option(1.0, gt=0, unit="cells")
    damping: float = option(0.0, ge=0, unit="1/s")
    friction_width: float = option(0.0, ge=0, le=1)
    contact_width: float = option(0.0, ge=0, unit="cells")  # and <= spring_range / 2 (`scene._contact`)
    restitution: float = option(1.0, gt=0, le=1)  # < 1 in the analytic mode only (`scene._contact`)
    stiffness_factor: float = option(1.0, gt=0)
    mode: str = option("analytic", "choice", choices=CONTACT_MODES)
    pairing: str = option("all", "choice", choices=CONTACT_PAIRINGS)
    lateral_range: float = option(1.0, gt=0, unit="cells")
    markers_per_pair: int = option(0, "integer", ge=0)

    def friction_between(self, group_a: str, group_b: str) -> float:
        """μ for a pair of groups (order does not matter)."""
        for key in (f"{group_a}-{group_b}", f"{group_b}-{group_a}"):
            if key in self.friction_pairs:
                return self.friction_pairs[key]
        return self.friction


@dataclass(frozen=True)
class RunSpec:
    """Run length and output: duration, record and field intervals (s), steps per jitted chunk
    (a whole number of records and field snapshots), restart checkpoint (and how often, in seconds of wall
    time, it is rewritten while the run goes on), allowed relative mass drift, and the particle groups whose
    pose, velocity and nearest surface gap are written every step (`track`)."""

    duration: float
    record_interval: float
    field_interval: float | None
    chunk_steps: int
    checkpoint: bool = option(False, "boolean")
    checkpoint_interval: float = option(600.0, gt=0, unit="s")
    max_mass_drift: float = option(1e-4, gt=0)
    track: tuple[str, ...] = ()


# ------------------------------------------------------------------------------ checked readers
MISSING = object()


def format_value(value: Any) -> str:
    """A value as it would be written in TOML (for messages)."""
    try:
        return toml_value(value)
    except (TypeError, ValueError):
        return repr(value)


def fail(field: str, value: Any, reason: str) -> NoReturn:
    raise SceneError(f"{field} = {format_value(value)} is invalid: {reason}")


def _range_text(gt, ge, lt, le, unit) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    return " and ".join(parts) + (f" {unit}" if unit else "")


def type_name(value) -> str:
    """How a TOML value's type reads in a message."""
    names = {bool: "a boolean", str: "a string", int: "an integer", float: "a float", list: "an array",
             dict: "a table"}
    return names.get(type(value), type(value).__name__)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class Recorder:
    """What the readers of a scene asked for, for the generated scene-file reference (`scene_reference`):
    `tables` maps a table's dotted path to its valid keys, `keys` maps (path, key) to (kind, first default,
    valid range or options, unit), `defaults` (path, key) to every distinct default a reader passed (more than
    one: the default depends on the scene). Install one with `recording()`; readers note into it while it is
    active."""

    active: Recorder | None = None

    def __init__(self):
        self.tables: dict[str, tuple[str, ...]] = {}
        self.keys: dict[tuple[str, str], tuple[str, Any, str, str]] = {}
        self.defaults: dict[tuple[str, str], list] = {}

    def table(self, path, valid):
        self.tables.setdefault(path, tuple(valid))

    def note(self, path, key, kind, default, valid="", unit=""):
        default = None if default is MISSING else default
        self.keys.setdefault((path, key), (kind, default, valid, unit))
        seen = self.defaults.setdefault((path, key), [])
        if default not in seen:
            seen.append(default)


class recording:  # noqa: N801 (a context manager used as `with recording() as r:`)
    """`with recording() as r:` — every Table created and every key read inside is noted in `r` (a new
    `Recorder`, or the one given)."""

    def __init__(self, recorder: Recorder | None = None):
        self.recorder = Recorder() if recorder is None else recorder

    def __enter__(self) -> Recorder:
        self.previous, Recorder.active = Recorder.active, self.recorder
        return self.recorder

    def __exit__(self, *exc):
        Recorder.active = self.previous
        return False


class Table:
    """A TOML table at dotted `path` whose keys must be among `valid` (else a SceneError)."""

    def __init__(self, data: Any, path: str, valid: tuple[str, ...]):
        if Recorder.active is not None:
            Recorder.active.table(path, valid)
        if not isinstance(data, dict):
            fail(path, data, f"expected a table with keys {', '.join(valid)}")
        for key in data:
            if key not in valid:
                raise SceneError(
                    f"unknown key {self._join(path, key)} = {format_value(data[key])}: "
                    f"valid keys {'in [' + path + ']' if path else 'at top level'} are {', '.join(valid)}"
                )
        self.data, self.path = data, path

    @staticmethod
    def _join(path: str, key: str) -> str:
        return f"{path}.{key}" if path else key

    def field(self, key: str) -> str:
        return self._join(self.path, key)

    def has(self, key: str) -> bool:
        return key in self.data

    def _note(self, key, kind, default, valid="", unit=""):
        if Recorder.active is not None:
            Recorder.active.note(self.path, key, kind, default, valid, unit)

    def _get(self, key, default):
        if key in self.data:
            return self.data[key]
        if default is MISSING:
            raise SceneError(f"{self.field(key)} is required but missing")
        return default

    def number(self, key, default=MISSING, *, gt=None, ge=None, lt=None, le=None, unit="") -> float | None:
        self._note(key, "number", default, _range_text(gt, ge, lt, le, ""), unit)
        value = self._get(key, default)
        if value is None or key not in self.data:
            return None if value is None else float(value)
        expected = f"a number{' (' + unit + ')' if unit else ''}"
        if not _is_number(value):
            fail(self.field(key), value, f"expected {expected}, got {type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            fail(self.field(key), value, f"{key} must be a finite number")
        ok = (gt is None or value > gt) and (ge is None or value >= ge)
        ok = ok and (lt is None or value < lt) and (le is None or value <= le)
        if not ok:
            fail(self.field(key), value, f"{key} must be {_range_text(gt, ge, lt, le, unit)}".rstrip())
        return value

    def integer(self, key, default=MISSING, *, ge=None, le=None) -> int | None:
        self._note(key, "integer", default, _range_text(None, ge, None, le, ""))
        value = self._get(key, default)
        if value is None or key not in self.data:
            return value
        if not isinstance(value, int) or isinstance(value, bool):
            fail(self.field(key), value, f"expected an integer, got {type_name(value)}")
        if (ge is not None and value < ge) or (le is not None and value > le):
            fail(self.field(key), value, f"{key} must be an integer {_range_text(None, ge, None, le, '')}".rstrip())
        return value

    def boolean(self, key, default=MISSING) -> bool:
        self._note(key, "boolean", default)
        value = self._get(key, default)
        if not isinstance(value, bool):
            fail(self.field(key), value, "expected true or false")
        return value

    def string(self, key, default=MISSING) -> str:
        self._note(key, "string", default)
        value = self._get(key, default)
        if not isinstance(value, str):
            fail(self.field(key), value, f"expected a string, got {type_name(value)}")
        return value

    def strings(self, key, default=MISSING) -> tuple[str, ...]:
        self._note(key, "list of strings", default)
        value = self._get(key, default)
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            fail(self.field(key), value, "expected a list of strings")
        return tuple(value)

    def choice(self, key, options: tuple[str, ...], default=MISSING) -> str:
        self._note(key, "choice", default, ", ".join(f'"{o}"' for o in options))
        value = self._get(key, default)
        if value not in options or not isinstance(value, str):
            fail(self.field(key), value, f"valid options are {', '.join(map(repr, options))}")
        return value

    def vector(self, key, default=MISSING, *, n=3, unit="") -> tuple[float, ...]:
        self._note(key, f"{n} numbers", default, "", unit)
        value = self._get(key, default)
        if not isinstance(value, (list, tuple)) or len(value) != n or not all(map(_is_number, value)):
            fail(self.field(key), value, f"expected a list of {n} numbers{' (' + unit + ')' if unit else ''}")
        if not all(math.isfinite(v) for v in value):
            fail(self.field(key), value, "components must be finite")
        return tuple(float(v) for v in value)

    def table(self, key, valid: tuple[str, ...]) -> "Table":
        return Table(self.data.get(key, {}), self.field(key), valid)


def read_options(t: Table, spec_cls, skip: tuple[str, ...] = (), **defaults) -> dict[str, Any]:
    """{name: value} of every `option` field of `spec_cls` (but those in `skip`) read from table `t` with the
    declared kind, range and unit; `defaults` replaces a declared default where it depends on the scene."""
    out = {}
    for f in fields(spec_cls):
        o = f.metadata.get("option")
        if o is None or f.name in skip:
            continue
        default = defaults.get(f.name, f.default)
        if o.kind == "number":
            out[f.name] = t.number(f.name, default, gt=o.gt, ge=o.ge, lt=o.lt, le=o.le, unit=o.unit)
        elif o.kind == "integer":
            out[f.name] = t.integer(f.name, default, ge=o.ge, le=o.le)
        elif o.kind == "boolean":
            out[f.name] = t.boolean(f.name, default)
        else:
            out[f.name] = t.choice(f.name, o.choices, default)
    return out


# ------------------------------------------------------------------------------ TOML writer
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else toml_string(key)


def toml_string(text: str) -> str:
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(value: Any) -> str:
    """One TOML value: bool, int, float, str, list (inline array) or dict (inline table)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _emit(lines: list[str], table: dict, prefix: tuple[str, ...], header: str | None):
    if header is not None:
        lines.append("")
        lines.append(header)
    nested = []
    for key, value in table.items():
        if value is None:
            continue
        if isinstance(value, dict) or _is_table_array(value):
            nested.append((key, value))
        else:
            lines.append(f"{toml_key(key)} = {toml_value(value)}")
    for key, value in nested:
        path = prefix + (key,)
        dotted = ".".join(toml_key(k) for k in path)
        if isinstance(value, dict):
            _emit(lines, value, path, f"[{dotted}]")
        else:
            for item in value:
                _emit(lines, item, path, f"[[{dotted}]]")


def dumps(data: dict, header_comment: str = "") -> str:
    """TOML text for a nested dict (None values are skipped); `header_comment` lines become # comments."""
    lines = [f"# {line}".rstrip() for line in header_comment.splitlines()]
    _emit(lines, data, (), None)
    return "\n".join(lines).lstrip("\n") + "\n"
