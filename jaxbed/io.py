"""Run files (HDF5, SI units) and restart checkpoints.

A run file is written by :class:`RunWriter` in HDF5 SWMR mode: a reader may open it with
``h5py.File(path, "r", swmr=True)`` while it grows, and after an abrupt stop it holds everything up
to the last :meth:`RunWriter.flush`. Layout (docs/design.md §4)::

    /                       attrs: jaxbed_version, scene (TOML text), dx, dt, tau, lattice_viscosity, ...
    /particles/<prop>       (N,)        static properties (shape, diameter, length, density, fixed, group)
    /series/time            (T,)        s
    /series/diagnostics/<d> (T,)
    /series/particles/{position (T,N,3) m, velocity (T,N,3) m/s, quaternion (T,N,4), omega (T,N,3) rad/s}
    /series/tracked/{time (T',) s, position (T',K,3) m, velocity (T',K,3) m/s, quaternion (T',K,4),
                     gap (T',K) m}    every step, for the K bodies of [run] track; attr `index` (K,)
    /fields/time            (S,)        s
    /fields/velocity        (S,nz,ny,nx,3) float32 m/s, one snapshot per chunk; sidecar <stem>.xdmf
    /results                attrs: scenario outcome, written by ``close(results)``

A checkpoint (:func:`save_checkpoint`) stores every leaf of a state pytree bit-exactly.
"""

from __future__ import annotations

import importlib.metadata
import os
import pathlib
import re
import tempfile
import tomllib
from collections.abc import Mapping, Sequence

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from jaxbed.xdmf import write_xdmf

__all__ = ["RunWriter", "RunFileError", "check_complete", "read_finished", "read_run", "save_checkpoint", "load_checkpoint",
           "PARTICLE_SERIES"]

# Per-particle time series and their trailing width.
PARTICLE_SERIES = {"position": 3, "velocity": 3, "quaternion": 4, "omega": 3}
# Per-step series of the tracked bodies and their trailing width (0: one value per body).
TRACKED_SERIES = {"position": 3, "velocity": 3, "quaternion": 4, "gap": 0}
# Bounds (low, high) of the HDF5 file format: v110 is the oldest that supports SWMR, and capping
# the high bound keeps files readable by HDF5 1.10+ (e.g. the one bundled with ParaView).
_LIBVER = ("v110", "v110")
_SERIES_CHUNK_BYTES = 1 << 16


def _version() -> str:
    try:
        return importlib.metadata.version("jaxbed")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def _attr_value(key: str, value):
    """Validate one attribute value: str, bool, int, float (numpy/JAX scalars) or a numeric array."""
    if isinstance(value, (str, bool, int, float, np.generic)):
        return value
    if isinstance(value, (np.ndarray, jax.Array, list, tuple)):
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            return arr
    raise TypeError(f"attribute {key!r}: unsupported value {value!r} (use str, bool, int, float)")


def _write_attrs(obj, attrs: Mapping) -> None:
    for key, value in attrs.items():
        obj.attrs[key] = _attr_value(key, value)


def _read_attrs(obj) -> dict:
    out = {}
    for key, value in obj.attrs.items():
        if isinstance(value, bytes):
            value = value.decode("utf-8")
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out


def _check_name(name: str) -> str:
    if not name or "/" in name or name in (".", ".."):
        raise ValueError(f"invalid HDF5 dataset name {name!r}")
    return name


