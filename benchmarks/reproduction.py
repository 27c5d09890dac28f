"""Reduced-scale reproduction of Derksen's trends: depth and final angle against μ (vertical
cylinder) and γ (horizontal cylinder), with bed realizations of one case, from `reduced_base_case`.

    python benchmarks/reproduction.py [--cases ...] [--seeds 0] [--extra-seeds 1 2] [--steps N]
                                      [--dir reproduction] [--out reproduction.json] [--markdown reproduction.md]

Resumable: finished run files in --dir are read, not rerun. `jaxbed bench reproduction` runs the same code
(`jaxbed/bench/reproduction.py`, where the cases are described). ≈ 9 minutes per run on the 2-core CPU.
"""

from jaxbed.bench import reproduction
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(reproduction.main, "reproduction.json")
