"""Host driver: runs a scene in jitted chunks, writes the run file, watches the diagnostics.

Between chunks it appends the records to the HDF5 run file and flushes it (so the file is readable
up to the last finished chunk, even after a crash), checks NaN/Inf, Mach and mass drift, updates the
progress bar, and honours Ctrl-C and SIGTERM by stopping cleanly after the current chunk (a second signal: at
once, with the last finished chunk), checkpoint and /results written.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
import tomllib
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import h5py
import jax
import numpy as np
from tqdm.auto import tqdm

from . import diagnostics as diag
from .build import Simulation, build
from .contacts import CapacityOverflow, ChunkAbandoned, initial_contacts, run_chunk, tracked_pair_capacity
from .io import TRACKED_SERIES, RunWriter, check_complete, load_checkpoint, read_run, save_checkpoint
from .rollout import rollout
from .scenarios.analytic import evaluate
from .scene import Scene, SceneError, scenario_of_run
from .step import macroscopic


@dataclass
class RunReport:
    """What a run did. `status` is 'completed', 'paused' (wall-time budget), 'interrupted' (by SIGINT or
    SIGTERM: `signal`) or 'failed' (see `message`)."""

    path: Path
    status: str
    step: int
    n_steps: int
    wall_s: float
    compile_s: float
    message: str = ""
    results: dict = field(default_factory=dict)
    state: object = None
    signal: int | None = None
    checkpoint: Path | None = None
    in_flight: bool = False
    """A second signal left a chunk computing unread: exit the process at once (`os._exit`) rather than
    wait for it at interpreter shutdown; everything is written by then."""

    @property
    def ok(self) -> bool:
        return self.status == "completed"


@partial(jax.jit, static_argnames=("config", "n_records", "save_every", "tracked", "capacity"))
def _chunk(state, params, config, n_records, save_every, tracked=(), capacity=0):
    """One chunk: the records, and with `tracked` bodies (records, their every-step probe)."""
    probe = partial(diag.tracked, bodies=tracked, capacity=capacity) if tracked else None
    return rollout(state, params, config, n_records, save_every, diag.record, probe=probe)


_initial_record = jax.jit(diag.record, static_argnames="config")
_initial_tracked = jax.jit(diag.tracked, static_argnames=("config", "bodies", "capacity"))


def _tracked_capacity(tracked, params, config) -> int:
    """Static capacity of the tracked bodies' pair evaluation (`contacts.tracked_pair_capacity`)."""
    if not tracked or config.contacts is None:
        return 0
    return tracked_pair_capacity(params.particles, tracked, config.contacts)


@dataclass
class Interrupt:
    """What the signal handlers saw: `signal` the first SIGINT/SIGTERM (stop after the chunk in flight),
    `now` a second one (abandon the chunk in flight and stop with the last finished one). Until the run
    file holds its first record (`armed` False) a signal stops at once with KeyboardInterrupt, as usual."""

    signal: int | None = None
    now: threading.Event = field(default_factory=threading.Event)
    armed: bool = False

    def is_set(self) -> bool:
        return self.signal is not None


@contextmanager
def _interrupt_flag():
    """Install SIGINT and SIGTERM handlers recording an `Interrupt` (main thread only); restore them after."""
    seen = Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield seen
        return
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.getsignal(s) for s in signals}

    def handler(signum, frame):
        if not seen.armed:  # building the bed or the first record: nothing to save yet
            raise KeyboardInterrupt
        if seen.is_set():
            seen.now.set()
        else:
            seen.signal = signum

    for s in signals:
        signal.signal(s, handler)
    try:
        yield seen
    finally:
        for s in signals:
            signal.signal(s, previous[s])


def _wait(tree, interrupted: Interrupt, poll_s: float = 0.05) -> bool:
    """Wait for a dispatched computation's outputs in Python, so that a signal handler runs meanwhile;
    False if a second signal asked to stop at once (the computation is then left to finish unread)."""
    leaves = [x for x in jax.tree.leaves(tree) if hasattr(x, "is_ready")]
    while not all(x.is_ready() for x in leaves):
        if interrupted.now.is_set():
            return False
        time.sleep(poll_s)
    return True


