"""The reduced-resolution advice of the Derksen scene files and of `jaxbed show`: at 6 cells per d_b with the
paper's d_b²/(νΔt) the preview warns of τ close to ½, of the light bed without the virtual mass, of the
lattice-units contact stiffness (overlap in units of d_b) and of springs resolved by too few steps, and the
scene files' suggested overrides clear those warnings."""

import math
import re
import shlex

import pytest

from jaxbed.scene import preview_scene

DELTA0 = 0.1  # contact range δ₀ (cells); the rule compresses a contact 0.6 δ₀ under one weight


# --------------------------------------------------------------------------- reduced-resolution advice
def _advice(name: str) -> list[str]:
    """The `--set KEY=VALUE` overrides a scene file's "smaller machines" comment gives."""
    from importlib.resources import files

    text = (files("jaxbed.scenarios") / f"{name}.toml").read_text()
    block = text.split("# smaller machines", 1)[1].split("\n# Keys", 1)[0]
    words = shlex.split(" ".join(line.lstrip("# ") for line in block.splitlines()))
    return [words[i + 1] for i, w in enumerate(words) if w == "--set"]


TAU, LIGHT, STIFF, FREQ = "close to 0.5", "set numerics.virtual_mass = 1", "stiffness_scaling = 'paper_resolution'", \
    "contact frequency"


def _hits(warnings, fragment):
    return [w for w in warnings if fragment in w]


def test_show_warns_of_each_problem_at_6_cells_with_the_papers_viscous_steps():
    """cells_per_db = 6 keeping d_b²/(νΔt) = 25 600: τ − ½ = 3·36/25 600 = 0.00422; a bed-particle weight
    compresses a contact 0.06/6 = 0.01 d_b (the paper: 0.06/16 = 0.00375 d_b) and the alien, (γ − 1)/(ρ_b/ρ − 1)
    · (π/4 · 2² · 8)/(π/6) = 480 bed weights, presses it into the bed."""
    w = preview_scene("base_case", ["numerics.cells_per_db=6"]).warnings
    (tau,) = _hits(w, TAU)
    assert "tau - 1/2 = 0.00422" in tau and "numerics.viscous_steps = 9600" in tau
    assert _hits(w, LIGHT)
    (stiff,) = _hits(w, STIFF)
    assert "0.01 d_b" in stiff and "2.67x" in stiff and "0.00375 d_b" in stiff and "weighs 480" in stiff
    assert not _hits(w, FREQ)
    # τ given directly is flagged too
    direct = preview_scene("base_case", ["numerics.cells_per_db=6", "numerics.viscous_steps=none",
                                         "numerics.tau=0.505"]).warnings
    assert _hits(direct, TAU) and "numerics.tau = 0.505" in _hits(direct, TAU)[0]


@pytest.mark.parametrize("name", ["base_case", "cylinder_bed_horizontal", "horizontal_gamma4"])
def test_the_scene_files_advice_clears_those_warnings(name):
    over = _advice(name)
    assert {"numerics.cells_per_db=6", "numerics.viscous_steps=9600", "numerics.stiffness_scaling=paper_resolution",
            "numerics.virtual_mass=1"} == set(over)
    p = preview_scene(name, over)
    assert p.skeleton.tau == pytest.approx(0.5 + 3 * 36 / 9600, rel=1e-12)  # 0.51125
    for fragment in (TAU, LIGHT, STIFF, FREQ):
        assert not _hits(p.warnings, fragment), (fragment, p.warnings)


def test_paper_resolution_raises_none_of_them():
    w = preview_scene("base_case").warnings
    for fragment in (TAU, LIGHT, STIFF, FREQ):
        assert not _hits(w, fragment)


def test_show_warns_when_the_springs_are_resolved_by_too_few_steps():
    """derksen_mini (Ar = 10³, τ = 0.6, 6 cells) with k × 64: ω_c = √(k/m*) = √(2 · 64 (ρ_b/ρ − 1) g/(0.6 δ₀ ρ_b/ρ))
    ≈ 0.35 per step, above the leapfrog's accurate ω_c ≲ 0.3 (and still above the map's refused 3.9 steps)."""
    p = preview_scene("derksen_mini", ["numerics.stiffness_factor=64"])
    g = p.spec.figures["gravity"]
    omega = math.sqrt(2 * 64 * 0.1 * g / (0.6 * DELTA0 * 1.1))
    assert 0.3 < omega < math.pi / 7.11
    (freq,) = _hits(p.warnings, FREQ)
    assert float(re.search(r"omega_c = ([0-9.]+) per time step", freq).group(1)) == pytest.approx(omega, rel=2e-3)
    assert "numerics.viscous_steps" in freq and "numerics.stiffness_factor" in freq
    assert not _hits(preview_scene("derksen_mini").warnings, FREQ)


def test_marker_pairs_over_a_light_bed_ask_for_the_virtual_mass():
    """`reduced_base_case` (ρ_b/ρ = 1.1, τ = 0.56: the light-bed warning of small τ does not apply) in the marker-pair
    mode warns until numerics.virtual_mass = 1; the analytic mode does not."""
    marker = "marker-pair contacts over a light bed"
    assert _hits(preview_scene("reduced_base_case", ["numerics.contact_mode=marker_pair"]).warnings, marker)
    assert not _hits(preview_scene("reduced_base_case", ["numerics.contact_mode=marker_pair",
                                                         "numerics.virtual_mass=1"]).warnings, marker)
    assert not _hits(preview_scene("reduced_base_case").warnings, marker)
