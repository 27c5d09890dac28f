"""The scene-file reference page is generated from the scene readers and kept current."""

from pathlib import Path

from jaxbed.scene_reference import markdown, record

PAGE = Path(__file__).resolve().parents[1] / "docs" / "scene-reference.md"


def test_the_committed_reference_is_what_the_readers_declare():
    assert PAGE.read_text() == markdown(), (
        "docs/scene-reference.md is stale: regenerate it with `python -m jaxbed.scene_reference > "
        "docs/scene-reference.md`")


def test_every_valid_key_of_every_table_is_described():
    """No key of a generic scene file is left without its kind (a new option read by a typed reader
    appears in the reference by itself; one read otherwise needs an entry in `NOTES`)."""
    text = markdown()
    assert "not reached" not in text
    generic = next(doc for top, doc in record().items() if "domain" in top)
    numerics = generic.keys[("numerics", "marker_spacing")]
    assert numerics[0] == "number" and numerics[1] == 0.6 and numerics[3] == "cells"
    assert "| `mode` | choice | `\"analytic\"` | \"analytic\", \"marker_pair\" |" in text
