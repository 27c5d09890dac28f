"""Figures of run files (matplotlib object API, no GUI backend): Derksen panels, several runs overlaid and
parameter sweeps.
The generic run figures and `plot_run` are in `jaxbed.plot`."""

from .compare import compare_figure, plot_compare, run_labels
from .figure import Figure
from .derksen import (alien_history, configuration_figure, history_figure, history_panels, is_derksen,
                      midplane_figure, midplane_speed, plot_derksen)
from .shapes import cylinder_axis, cylinder_projection, cylinder_section_field
from .sweep import PARAMETERS, SweepPoint, plot_sweep, read_sweep, run_parameter, sweep_figure

__all__ = [
    "Figure", "PARAMETERS", "SweepPoint", "alien_history", "compare_figure", "configuration_figure", "cylinder_axis",
    "cylinder_projection", "cylinder_section_field", "history_figure", "history_panels", "is_derksen",
    "midplane_figure", "midplane_speed", "plot_compare", "plot_derksen", "plot_sweep", "read_sweep", "run_labels",
    "run_parameter", "sweep_figure",
]
