"""Run file (SWMR HDF5 + XDMF sidecar) and checkpoint round trips."""

import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET

import equinox as eqx
import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.io import RunWriter, load_checkpoint, read_run, save_checkpoint

N = 2
SHAPE = (3, 4, 5)  # (nz, ny, nx)
DX = 1e-3
ORIGIN = (0.1, 0.2, 0.3)
DIAGS = ("mass", "max_speed")
SCENE = 'name = "drop"\n[fluid]\ntau = 0.6  # ünïcode\n'
ATTRS = {"scene": SCENE, "dt": 2.5e-5, "tau": 0.6, "lattice_viscosity": 1.0 / 30, "nx": 5,
         "x64": False}
PARTICLES = {
    "shape": np.array(["sphere", "rod"]),
    "diameter": np.array([1e-3, 2e-3]),
    "length": np.array([0.0, 5e-3]),
    "density": np.array([2500.0, 7800.0]),
    "fixed": np.array([False, True]),
    "group": np.array([0, 1], dtype=np.int32),
    "label": np.array(["grain α", "rod"]),
}


def _chunk(c, k=4):
    """Deterministic, distinct data for chunk c with k samples."""
    rng = np.random.default_rng(c)
    t = c * k + np.arange(k, dtype=np.float64)
    diags = {d: rng.standard_normal(k) for d in DIAGS}
    parts = {"position": rng.standard_normal((k, N, 3)), "velocity": rng.standard_normal((k, N, 3)),
             "quaternion": rng.standard_normal((k, N, 4)), "omega": rng.standard_normal((k, N, 3))}
    return t, diags, parts


def _writer(path, **kw):
    return RunWriter(path, attrs=ATTRS, particles=PARTICLES, diagnostics=DIAGS, n_particles=N,
                     field_shape=SHAPE, dx=DX, origin=ORIGIN, **kw)


def test_run_file_round_trip(tmp_path):
    path = tmp_path / "run.h5"
    chunks = [_chunk(c, k) for c, k in enumerate((4, 1, 3))]
    fields = [np.random.default_rng(10 + s).standard_normal((*SHAPE, 3)).astype(np.float32)
              for s in range(2)]
    results = {"penetration_depth": 1.25e-3, "n_contacts": 7, "outcome": "stuck", "ok": True}
    with _writer(path) as w:
        for s, (t, d, p) in enumerate(chunks):
            w.append_series(t, d, p)
            w.flush()
            if s < 2:
                w.append_field(float(t[-1]), fields[s])
        w.close(results)
    run = read_run(path)

    a = run["attrs"]
    assert a["scene"] == SCENE and a["dt"] == 2.5e-5 and a["nx"] == 5 and a["x64"] is False
    assert a["dx"] == DX and np.array_equal(a["origin"], ORIGIN) and isinstance(a["jaxbed_version"], str)
    assert list(run["particles"]["shape"]) == ["sphere", "rod"]
    assert list(run["particles"]["label"]) == ["grain α", "rod"]
    for k in ("diameter", "length", "density", "fixed", "group"):
        assert np.array_equal(run["particles"][k], PARTICLES[k])
        assert run["particles"][k].dtype == PARTICLES[k].dtype
    assert np.array_equal(run["time"], np.concatenate([c[0] for c in chunks]))
    assert run["time"].shape == (8,)
    for d in DIAGS:
        assert np.array_equal(run["diagnostics"][d], np.concatenate([c[1][d] for c in chunks]))
    for k, w_ in (("position", 3), ("velocity", 3), ("quaternion", 4), ("omega", 3)):
        got = run["series_particles"][k]
        assert got.shape == (8, N, w_)
        assert np.array_equal(got, np.concatenate([c[2][k] for c in chunks]))
    assert np.array_equal(run["fields"]["time"], [chunks[0][0][-1], chunks[1][0][-1]])
    assert run["fields"]["velocity"].dtype == np.float32
    assert np.array_equal(run["fields"]["velocity"], np.stack(fields))
    assert run["results"] == results
    # h5py reads the utf-8 strings directly too.
    with h5py.File(path, "r") as f:
        assert f["particles/shape"].asstr()[1] == "rod"
        assert f["series/time"].chunks is not None and f["fields/velocity"].chunks == (1, *SHAPE, 3)


