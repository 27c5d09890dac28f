"""Figures of the fluid validation scenes: the Poiseuille profile against the parabola, and the Taylor–Green
slice in the vortex's own plane."""

from __future__ import annotations

import numpy as np

from jaxbed.driver import run_scene
from jaxbed.io import read_run
from jaxbed.plot import _slice_axis, plot_run, poiseuille_figure
from jaxbed.scene import load_scene


def test_poiseuille_run_gets_a_profile_panel_against_the_parabola(tmp_path):
    """A channel run (3 H²/ν, the built-in scene) writes a profile figure whose lattice profile matches
    u = g z (H − z)/(2ν) to the scene's own L2 error (`/results/profile_error`), well under 1 %."""
    scene = load_scene("poiseuille", ["run.duration=30.72", "run.field_interval=30.72"])
    report = run_scene(scene, tmp_path / "p.h5", progress=False)
    run = read_run(tmp_path / "p.h5")
    fig = poiseuille_figure(run)
    assert fig is not None
    title = fig.axes[0].get_title()
    error = float(title.rsplit("L2 error", 1)[1])
    assert error < 1e-2
    assert abs(error - report.results["profile_error"]) < 1e-6  # the same comparison as the run's results
    lattice = fig.axes[0].lines[1]
    assert len(lattice.get_xdata()) == 32
    made = plot_run(tmp_path / "p.h5")
    assert tmp_path / "p_profile.png" in made


def test_the_taylor_green_slice_is_taken_in_the_vortex_plane():
    assert _slice_axis({"attrs": {"scene": '[fluid]\ninitial = { kind = "taylor_green" }\n'}}) == "z"
    assert _slice_axis({"attrs": {"scene": '[fluid]\nviscosity = 1e-6\n'}}) == "y"
    assert _slice_axis({"attrs": {}}) == "y"


def test_no_profile_panel_for_a_scene_without_walls_or_force(tmp_path):
    run = {"attrs": {"scene": '[fluid]\nbody_force = [0.0, 0.0, 0.0]\n', "dx": 1e-4},
           "fields": {"time": np.array([1.0]), "velocity": np.zeros((1, 4, 4, 4, 3))}}
    assert poiseuille_figure(run) is None
