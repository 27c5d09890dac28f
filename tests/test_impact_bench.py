"""benchmarks/impact.py: the fall to first contact per resolution, in its --quick form, and the order estimate."""

from __future__ import annotations

import json
import math

import pytest

from .scripts import load_benchmark


def _impact():
    return load_benchmark("impact")


def test_observed_order_of_a_known_series():
    """f(n) = 1 + 3 n⁻² at n = 6, 8, 12 (unequal refinement ratios 4/3 and 3/2): p = 2, limit 1."""
    impact = _impact()
    cells = [6.0, 8.0, 12.0]
    p, limit = impact.observed_order([1.0 + 3.0 / n**2 for n in cells], cells)
    assert p == pytest.approx(2.0, rel=1e-6) and limit == pytest.approx(1.0, rel=1e-9)
    assert impact.observed_order([1.0, 2.0, 1.5], cells) == (None, None)  # oscillating: no order


def test_quick_fall_stops_at_first_contact_and_resumes_from_its_files(tmp_path):
    """The base case in a 4·4 d_b box over a 2.5 d_b bed at 4 and 6 cells per d_b: each run stops at the step
    the gap falls below δ₀ = 0.1Δ (and goes on to the next record); lubrication (from δ_d = Δ) has slowed the cylinder by then, so
    Re_i < Re at lubrication onset <= the fall's largest Re; a rerun reads the JSON files instead of running."""
    impact = _impact()
    rows = impact.main(["--quick", "--out", str(tmp_path), "--bed-cache", str(tmp_path / "beds")])
    assert [r["cells_per_db"] for r in rows] == [4.0, 6.0]
    for r in rows:
        # on past contact to the built-in scene's next record (every `record_every` steps), then stopped
        assert r["contact_step"] <= r["steps"] < r["contact_step"] + r["record_every"] + 25
        assert r["re_i_first_record"] < r["re_i"]  # the record-based reading is late and low
        assert r["steps"] < impact.fall_steps(impact.case_at("base_case", r["cells_per_db"], True))
        assert 0 < r["re_i"] < r["re_lubrication_onset"] <= r["re_max"] + 1e-9
        assert r["bed_spheres_fixed"] > 0 and math.isfinite(r["max_mach"])
    assert (tmp_path / "impact.md").read_text().count("| base_case |") == 3
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")}
    again = impact.main(["--quick", "--out", str(tmp_path), "--bed-cache", str(tmp_path / "beds")])
    assert [r["re_i"] for r in again] == [r["re_i"] for r in rows]
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.json")} == before
    assert json.loads((tmp_path / "base_case-4-quick.json").read_text())["paper_re_i"] == 350.0