def test_writer_validates_input(tmp_path):
    with _writer(tmp_path / "run.h5") as w:
        t, d, p = _chunk(0)
        with pytest.raises(ValueError, match="max_speed"):
            w.append_series(t, {"mass": d["mass"]}, p)
        with pytest.raises(ValueError, match="quaternion"):
            w.append_series(t, d, {**p, "quaternion": p["position"]})
        with pytest.raises(ValueError, match="velocity shape"):
            w.append_field(0.0, np.zeros((5, 4, 3, 3)))
    with pytest.raises(TypeError, match="bad"):
        RunWriter(tmp_path / "b.h5", attrs={"bad": None}, diagnostics=(), dx=1.0)


def test_reader_while_writing(tmp_path):
    path = tmp_path / "run.h5"
    t, d, p = _chunk(0)
    with _writer(path) as w:
        w.append_series(t, d, p)
        w.flush()
        run = read_run(path)  # same process, writer still open
        assert np.array_equal(run["time"], t)
        assert np.array_equal(run["series_particles"]["omega"], p["omega"])
        assert run["fields"]["time"].shape == (0,)
        code = textwrap.dedent(f"""
            import h5py
            with h5py.File({str(path)!r}, "r", swmr=True, libver="latest") as f:
                print(f["series/time"].shape[0], f["series/diagnostics/mass"][-1].hex())
        """)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        assert out.stdout.split() == ["4", float(d["mass"][-1]).hex()]
        t2, d2, p2 = _chunk(1)
        w.append_series(t2, d2, p2)
        w.flush()
        assert read_run(path)["time"].shape == (8,)


