"""Figure building blocks (matplotlib object API, no GUI backend): `Figure`, which renders itself in
Jupyter, and the projections and sections of particles drawn to scale (`shapes`).

The generic run figures and `plot_run` are in `jaxbed.plot`; a scenario's own figures live with the
scenario (the Derksen ones in `jaxbed.scenarios.derksen`: `figures`, `compare` overlaying several runs,
`sweep` a parameter sweep of them)."""

from .figure import Figure
from .shapes import cylinder_axis, cylinder_projection, cylinder_section_field

__all__ = ["Figure", "cylinder_axis", "cylinder_projection", "cylinder_section_field"]
