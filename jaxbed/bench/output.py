"""Benchmark output shared by `jaxbed bench …` and the scripts in benchmarks/: print the Markdown,
write it and the JSON report where asked; a script's default JSON file name."""

from __future__ import annotations

import json
import sys


def publish(report: dict, text: str, out=None, markdown=None) -> dict:
    """Print `text`; write it to `markdown` and `report` (JSON) to `out` when given."""
    print(text)
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(text + "\n")
    if out:
        with open(out, "w") as fh:
            json.dump(report, fh, indent=2)
        print(f"written {out}")
    return report


def script(main, default_out: str, argv=None):
    """Run a benchmark's `main(argv)` from a script, adding `--out default_out` unless --out/--json is given."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(a in ("--out", "--json") or a.startswith(("--out=", "--json=")) for a in argv):
        argv += ["--out", default_out]
    return main(argv)
