"""Speed–accuracy trade-off of every numerical knob: the error against a
reference, the run time (compile apart) and the peak memory on the Stokes drag of a periodic sphere
array, a settling sphere and the reduced Derksen scene (derksen_mini), with a Pareto plot.

    python benchmarks/tradeoff.py [--quick] [--problems stokes settling derksen] [--budget S]
                                  [--out tradeoff.json] [--markdown tradeoff.md] [--plot tradeoff.png]

Writes the JSON report (default tradeoff.json) and prints the Markdown table; `jaxbed bench tradeoff`
runs the same code (`jaxbed/bench/tradeoff.py`, where the problems and knobs are described) without a
default file.
"""

from jaxbed.bench import tradeoff
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(tradeoff.main, "tradeoff.json")
