"""benchmarks/resolution.py: one SI scene on several lattices, in its --quick form (6 and 7 cells per d_b, to just
past first contact), and the calibration file it writes for the coarse-grid fit."""

from __future__ import annotations

import json
import math
import tomllib

import pytest

from .scripts import load_benchmark


def _resolution():
    return load_benchmark("resolution")


def test_quick_study_refines_the_lattice_only_and_resumes_from_its_files(tmp_path):
    """The same bed, box and horizon in SI on 6 and 7 cells per d_b: Δx scales as 1/n and Δt as 1/n² (τ kept),
    the physical contact ranges grow in cells as n/6; both runs touch the bed (a finite Re_i and depth), and a
    rerun reads the JSON rows instead of running."""
    res = _resolution()
    args = ["--quick", "--out", str(tmp_path), "--bed-cache", str(tmp_path / "beds"), "--quiet"]
    rows = res.main(args)["rows"]
    assert [r["cells_per_db"] for r in rows] == [6.0, 7.0]
    coarse, fine = rows
    assert fine["shape"] == [28, 28, 70] and coarse["shape"] == [24, 24, 60]
    assert fine["dt_s"] / coarse["dt_s"] == pytest.approx((6 / 7) ** 2, rel=1e-12)
    assert fine["horizon_s"] == pytest.approx(coarse["horizon_s"], rel=0.02)
    assert fine["spring_range_cells"] == pytest.approx(0.1 * 7 / 6) and coarse["lubrication_range_cells"] == 1.0
    for r in rows:
        assert r["tau"] == 0.6 and math.isfinite(r["re_i"]) and r["re_i"] > 0 and math.isfinite(r["depth_db"])
        assert r["first_contact_s"] < r["horizon_s"]
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")}
    again = res.main(args)["rows"]
    assert [r["depth_db"] for r in again] == [r["depth_db"] for r in rows]
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")} == before
    assert "| physical | 7 | 0 |" in (tmp_path / "resolution.md").read_text()


def test_lattice_contacts_keep_the_scenes_ranges_and_the_fit_file_targets_the_given_depth(tmp_path):
    """`scene_at` with lattice contacts keeps δ₀ = 0.1 and δ_d = 1 cell at any resolution, with spring contacts δ_d
    only; the calibration file fits
    μ_bb on the written coarse scene to the given depth, and reads as a valid calibration."""
    from jaxbed.calibration.config import read_calibration

    res = _resolution()
    base = {"numerics": {"dx": 1e-5, "tau": 0.6}, "contact": {"spring_range": 0.1, "lubrication_range": 1.0},
            "run": {"duration": 0.05, "record_interval": 0.001, "chunk_steps": 50}}
    lattice = res.scene_at(base, 12.0, "lattice")
    physical = res.scene_at(base, 12.0, "physical")
    assert lattice["numerics"]["dx"] == physical["numerics"]["dx"] == pytest.approx(0.5e-5)
    assert lattice["contact"] == base["contact"]
    assert physical["contact"] == {"spring_range": pytest.approx(0.2), "lubrication_range": pytest.approx(2.0)}
    assert res.scene_at(base, 12.0, "spring")["contact"] == {"spring_range": pytest.approx(0.2), "lubrication_range": 1.0}
    assert "chunk_steps" not in lattice["run"] and lattice["run"]["duration"] == 0.05
    with pytest.raises(ValueError, match="contacts"):
        res.scene_at(base, 12.0, "paper")
    twin = res.base_scene(0, tmp_path / "beds")
    path = res.calibration_file(tmp_path, twin, 6.0, 0.4321)
    cal = read_calibration(path)
    target = tomllib.loads(path.read_text())["target"][0]
    assert target["depth"] == 0.4321 and not target["dry"] and (tmp_path / target["scene"]).exists()
    assert [p.name for p in cal.parameters] == ["mu_bb"]
    written = tomllib.loads((tmp_path / target["scene"]).read_text())
    assert written["numerics"]["dx"] == pytest.approx(twin["numerics"]["dx"])
    assert json.dumps(written["contact"]["friction_pairs"]) == json.dumps(twin["contact"]["friction_pairs"])
