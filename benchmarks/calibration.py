"""Calibration benchmark: depth s(μ_bb) against the AD slope for hard and smoothed friction
over several bed realizations, a twin-experiment fit of μ_bb, and the time and memory of forward- and
reverse-mode gradients against a forward run (dry and wet).

    python benchmarks/calibration.py [--parts sweep twin cost] [--seeds 0 1] [--steps 3000]
                                     [--widths 0 0.05 0.2] [--cost-steps 200]
                                     [--out calibration.json] [--markdown calibration.md]

Writes the JSON report (default calibration.json) and prints the Markdown tables; `jaxbed bench
calibration` runs the same code (`jaxbed/bench/calibration.py`, where the cases are described).
"""

from jaxbed.bench import calibration
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(calibration.main, "calibration.json")
