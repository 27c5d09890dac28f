"""Immersed boundary: delta kernels, body-frame marker templates, lattice ↔ marker transfer."""

from .forcing import Markers, direct_forcing, marker_kinematics
from .kernels import DeltaKernel, Peskin4, Roma3, TwoPoint, make_kernel
from .markers import MarkerTemplate, cylinder_markers, marker_count, marker_template, sphere_markers
from .transfer import Stencil, build_stencil, interpolate, spread

__all__ = [
    "DeltaKernel",
    "Markers",
    "direct_forcing",
    "marker_kinematics",
    "MarkerTemplate",
    "Peskin4",
    "Roma3",
    "Stencil",
    "TwoPoint",
    "build_stencil",
    "cylinder_markers",
    "interpolate",
    "make_kernel",
    "marker_count",
    "marker_template",
    "sphere_markers",
    "spread",
]
