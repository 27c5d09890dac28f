"""mkdocs hook: the notebooks under `notebooks/` as the site's tutorial pages.

Before each build every `notebooks/<name>.ipynb` becomes `docs/tutorials/<name>.md` (not committed): its
Markdown cells as they are, its code cells as Python blocks, without outputs (the notebooks are stored
without them; `tests/test_notebooks.py` runs them). A page is rewritten only when its text changes, so
that `mkdocs serve` does not rebuild in a loop.
"""

from __future__ import annotations

import json
from pathlib import Path

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"


def notebook_markdown(path: Path) -> str:
    """The Markdown page of one notebook."""
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    parts = []
    for cell in cells:
        text = "".join(cell["source"]).rstrip()
        if not text:
            continue
        parts.append(text if cell["cell_type"] == "markdown" else f"```python\n{text}\n```")
    parts.append(f"*This page is the notebook `notebooks/{path.name}` of the repository, shown without its "
                 "outputs; open it in Jupyter to run it (`pip install -e '.[test]'` installs what it needs).*")
    return "\n\n".join(parts) + "\n"


def on_pre_build(config, **kwargs):
    out = Path(config["docs_dir"]) / "tutorials"
    out.mkdir(exist_ok=True)
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        page, text = out / f"{path.stem}.md", notebook_markdown(path)
        if not page.exists() or page.read_text(encoding="utf-8") != text:
            page.write_text(text, encoding="utf-8")