def test_abrupt_stop_keeps_flushed_chunk(tmp_path):
    path = tmp_path / "run.h5"
    code = textwrap.dedent(f"""
        import os, signal, sys
        import numpy as np
        sys.path[:0] = [{os.path.dirname(__file__)!r}, {os.path.dirname(os.path.dirname(os.path.abspath(__file__)))!r}]
        from test_io import _chunk, _writer
        w = _writer({str(path)!r})
        t, d, p = _chunk(0)
        w.append_series(t, d, p)
        w.flush()
        w.append_field(1.5, np.full((3, 4, 5, 3), 0.25, np.float32))  # flushes itself
        t, d, p = _chunk(1)
        w.append_series(t, d, p)  # never flushed: may or may not survive
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == -9, proc.stderr
    run = read_run(path)
    t, d, p = _chunk(0)
    assert run["time"].shape[0] >= 4
    assert np.array_equal(run["time"][:4], t)
    assert np.array_equal(run["diagnostics"]["max_speed"][:4], d["max_speed"])
    assert np.array_equal(run["series_particles"]["position"][:4], p["position"])
    assert run["attrs"]["scene"] == SCENE and list(run["particles"]["shape"]) == ["sphere", "rod"]
    assert np.array_equal(run["fields"]["velocity"], np.full((1, *SHAPE, 3), 0.25, np.float32))
    assert run["results"] == {}
    assert len(ET.parse(path.with_suffix(".xdmf")).getroot().findall("./Domain/Grid/Grid")) == 1


def test_xdmf_sidecar(tmp_path):
    path = tmp_path / "case.h5"
    times = [0.5, 1.0, 1.5]
    with _writer(path) as w:
        for s, t in enumerate(times):
            w.append_field(t, np.full((*SHAPE, 3), s, np.float32))
    root = ET.parse(tmp_path / "case.xdmf").getroot()  # raises if not well-formed
    assert root.tag == "Xdmf"
    series = root.find("./Domain/Grid")
    assert series.get("GridType") == "Collection" and series.get("CollectionType") == "Temporal"
    grids = series.findall("Grid")
    assert len(grids) == len(times)
    nz, ny, nx = SHAPE
    for s, (g, t) in enumerate(zip(grids, times)):
        assert float(g.find("Time").get("Value")) == t
        topo = g.find("Topology")
        assert topo.get("TopologyType") == "3DCoRectMesh" and topo.get("Dimensions") == f"{nz} {ny} {nx}"
        origin, spacing = (np.array(e.text.split(), float) for e in g.findall("Geometry/DataItem"))
        # (z, y, x) order, cell centres
        assert np.allclose(origin, np.array(ORIGIN[::-1]) + DX / 2, rtol=0, atol=1e-15)
        assert np.allclose(spacing, DX)
        attr = g.find("Attribute")
        assert attr.get("Name") == "velocity" and attr.get("Center") == "Node"
        assert attr.get("AttributeType") == "Vector"
        slab = attr.find("DataItem")
        assert slab.get("ItemType") == "HyperSlab" and slab.get("Dimensions") == f"{nz} {ny} {nx} 3"
        sel, src = slab.findall("DataItem")
        assert sel.get("Dimensions") == "3 5"
        start, stride, count = np.array(sel.text.split(), int).reshape(3, 5)
        assert list(start) == [s, 0, 0, 0, 0] and list(stride) == [1] * 5
        assert list(count) == [1, nz, ny, nx, 3]
        assert src.get("Format") == "HDF" and src.text.strip() == "case.h5:/fields/velocity"
        assert src.get("Dimensions") == f"{len(times)} {nz} {ny} {nx} 3"
        # the hyperslab selects snapshot s in the file
        with h5py.File(path, "r") as f:
            h5name, dset = src.text.strip().split(":")
            v = f[dset][tuple(slice(a, a + c * b, b) for a, b, c in zip(start, stride, count))]
            assert np.all(v == s)


def test_read_run_cuts_to_common_length(tmp_path):
    # A writer stopped between two dataset appends leaves series of unequal length.
    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append_series(*_chunk(0))
        w.append_field(0.0, np.zeros((*SHAPE, 3)))
    with h5py.File(path, "r+") as f:
        f["series/diagnostics/mass"].resize((6,))
        f["series/particles/omega"].resize((5, N, 3))
        f["fields/velocity"].resize((2, *SHAPE, 3))
    run = read_run(path)
    assert run["time"].shape == (4,) and run["diagnostics"]["mass"].shape == (4,)
    assert run["series_particles"]["omega"].shape == (4, N, 3)
    assert run["fields"]["velocity"].shape == (1, *SHAPE, 3)


def test_no_snapshots_no_xdmf(tmp_path):
    path = tmp_path / "run.h5"
    with RunWriter(path, attrs={}, diagnostics=("mass",), dx=1.0) as w:
        w.append_series(np.array([0.0]), {"mass": np.array([1.0])})
    run = read_run(path)
    assert run["fields"] is None and run["series_particles"] is None and run["particles"] is None
    assert not path.with_suffix(".xdmf").exists()
    w.close({"x": 1.0})  # idempotent close still writes results
    assert read_run(path)["results"] == {"x": 1.0}


class _Inner(eqx.Module):
    counts: jax.Array
    missing: object


class _State(eqx.Module):
    f: jax.Array
    rho: jax.Array
    inner: _Inner
    pairs: list


def _state(shift=0):
    return _State(
        f=jnp.arange(24, dtype=jnp.float32).reshape(2, 3, 4) / 7 + shift,
        rho=jnp.linspace(0.0, 1.0, 5, dtype=jnp.float64) ** 0.5 + shift,
        inner=_Inner(counts=jnp.array([1, -2, 3], dtype=jnp.int32) + shift, missing=None),
        pairs=[jnp.full((2,), jnp.pi, jnp.float64)],
    )


def test_checkpoint_round_trip(tmp_path):
    x64 = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        state = _state()
        assert state.rho.dtype == jnp.float64
        path = tmp_path / "ckpt.h5"
        meta = {"scene": SCENE, "step": 1200, "t": 0.03}
        save_checkpoint(path, state, meta=meta)
        assert sorted(os.listdir(tmp_path)) == ["ckpt.h5"]  # no temp file left
        loaded, got_meta = load_checkpoint(path, _state(shift=1))
        assert got_meta["scene"] == SCENE and got_meta["step"] == 1200 and got_meta["t"] == 0.03
        assert loaded.inner.missing is None
        for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(loaded)):
            assert isinstance(b, jax.Array) and a.dtype == b.dtype and a.shape == b.shape
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()

        bad = eqx.tree_at(lambda s: s.inner.counts, state, jnp.zeros(4, jnp.int32))
        with pytest.raises(ValueError, match=r"\.inner\.counts"):
            load_checkpoint(path, bad)
        bad = eqx.tree_at(lambda s: s.rho, state, state.rho.astype(jnp.float32))
        with pytest.raises(ValueError, match=r"\.rho"):
            load_checkpoint(path, bad)
        bad = eqx.tree_at(lambda s: s.pairs, state, [state.pairs[0], state.pairs[0]])
        with pytest.raises(ValueError, match=r"pairs\[1\]"):
            load_checkpoint(path, bad)
    finally:
        jax.config.update("jax_enable_x64", x64)


def test_checkpoint_failed_write_keeps_old_file(tmp_path):
    path = tmp_path / "ckpt.h5"
    save_checkpoint(path, {"a": jnp.ones(3)}, meta={"step": 1})
    with pytest.raises(TypeError, match=r"\['b'\]"):
        save_checkpoint(path, {"a": jnp.zeros(3), "b": "not an array"}, meta={"step": 2})
    assert sorted(os.listdir(tmp_path)) == ["ckpt.h5"]
    state, meta = load_checkpoint(path, {"a": jnp.zeros(3)})
    assert meta["step"] == 1 and np.array_equal(state["a"], np.ones(3))


def test_truncated_run_file_is_refused_at_once(tmp_path):
    """A finished run file cut short (an incomplete copy) is refused with the reason, by `read_run` and by
    `jaxbed plot` (exit 2), instead of a SWMR read that retries for minutes; the whole file still reads."""
    from jaxbed.io import RunFileError

    path = tmp_path / "run.h5"
    with _writer(path) as w:
        w.append_series(*_chunk(0))
        w.append_field(0.0, np.zeros((*SHAPE, 3), np.float32))
        w.flush()
        w.close({"ok": True})
    whole = path.read_bytes()
    assert read_run(path)["time"].shape == (4,)
    cut = tmp_path / "cut.h5"
    cut.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(RunFileError, match=f"truncated: {len(whole) // 2} of the {len(whole)} bytes"):
        read_run(cut)
    other = tmp_path / "notes.h5"
    other.write_text("not HDF5")
    with pytest.raises(RunFileError, match="not an HDF5 run file"):
        read_run(other)
    result = subprocess.run([sys.executable, "-m", "jaxbed", "plot", str(cut)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2 and "truncated" in result.stderr and "Traceback" not in result.stderr


def test_wrong_kind_or_broken_files_are_named(tmp_path):
    """A checkpoint given to `read_run`, a run file given as a checkpoint, and an empty, zeroed, truncated
    or mismatched checkpoint each raise RunFileError saying what the file is or what differs."""
    from jaxbed.io import RunFileError

    state = {"f": jnp.arange(6.0).reshape(2, 3), "step": jnp.asarray(3)}
    ck = tmp_path / "ck.h5"
    save_checkpoint(ck, state, meta={"step": 3})
    with pytest.raises(RunFileError, match="a checkpoint"):
        read_run(ck)
    run = tmp_path / "run.h5"
    with _writer(run) as w:
        w.append_series(*_chunk(0))
        w.close({"ok": True})
    with pytest.raises(RunFileError, match="a run file"):
        load_checkpoint(run, like=state)
    with pytest.raises(RunFileError, match=r"leaf .*f.*stored float\d+\[2, 3\].*this scene's float\d+\[3, 2\]"):
        load_checkpoint(ck, like={"f": jnp.zeros((3, 2)), "step": jnp.asarray(0)})
    empty, zeroed, cut = tmp_path / "empty.h5", tmp_path / "zeroed.h5", tmp_path / "cut.h5"
    empty.write_bytes(b"")
    zeroed.write_bytes(bytes(4096))
    cut.write_bytes(ck.read_bytes()[:1000])
    for bad, fragment in ((empty, "not an HDF5 checkpoint"), (zeroed, "not an HDF5 checkpoint"), (cut, "truncated")):
        with pytest.raises(RunFileError, match=fragment):
            load_checkpoint(bad, like=state)
