"""benchmarks/gpu_check.py: the CPU rehearsal (--mini) of the one-call GPU check, and its failure isolation."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.py"


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=900)


@pytest.mark.slow
@pytest.mark.ci
def test_the_mini_rehearsal_runs_every_part_and_reports_consistent_figures(tmp_path):
    proc = _run("--out", str(tmp_path), "--mini")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    report = json.loads((tmp_path / "gpu_check.json").read_text())
    parts = report["parts"]
    assert list(parts) == ["bandwidth", "fluid_f32", "coupled", "base_case", "gradient", "fluid_f64"]
    assert all("error" not in p for p in parts.values())
    gbps = parts["bandwidth"]["GBps"]
    for name, itemsize in (("fluid_f32", 4), ("fluid_f64", 8)):
        assert {c["collision"] for c in parts[name]["cases"]} == {"bgk", "regularized"}
        for c in parts[name]["cases"]:
            assert c["bytes_per_node"] == 2 * 19 * itemsize  # one read and one write of Q = 19 populations
            assert c["roofline_fraction"] == pytest.approx(c["mlups_median"] * 1e6 * c["bytes_per_node"] / (gbps * 1e9))
    for row in parts["coupled"]["rows"]:
        # markers on a sphere retracted by 0.4 cells: ≈ π (d − 0.8)² / spacing² each
        spacing = 0.6 if row["setting"].startswith("paper") else 1.0
        expected = row["particles"] * math.pi * (6.0 - 0.8) ** 2 / spacing**2
        assert row["markers"] == pytest.approx(expected, rel=0.05)
        assert row["ratio"] > 1.0  # the particles cost something on top of the fluid step
    base = parts["base_case"]
    assert base["scene"] == "derksen_mini" and base["finite"] and base["ratio"] > 1.0
    assert base["projected_run_h"] == pytest.approx(base["run_steps"] * base["step_s"] / 3600)
    grad = parts["gradient"]
    assert grad["finite"] and grad["gradient"] < 0  # heavier spheres sink further: the mean height falls
    assert grad["gradient"] == pytest.approx(grad["central_difference"], rel=0.1)  # float32, h = 0.05
    assert grad["gradient_peak_GiB"] >= grad["forward_peak_GiB"]
    table = proc.stdout[proc.stdout.index("gpu_check (mini)"):]
    rows = table.splitlines()
    assert sum(r.startswith(("| bgk ", "| regularized ")) for r in rows) == 4  # 2 collisions × 2 precisions
    assert any(r.startswith("| gradient ") for r in rows) and "FAILED" not in table


def test_a_failing_part_is_recorded_and_the_others_go_on(tmp_path):
    # a bed cache that cannot be created: the base case fails, the bandwidth part before it is kept
    proc = _run("--out", str(tmp_path), "--mini", "--parts", "bandwidth", "base_case",
                "--bed-cache", "/dev/null/beds")
    assert proc.returncode == 1
    parts = json.loads((tmp_path / "gpu_check.json").read_text())["parts"]
    assert parts["bandwidth"]["GBps"] > 0 and "error" not in parts["bandwidth"]
    assert "error" in parts["base_case"] and parts["base_case"]["returncode"] != 0
    assert "FAILED" in proc.stdout
