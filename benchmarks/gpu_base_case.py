"""The paper's base case at d_b = 16 Δx on one GPU, in calls of at most ~10 minutes.

    python benchmarks/gpu_base_case.py [--scene base_case] [--set key=value ...] [--dir gpu_base_case]
                                       [--max-wall 540]

Each call continues the run where the previous one stopped: it builds the scene (the bed is dry-settled
once and cached — `--set run.bed_cache=DIR` to choose where; the first call may spend its time there),
resumes from the newest checkpoint in `--dir`, runs until `--max-wall` seconds of wall time have passed
(counted from the start of the call, compilation and bed preparation included; the run pauses at the end
of the chunk in progress), and writes the next segment `part-K.h5` and checkpoint `checkpoint-K.h5`
(the previous one is kept until the new one is complete). Run it again until it prints `completed`;
then the segments are read as one run (`jaxbed.read_segments`) and the Derksen outcome (first contact,
Re_i, depth s, final angle Ψ∞, rest time) is printed and written to `summary.json` with the wall time,
MLUPS and device of every call (`calls.json`).

On a CPU the same script runs any scene, e.g. the CI-sized check
`python benchmarks/gpu_base_case.py --scene derksen_mini --set run.steps=120 --max-wall 0 --dir /tmp/g`
(repeat until completed).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import jax
import numpy as np

from jaxbed import metrics, read_segments
from jaxbed.config import precision_scope
from jaxbed.driver import run_scene
from jaxbed.scene import load_scene


def _latest(folder: Path, stem: str) -> tuple[int, Path | None]:
    """(index, path) of the newest `stem-K.h5` in folder, or (-1, None)."""
    found = [(int(m.group(1)), p) for p in folder.glob(f"{stem}-*.h5")
             if (m := re.fullmatch(rf"{stem}-(\d+)\.h5", p.name))]
    return max(found) if found else (-1, None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="base_case", help="built-in scene or TOML file (default base_case)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    ap.add_argument("--dir", default="gpu_base_case", help="folder of the segments and checkpoints")
    ap.add_argument("--max-wall", type=float, default=540.0, help="seconds of wall time per call (default 540)")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    folder = Path(args.dir)
    folder.mkdir(parents=True, exist_ok=True)
    scene = load_scene(args.scene, args.set)
    k, resume = _latest(folder, "checkpoint")
    prepared = time.perf_counter() - t0
    print(f"{scene.name}: {scene.shape} cells, {len(scene.particles)} particles, {scene.n_steps} steps; "
          f"segment {k + 1}, {'resuming ' + resume.name if resume else 'from the start'}; device {jax.devices()[0]}")
    with precision_scope(scene.numerics.precision):
        report = run_scene(scene, folder / f"part-{k + 1}.h5", checkpoint=folder / f"checkpoint-{k + 1}.h5",
                           resume=resume, max_wall_s=max(args.max_wall - prepared, 0.0))
    if resume is not None and report.status in ("paused", "completed"):
        resume.unlink()  # the new checkpoint is complete (written atomically)
    calls_file = folder / "calls.json"
    calls = json.loads(calls_file.read_text()) if calls_file.exists() else []
    calls.append({"segment": k + 1, "status": report.status, "step": report.step, "n_steps": report.n_steps,
                  "wall_s": time.perf_counter() - t0, "run_wall_s": report.wall_s, "compile_s": report.compile_s,
                  "prepare_s": prepared, "mlups": report.results.get("mlups"), "device": str(jax.devices()[0])})
    calls_file.write_text(json.dumps(calls, indent=2))
    print(f"{report.status}: step {report.step}/{report.n_steps} in {calls[-1]['wall_s']:.0f} s "
          f"({report.results.get('mlups', 0):.1f} MLUPS) {report.message}")
    if report.status == "paused":
        print("run the same command again to continue")
        return 0
    if report.status != "completed":
        return 1
    parts = [folder / f"part-{i}.h5" for i in range(k + 2) if (folder / f"part-{i}.h5").exists()]
    run = read_segments(parts)
    outcome = metrics.from_run(run)
    summary = {"scene": scene.name, "segments": [p.name for p in parts], "calls": calls,
               "total_wall_s": float(sum(c["wall_s"] for c in calls)),
               "outcome": None if outcome is None else {key: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist())
                                                         for key, v in outcome.as_dict().items()}}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary["outcome"], indent=2))
    print(f"written {folder / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
