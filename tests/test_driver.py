"""Host driver, run file, restart and command line, end to end on small built-in scenes."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxbed import diagnostics as diag
from jaxbed.cli import main
from jaxbed.driver import run_scene
from jaxbed.io import read_run, read_segments
from jaxbed.scene import load_scene

TG_SHORT = ["run.duration=0.04", "run.record_interval=0.004", "run.chunk_steps=36",
            "domain.size=[1.6e-3, 1.6e-3, 0.8e-3]"]  # 16 x 16 x 8 cells, 120 steps, records every 12


def _scene(duration=None, extra=()):
    overrides = list(TG_SHORT) + list(extra)
    if duration is not None:
        overrides.append(f"run.duration={duration}")
    return load_scene("taylor_green", overrides)


def test_run_writes_readable_series_and_results(tmp_path):
    scene = _scene(extra=["run.field_interval=0.012"])
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.ok and report.step == scene.n_steps == 120
    run = read_run(tmp_path / "run.h5")
    np.testing.assert_allclose(run["time"], scene.units.dt * np.arange(0, 121, 12), rtol=1e-12)
    assert set(diag.NAMES) <= set(run["diagnostics"])
    assert abs(run["diagnostics"]["mass_drift"][-1]) < 1e-7  # float32, shifted populations
    energy = run["diagnostics"]["kinetic_energy"]
    assert np.all(np.diff(energy) < 0)  # a decaying vortex
    assert run["results"]["status"] == "completed"
    assert abs(run["results"]["decay_rate_error"]) < 0.01
    assert run["fields"]["velocity"].shape == (4, 8, 16, 16, 3)  # t = 0, 36, 72, 108 steps
    assert "numerics" in run["attrs"]["scene"] and run["attrs"]["dt"] == scene.units.dt
    assert (tmp_path / "run.xdmf").exists()


def test_snapshots_land_on_chunk_ends_and_the_run_on_a_record(tmp_path):
    """A field interval of 35 steps over records of 12 becomes 36 (3 records) with a warning, the default chunk
    divides it and never exceeds the run, and every snapshot is written; a duration of 125 steps, not a whole
    number of records (and no record interval within 25 % divides it), runs on to the next record (132 steps)
    with a warning instead of a 5-step tail chunk; where one does, the records take it and the run is kept."""
    scene = load_scene("taylor_green", TG_SHORT[:2] + TG_SHORT[3:] + ["run.field_interval=0.0116",
                                                                       "run.duration=0.0416"])
    assert (scene.record_every, scene.field_every, scene.n_steps) == (12, 36, 132)
    assert any("a snapshot every 36 steps" in w for w in scene.warnings)
    assert any("running 132 steps" in w for w in scene.warnings)
    assert 36 % scene.run.chunk_steps == 0 and scene.run.chunk_steps % 12 == 0
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.ok and report.step == 132
    run = read_run(tmp_path / "run.h5")
    np.testing.assert_allclose(run["fields"]["time"], scene.units.dt * np.array([0, 36, 72, 108]), rtol=1e-12)
    np.testing.assert_allclose(run["time"][-1], scene.units.dt * 132, rtol=1e-12)
    kept = load_scene("taylor_green", TG_SHORT[:2] + TG_SHORT[3:] + ["run.duration=0.04", "run.record_interval=0.0043"])
    assert (kept.n_steps, kept.record_every) == (120, 12)  # 13 steps do not divide 120; 12, within 25 %, do
    assert any("a record every 12 steps" in w for w in kept.warnings)
    long = load_scene("taylor_green", ["numerics.tau=0.5000001"])
    assert any("3.9e+08 steps" in w for w in long.warnings)
    assert long.run.chunk_steps <= max(long.record_every, 1000)


def test_restart_is_bit_identical(tmp_path):
    """2N steps in one go against N steps, a checkpoint, and N more from the checkpoint."""
    full = run_scene(_scene(0.04), tmp_path / "full.h5", progress=False)
    half = run_scene(_scene(0.02), tmp_path / "half.h5", checkpoint=tmp_path / "ck.h5", progress=False)
    assert half.step == 60
    resumed = run_scene(_scene(0.04), tmp_path / "resumed.h5", resume=tmp_path / "ck.h5", progress=False)
    assert resumed.ok and resumed.step == 120
    np.testing.assert_array_equal(np.asarray(resumed.state.f), np.asarray(full.state.f))
    a, b = read_run(tmp_path / "full.h5"), read_run(tmp_path / "resumed.h5")
    tail = len(b["time"])
    np.testing.assert_array_equal(a["diagnostics"]["kinetic_energy"][-tail:], b["diagnostics"]["kinetic_energy"])


def test_wall_time_budget_pauses_and_resumes_bit_identically(tmp_path):
    """max_wall_s = 0 pauses after the first chunk with a checkpoint (status 'paused', partial run file
    readable); resuming segment by segment ends on the same populations as one uninterrupted run."""
    full = run_scene(_scene(0.04), tmp_path / "full.h5", progress=False)
    segments, resume = [], None
    for k in range(20):
        report = run_scene(_scene(0.04), tmp_path / f"part{k}.h5", checkpoint=tmp_path / f"ck{k}.h5",
                           resume=resume, progress=False, max_wall_s=0.0)
        segments.append(report)
        resume = tmp_path / f"ck{k}.h5"
        if report.status != "paused":
            break
    assert len(segments) >= 2 and all(r.status == "paused" for r in segments[:-1]), [r.status for r in segments]
    assert segments[-1].ok and segments[-1].step == 120
    assert read_run(tmp_path / "part0.h5")["results"]["status"] == "paused"
    np.testing.assert_array_equal(np.asarray(segments[-1].state.f), np.asarray(full.state.f))
    whole, merged = read_run(tmp_path / "full.h5"), read_segments([tmp_path / f"part{k}.h5" for k in range(len(segments))])
    np.testing.assert_array_equal(merged["time"], whole["time"])
    np.testing.assert_array_equal(merged["diagnostics"]["kinetic_energy"], whole["diagnostics"]["kinetic_energy"])
    assert merged["results"]["status"] == "completed"


def test_resuming_into_the_same_run_file_continues_it(tmp_path):
    """A run paused after every chunk and resumed each time into the same run file ends with that file equal to
    one uninterrupted run's: every record, diagnostic and field snapshot from step 0, start_step 0, the populations
    bit-identical; no backup of the earlier part is left behind."""
    extra = ["run.field_interval=0.012"]
    full = run_scene(_scene(0.04, extra), tmp_path / "full.h5", progress=False)
    out, resume = tmp_path / "run.h5", None
    for k in range(20):
        report = run_scene(_scene(0.04, extra), out, checkpoint=tmp_path / f"ck{k}.h5", resume=resume,
                           progress=False, max_wall_s=0.0)
        resume = tmp_path / f"ck{k}.h5"
        if report.status != "paused":
            break
    assert k >= 2 and report.ok and report.step == 120
    np.testing.assert_array_equal(np.asarray(report.state.f), np.asarray(full.state.f))
    whole, continued = read_run(tmp_path / "full.h5"), read_run(out)
    np.testing.assert_array_equal(continued["time"], whole["time"])
    for name in ("kinetic_energy", "mass_drift", "max_mach"):
        np.testing.assert_array_equal(continued["diagnostics"][name], whole["diagnostics"][name])
    np.testing.assert_array_equal(continued["fields"]["time"], whole["fields"]["time"])
    np.testing.assert_array_equal(continued["fields"]["velocity"], whole["fields"]["velocity"])
    assert continued["attrs"]["start_step"] == 0 and continued["results"]["status"] == "completed"
    assert continued["results"]["decay_rate_error"] == pytest.approx(whole["results"]["decay_rate_error"], rel=1e-12)
    assert not list(tmp_path.glob("*before-resume*"))


def test_a_step_zero_restart_continues_without_a_second_initial_record(tmp_path, capsys):
    """A first chunk that fails (here on an impossible mass-drift limit) leaves the restart file of step 0; resumed
    into the same run file with the limit relaxed, the run has its step-0 record and snapshot once. A run file of
    other physics at the same path is not continued but replaced, with a message."""
    extra = ["run.field_interval=0.012"]
    out, ck = tmp_path / "run.h5", tmp_path / "ck.h5"
    failed = run_scene(_scene(0.04, extra + ["run.max_mass_drift=1e-30"]), out, checkpoint=ck, progress=False)
    assert failed.status == "failed" and failed.step == 0
    done = run_scene(_scene(0.04, extra), out, resume=ck, progress=False)
    run = read_run(out)
    steps = np.rint(run["time"] / run["attrs"]["dt"]).astype(int)
    assert done.ok and list(steps) == list(range(0, 121, 12))
    assert list(np.rint(run["fields"]["time"] / run["attrs"]["dt"]).astype(int)) == [0, 36, 72, 108]
    other = tmp_path / "other.h5"
    run_scene(_scene(0.04, ["numerics.tau=0.7"]), other, progress=False)  # another τ: other physics
    again = run_scene(_scene(0.04, extra), other, resume=ck, progress=False)
    assert again.ok and "is not this run's file" in capsys.readouterr().err
    assert read_run(other)["attrs"]["tau"] == run["attrs"]["tau"]


def test_a_run_killed_outright_resumes_from_its_periodic_checkpoint(tmp_path):
    """SIGKILL leaves no chance to write a restart file at the end; with `[run] checkpoint_interval` short the run
    has written one after a chunk, and resuming from it into the same run file completes the run with its records
    from step 0."""
    out, checkpoint = tmp_path / "p.h5", tmp_path / "ck.h5"
    scene = ["poiseuille", "--set", "run.chunk_steps=96", "--set", "run.checkpoint_interval=0.001"]
    args = [*scene, "--checkpoint", str(checkpoint)]
    proc = _start_and_wait(args, out, 4)
    proc.kill()
    proc.communicate(timeout=120)
    assert checkpoint.exists()
    segment = _cli("run", *scene, "--quiet", "--resume", str(checkpoint), "--out", str(tmp_path / "rest.h5"))
    assert segment.returncode == 0, segment.stderr
    joined = read_segments([out, tmp_path / "rest.h5"])  # the killed part's records past the restart step go
    resumed = _cli("run", *args, "--quiet", "--resume", str(checkpoint), "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    run = read_run(out)
    assert run["results"]["steps"] == 18432 and run["attrs"]["start_step"] == 0
    steps = np.rint(run["time"] / run["attrs"]["dt"]).astype(int)
    assert steps[0] == 0 and steps[-1] == 18432 and np.all(np.diff(steps) > 0)
    np.testing.assert_array_equal(joined["time"], run["time"])
    np.testing.assert_array_equal(joined["diagnostics"]["max_speed"], run["diagnostics"]["max_speed"])


def test_resume_refuses_a_different_lattice(tmp_path):
    run_scene(_scene(0.02), tmp_path / "a.h5", checkpoint=tmp_path / "ck.h5", progress=False)
    other = load_scene("taylor_green", ["run.duration=0.04"])  # 32³ instead of 16 x 16 x 8
    with pytest.raises(Exception, match="checkpoint"):
        run_scene(other, tmp_path / "b.h5", resume=tmp_path / "ck.h5", progress=False)


def test_resume_refuses_other_physics_and_names_it(tmp_path):
    """A scene with another fluid density or gravity (same lattice and time step) resumed from a
    checkpoint would run a wrong trajectory: refused, naming each differing key with both values; a
    changed [run] table is accepted, and so is the scene's `origin` (the plug-in that wrote it: a checkpoint
    written before scenes recorded it resumes)."""
    from jaxbed.driver import physics_differences

    text = _scene(0.02).to_toml()
    assert physics_differences(text, _scene(0.04).to_toml()) == []
    assert physics_differences(text, 'origin = "derksen"\n' + text) == []
    changed = _scene(0.02, ["fluid.density=1100.0", "fluid.gravity=[0.0, 0.0, -9.81]"]).to_toml()
    lines = physics_differences(text, changed)
    assert len(lines) == 2 and lines[0] == "fluid.density: 1000.0 -> 1100.0", lines
    assert lines[1].startswith("fluid.gravity: [0.0, 0.0, 0.0] -> [0.0, 0.0, -9.81]"), lines
    run_scene(_scene(0.02), tmp_path / "a.h5", checkpoint=tmp_path / "ck.h5", progress=False)
    with pytest.raises(Exception, match=r"fluid\.density: 1000\.0 -> 1100\.0"):
        run_scene(_scene(0.04, ["fluid.density=1100.0"]), tmp_path / "b.h5", resume=tmp_path / "ck.h5",
                  progress=False)


def test_failed_diagnostic_stops_with_step_and_name(tmp_path):
    scene = _scene(extra=["run.max_mass_drift=1e-30"])
    report = run_scene(scene, tmp_path / "run.h5", progress=False)
    assert report.status == "failed"
    assert "mass_drift" in report.message and "step 12" in report.message
    run = read_run(tmp_path / "run.h5")  # what was written stays readable
    res = run["results"]
    assert res["status"] == "failed" and len(run["time"]) >= 2
    # the summary and /results agree with the file: records to the failing chunk's end, the step that failed,
    # and the last state whose chunk passed every check (the one returned)
    dt = run["attrs"]["dt"]
    assert res["steps_recorded"] == round(run["time"][-1] / dt) and res["failed_at_step"] == 12
    assert res["steps"] == res["healthy_step"] == report.step == int(report.state.step) < res["failed_at_step"]
    assert f"records to step {res['steps_recorded']}" in report.message


def test_a_runaway_light_sphere_is_stopped_by_the_particle_mach_check(tmp_path):
    """ρ_p/ρ = 1.0001 at 6 cells per diameter without the virtual mass: the internal-fluid coupling spins the
    sphere up until its surface moves faster than the lattice can carry (it used to end "completed" with |ω|
    grown 10⁶×); the particle Mach check stops it, naming the spin, before anything is NaN."""
    scene = load_scene("settling_sphere", ["particle[0].density=1000.1", "numerics.dx=1.866666666667e-4",
                                           "run.duration=0.35", "run.record_interval=0.01"])
    report = run_scene(scene, tmp_path / "light.h5", progress=False)
    assert report.status == "failed" and "a particle moves at Mach" in report.message, report.message
    assert "surface speed from its spin" in report.message
    d = read_run(tmp_path / "light.h5")["diagnostics"]
    bad = int(np.nonzero(d["particle_mach"] > scene.numerics.mach_limit)[0][0])
    assert np.all(np.isfinite(d["max_speed"][:bad + 1]))  # caught while the fluid was still finite
    assert d["max_surface_speed"][bad] > d["max_particle_speed"][bad]  # a runaway spin, not a fall


def test_check_names_nan_and_mach():
    series = {name: np.array([0.0, 0.0]) for name in diag.NAMES}
    series["max_speed"] = np.array([0.01, np.nan])
    with pytest.raises(diag.InstabilityError, match="step 20: diagnostic max_speed is nan"):
        diag.check(series, np.array([10, 20]), mach_limit=0.3, max_mass_drift=1e-3)
    series["max_speed"][:] = 0.0
    series["max_mach"] = np.array([0.1, 0.4])
    with pytest.raises(diag.InstabilityError, match="step 20: max_mach = 0.4 exceeds"):
        diag.check(series, np.array([10, 20]), mach_limit=0.3, max_mass_drift=1e-3)
    series["max_mach"][:] = 0.0
    series["particle_mach"] = np.array([0.0, 0.35])
    with pytest.raises(diag.InstabilityError, match="step 20: a particle moves at Mach 0.35"):
        diag.check(series, np.array([10, 20]), mach_limit=0.3, max_mass_drift=1e-3)


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "jaxbed", *args], capture_output=True, text=True, **kw)


def test_cli_bad_scene_exits_nonzero_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[domain]\nsize = [1e-3, 1e-3, 1e-3]\n[numerics]\ndx = 1e-4\ntau = 0.5\n[run]\nduration = 1.0\n')
    result = _cli("run", str(bad), "--out", str(tmp_path / "x.h5"))
    assert result.returncode == 2
    assert "numerics.tau = 0.5" in result.stderr and "Traceback" not in result.stderr
    result = _cli("show", "taylor_green", "--set", "fluid.viscosty=1e-6")
    assert result.returncode == 2 and "viscosty" in result.stderr and "viscosity" in result.stderr


def test_cli_refuses_colliding_or_unwritable_output_paths_before_building(tmp_path):
    """Each would have destroyed data or failed only after the whole run: the run file and the checkpoint
    the same file, the run file the restart file being resumed, the run file the scene file, a
    checkpoint under a regular file. Refused with exit 2 and no traceback, before the scene is even
    read (the scene file here is invalid, and the message is the path's, not the scene's); the scene
    file is kept."""
    scene = tmp_path / "scene.toml"
    scene.write_text('[domain]\nsize = [1e-3, 1e-3, 1e-3]\n[numerics]\ndx = 1e-4\ntau = 0.5\n[run]\nduration = 1.0\n')
    before = scene.read_text()
    blocker = tmp_path / "plain"
    blocker.write_text("not a folder")
    x = str(tmp_path / "x.h5")
    cases = [(["--out", x, "--checkpoint", x], "--out and --checkpoint are the same file"),
             (["--resume", x, "--out", x], "--out and --resume are the same file"),
             (["--out", str(scene)], "is the scene file itself"),
             (["--out", x, "--checkpoint", str(blocker / "ck.h5")], "--checkpoint")]
    for extra, fragment in cases:
        result = _cli("run", str(scene), *extra)
        assert result.returncode == 2 and fragment in result.stderr, result.stderr
        assert "Traceback" not in result.stderr and "numerics.tau" not in result.stderr
    assert scene.read_text() == before and not (tmp_path / "x.h5").exists()


def test_missing_checkpoint_folder_is_created_up_front(tmp_path):
    from jaxbed.cli import check_run_paths

    ck = tmp_path / "new" / "deeper" / "ck.h5"
    assert check_run_paths("taylor_green", tmp_path / "run.h5", str(ck), None) is None
    assert ck.parent.is_dir()
    assert check_run_paths("taylor_green", tmp_path / "run.h5", str(tmp_path / "run.h5"), None) is not None


def test_show_compile_measures_the_runs_chunks(capsys):
    """`show --compile` builds the scene and compiles each distinct chunk of its run without running it."""
    assert main(["show", "taylor_green", "--set", "run.chunk_steps=45", "--compile"]) == 0
    out = capsys.readouterr().out
    scene = load_scene("taylor_green", ["run.chunk_steps=45"])
    assert "compile" in out and "measured on this machine" in out
    for n, every in scene.chunk_shapes():
        assert f"{n} x {every} steps:" in out


def test_cli_show_and_scenes():
    result = _cli("show", "poiseuille")
    assert result.returncode == 0 and "tau" in result.stdout and "Mach" in result.stdout
    result = _cli("scenes")
    assert "taylor_green" in result.stdout and "poiseuille" in result.stdout


def _start_and_wait(args, out, records: int):
    """Start `python -m jaxbed run ...`; return the process once the run file holds `records` records."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "jaxbed", "run", *args, "--out", str(out), "--quiet"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        time.sleep(0.2)
        try:
            if out.exists() and len(read_run(out)["time"]) >= records:
                break
        except OSError:
            pass
    return proc


