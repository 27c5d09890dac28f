"""The scene-file reference (docs/scene-reference.md), generated from the scene readers themselves.

Every key a scene file may hold is read by one checked reader of `scene_schema.Table`, which declares its
kind, default, valid range or options and unit. This module resolves every built-in scene, plus one scene
that exercises the optional tables no built-in scene uses (moving walls, per-group numerics, friction
pairs, a cylinder), with a `scene_schema.Recorder` installed, and writes what the readers asked for as
Markdown tables: one for a generic scene file, one for each scenario's file (a scenario scene starts a
document of its own, told apart by its top-level keys). A key the readers did not reach is listed with
its table's valid keys and marked so; the test `tests/test_scene_reference.py` keeps the committed page
equal to this output.

    python -m jaxbed.scene_reference > docs/scene-reference.md
"""

from __future__ import annotations

import re
import sys

from .scene import builtin_scenes, preview_scene, resolve_scene
from .scene_schema import Recorder, format_value, recording

COVERAGE_SCENE = {
    "name": "coverage",
    "domain": {"size": [1e-3, 1e-3, 2e-3], "boundaries": {"x": "no_slip", "y": "no_slip", "z": "no_slip"},
               "wall_velocity": {"x_low": [0.0, 0.0, 0.0], "x_high": [0.0, 0.0, 0.0], "y_low": [0.0, 0.0, 0.0],
                                 "y_high": [0.0, 0.0, 0.0], "z_low": [0.0, 0.0, 0.0], "z_high": [0.0, 0.0, 0.0]}},
    "fluid": {"density": 1000.0, "viscosity": 1e-6, "gravity": [0.0, 0.0, -9.81],
              "initial": {"kind": "rest"}},
    "particle": [{"shape": "sphere", "diameter": 2e-4, "position": [5e-4, 5e-4, 5e-4], "density": 2500.0,
                  "group": "a"},
                 {"shape": "cylinder", "diameter": 2e-4, "length": 2e-4, "position": [5e-4, 5e-4, 1.2e-3],
                  "density": 2500.0, "group": "b", "orientation": "vertical"}],
    "contact": {"friction_pairs": {"a-b": 0.3}},
    "numerics": {"cells_per_diameter": 8, "tau": 0.8, "groups": {"a": {"marker_spacing": 0.8}}},
    "run": {"duration": 1e-3},
}
"""A scene that reaches the readers of the optional tables (it is resolved, never run)."""

NOTES = {
    ("", "scenario"): ("string: a scenario plug-in's name", "—", '"derksen" (`jaxbed.scenarios()` lists them)', ""),
    ("", "origin"): ("string: the scenario plug-in that produced this generic scene (written by it; its outcome "
                     "metrics and figures apply to the run)", '""', "a registered scenario's name, or empty", ""),
    ("contact", "stiffness"): ('number or "weight_rule"', '"weight_rule"', "> 0", "N/m"),
    ("contact", "contact_width"): ("number", "0.0", ">= 0 and <= contact.spring_range / 2", "cells"),
    ("particle", "orientation"): ('"vertical", "horizontal" or 4 numbers (unit quaternion w, x, y, z)',
                                  '"vertical"', "", ""),
}
"""Keys read outside the typed readers (a value of one of two kinds), described by hand."""

_INDEXED = (re.compile(r"^particle\[\d+\]$"), "particle"), (re.compile(r"^numerics\.groups\.[^.]+$"),
                                                            "numerics.groups.<group>")


def _generic(path: str) -> str:
    for pattern, name in _INDEXED:
        if pattern.match(path):
            return name
    return path


class _Documents(Recorder):
    """A recorder that starts a new document at every top-level table (a generic scene or a scenario's
    file), keyed by that table's valid keys."""

    def __init__(self):
        super().__init__()
        self.documents: dict[tuple, Recorder] = {}
        self.current: Recorder | None = None

    def table(self, path, valid):
        if path == "":
            self.current = self.documents.setdefault(tuple(valid), Recorder())
        path = _generic(path)
        if path in ("numerics.groups", "contact.friction_pairs"):
            return  # keys are group names / group pairs, not fixed
        self.current.tables.setdefault(path, tuple(valid))

    def note(self, path, key, kind, default, valid="", unit=""):
        path = _generic(path)
        if path == "contact.friction_pairs":
            path, key = "contact.friction_pairs", "<groupA>-<groupB>"
        self.current.note(path, key, kind, default, valid, unit)


