"""Bed preparation (docs/design.md §2): packing growth, cylinder beds, bed metrics, HDF5 cache.

Host-side numpy/scipy, lattice units. Dry settling under gravity with damping (`settle_dry`) and the
whole preparation (`prepare_bed`: grow, place, fix, settle, measure, cache) run the jitted dry
simulation of `jaxbed.contacts`.
"""

from .metrics import (
    bond_order_q6,
    bulk_packing_fraction,
    coordination_number,
    max_overlap,
    packing_fraction,
    surface_height,
)
from .packing import (
    CylinderBed,
    GrowthControls,
    PackingResult,
    box_for,
    cylinder_bed_sphere_diameter,
    equal_volume_cylinder_diameter,
    fixed_bottom_layer,
    grow_packing,
    random_placement,
    random_quaternions,
    replace_by_cylinders,
)
from .settle import (
    BedPreparationError,
    BedSpec,
    PreparedBed,
    SettleResult,
    Shake,
    contact_frequency,
    prepare_bed,
    settle_dry,
    settle_wet,
)
from .store import Bed, load_bed, save_bed

__all__ = [
    # packing
    "CylinderBed", "GrowthControls", "PackingResult", "box_for", "cylinder_bed_sphere_diameter",
    "equal_volume_cylinder_diameter", "fixed_bottom_layer", "grow_packing", "random_placement",
    "random_quaternions", "replace_by_cylinders",
    # metrics
    "bond_order_q6", "bulk_packing_fraction", "coordination_number", "max_overlap", "packing_fraction",
    "surface_height",
    # settle
    "BedPreparationError", "BedSpec", "PreparedBed", "SettleResult", "Shake", "contact_frequency", "prepare_bed",
    "settle_dry", "settle_wet",
    # store
    "Bed", "load_bed", "save_bed",
]
