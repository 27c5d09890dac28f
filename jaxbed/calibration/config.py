"""`jaxbed calibrate CONFIG.toml`: a calibration described in a TOML file.

```toml
[parameters]                                  # what to fit, start values, bounds (see parameters.py)
mu_bb = { initial = 0.45, lower = 0.0, upper = 1.0 }

[optimiser]
name = "levenberg_marquardt"                  # levenberg_marquardt | gauss_newton | adam | sgd
iterations = 30                               # the most steps (least squares stops earlier by its own rules)
tolerance = 0.0                               # stop once the loss is below it
learning_rate = 0.1                           # adam | sgd: on the unconstrained θ
schedule = "cosine"                           # adam | sgd: cosine (decay to 0 over the iterations) | constant

[gradient]
mode = "auto"                                 # auto (forward while parameters <= residuals, else reverse) | forward | reverse
stored_states = 30                            # reverse (and auto) mode: most checkpoint States held at once (omit: one per step)
batch = false                                 # vmap realizations that share a Config

[output]                                      # paths relative to the calibration file
log = "calibration.csv"
plot = "calibration.png"

[twin]                                        # optional: measurements simulated at these values
values = { mu_bb = 0.25 }

[[target]]                                    # one realization (repeat for more)
scene = "derksen_mini"                        # a built-in name or a scene file (relative to this file)
set = ["run.seed=1"]                          # scene overrides, as with --set
dry = false                                   # true: the same scene without the fluid
depth = 1.2                                   # measured s (d_b) ...
depth_sigma = 0.05                            # ... and its uncertainty
angle = 12.0                                  # measured Ψ∞ (degrees), angle_sigma
curve = "za.csv"                              # measured (z_a − z_bs)/d_b against t (s): two columns
curve_sigma = 0.05
```

With `[twin]`, a target lists what is measured as `observe = ["depth", "angle"]` instead of values.
Every error names the key and the valid values, before anything is built.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import optax

from ..build import build, particle_groups
from ..scene import SceneError, load_scene
from .fitting import (
    FitResult,
    LevenbergMarquardt,
    evaluate_observables,
    fit,
    gauss_newton,
    theta_of,
)
from .gradients import GradientMode, make_mode
from .parameters import FitParameter, friction_pairs
from .report import plot_history
from .targets import make_target
from .twin import dry_scene

TOP = ("parameters", "optimiser", "gradient", "output", "twin", "target")
TARGET_KEYS = ("scene", "set", "dry", "depth", "depth_sigma", "angle", "angle_sigma", "curve", "curve_sigma",
               "observe", "name")
OPTIMISERS = {"levenberg_marquardt": lambda lr: LevenbergMarquardt(), "gauss_newton": lambda lr: gauss_newton(),
              "adam": optax.adam, "sgd": optax.sgd}
"""[optimiser] name → the optimiser (a learning rate, given or not, reaches only the optax ones)."""


def _fail(key, value, reason):
    raise SceneError(f"calibration {key} = {value!r}: {reason}")


def _keys(table: dict, valid, where: str):
    for k in table:
        if k not in valid:
            _fail(f"{where}.{k}" if where else k, table[k], f"unknown key; valid: {', '.join(valid)}")


def _number(table, key, default, where, *, gt=None, ge=None, integer=False):
    v = table.get(key, default)
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and (not integer or float(v).is_integer())
    if not ok or (gt is not None and not v > gt) or (ge is not None and not v >= ge):
        bound = f" > {gt}" if gt is not None else (f" >= {ge}" if ge is not None else "")
        _fail(f"{where}.{key}", v, f"must be {'an integer' if integer else 'a number'}{bound}")
    return int(v) if integer else float(v)


@dataclass
class Calibration:
    """A parsed calibration file: parameters, optimiser settings, gradient mode, targets (not built yet)."""

    parameters: tuple
    optimiser: object
    iterations: int
    tolerance: float
    mode: GradientMode
    batch: bool
    log: Path | None
    plot: Path | None
    twin: dict | None
    targets: list  # dicts of target options
    base: Path


def read_calibration(path) -> Calibration:
    """Parse and validate a calibration file (no scene is built here)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"calibration file {path}: {err}") from None
    _keys(data, TOP, "")
    if not data.get("parameters"):
        _fail("parameters", data.get("parameters"), "give at least one parameter, e.g. mu_bb = {initial = 0.45, "
                                                   "lower = 0.0, upper = 1.0}")
    parameters = []
    for name, spec in data["parameters"].items():
        if not isinstance(spec, dict):
            _fail(f"parameters.{name}", spec, "must be a table {initial, lower, upper}")
        _keys(spec, ("initial", "lower", "upper"), f"parameters.{name}")
        try:
            parameters.append(FitParameter(name, _number(spec, "initial", None, f"parameters.{name}"),
                                           spec.get("lower"), spec.get("upper")))
        except ValueError as err:
            raise SceneError(f"calibration parameters.{name}: {err}") from None
    names = [p.name for p in parameters]
    setters: dict[frozenset, str] = {}  # each friction pair may be set by one fitted parameter only
    for n in names:
        for pair in map(frozenset, friction_pairs(n)):
            if pair in setters:
                a, b = sorted(pair) * (3 - len(pair))
                _fail("parameters", names, f"{setters[pair]} and {n} both set the friction of {a}-{b}; fit one of them")
            setters[pair] = n
    opt = data.get("optimiser", {})
    _keys(opt, ("name", "learning_rate", "schedule", "iterations", "tolerance"), "optimiser")
    name = opt.get("name", "levenberg_marquardt")
    if name not in OPTIMISERS:
        _fail("optimiser.name", name, f"valid: {', '.join(OPTIMISERS)}")
    iterations = _number(opt, "iterations", 30, "optimiser", ge=0, integer=True)
    rate = _number(opt, "learning_rate", 0.1, "optimiser", gt=0)
    schedule = opt.get("schedule", "cosine")
    if schedule not in ("cosine", "constant"):
        _fail("optimiser.schedule", schedule, "valid: cosine, constant")
    lr = optax.cosine_decay_schedule(rate, max(1, iterations)) if schedule == "cosine" else rate
    grad = data.get("gradient", {})
    _keys(grad, ("mode", "stored_states", "batch"), "gradient")
    stored = grad.get("stored_states")
    if stored is not None:
        stored = _number(grad, "stored_states", None, "gradient", ge=1, integer=True)
    try:
        mode = make_mode(grad.get("mode", "auto"), stored)
    except ValueError as err:
        raise SceneError(f"calibration {err}") from None
    out = data.get("output", {})
    _keys(out, ("log", "plot"), "output")
    base = path.parent
    twin = data.get("twin")
    if twin is not None:
        _keys(twin, ("values",), "twin")
        values = twin.get("values", {})
        missing = [p.name for p in parameters if p.name not in values]
        if missing:
            _fail("twin.values", values, f"give a true value for every fitted parameter; missing {missing}")
        twin = {k: float(v) for k, v in values.items()}
    targets = data.get("target", [])
    if not targets:
        _fail("target", targets, "give at least one [[target]] with a scene and a measurement")
    for i, t in enumerate(targets):
        where = f"target[{i}]"
        _keys(t, TARGET_KEYS, where)
        if "scene" not in t:
            _fail(f"{where}.scene", None, "required: a built-in scene name or a scene file")
        measured = [k for k in ("depth", "angle", "curve") if k in t]
        if twin is None and not measured:
            _fail(where, t, "give a measured depth, angle or curve")
        if twin is not None and (measured or not t.get("observe")):
            _fail(f"{where}.observe", t.get("observe"), "with [twin], list what is measured: observe = ['depth']")
        for o in t.get("observe", []):
            if o not in ("depth", "angle"):
                _fail(f"{where}.observe", o, "valid: depth, angle")
    return Calibration(tuple(parameters), OPTIMISERS[name](lr), iterations,
                       _number(opt, "tolerance", 0.0, "optimiser", ge=0), mode, bool(grad.get("batch", False)),
                       base / out["log"] if "log" in out else None, base / out["plot"] if "plot" in out else None,
                       twin, targets, base)