def record() -> dict[tuple, Recorder]:
    """Resolve every built-in scene (scenario scenes through their preview) and `COVERAGE_SCENE` while
    recording; {top-level valid keys: Recorder}."""
    docs = _Documents()
    with recording(docs):
        for name in builtin_scenes():
            preview_scene(name)
        resolve_scene(dict(COVERAGE_SCENE), "coverage")
    return docs.documents


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _default(value) -> str:
    if value is None:
        return "—"
    return f"`{format_value(list(value) if isinstance(value, tuple) else value)}`"


def _table_markdown(doc: Recorder, path: str, generic: Recorder | None) -> list[str]:
    title = f"`[{path}]`" if path else "top level"
    if path == "particle":
        title = "`[[particle]]` (one table per particle)"
    lines = [f"### {title}", "", "| key | kind | default | valid | unit |", "|---|---|---|---|---|"]
    subtables = {p for p in doc.tables if p}
    keys = list(doc.tables[path])
    if path == "contact":
        keys = [k for k in keys if k != "friction_pairs"] + ["friction_pairs"]
    for key in keys:
        full = f"{path}.{key}" if path else key
        if (path, key) in NOTES:
            kind, default, valid, unit = NOTES[(path, key)]
            lines.append(f"| `{key}` | {_cell(kind)} | `{default}` | {_cell(valid)} | {unit} |")
        elif (path, key) in doc.keys:
            kind, default, valid, unit = doc.keys[(path, key)]
            varies = len(doc.defaults.get((path, key), ())) > 1
            shown = "depends on the scene" if varies else _default(default)
            lines.append(f"| `{key}` | {kind} | {_cell(shown)} | {_cell(valid) or '—'} | {unit} |")
        elif generic is not None and (path, key) in generic.keys:
            lines.append(f"| `{key}` | as in a generic scene file's `[{path}]` (passed on to it) | — | — | |")
        elif full in subtables or full == "contact.friction_pairs" or full == "numerics.groups":
            target = {"contact.friction_pairs": "table of μ per group pair, keys `\"<groupA>-<groupB>\"`",
                      "numerics.groups": "table per particle group, see `[numerics.groups.<group>]`",
                      "particle": "array of tables, see `[[particle]]`"}.get(full, f"table, see `[{full}]`")
            lines.append(f"| `{key}` | {target} | — | — | |")
        else:
            lines.append(f"| `{key}` | (not reached by any built-in scene) | — | — | |")
    return lines + [""]


def markdown(documents: dict[tuple, Recorder] | None = None) -> str:
    """The reference page."""
    documents = record() if documents is None else documents
    out = ["# Scene-file reference", "",
           "Generated from the scene readers by `python -m jaxbed.scene_reference` (do not edit by hand; "
           "`tests/test_scene_reference.py` checks that this page is current). Every quantity is SI unless the "
           "unit column says otherwise (cells: lattice spacings Δx). A key left out takes the default; "
           "a default of — means the key is required, or derived from others (for example exactly one of "
           "`numerics.dx` and `numerics.cells_per_diameter`, and of `numerics.tau` and `numerics.dt`). "
           "`jaxbed show SCENE --toml` prints any scene with every default filled in.", ""]
    generic = next((doc for top, doc in documents.items() if "domain" in top), None)
    for top, doc in documents.items():
        scenario = "scenario" in top and "domain" not in top
        out += ["## " + ("A scenario's scene file (`scenario = \"derksen\"`)" if scenario else "A generic scene file"),
                ""]
        order = sorted(doc.tables, key=lambda p: (p != "", p.split(".")[0] == "run", p))
        for path in order:
            out += _table_markdown(doc, path, generic if scenario else None)
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown())
