"""`jaxbed bench tradeoff` on its tiniest settings: the report's structure, measured (finite, positive)
errors and times, and the recommendation rule. No timing assertions."""

import json
import math

from jaxbed.bench import tradeoff


def test_tradeoff_smoke_report(tmp_path):
    out, md, png = tmp_path / "t.json", tmp_path / "t.md", tmp_path / "t.png"
    tradeoff.main(["--smoke", "--problems", "stokes", "settling", "--out", str(out), "--markdown", str(md),
                   "--plot", str(png)])
    report = json.loads(out.read_text())
    assert report["benchmark"] == "tradeoff" and report["problems"] == ["stokes", "settling"]
    assert png.stat().st_size > 0 and "| problem | knob |" in md.read_text()
    rows = report["rows"]
    assert {r["problem"] for r in rows} == {"stokes", "settling"}
    for r in rows:
        assert r["status"] == "ok", r
        for key in ("time_s", "compile_s", "peak_rss_mib", "result"):
            assert math.isfinite(r[key]) and r[key] > 0, (key, r)
        assert r["steps"] > 0 and r["settings"]["precision"] in ("float32", "float64")
    stokes = [r for r in rows if r["problem"] == "stokes"]
    assert {r["settings"]["precision"] for r in stokes} == {"float32", "float64"}
    for r in stokes:  # K of the d = 4 array against 2.842: a measured, non-zero error
        assert 0 < r["error"] < 1 and abs(r["error"] - abs(r["result"] / tradeoff.SANGANI_ACRIVOS_K - 1)) < 1e-12
    settling = [r for r in rows if r["problem"] == "settling"]
    ref = [r for r in settling if r["is_reference"]]
    assert len(ref) == 1 and ref[0]["settings"]["d"] == 5 and ref[0]["error"] == 0
    other = [r for r in settling if not r["is_reference"]]
    assert other and all(math.isfinite(r["error"]) and r["error"] > 0 for r in other)
    assert report["not_available"] == []  # every knob of the plan exists (the marker-pair contact mode too)


def test_tradeoff_runs_only_the_named_knobs(tmp_path):
    """`--knobs` runs the default setting and the named knobs' other values, nothing else."""
    out = tmp_path / "k.json"
    tradeoff.main(["--smoke", "--problems", "stokes", "--knobs", "precision", "--out", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [(r["knob"], r["value"], r["is_default"]) for r in rows] == [("d", 4, True), ("precision", "float32", False)]
    assert all(r["status"] == "ok" and math.isfinite(r["change"]) for r in rows)


def _row(cells, depth_error, time_s, reference=False, status="ok"):
    return {"problem": "derksen", "settings": {"cells_per_db": cells}, "is_reference": reference,
            "status": status, "error": depth_error, "time_s": time_s}


def test_recommendation_is_cheapest_within_tolerance():
    rows = [_row(10, 0.0, 100.0, reference=True), _row(4, 0.30, 3.0), _row(5, 0.10, 8.0), _row(6, 0.05, 20.0),
            _row(3, float("nan"), 1.0, status="unstable")]
    rec = tradeoff.recommend(rows)
    assert rec["setting"] == {"cells_per_db": 5} and rec["meets_acceptance"] and abs(rec["time_ratio"] - 0.08) < 1e-12
    rows[2]["time_s"] = 15.0  # the cheapest within 15 % now takes 15 % of the reference time
    rec = tradeoff.recommend(rows)
    assert rec["setting"] == {"cells_per_db": 5} and not rec["meets_acceptance"]
    assert tradeoff.recommend(rows[:2])["setting"] is None