SIGNAL_NAMES = {signal.SIGINT: "Ctrl-C (SIGINT)", signal.SIGTERM: "SIGTERM"}


def _fingerprint(scene: Scene) -> str:
    """What a checkpoint must share with the scene it resumes: lattice and time step."""
    n = scene.numerics
    return f"{scene.shape}|{n.lattice}|{n.collision}|{n.precision}|dx={n.dx!r}|dt={n.dt!r}"


def _flat_physics(toml_text: str) -> dict:
    """{dotted key: value} of a resolved scene's TOML without what a resumed run may change: the [run]
    table (duration, records, chunking, ...), the name and the description."""
    out = {}

    def walk(prefix, node):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(f"{prefix}.{k}" if prefix else k, v)
        elif isinstance(node, list) and node and all(isinstance(v, dict) for v in node):
            for i, v in enumerate(node):
                walk(f"{prefix}[{i}]", v)
        else:
            out[prefix] = node

    data = tomllib.loads(toml_text)
    for key in ("run", "name", "description", "origin"):  # `origin` names the plug-in, not a physical input
        data.pop(key, None)
    walk("", data)
    return out


def physics_differences(checkpoint_scene: str, scene_toml: str, limit: int = 8) -> list[str]:
    """The physical inputs in which two resolved scenes (TOML) differ, as 'key: old -> new' lines."""
    old, new = _flat_physics(checkpoint_scene), _flat_physics(scene_toml)
    keys = sorted(k for k in old.keys() | new.keys() if old.get(k) != new.get(k))
    lines = [f"{k}: {old.get(k, '(absent)')!r} -> {new.get(k, '(absent)')!r}" for k in keys[:limit]]
    return lines + ([f"... and {len(keys) - limit} more"] if len(keys) > limit else [])


MARKER_CAPACITIES = ("markers_per_pair", "big_markers", "big_capacity", "active_capacity", "wall_markers")
"""Marker-pair capacities a checkpoint records (the shapes of the marker-pair memory)."""


def _resume_capacity(path, state, params, config):
    """(Config, State template) with the neighbour capacities the checkpoint was written with."""
    if config.contacts is None:
        return config, state

    with h5py.File(path, "r") as f:
        capacity = f.attrs.get("pair_capacity")
        cell_capacity = f.attrs.get("cell_capacity")
        markers = {k: f.attrs[f"marker_{k}"] for k in MARKER_CAPACITIES if f"marker_{k}" in f.attrs}
    if capacity is None:
        return config, state
    grid = dataclasses.replace(config.contacts.grid, capacity=int(capacity), cell_capacity=int(cell_capacity))
    cc = dataclasses.replace(config.contacts, grid=grid)
    if cc.markers is not None and markers:
        markers = {k: tuple(int(x) for x in v) if k == "big_markers" else int(v) for k, v in markers.items()}
        cc = dataclasses.replace(cc, markers=dataclasses.replace(cc.markers, **markers))
    config = dataclasses.replace(config, contacts=cc)
    return config, dataclasses.replace(state, contacts=initial_contacts(state.particles, params.particles,
                                                                         config.contacts))


def measure_compile(scene: Scene) -> dict:
    """Build `scene` (a scenario's bed is prepared or read from its cache) and compile what a run compiles,
    ahead of time and without running it: each distinct chunk of the run and the initial record.

    Returns {"chunks": [(n_records, save_every, seconds), ...], "record_s", "build_s", "total_s"} (seconds
    of wall time on this machine; `total_s` = chunks + record)."""
    t0 = time.perf_counter()
    sim = build(scene)
    config, params, state = sim.config, sim.params, sim.state
    build_s = time.perf_counter() - t0
    tracked = scene.tracked
    capacity = _tracked_capacity(tracked, params, config)
    chunks = []
    for n_records, every in scene.chunk_shapes():
        t = time.perf_counter()
        _chunk.lower(state, params, config=config, n_records=n_records, save_every=every, tracked=tracked,
                     capacity=capacity).compile()
        chunks.append((n_records, every, time.perf_counter() - t))
    t = time.perf_counter()
    _initial_record.lower(state, params, config=config).compile()
    record_s = time.perf_counter() - t
    return {"chunks": chunks, "record_s": record_s, "build_s": build_s,
            "total_s": sum(c[2] for c in chunks) + record_s}


