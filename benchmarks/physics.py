"""'Model only what a scene requires', measured: the step of the reduced Derksen scene (derksen_mini)
with each physics piece on and off — fluid (wet/dry), lubrication, friction history, cylinder
geometry, fixed particles' internal momentum — against the all-on step in the same run.

    python benchmarks/physics.py [--scene derksen_mini] [--steps 5] [--dry-steps 50] [--repeats 5]
                                 [--out physics.json] [--markdown physics.md]

Writes the JSON report (default physics.json) and prints the Markdown table; `jaxbed bench physics`
runs the same code (`jaxbed/bench/physics.py`, where the cases are described) without a default file.
"""

from jaxbed.bench import physics
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(physics.main, "physics.json")
