"""The Derksen scenario: a heavy cylinder settling into a granular bed, as a scene plug-in.

J.J. Derksen, "Settling of heavy cylindrical particles in granular beds" (the paper's Table 1 and §§3–4).

    case        `DerksenCase`, the paper's dimensionless inputs and their lattice figures; the bed and the
                generic SI scene a case stands for (`derksen_scene`)
    scene_file  the `scenario = "derksen"` scene file: read, previewed without the bed, resolved with it
    figures     the paper's figures of a run (Fig. 3 and 4 style)

and the plug-in `SCENARIO` that ties them to the generic layers: the run's outcome (Re_i, the depth s, the
angle Ψ and the time to rest, `jaxbed.metrics.from_run`) stored in the run file by `run_scene`, its figures
drawn by `jaxbed plot`, and the friction aliases a calibration fits — μ_bb (bed–bed and bed–wall), μ_ab
(alien–bed and alien–wall) and μ (all four, the paper's single-μ series).
"""

from ...metrics import from_run
from ...scene import Scenario
from .case import (
    MINI_CASE,
    PAPER_CELLS_PER_DB,
    WATER_DENSITY,
    WATER_VISCOSITY,
    DerksenCase,
    base_duration,
    bed_particle_count,
    bed_spec,
    derksen_bed,
    derksen_scene,
    impact_speed_bound,
    lattice_figures,
    reference_ranges,
    release_surface,
    scene_dict,
)
from .figures import is_derksen, plot_derksen
from .scene_file import DerksenPreview, DerksenSpec, default_bed_cache, preview, read_spec, resolve

BED_PAIRS = (("bed", "bed"), ("bed", "wall"))
ALIEN_PAIRS = (("alien", "bed"), ("alien", "wall"))
FIT_PARAMETERS = {"mu_bb": BED_PAIRS, "mu_ab": ALIEN_PAIRS, "mu": BED_PAIRS + ALIEN_PAIRS}
"""The friction pairs each Derksen fit parameter sets (groups "alien", "bed", and "wall" for the walls)."""


def run_outcome(run: dict) -> dict | None:
    """The paper's outcome of a run file (dict of `jaxbed.read_run`) as a flat dict (`metrics.Outcome.as_dict`);
    None when it lacks the groups "alien" and "bed"."""
    outcome = from_run(run)
    return None if outcome is None else outcome.as_dict()


SCENARIO = Scenario("derksen", read_spec, preview, resolve, outcome=run_outcome, figures=plot_derksen,
                    recognizes=is_derksen, fit_parameters=FIT_PARAMETERS)
"""The derksen scene family as a plug-in of the scene layer (`scene.register_scenario`)."""

__all__ = [
    "ALIEN_PAIRS", "BED_PAIRS", "FIT_PARAMETERS", "MINI_CASE", "PAPER_CELLS_PER_DB", "SCENARIO", "WATER_DENSITY",
    "WATER_VISCOSITY", "DerksenCase", "DerksenPreview", "DerksenSpec", "base_duration", "bed_particle_count",
    "bed_spec", "default_bed_cache", "derksen_bed", "derksen_scene", "impact_speed_bound", "lattice_figures",
    "preview", "read_spec", "reference_ranges", "release_surface", "resolve", "run_outcome", "scene_dict",
]
