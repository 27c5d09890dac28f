"""Stability map: for each collision operator, stable/unstable and the error over τ × Mach
(Taylor–Green), particle density ratio (a settling sphere) and friction × contact stiffness (a dry bed),
each at two resolutions.

    python benchmarks/stability.py [--parts fluid particle contact] [--quick]
                                   [--out stability.json] [--markdown stability.md] [--plot stability.png]

Writes the JSON report (default stability.json) and prints the Markdown tables; `jaxbed bench stability`
runs the same code (`jaxbed/bench/stability.py`, where the cases and criteria are described).
"""

from jaxbed.bench import stability
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(stability.main, "stability.json")