def test_ctrl_c_stops_after_chunk_and_keeps_file(tmp_path):
    """One Ctrl-C: the run stops after the chunk in flight, keeps its records and /results, and exits 130
    (not 1, the code of a failed run)."""
    out = tmp_path / "p.h5"
    proc = _start_and_wait(["poiseuille", "--set", "run.chunk_steps=96"], out, 3)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    run = read_run(out)
    assert run["results"]["status"] == "interrupted"
    assert 0 < run["results"]["steps"] < 18432 and run["results"]["steps"] == round(run["time"][-1] / run["attrs"]["dt"])
    assert "interrupted by Ctrl-C (SIGINT) at step" in stderr


def test_sigterm_is_a_ctrl_c_and_run_checkpoint_true_writes_one(tmp_path):
    """SIGTERM (a batch system's stop) stops like Ctrl-C, exit 143; `[run] checkpoint = true` writes the
    restart file next to the run file, and the run resumes from it to the end."""
    out = tmp_path / "p.h5"
    proc = _start_and_wait(["poiseuille", "--set", "run.chunk_steps=96", "--set", "run.checkpoint=true"], out, 3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, (stdout, stderr)
    checkpoint = tmp_path / "p-checkpoint.h5"
    assert checkpoint.exists() and "interrupted by SIGTERM" in stderr and str(checkpoint) in stdout
    stopped = read_run(out)["results"]["steps"]
    assert 0 < stopped < 18432
    resumed = _cli("run", "poiseuille", "--quiet", "--set", "run.checkpoint=true", "--resume", str(checkpoint),
                   "--out", str(tmp_path / "rest.h5"))
    assert resumed.returncode == 0, resumed.stderr
    assert read_run(tmp_path / "rest.h5")["results"]["steps"] == 18432


def test_a_second_ctrl_c_stops_at_once_with_the_last_finished_chunk(tmp_path):
    """A 64³ Taylor–Green run in one chunk of 3000 steps (minutes here): the first Ctrl-C would wait for the
    chunk, a second one abandons it; the process exits 130 within seconds, with /results and the checkpoint
    of the last finished state (step 0)."""
    out = tmp_path / "tg.h5"
    big = ["taylor_green", "--set", "domain.size=[0.0128, 0.0128, 0.0128]", "--set", "run.duration=1.0",
           "--set", "run.record_interval=0.25", "--checkpoint", str(tmp_path / "ck.h5")]
    proc = _start_and_wait(big, out, 1)
    time.sleep(3.0)  # into the first chunk
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    t0 = time.time()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and time.time() - t0 < 20, (stdout, stderr)
    assert "stopped at once by a second signal at step 0" in stderr
    assert read_run(out)["results"]["status"] == "interrupted" and (tmp_path / "ck.h5").exists()


def test_a_scene_larger_than_this_machine_is_refused_by_show_and_run(tmp_path):
    """10⁴ cells per side: the populations alone exceed any machine's memory; `show` and `run` refuse it
    with the figures (exit 2) instead of printing an estimate or dying in numpy."""
    big = ["--set", "numerics.dx=1e-4", "--set", "domain.size=[1.0, 1.0, 1.0]"]
    for command in (["show", "taylor_green"], ["run", "taylor_green", "--out", str(tmp_path / "x.h5")]):
        result = _cli(*command, *big)
        assert result.returncode == 2 and "GiB for its lattice populations" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
    assert not (tmp_path / "x.h5").exists()