def _checkpoint_meta(scene: Scene, step: int, mass_excess0: float, config) -> dict:
    """What a restart file records besides the state: the scene (its fingerprint and TOML), the step, the
    initial mass excess, and the neighbour-list capacities the state's contact memory was sized with."""
    meta = {"fingerprint": _fingerprint(scene), "step": step, "mass_excess0": mass_excess0, "scene": scene.to_toml()}
    if config.contacts is not None:
        meta.update(pair_capacity=config.contacts.grid.capacity, cell_capacity=config.contacts.grid.cell_capacity)
        if config.contacts.markers is not None:
            meta.update({f"marker_{k}": getattr(config.contacts.markers, k) for k in MARKER_CAPACITIES})
    return meta


def _earlier_records(out: Path, start: int, scene: Scene, shape, tracked) -> dict | None:
    """The records of `out` up to step `start`, when `out` is the run file of this run's part before the
    checkpoint it resumes from: the same physics (only [run] may differ), lattice, Δt, particles and
    diagnostics, and a record at exactly step `start` (every checkpoint step ends a chunk, so the earlier part has
    one). Else None, and the resumed part is written to `out` alone (a run in several files:
    `jaxbed.io.read_segments`). The tracked series are kept only for the same tracked bodies. A backup left by a
    continuation that was killed before its first chunk (`<out>-before-resume`) is read instead of `out`."""
    backup = _resume_backup(out)
    source = backup if backup.exists() else out
    if not source.exists():
        return None
    try:
        run = read_run(source)
        attrs, times = run["attrs"], np.asarray(run["time"])
        dt = scene.units.dt
        same = (np.isclose(float(attrs.get("dt", np.nan)), dt, rtol=1e-12, atol=0.0)
                and list(np.asarray(attrs.get("shape", ()))) == list(shape)
                and not physics_differences(str(attrs.get("scene", "")), scene.to_toml())
                and set(diag.NAMES) <= set(run["diagnostics"])
                and (run["series_particles"] is None) == (len(scene.particles) == 0)
                and (run["series_particles"] is None
                     or np.shape(run["series_particles"]["position"])[1] == len(scene.particles))
                and np.any(np.abs(times - start * dt) <= 0.25 * dt))
    except (OSError, ValueError, KeyError, tomllib.TOMLDecodeError):
        same = False
    if not same:
        print(f"jaxbed: {source} is not this run's file up to step {start}; {out} is replaced by the resumed part",
              file=sys.stderr, flush=True)
        return None
    upto = start * dt + 0.5 * dt
    keep = times <= upto
    previous = run["tracked"]
    kept_tracked = None
    if previous is not None and list(np.asarray(previous["index"])) == list(tracked):
        on = np.asarray(previous["time"]) <= upto
        kept_tracked = {k: np.asarray(previous[k])[on] for k in ("time", *TRACKED_SERIES)}
    fields = run["fields"]
    if fields is not None:
        on = np.asarray(fields["time"]) <= upto
        fields = {"time": np.asarray(fields["time"])[on], "velocity": np.asarray(fields["velocity"])[on]}
    return {"start_step": int(attrs.get("start_step", 0)), "time": times[keep],
            "diagnostics": {k: np.asarray(run["diagnostics"][k])[keep] for k in diag.NAMES},
            "particles": None if run["series_particles"] is None else
            {k: np.asarray(v)[keep] for k, v in run["series_particles"].items()},
            "tracked": kept_tracked, "fields": fields, "source": source,
            "wall_s": float(run["results"].get("wall_s", 0.0)) + float(run["results"].get("wall_s_earlier", 0.0))}


