"""The fluid and coupled steps under the compiler's automatic partitioning over 4 (fake CPU) devices:
the same result as one device, and only halo planes and marker-sized reductions communicated
(`benchmarks/sharding_collectives.py`; run in a subprocess, since the device count is fixed when jax
starts)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_sharded_step_equals_one_device_and_communicates_halos_only(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = tmp_path / "sharding.json"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sharding_collectives.py"), "--quick", "--out", str(out)],
                   check=True, env=env, cwd=ROOT, capture_output=True, timeout=900)
    rows = json.loads(out.read_text())["rows"]
    assert [r["spheres"] for r in rows] == [0, 2]
    for r in rows:
        assert r["max_abs_difference_to_one_device"] < 1e-6  # float32 round-off of a differently fused step
        assert r["collectives"]["all-gather"] == 0 and r["collectives"]["all-to-all"] == 0
        # the halo: the 10 populations with c_x ≠ 0, plus the free-slip walls' reflected reads (≤ 1.5×)
        assert r["halo_bytes_per_device"] <= r["permute_bytes_per_device"] <= 1.5 * r["halo_bytes_per_device"]
        for shape in r["collective_shapes"].get("all-reduce", []):  # never a lattice field
            assert "16,16" not in shape and "32,16" not in shape, shape
    assert rows[0]["collectives"]["all-reduce"] == 0
