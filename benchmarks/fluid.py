"""Fluid benchmark: jaxbed's MLUPS, a plain-roll baseline, the memory bandwidth, and — in the
same run — XLB and lbmpy on the same lattice and sizes, with the ratios.

    python benchmarks/fluid.py [--sizes 64 96 128] [--json fluid.json] [--third-party-python PY]

`--third-party-python` names the interpreter of an environment with the `bench` extra
(`pip install -e '.[bench]'`: xlb 0.3.1, warp-lang 1.10.1, lbmpy); by default the current one is
tried. `jaxbed bench fluid` runs the jaxbed part alone.
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from jaxbed.bench import fluid


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[64, 96, 128])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", default="fluid.json")
    p.add_argument("--third-party-python", default=sys.executable)
    p.add_argument("--no-third-party", action="store_true")
    args = p.parse_args(argv)
    sizes = [str(n) for n in args.sizes]
    report = fluid.main(["--sizes", *sizes, "--repeats", str(args.repeats)])
    if not args.no_third_party:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "third_party.json"
            cmd = [args.third_party_python, str(Path(__file__).with_name("third_party.py")), "--sizes", *sizes,
                   "--repeats", str(args.repeats), "--json", str(out)]
            done = subprocess.run(cmd)
            report["third_party"] = json.loads(out.read_text()) if done.returncode == 0 and out.exists() else {
                "unavailable": f"{' '.join(cmd)} exited {done.returncode}"}
    with open(args.json, "w") as fh:
        json.dump(report, fh, indent=2)
    print(f"written {args.json}")


if __name__ == "__main__":
    main()