def _resume_backup(out: Path) -> Path:
    """Where a run file continued by `--resume` is kept until the continuation has written its first chunk."""
    return out.with_name(f"{out.stem}-before-resume{out.suffix}")


def _write_earlier(writer: RunWriter, earlier: dict, history: dict) -> None:
    """Write the earlier part's records (`_earlier_records`) to the new run file, and into the `history`
    the run's results are evaluated on."""
    writer.append_series(earlier["time"], earlier["diagnostics"], earlier["particles"])
    for name, values in (("time", earlier["time"]), *earlier["diagnostics"].items()):
        if name in history:
            history[name].extend(np.asarray(values).tolist())
    if earlier["tracked"] is not None and writer.tracked:
        writer.append_tracked(earlier["tracked"]["time"], {k: earlier["tracked"][k] for k in TRACKED_SERIES})
    if earlier["fields"] is not None and writer.field_shape is not None:
        for t, u in zip(earlier["fields"]["time"], earlier["fields"]["velocity"]):
            writer.append_field(float(t), u)


def run_scene(scene: Scene, out, *, checkpoint=None, resume=None, progress: bool = True,
              snapshots: bool = True, max_wall_s: float | None = None) -> RunReport:
    """Run `scene`, writing the run file `out`. Optionally write a restart file `checkpoint` at the end
    (and when stopped, and every `[run] checkpoint_interval` seconds of wall time while it runs, so that a run
    killed outright loses at most that much and the chunk in flight; `[run] checkpoint = true` puts one next to
    the run file), or
    continue from the restart file `resume`: when `out` is the run file of the run's part before that
    restart file, it is continued (its records up to the restart step kept, the rest recomputed); otherwise
    `out` holds the resumed part only. `max_wall_s`: pause (status "paused") after the first chunk that ends
    past this many seconds of wall time, compile included — with `checkpoint`, a long run is then continued
    call by call (`--resume`).

    SIGINT (Ctrl-C) and SIGTERM stop the run after the chunk in flight, with its records, the checkpoint
    and /results written (status "interrupted"); a second signal abandons the chunk in flight and stops
    with the last finished one. The handlers stay installed until the files are written."""
    with _interrupt_flag() as interrupted:
        return _run_scene(scene, out, checkpoint, resume, progress, snapshots, max_wall_s, interrupted)


