"""Every Python block of README.md and of the docs' getting-started page runs on its own, as a reader would paste
it (each in a fresh process)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = (README, ROOT / "docs" / "getting-started.md")
BLOCKS = [(page.name, block) for page in PAGES
          for block in re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)]
SHORTER = {"iterations=30": "iterations=2", "n_steps=3000": "n_steps=200"}
"""The calibration block at a shorter horizon and two iterations: the same calls, minutes less."""


def test_the_readme_has_its_python_blocks():
    assert sum(page == README.name for page, _ in BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_block_runs_on_its_own(index, tmp_path):
    page, code = BLOCKS[index]
    for long, short in SHORTER.items():
        code = code.replace(long, short)
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, f"{page} block {index + 1} failed:\n{code}\n{result.stderr[-3000:]}"
