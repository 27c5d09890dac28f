"""`jaxbed bench coupled`: interleaved timing and the report's rows (tiny lattice, CI)."""

import time

import numpy as np

from jaxbed.bench.coupled import interleaved_ms, main


def test_interleaved_timing_gives_one_row_per_repeat_and_the_ratio_of_known_sleeps():
    def sleeper(seconds):
        def fn():
            time.sleep(seconds)
            return np.zeros(1)
        return fn

    times = interleaved_ms([(sleeper(0.004), ()), (sleeper(0.012), ())], steps=1, repeats=3)
    assert times.shape == (3, 2)
    assert np.all(times[:, 0] >= 4.0) and np.all(times[:, 1] >= 12.0)  # ms, sleep is a lower bound
    assert 1.5 < np.median(times[:, 1] / times[:, 0]) < 4.0  # 3 nominal, loose for scheduler jitter


def test_bench_coupled_reports_the_step_the_fluid_baseline_and_the_stage(tmp_path):
    report = main(["--size", "16", "--counts", "0", "1", "--diameter", "4", "--steps", "1", "--repeats", "2",
                   "--json", str(tmp_path / "coupled.json")])
    empty, one = report["rows"]
    assert empty["markers"] == 0 and empty["ratio"] == 1.0 and empty["step_ms"] == empty["fluid_ms"] > 0
    assert one["markers"] > 0 and one["step_ms"] > 0 and one["fluid_ms"] > 0 and one["particle_stage_ms"] > 0
    assert one["ratio"] > 0 and (tmp_path / "coupled.json").exists()