def _run_scene(scene: Scene, out, checkpoint, resume, progress: bool, snapshots: bool, max_wall_s,
               interrupted: Interrupt) -> RunReport:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if checkpoint is None and scene.run.checkpoint:  # [run] checkpoint = true: next to the run file
        checkpoint = out.with_name(f"{out.stem}-checkpoint.h5")
    sim: Simulation = build(scene)
    config, params, units = sim.config, sim.params, sim.units
    state = sim.state
    mass_excess0 = float(_initial_record(state, params, config)["fluid"]["mass_excess"])
    if resume is not None:
        check_complete(resume, "checkpoint")
        config, state = _resume_capacity(resume, state, params, config)
        state, meta = load_checkpoint(resume, like=state)
        if meta.get("fingerprint") != _fingerprint(scene):
            raise SceneError(f"--resume {resume}: the checkpoint was written for {meta.get('fingerprint')}, "
                             f"not this scene's {_fingerprint(scene)}")
        differences = physics_differences(str(meta["scene"]), scene.to_toml()) if "scene" in meta else []
        if differences:
            raise SceneError(f"--resume {resume}: the checkpoint was written for a scene with other physics "
                             f"(checkpoint -> this scene): {'; '.join(differences)}. Resume with the scene it was "
                             "written for; only the [run] table may change")
        mass_excess0 = float(meta["mass_excess0"])
    start = int(state.step)
    # resumed into the run file of the run's earlier part: that file is continued, not replaced
    earlier = _earlier_records(out, start, scene, config.shape, scene.tracked) if resume is not None else None
    backup = _resume_backup(out)
    if earlier is not None and earlier["source"] != backup:  # kept until the new file holds the earlier records
        os.replace(out, backup)
    field_shape = (config.shape[2], config.shape[1], config.shape[0]) if (
        snapshots and scene.field_every and config.fluid) else None
    n_cells = config.n_cells if config.fluid else 0  # a dry run has no fluid mass
    attrs = {"scene": scene.to_toml(), "dx": units.dx, "dt": units.dt, "tau": scene.tau,
             "lattice_viscosity": scene.nu_lattice, "lattice": scene.numerics.lattice,
             "collision": scene.numerics.collision, "precision": scene.numerics.precision,
             "shape": np.asarray(config.shape), "start_step": start if earlier is None else earlier["start_step"]}
    attrs = {k: v for k, v in attrs.items() if v is not None}  # a dry run has no tau or fluid viscosity
    n_particles = len(scene.particles)
    static = None
    if n_particles:
        ps = scene.particles
        static = {"shape": np.array([p.shape for p in ps]), "diameter": np.array([p.diameter for p in ps]),
                  "length": np.array([p.length or 0.0 for p in ps]), "density": np.array([p.density for p in ps]),
                  "fixed": np.array([p.fixed for p in ps]), "group": np.array([p.group for p in ps])}
    tracked = scene.tracked
    capacity = _tracked_capacity(tracked, params, config)
    try:
        writer = RunWriter(out, attrs=attrs, diagnostics=diag.NAMES, field_shape=field_shape, dx=units.dx,
                           particles=static, n_particles=n_particles, tracked=tracked)
    except BaseException:
        if earlier is not None:
            os.replace(backup, out)
        raise

    history = {name: [] for name in ("time", *diag.NAMES)}

    def record(steps, lattice_records):
        series = diag.to_si(lattice_records["fluid"], units, n_cells, mass_excess0)
        times = units.dt * np.asarray(steps, float)
        particles = lattice_records.get("particles")
        writer.append_series(times, series, None if particles is None else diag.particles_to_si(particles, units))
        for name, values in (("time", times), *series.items()):
            history[name].extend(np.atleast_1d(values).tolist())
        return series

    def snapshot(s):
        _, u = macroscopic(s, params, config)
        writer.append_field(units.dt * int(s.step), units.velocity_to_si(np.asarray(u).transpose(3, 2, 1, 0)))

    def record_tracked(steps, probes):
        writer.append_tracked(units.dt * np.asarray(steps, float), diag.tracked_to_si(probes, units))

    if earlier is not None:
        try:
            _write_earlier(writer, earlier, history)
            writer.flush()
        except BaseException:  # the earlier part stays where it was
            writer.close()
            os.replace(backup, out)
            raise
        backup.unlink()
    if start == 0 and earlier is None:
        record([0], jax.tree.map(lambda x: np.asarray(x)[None], _initial_record(state, params, config)))
        if tracked:
            record_tracked([0], jax.tree.map(lambda x: np.asarray(x)[None],
                                             _initial_tracked(state, params, config, bodies=tracked,
                                                              capacity=capacity)))
        if field_shape:
            snapshot(state)
    writer.flush()

    t0 = time.perf_counter()
    last_checkpoint = t0
    compile_s, status, message, previous, stop_signal, abandoned = 0.0, "completed", "", state, None, False
    compiled = {}
    bar = tqdm(total=scene.n_steps, initial=start, unit="step", disable=not progress, dynamic_ncols=True,
               desc=scene.name)
    interrupted.armed, written = True, start
    try:
        for n_records, every in scene.chunk_plan(start):
            previous = state

            def chunk(s, p, c):
                nonlocal compile_s
                key = (c, n_records, every)
                if key not in compiled:
                    tc = time.perf_counter()
                    compiled[key] = _chunk.lower(s, p, config=c, n_records=n_records, save_every=every,
                                                 tracked=tracked, capacity=capacity).compile()
                    compile_s += time.perf_counter() - tc
                return compiled[key](s, p)

            try:  # a chunk that overflowed the neighbour list is re-run with more room
                config, state, records = run_chunk(chunk, previous, params, config, max_tries=8,
                                                   wait=lambda *out: _wait(out, interrupted))
            except CapacityOverflow as err:
                raise diag.InstabilityError(str(err), err.step) from None
            except ChunkAbandoned:
                state = previous
                status, message = "interrupted", (f"stopped at once by a second signal at step {int(state.step)} "
                                                  "(the chunk in flight was discarded)")
                abandoned = True
                break
            records = jax.tree.map(np.asarray, records)
            step = int(state.step)
            steps = step - every * np.arange(n_records)[::-1]
            if tracked:
                records, probes = records
                record_tracked(np.arange(step - n_records * every + 1, step + 1),
                               jax.tree.map(lambda x: x.reshape(n_records * every, *x.shape[2:]), probes))
            series = record(steps, records)
            written = step
            if field_shape and step % scene.field_every == 0:
                snapshot(state)
            writer.flush()
            bar.update(n_records * every)
            bar.set_postfix_str(f"t={step * units.dt:.4g} s, Mach={series['max_mach'][-1]:.3f}")
            diag.check(series, steps, mach_limit=scene.numerics.mach_limit,
                       max_mass_drift=scene.run.max_mass_drift)
            now = time.perf_counter()
            if checkpoint is not None and step < scene.n_steps and now - last_checkpoint >= scene.run.checkpoint_interval:
                save_checkpoint(checkpoint, state, meta=_checkpoint_meta(scene, step, mass_excess0, config))
                last_checkpoint = now  # a run killed outright resumes from here (`--resume`, same run file)
            if interrupted.is_set() and step < scene.n_steps:
                status, message = "interrupted", (f"interrupted by {SIGNAL_NAMES[interrupted.signal]} at step "
                                                  f"{step}")
                break
            if max_wall_s is not None and time.perf_counter() - t0 > max_wall_s and step < scene.n_steps:
                status, message = "paused", f"wall-time budget {max_wall_s:g} s reached at step {step}"
                break
        stop_signal = interrupted.signal
    except diag.InstabilityError as err:
        # the file holds the failing chunk's records (they show the failure); the state kept, and checkpointed,
        # is the last one whose chunk passed every diagnostic
        status, message, failed_at = "failed", str(err), err.step
        state = previous
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    step = int(state.step)
    run_s = max(wall - compile_s, 1e-9)
    results = {"status": status, "message": message, "steps": step, "time": step * units.dt,
               "wall_s": wall, "compile_s": compile_s,
               "mlups": n_cells * (step - start) / run_s / 1e6}
    if earlier is not None:  # wall_s, compile_s and mlups are this part's; the parts before it took this long
        results["wall_s_earlier"] = earlier["wall_s"]
    if status == "failed":
        results.update(failed_at_step=failed_at, steps_recorded=written, healthy_step=step)
        message += (f"; the run file holds records to step {written}; the last state that passed every check is "
                    f"step {step}" + (" (the checkpoint holds it)" if checkpoint is not None else ""))
        results["message"] = message
    if status == "completed":
        results.update(evaluate(scene, sim, state, {k: np.asarray(v) for k, v in history.items()}))
    if checkpoint is not None:
        save_checkpoint(checkpoint, state, meta=_checkpoint_meta(scene, step, mass_excess0, config))
    writer.close()
    run = read_run(out, load_fields=False)
    plugin = scenario_of_run(run)  # the scenario that made the scene measures its own outcome
    outcome = None if plugin is None or plugin.outcome is None else plugin.outcome(run)
    if outcome is not None:
        results.update(outcome)
    writer.close(results=results)
    return RunReport(out, status, step, scene.n_steps, wall, compile_s, message, results, state, stop_signal,
                     None if checkpoint is None else Path(checkpoint), abandoned)
