"""Contact benchmark: dry step time and contacts per second for 10³, 5·10³, 2·10⁴ packed spheres, the
neighbour-rebuild cost, a frictionless/lubrication-free variant, and the contact share of the coupled
step of a 64×64×112 bed (fluid only vs fluid + IBM vs full).

    python benchmarks/contacts.py [--sizes 1000 5000 20000] [--steps 5] [--repeats 3] [--skip-coupled]
                                  [--out contacts.json] [--markdown contacts.md]

Writes the JSON report (default contacts.json) and prints the Markdown tables; `jaxbed bench contacts`
runs the same code (`jaxbed/bench/contacts.py`, where the cases are described) without a default file.
"""

from jaxbed.bench import contacts
from jaxbed.bench.output import script

if __name__ == "__main__":
    script(contacts.main, "contacts.json")
