"""benchmarks/like_for_like.py: the paper's cases at the closest configuration run here, in its --quick form, and
the pieces its table rests on (the overrides per case, the clearance over the fixed layer)."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from .scripts import load_benchmark


def _l4l():
    return load_benchmark("like_for_like")


def _args(**kw):
    base = dict(cells=6.0, seed=0, contact_mode="analytic", bed_depth_db=16.0, horizontal_gap_db=6.62,
                bed_cache=None, quick=False, bed_settling="wet")
    base.update(kw)
    return argparse.Namespace(**base)


def test_quick_row_runs_past_first_contact_and_a_rerun_reads_it(tmp_path):
    """The quick base case touches the bed (finite Re_i near the scale of the paper's 350, whose fall it shares,
    and a depth), is not at rest (so not like for like), its path is drawn with the paper's depth, and a rerun
    reads its JSON row instead of running."""
    l4l = _l4l()
    args = ["--quick", "--out", str(tmp_path), "--bed-cache", str(tmp_path / "beds"), "--quiet"]
    (row,) = l4l.main(args)["rows"]
    assert row["case"] == "base_case" and row["shape"] == [24, 24, 90]
    assert row["tau"] == pytest.approx(0.5 + 3 * 6**2 / 9600)  # the paper's Mach number at 6 cells per d_b
    assert 150 < row["re_i"] < 400 and math.isfinite(row["depth_db"])
    assert row["first_contact_s"] < row["horizon_s"] and not math.isfinite(row["rest_after_contact"])
    assert math.isfinite(row["clearance_db"]) and row["max_mach"] > 0
    assert any("settled dry" in d for d in row["differences"])
    table = (tmp_path / "like_for_like.md").read_text()
    assert "| base_case | 350 |" in table and "no: not at rest" in table
    fig = l4l.path_figure([row])  # also written beside the table
    assert (tmp_path / "like_for_like.png").stat().st_size > 0
    (paper_line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == "paper:base_case"]
    assert paper_line.get_ydata()[0] == -1.32  # the paper's s, below the bed surface
    mtime = (tmp_path / f"{row['stem']}.json").stat().st_mtime_ns
    (again,) = l4l.main(args)["rows"]
    assert again["depth_db"] == row["depth_db"]
    assert (tmp_path / f"{row['stem']}.json").stat().st_mtime_ns == mtime
    (reported,) = l4l.main(["--report", "--out", str(tmp_path)])["rows"]
    assert (reported["stem"], reported["re_i"], reported["depth_db"]) == (row["stem"], row["re_i"], row["depth_db"])


def test_case_overrides_keep_the_papers_case_but_the_listed_differences():
    """At 6 cells per d_b the paper's Mach number gives τ = 1/2 + 3·6²/9600 = 0.51125; the horizontal cylinders are
    released 6.62 d_b above the bed, the vertical one at the paper's 3.62; a shallower bed lowers the box by the same
    depth (the 11.9 d_b of liquid above the bed kept); each change shows in the differences."""
    from jaxbed.scene import preview_scene

    l4l = _l4l()
    base = preview_scene("base_case", l4l.case_sets("base_case", _args()))
    assert base.spec.case.gap_db == 3.62 and base.spec.case.domain_db == (16.0, 16.0, 28.0)
    assert base.spec.figures["tau"] == pytest.approx(0.5 + 3 * 36 / 9600)
    assert base.spec.case.bed_settling == "wet" and base.n_bed == 4850
    horizontal = preview_scene("horizontal_gamma4", l4l.case_sets("horizontal_gamma4", _args()))
    assert horizontal.spec.case.gap_db == 6.62
    assert any("6.62" in d for d in l4l.differences("horizontal_gamma4", _args()))
    shallow = preview_scene("base_case", l4l.case_sets("base_case", _args(bed_depth_db=8.0)))
    assert shallow.spec.case.domain_db == (16.0, 16.0, 20.0) and shallow.spec.case.bed_depth_db == 8.0
    assert any("8 d_b deep" in d for d in l4l.differences("base_case", _args(bed_depth_db=8.0)))
    shifted = preview_scene("base_case", l4l.case_sets("base_case", _args(), offset_db=-4.0))
    assert shifted.spec.case.offset_db == -4.0
    dry = _args(bed_settling="dry")
    assert preview_scene("base_case", l4l.case_sets("base_case", dry)).spec.case.bed_settling == "dry"
    assert l4l._stem("base_case", dry, 0.0) == "base_case-6-s0-dry" and l4l._stem("base_case", _args(), 4.0) == \
        "base_case-6-s0-x+4"
    with pytest.raises(ValueError, match="case"):
        l4l.case_sets("no_such_case", _args())


def test_paper_contact_ranges_keep_the_16_cell_ranges_in_d_b_and_the_same_spring():
    """`--contact-ranges paper` at 6 cells per d_b: δ₀ = 0.1·6/16 = 0.0375 and δ_d = 6/16 = 0.375 cells (the paper's
    0.1Δx and Δx at 16 cells per d_b, in d_b); the weight rule k = W/(0.6 δ₀) is then the same spring as the default
    reading's 16/6 × W/(0.6·0.1), so only the ranges differ; the row's stem and differences say so."""
    from jaxbed.scene import preview_scene

    l4l = _l4l()
    lattice = preview_scene("base_case", l4l.case_sets("base_case", _args())).skeleton
    paper_args = _args(contact_ranges="paper")
    paper = preview_scene("base_case", l4l.case_sets("base_case", paper_args)).skeleton
    assert (lattice.contact.spring_range, lattice.contact.lubrication_range) == (0.1, 1.0)
    assert paper.contact.spring_range == pytest.approx(0.0375) and paper.contact.lubrication_range == pytest.approx(0.375)
    assert paper.contact_stiffness() == pytest.approx(lattice.contact_stiffness(), rel=1e-12)
    assert l4l._stem("base_case", paper_args, 0.0) == "base_case-6-s0-rpaper"
    assert any("δ_d = d_b/16" in d for d in l4l.differences("base_case", paper_args))
    assert l4l._stem("base_case", _args(), 0.0) == "base_case-6-s0"

def test_clearance_is_the_cylinder_lowest_point_over_the_fixed_tops():
    """A vertical cylinder (d_a = 2, ℓ_a = 8) whose centre falls from z = 12 to 9, over a fixed sphere (d = 1)
    centred at z = 1.5 and a free one higher up: its lowest point ends at 9 − 4 = 5, the fixed top is at 2, so the
    clearance is 3 d_b; lying flat at the last record (lowest point 9 − 1 = 8) the smallest is the middle record's
    10 − 4 − 2 = 4 d_b."""
    l4l = _l4l()
    upright = [1.0, 0.0, 0.0, 0.0]
    lying = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]

    def run(final_quaternion):
        z = np.array([12.0, 10.0, 9.0])
        pos = np.zeros((3, 3, 3))
        pos[:, 0, 2], pos[:, 1, 2], pos[:, 2, 2] = z, 1.5, 3.0
        quat = np.tile(upright, (3, 3, 1)).astype(float)
        quat[-1, 0] = final_quaternion
        parts = {"group": np.array(["alien", "bed", "bed"]), "fixed": np.array([False, True, False]),
                 "shape": np.array(["cylinder", "sphere", "sphere"]),
                 "diameter": np.array([2.0, 1.0, 1.0]), "length": np.array([8.0, 0.0, 0.0])}
        return {"particles": parts, "series_particles": {"position": pos, "quaternion": quat}}

    assert l4l.clearance_db(run(upright)) == pytest.approx(3.0)
    assert l4l.clearance_db(run(lying)) == pytest.approx(4.0)


def test_fit_file_targets_the_published_depth_on_the_run_configuration(tmp_path):
    """The calibration file for the horizontal γ = 4 case fits the single μ to the paper's s̄ = 3.03 d_b on the scene
    with the same overrides as its like-for-like run, and reads as a valid calibration; a case whose depth the text
    does not state is refused with the list of those that have one."""
    from jaxbed.calibration.config import read_calibration

    l4l = _l4l()
    args = _args(out=str(tmp_path), offsets=[0.0])
    cal = read_calibration(l4l.fit_file("horizontal_gamma4", args))
    (target,) = cal.targets
    assert [p.name for p in cal.parameters] == ["mu"] and target["depth"] == 3.03
    assert target["scene"] == "horizontal_gamma4" and target["set"] == l4l.case_sets("horizontal_gamma4", args)
    three = read_calibration(l4l.fit_file("horizontal_gamma4", _args(out=str(tmp_path), offsets=[0.0, 4.0, -4.0])))
    assert [t["depth"] for t in three.targets] == [3.03] * 3
    assert three.targets[2]["depth_sigma"] == pytest.approx(target["depth_sigma"] * math.sqrt(3))
    assert "derksen.offset_db=-4" in three.targets[2]["set"]
    with pytest.raises(ValueError, match="base_case"):
        l4l.fit_file("lateral_8", args)


def test_the_verdict_needs_a_lasting_rest_and_a_positive_clearance():
    """A row is like for like only at rest for at least REST_SPAN time units before the horizon and with the
    cylinder never on the fixed layer; each failing condition is named."""
    l4l = _l4l()
    base = {"case": "base_case", "stem": "x", "offset_db": 0.0, "re_i": 330.0, "depth_db": 1.2, "angle_deg": 80.0,
            "horizon_after_contact": 90.0, "end_speed_ratio": 0.001, "max_mach": 0.4, "differences": ["d"],
            "wall_s": 1.0}
    rows = {"yes": dict(base, rest_after_contact=40.0, clearance_db=2.0),
            "no: not at rest": dict(base, rest_after_contact=88.0, clearance_db=2.0),
            "no: reached the fixed layer": dict(base, rest_after_contact=40.0, clearance_db=-0.1)}
    for verdict, row in rows.items():
        assert f"| {verdict} |" in l4l.table([row]), verdict
    assert l4l.at_rest_for(dict(base, rest_after_contact=math.nan)) == 0.0