def _scene(t: dict, base: Path):
    source = t["scene"]
    if (base / source).exists():
        source = base / source
    scene = load_scene(source, t.get("set", []))
    if not t.get("dry", False):
        return scene
    data = tomllib.loads(scene.to_toml())
    data.pop("scenario", None)
    return load_scene(dry_scene(data))


def _curve(file, base: Path, dt: float, record_every: int, n_steps: int):
    t, z = np.loadtxt(base / file, delimiter=",", unpack=True, comments="#")
    times = dt * record_every * np.arange(1, n_steps // record_every + 1)
    if times[-1] > t[-1] + 1e-12 or times[0] < t[0] - 1e-12:
        raise SceneError(f"calibration curve {file}: covers t = {t[0]:g} ... {t[-1]:g} s, but the records run "
                         f"{times[0]:g} ... {times[-1]:g} s")
    return np.interp(times, t, z)


def build_targets(cal: Calibration, progress: bool = False) -> list:
    """The Targets of a calibration: scenes built (beds prepared or loaded), measurements attached."""
    targets = []
    for i, t in enumerate(cal.targets):
        scene = _scene(t, cal.base)
        try:  # a stored-States budget too small for this horizon fails before the twin run and the fit
            cal.mode.scan_policy(scene.n_steps)
        except ValueError as err:
            raise SceneError(f"calibration gradient.{err} (target {i}, scene {scene.name!r})") from None
        sim = build(scene)
        groups = particle_groups(scene)
        name = t.get("name", f"{scene.name}[{i}]")
        kw = {k: t[k] for k in ("depth", "depth_sigma", "angle", "angle_sigma", "curve_sigma") if k in t}
        record_every = 0
        if "curve" in t:
            record_every = max(1, round(scene.run.record_interval / scene.units.dt))
            kw["curve"] = _curve(t["curve"], cal.base, scene.units.dt, record_every, scene.n_steps)
        if cal.twin is not None:
            probe = make_target(sim, groups, scene.n_steps, depth=0.0, name=name)
            x = [cal.twin[p.name] for p in cal.parameters]
            true = evaluate_observables(theta_of(cal.parameters, x, probe.config.dtype), probe, cal.parameters)
            kw.update({o: float(true[o]) for o in t["observe"]})
            if progress:
                print(f"  twin {name}: " + ", ".join(f"{o} = {float(true[o]):.4g}" for o in t["observe"]))
        targets.append(make_target(sim, groups, scene.n_steps, record_every=record_every, name=name, **kw))
    return targets


def run_calibration(path, progress: bool = True) -> FitResult:
    """Read, build, fit; write the log and the plot; return the result."""
    cal = read_calibration(path)
    targets = build_targets(cal, progress)
    result = fit(targets, cal.parameters, optimiser=cal.optimiser, iterations=cal.iterations, mode=cal.mode,
                 batch=cal.batch, tolerance=cal.tolerance, log=cal.log, progress=progress)
    if cal.plot is not None:
        plot_history(result, cal.plot)
    return result


__all__ = ["Calibration", "build_targets", "read_calibration", "run_calibration"]