class RunWriter:
    """One HDF5 file per run, readable while being written (SWMR) and after an abrupt stop up to
    the last flushed chunk.

    attrs: root attributes (scene TOML text, dt s, tau, lattice_viscosity, ...); ``dx`` (m),
    ``origin`` (m, lower corner of the lattice) and ``jaxbed_version`` are added. particles: static
    (N,) arrays; string arrays are stored as UTF-8. diagnostics: names of the scalar series.
    n_particles: N of the per-particle series (0 = none). field_shape: (nz, ny, nx) lattice cells of
    the velocity snapshots, or None for no snapshots. tracked: indices of the bodies whose pose, velocity
    and nearest gap are written every step (`append_tracked`).
    """

    def __init__(
        self, path, *, attrs: dict, particles: dict[str, np.ndarray] | None = None,
        diagnostics: Sequence[str], n_particles: int = 0,
        field_shape: tuple[int, int, int] | None = None, dx: float,
        origin=(0.0, 0.0, 0.0), tracked: Sequence[int] = (),
    ):
        self.path = pathlib.Path(path)
        self.diagnostics = tuple(_check_name(d) for d in diagnostics)
        self.n_particles = int(n_particles)
        self.tracked = tuple(int(k) for k in tracked)
        self.field_shape = None if field_shape is None else tuple(int(n) for n in field_shape)
        self.dx = float(dx)
        self.origin = tuple(float(o) for o in origin)
        self._field_times: list[float] = []
        self._closed = False
        f = self._file = h5py.File(self.path, "w", libver=_LIBVER)
        try:
            _write_attrs(f, {"jaxbed_version": _version(), **attrs,
                             "dx": self.dx, "origin": np.asarray(self.origin)})
            group = f.create_group("particles")
            for name, values in (particles or {}).items():
                values = np.asarray(values)
                if values.dtype.kind in "UO":
                    values = np.asarray(values, dtype=object)
                    group.create_dataset(_check_name(name), data=values.astype(str).astype(object),
                                         dtype=h5py.string_dtype("utf-8"))
                else:
                    group.create_dataset(_check_name(name), data=values)
            series = f.create_group("series")
            self._series_ds(series, "time", ())
            diag = series.create_group("diagnostics")
            for name in self.diagnostics:
                self._series_ds(diag, name, ())
            if self.n_particles > 0:
                sp = series.create_group("particles")
                for name, width in PARTICLE_SERIES.items():
                    self._series_ds(sp, name, (self.n_particles, width))
            if self.tracked:
                tr = series.create_group("tracked")
                tr.attrs["index"] = np.asarray(self.tracked, np.int64)
                self._series_ds(tr, "time", ())
                for name, width in TRACKED_SERIES.items():
                    self._series_ds(tr, name, (len(self.tracked), width) if width else (len(self.tracked),))
            if self.field_shape is not None:
                fields = f.create_group("fields")
                self._series_ds(fields, "time", ())
                fields.create_dataset(
                    "velocity", shape=(0, *self.field_shape, 3),
                    maxshape=(None, *self.field_shape, 3),
                    chunks=(1, *self.field_shape, 3), dtype="f4",
                )
            f.create_group("results")
            f.swmr_mode = True
        except BaseException:
            f.close()
            raise

    @staticmethod
    def _series_ds(group, name, tail):
        width = int(np.prod(tail)) if tail else 1
        rows = max(1, _SERIES_CHUNK_BYTES // (8 * width))
        return group.create_dataset(name, shape=(0, *tail), maxshape=(None, *tail),
                                    chunks=(rows, *tail), dtype="f8")

    @staticmethod
    def _append(ds, values) -> None:
        n = ds.shape[0]
        ds.resize(n + values.shape[0], axis=0)
        ds[n:] = values

    def append_series(
        self, time: np.ndarray, diagnostics: dict[str, np.ndarray],
        particles: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Append k samples: time (k,) s, each diagnostic (k,), particle series (k, N, 3|4) SI.

        Diagnostics must match the names given at construction; particles are required iff
        n_particles > 0. Time is written last, so ``len(/series/time)`` never exceeds the data.
        """
        self._check_open()
        time = np.atleast_1d(np.asarray(time, dtype=np.float64))
        k = time.shape[0]
        if set(diagnostics) != set(self.diagnostics):
            raise ValueError(f"diagnostics {sorted(diagnostics)} do not match the declared "
                             f"{sorted(self.diagnostics)}")
        data = {f"diagnostics/{n}": (np.asarray(v, np.float64), (k,)) for n, v in diagnostics.items()}
        if self.n_particles > 0:
            if particles is None or set(particles) != set(PARTICLE_SERIES):
                raise ValueError(f"particles must hold exactly {sorted(PARTICLE_SERIES)}")
            for n, w in PARTICLE_SERIES.items():
                data[f"particles/{n}"] = (np.asarray(particles[n], np.float64), (k, self.n_particles, w))
        elif particles:
            raise ValueError("particles given but the writer was created with n_particles=0")
        for name, (values, shape) in data.items():
            if values.shape != shape:
                raise ValueError(f"series {name!r}: shape {values.shape}, expected {shape}")
        series = self._file["series"]
        for name, (values, _) in data.items():
            self._append(series[name], values)
        self._append(series["time"], time)

    def append_tracked(self, time: np.ndarray, series: dict[str, np.ndarray]) -> None:
        """Append k steps of the tracked bodies: time (k,) s and each of `TRACKED_SERIES` (k, K[, w]) SI;
        time is written last."""
        self._check_open()
        if not self.tracked:
            raise ValueError("append_tracked: the writer was created with no tracked bodies")
        time = np.atleast_1d(np.asarray(time, dtype=np.float64))
        if set(series) != set(TRACKED_SERIES):
            raise ValueError(f"tracked series must hold exactly {sorted(TRACKED_SERIES)}")
        for name, width in TRACKED_SERIES.items():
            shape = (time.shape[0], len(self.tracked)) + ((width,) if width else ())
            if np.shape(series[name]) != shape:
                raise ValueError(f"tracked series {name!r}: shape {np.shape(series[name])}, expected {shape}")
        group = self._file["series/tracked"]
        for name in TRACKED_SERIES:
            self._append(group[name], np.asarray(series[name], np.float64))
        self._append(group["time"], time)

    def append_field(self, time: float, velocity: np.ndarray) -> None:
        """Append one velocity snapshot (nz, ny, nx, 3) m/s at ``time`` s (stored float32), flush,
        and rewrite the XDMF sidecar so it stays valid after an abrupt stop."""
        self._check_open()
        if self.field_shape is None:
            raise ValueError("append_field: the writer was created with field_shape=None")
        velocity = np.asarray(velocity, dtype=np.float32)
        if velocity.shape != (*self.field_shape, 3):
            raise ValueError(f"velocity shape {velocity.shape}, expected {(*self.field_shape, 3)}")
        fields = self._file["fields"]
        self._append(fields["velocity"], velocity[None])
        self._append(fields["time"], np.array([time], dtype=np.float64))
        self._field_times.append(float(time))
        self._file.flush()
        self._write_xdmf()

    @property
    def xdmf_path(self) -> pathlib.Path:
        return self.path.with_suffix(".xdmf")

    def _write_xdmf(self) -> None:
        write_xdmf(self.xdmf_path, self.path.name, self._field_times, self.field_shape,
                   self.dx, self.origin)

    def flush(self) -> None:
        """Flush everything appended so far to disk (call after every chunk)."""
        self._check_open()
        self._file.flush()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"RunWriter for {self.path} is closed")

    def close(self, results: dict | None = None) -> None:
        """Close the file; write ``results`` (str/bool/int/float) as attrs of /results. Idempotent:
        later calls only (re)write results if given."""
        if not self._closed:
            self._closed = True
            self._file.close()
            if self._field_times:
                self._write_xdmf()
        if results:
            with h5py.File(self.path, "r+", libver=_LIBVER) as f:
                _write_attrs(f["results"], results)

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


class RunFileError(ValueError):
    """A run file that cannot be read (truncated, or not HDF5), with the reason."""


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def check_complete(path, what: str = "run file") -> None:
    """Raise RunFileError if `path` is not an HDF5 file, or is shorter than the end-of-file address its
    superblock records while no writer holds it (superblock version ≥ 2, file-consistency flags 0;
    older superblocks, as in checkpoints, by a plain HDF5 open).

    A SWMR read of such a file does not fail but retries its metadata reads for minutes; a file still
    being written (or left by a writer that stopped abruptly) carries non-zero flags and is read as
    it stands."""
    path = pathlib.Path(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(48)
    if head[:8] != _HDF5_SIGNATURE:
        raise RunFileError(f"{path}: not an HDF5 {what} ({size} bytes, no HDF5 signature at its start)")
    version, offsets, flags = head[8], head[9], head[11]
    if version < 2 or len(head) < 12 + 3 * offsets:  # older superblocks (no SWMR): HDF5's own open checks
        try:
            h5py.File(path, "r").close()
        except OSError as err:
            raise RunFileError(f"{path}: {'truncated' if 'truncated' in str(err) else 'unreadable'} {what}: "
                               f"{err}") from None
        return
    eof = int.from_bytes(head[12 + 2 * offsets:12 + 3 * offsets], "little")
    if flags == 0 and size < eof:
        raise RunFileError(f"{path}: truncated: {size} of the {eof} bytes its header records (an incomplete "
                           "copy or download, or a full disk); it cannot be read")


def read_finished(path, statuses=("completed",), *, load_fields: bool = False) -> dict | None:
    """`read_run` of the run file at `path` if it exists, reads, and its /results status is one of `statuses`;
    None otherwise (absent, unreadable, interrupted, paused or still running)."""
    if not pathlib.Path(path).exists():
        return None
    try:
        run = read_run(path, load_fields=load_fields)
    except (OSError, KeyError, RunFileError):
        return None
    return run if (run["results"] or {}).get("status") in statuses else None


def scene_of(run: dict) -> dict:
    """The resolved scene of a run file (dict of `read_run`; its TOML text in the root attrs) as a dict; {} if the
    file has none."""
    text = run.get("attrs", {}).get("scene")
    return tomllib.loads(str(text)) if text else {}


def read_run(path, *, load_fields: bool = True) -> dict:
    """Read a run file, finished or still being written (opened with ``swmr=True``).

    Returns ``{"attrs", "time", "diagnostics", "particles", "series_particles", "tracked", "fields",
    "results"}``; absent parts are None. ``tracked`` is ``{"index": (K,), "time": (T',), "position",
    "velocity", "quaternion", "gap"}``, every step of the bodies of [run] track. Series are cut to the length common to all of them, so a
    file caught mid-append reads consistently. ``fields`` is ``{"time": (S,), "velocity":
    (S, nz, ny, nx, 3) array, or None if not load_fields}``.
    """
    check_complete(path)
    with h5py.File(path, "r", swmr=True, libver="latest") as f:
        if "series" not in f:
            kind = "a checkpoint (restart file; `jaxbed run --resume` reads it)" if "state" in f else \
                "not a jaxbed run file"
            raise RunFileError(f"{path}: {kind}: it has no /series to read")
        series = f["series"]
        ds = {"time": series["time"]}
        ds.update({f"d/{n}": v for n, v in series["diagnostics"].items()})
        if "particles" in series:
            ds.update({f"p/{n}": v for n, v in series["particles"].items()})
        n = min(d.shape[0] for d in ds.values())
        arrays = {k: d[:n] for k, d in ds.items()}
        particles = None
        if len(f["particles"]):
            particles = {}
            for name, d in f["particles"].items():
                particles[name] = d.asstr()[()] if h5py.check_string_dtype(d.dtype) else d[()]
        tracked = None
        if "tracked" in series:
            tr = series["tracked"]
            m = min(tr[name].shape[0] for name in ("time", *TRACKED_SERIES))
            tracked = {"index": np.asarray(tr.attrs["index"]), "time": tr["time"][:m],
                       **{name: tr[name][:m] for name in TRACKED_SERIES}}
        fields = None
        if "fields" in f:
            s = min(f["fields/time"].shape[0], f["fields/velocity"].shape[0])
            fields = {"time": f["fields/time"][:s],
                      "velocity": f["fields/velocity"][:s] if load_fields else None}
        return {
            "attrs": _read_attrs(f),
            "time": arrays["time"],
            "diagnostics": {k[2:]: v for k, v in arrays.items() if k.startswith("d/")},
            "particles": particles,
            "series_particles": ({k[2:]: v for k, v in arrays.items() if k.startswith("p/")}
                                 if "particles" in series else None),
            "tracked": tracked,
            "fields": fields,
            "results": _read_attrs(f["results"]),
        }


def read_segments(paths, *, load_fields: bool = False) -> dict:
    """One run read from the run files of its consecutive segments (a run continued with `--resume`,
    each call writing its own file): series and field snapshots concatenated in time, attributes and
    particle tables from the first file, results from the last. Same layout as `read_run`."""
    runs = [read_run(p, load_fields=load_fields) for p in paths]
    if not runs:
        raise ValueError("read_segments: no run files given")
    for k in range(1, len(runs)):
        prev, run = runs[k - 1], runs[k]
        if not (run["time"].size and prev["time"].size and run["time"][0] <= prev["time"][-1]):
            continue
        resumed_at = float(run["attrs"].get("start_step", 0)) * float(run["attrs"]["dt"])
        if not prev["time"][0] <= resumed_at < run["time"][0]:
            raise ValueError(f"read_segments: segments overlap or are out of order (a segment starts at "
                             f"t = {run['time'][0]:.6g} s, the previous one ends at {prev['time'][-1]:.6g} s)")
        # a segment killed past its last restart file: its records after the step the next one resumed from go
        runs[k - 1] = _cut(prev, resumed_at + 0.5 * float(run["attrs"]["dt"]))

    def cat(parts):
        parts = [x for x in parts if x is not None]
        if not parts:
            return None
        if isinstance(parts[0], Mapping):
            return {k: cat([x.get(k) for x in parts]) for k in parts[0]}
        return np.concatenate([np.asarray(x) for x in parts])

    merged = dict(runs[0], time=cat([r["time"] for r in runs]),
                  diagnostics=cat([r["diagnostics"] for r in runs]),
                  series_particles=cat([r["series_particles"] for r in runs]),
                  tracked=_cat_tracked([r["tracked"] for r in runs]),
                  fields=cat([r["fields"] for r in runs]), results=runs[-1]["results"])
    return merged


def _cut(run: dict, t_max: float) -> dict:
    """`run` (as `read_run` returns it) with the records, tracked steps and snapshots after t_max (s) dropped."""
    keep = np.asarray(run["time"]) <= t_max

    def cut(series, on):
        return None if series is None else {k: (v if k == "index" or v is None else np.asarray(v)[on])
                                            for k, v in series.items()}

    out = dict(run, time=np.asarray(run["time"])[keep], diagnostics=cut(run["diagnostics"], keep),
               series_particles=cut(run["series_particles"], keep))
    if run["tracked"] is not None:
        out["tracked"] = cut(run["tracked"], np.asarray(run["tracked"]["time"]) <= t_max)
    if run["fields"] is not None:
        out["fields"] = cut(run["fields"], np.asarray(run["fields"]["time"]) <= t_max)
    return out


def _cat_tracked(parts):
    """The tracked series of consecutive segments joined in time (index from the first; None if none)."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return None
    return {"index": parts[0]["index"],
            **{k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in ("time", *TRACKED_SERIES)}}


def _leaf_names(tree) -> tuple[list[str], list[str], list, object]:
    """Flatten ``tree``; return (dataset names, key strings, leaves, treedef)."""
    flat, treedef = jax.tree_util.tree_flatten_with_path(tree)
    keys = [jax.tree_util.keystr(p) for p, _ in flat]
    names = [re.sub(r"[^A-Za-z0-9_\-]+", "_", k).strip("_") or "root" for k in keys]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"checkpoint leaf names collide after sanitising: {dup}")
    return names, keys, [leaf for _, leaf in flat], treedef


def save_checkpoint(path, state, *, meta: dict) -> None:
    """Save every array leaf of the pytree ``state`` bit-exactly to ``path`` (HDF5), with ``meta``
    (scene TOML text, step, ...) as root attrs. Written to a temp file in the same folder and moved
    into place with ``os.replace``, so a crash never leaves a partial checkpoint at ``path``."""
    path = pathlib.Path(path)
    names, keys, leaves, _ = _leaf_names(state)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            _write_attrs(f, {"jaxbed_version": _version(), **meta})
            group = f.create_group("state")
            for name, key, leaf in zip(names, keys, leaves):
                if not isinstance(leaf, (jax.Array, np.ndarray, np.generic, bool, int, float)):
                    raise TypeError(f"checkpoint leaf {key}: unsupported type {type(leaf).__name__}")
                arr = np.asarray(leaf)
                ds = group.create_dataset(name, data=arr)
                ds.attrs["key"] = key
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def load_checkpoint(path, like) -> tuple[object, dict]:
    """Load a checkpoint into the structure of the template pytree ``like``.

    Returns (state, meta): state has ``like``'s structure with jnp arrays holding the stored values
    (placed like the template's arrays). Raises RunFileError (a ValueError) for a file that is not a
    whole checkpoint, and naming the leaf on a missing/extra leaf or a shape/dtype mismatch.
    """
    names, keys, leaves, treedef = _leaf_names(like)
    check_complete(path, "checkpoint")
    other = "(the checkpoint was written for another scene: a different size, particle count or physics)"
    with h5py.File(path, "r") as f:
        if "state" not in f:
            kind = "a run file (its series are read by `jaxbed plot`)" if "series" in f else "not a jaxbed checkpoint"
            raise RunFileError(f"{path}: {kind}: it has no /state to resume from")
        group = f["state"]
        extra = sorted(set(group) - set(names))
        if extra:
            raise RunFileError(f"{path}: checkpoint has leaves not in the template: "
                               f"{[group[n].attrs.get('key', n) for n in extra]} {other}")
        out = []
        for name, key, leaf in zip(names, keys, leaves):
            if name not in group:
                raise RunFileError(f"checkpoint leaf {key} missing from {path} {other}")
            arr = group[name][()]
            ref = np.asarray(leaf) if not isinstance(leaf, jax.Array) else leaf
            if arr.shape != ref.shape or np.dtype(arr.dtype) != np.dtype(ref.dtype):
                raise RunFileError(f"{path}: checkpoint leaf {key}: stored {arr.dtype}{list(arr.shape)}, "
                                   f"this scene's {np.dtype(ref.dtype)}{list(ref.shape)} {other}")
            if isinstance(leaf, jax.Array):
                out.append(jax.device_put(arr, leaf.sharding))
            else:
                out.append(jnp.asarray(arr))
        meta = _read_attrs(f)
    return jax.tree_util.tree_unflatten(treedef, out), meta
