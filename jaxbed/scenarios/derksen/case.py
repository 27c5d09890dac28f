"""The Derksen scenario: a heavy cylinder released above a granular bed, from the paper's inputs.

J.J. Derksen, "Settling of heavy cylindrical particles in granular beds" (Table 1; docs/design.md §1).
`DerksenCase` holds the dimensionless inputs — Archimedes number Ar = (γ − 1) g d_a³/ν², density
ratios γ = ρ_a/ρ and ρ_b/ρ, aspect ratio ℓ_a/d_a, size ratio d_b/d_a, friction μ_bb and μ_ab, release
gap h/d_b, domain in d_b — plus the numerics (cells per d_b, viscous steps d_b²/(νΔt) or τ).
`lattice_figures` turns them into lattice units; `derksen_scene` builds the generic SI scene (bed
included, from `jaxbed.bed.prepare_bed`, cached) that `jaxbed run` executes.

Physical units: water (ρ = 1000 kg/m³, ν = 10⁻⁶ m²/s) and g = 9.81 m/s²; d_a then follows from Ar
(2.24 mm at the base case, where the paper quotes 2 mm — one of the three printed inconsistencies
kept as documented choices in docs/design.md §1).
"""

from __future__ import annotations

import dataclasses
import math

from ...bed import BedSpec, prepare_bed
from ...scene import SceneError, settling_speed
from ...scene_schema import Table, option, option_names, read_options

WATER_DENSITY = 1000.0  # kg/m³
WATER_VISCOSITY = 1e-6  # m²/s
G = 9.81  # m/s²
PAPER_CELLS_PER_DB = 16.0  # the paper's resolution d_b/Δx


COLLISIONS = ("bgk", "trt", "regularized")
PRECISIONS = ("float32", "float64")
STIFFNESS_RULES = ("text", "formula")
STIFFNESS_SCALINGS = ("lattice", "paper_resolution")
CONTACT_REFERENCE_RANGES = ("spring_and_lubrication", "spring")


def _numerics(default):
    """A DerksenCase field that a scene file gives in [numerics] (`default`: a value, or an `option` field)."""
    if isinstance(default, dataclasses.Field):
        return dataclasses.field(default=default.default, metadata={**default.metadata, "section": "numerics"})
    return dataclasses.field(default=default, metadata={"section": "numerics"})


@dataclasses.dataclass(frozen=True)
class DerksenCase:
    """Inputs of one case (defaults: the paper's base case) and its numerics.

    archimedes       Ar = (γ − 1) g d_a³/ν²
    gamma            γ = ρ_a/ρ of the alien cylinder
    bed_density      ρ_b/ρ
    aspect           ℓ_a/d_a
    size_ratio       d_b/d_a
    mu_bb, mu_ab     friction bed–bed (and bed–wall), alien–bed (and alien–wall)
    gap_db           release gap h/d_b between the cylinder's lowest point and the surface z_bs of the sphere
                     bed; over a cylinder bed the same release height as over the sphere bed (`release_surface`)
    domain_db        (L_x, L_y, L_z) in d_b
    bed_depth_db     depth of the sphere bed in d_b, which sets the particle count (`bed_particle_count`; the
                     paper's 4850 spheres give z_bs ≈ 16.1 d_b); a cylinder bed has as many particles
    orientation      "vertical" | "horizontal" (axis along x)
    offset_db        release point shifted along x from the domain centre, in d_b
    bed_shape        "sphere" | "cylinder"; shaken: shake the bed before the release
    cells_per_db     d_b/Δx
    viscous_steps    d_b²/(νΔt) (the paper: 25 600 at 16 cells per d_b, τ = 0.53); or set `tau`
    collision, precision, contact stiffness rule ("text" | "formula", docs/design.md §1)
    stiffness_scaling  "lattice": the rule as the paper words it at any resolution (0.6 δ₀ = 0.06 Δx
                     compression under one bed particle's net weight); "paper_resolution": the rule
                     evaluated at the paper's 16 cells per d_b and kept in units of d_b, i.e. k × 16/cells_per_db,
                     so that a contact under a given load overlaps the same fraction of d_b as in the paper.
                     The two agree at 16 cells per d_b. At 6 cells per d_b "lattice" lets the alien's weight
                     (hundreds of bed-particle weights) press the bed spheres under it 0.4 d_b into each
                     other (benchmarks/RESULTS.md, reduced-scale reproduction).
    stiffness_factor a further factor on that k (default 1, the paper's): stiffer springs for intruders so
                     heavy that even the d_b-relative overlaps destabilize the light bed at a reduced resolution
    contact_reference_cells_per_db  None (the paper's rule at the run's own resolution: spring range δ₀ = 0.1Δx,
                     lubrication range δ_d = Δx, k from 0.6 δ₀ under one bed weight), or a resolution n_ref at which
                     those are taken and then kept in units of d_b at every resolution: δ₀ = 0.1 d_b/n_ref and
                     δ_d = d_b/n_ref, so the weight rule gives the same spring in N/m (the contacts stay the same
                     physical model while the grid is refined; benchmarks/resolution.py measures both readings).
                     Needs stiffness_scaling = "lattice" (the spring then follows δ₀)
    contact_reference_ranges  which ranges `contact_reference_cells_per_db` keeps in units of d_b:
                     "spring_and_lubrication" (both; default) or "spring" (δ₀ and the spring only, δ_d = Δx as in
                     the paper: the lubrication correction stays the closure of the gap flow the grid misses)
    bed_settling     "dry" (damped, fast) or "wet" (through the liquid at the case's τ and collision operator)
    contact_mode     "analytic" (one contact per body pair) or "marker_pair" (the paper's Eqs. 1–3 between surface
                     markers, `jaxbed.contacts.marker_pairs`); the bed is prepared with the analytic model either way
    contact_pairing  marker_pair: "all" (every marker pair in range acts) or "nearest" (only pairs in which one
                     marker is the other's nearest); the two readings of the paper's text
    """

    archimedes: float = option(1.1e5, gt=0)
    gamma: float = option(2.0)  # > 1: checked in `_check`, with the reason
    bed_density: float = option(1.1, gt=0)
    aspect: float = option(4.0, gt=0)
    size_ratio: float = option(0.5, gt=0)
    mu_bb: float = option(0.25, ge=0)
    mu_ab: float = option(0.25, ge=0)
    gap_db: float = option(3.62, unit="d_b")  # > 0: checked in `_check`, with the reason
    domain_db: tuple = (16.0, 16.0, 28.0)
    bed_depth_db: float = option(16.0, gt=0, unit="d_b")
    orientation: str = option("vertical", "choice", choices=("vertical", "horizontal"))
    offset_db: float = option(0.0, unit="d_b")
    bed_shape: str = option("sphere", "choice", choices=("sphere", "cylinder"))
    shaken: bool = option(False, "boolean")
    cells_per_db: float = _numerics(option(16.0, gt=0))
    viscous_steps: float | None = _numerics(25600.0)
    tau: float | None = _numerics(None)
    collision: str = _numerics(option("regularized", "choice", choices=COLLISIONS))
    precision: str = _numerics(option("float32", "choice", choices=PRECISIONS))
    stiffness_rule: str = _numerics(option("text", "choice", choices=STIFFNESS_RULES))
    stiffness_scaling: str = _numerics(option("lattice", "choice", choices=STIFFNESS_SCALINGS))
    stiffness_factor: float = _numerics(option(1.0, gt=0))
    contact_reference_cells_per_db: float | None = _numerics(None)
    contact_reference_ranges: str = _numerics(option("spring_and_lubrication", "choice",
                                                     choices=CONTACT_REFERENCE_RANGES))
    bed_settling: str = _numerics(option("dry", "choice", choices=("dry", "wet")))
    contact_mode: str = _numerics(option("analytic", "choice", choices=("analytic", "marker_pair")))
    contact_pairing: str = _numerics(option("all", "choice", choices=("all", "nearest")))

    def __post_init__(self):
        _check(self)


MINI_CASE = dict(archimedes=1e3, aspect=1.0, cells_per_db=6.0, domain_db=(4.0, 4.0, 8.0), bed_depth_db=2.5,
                 gap_db=1.0, viscous_steps=None, tau=0.6)
"""A miniature case for the demo and CI: 6 cells per d_b, a 47-sphere bed (4·4 d_b, 2.5 d_b deep), a short
vertical cylinder (ℓ_a = d_a = 2 d_b) released 1 d_b above it, Ar = 10³, τ = 0.6 — the paper's
geometry and laws at a Reynolds number a 2-core CPU reaches in minutes (not the paper's Ar = 1.1·10⁵)."""


NUMERICS_FIELDS = tuple(f.name for f in dataclasses.fields(DerksenCase) if f.metadata.get("section") == "numerics")
"""DerksenCase fields that a scene file gives in its [numerics] table (the others are in [derksen])."""
DERKSEN_OPTION_NAMES = tuple(n for n in option_names(DerksenCase) if n not in NUMERICS_FIELDS)
"""The declared options of the [derksen] table."""



def _fail(field, value, reason):
    section = "numerics" if field in NUMERICS_FIELDS else "derksen"
    raise SceneError(f"{section}.{field} = {value!r}: {reason}")


def read_case_options(t: Table, section: str) -> dict:
    """The declared options (`option` fields) of DerksenCase that a scene file gives in [`section`] ("derksen" or
    "numerics"), read from `t` with their kinds, ranges and choices."""
    other = DERKSEN_OPTION_NAMES if section == "numerics" else NUMERICS_FIELDS
    return read_options(t, DerksenCase, skip=other)


def _check(c: DerksenCase):
    if not c.gamma > 1:
        _fail("gamma", c.gamma, "the cylinder must be heavier than the liquid (γ > 1)")
    for section, names in (("derksen", DERKSEN_OPTION_NAMES), ("numerics", NUMERICS_FIELDS)):
        # every declared option's kind, range and choices, as a scene file's reader checks them
        values = {k: getattr(c, k) for k in names if k in option_names(DerksenCase)}
        read_case_options(Table(values, section, tuple(values)), section)
    if len(c.domain_db) != 3 or not all(v > 0 for v in c.domain_db):
        _fail("domain_db", list(c.domain_db), "expected three lengths (L_x, L_y, L_z) in d_b, each > 0")
    if not c.bed_depth_db > 0:
        _fail("bed_depth_db", c.bed_depth_db, "must be > 0")
    if (ref := c.contact_reference_cells_per_db) is not None:
        if not ref > 0:
            _fail("contact_reference_cells_per_db", ref, "must be > 0 (cells per d_b), or none for the paper's rule")
        if c.stiffness_scaling != "lattice":
            _fail("contact_reference_cells_per_db", ref, "needs stiffness_scaling = 'lattice': with contact ranges "
                                                         "kept in units of d_b the weight rule's spring already is")
    if (c.viscous_steps is None) == (c.tau is None):
        _fail("viscous_steps", c.viscous_steps, "give exactly one of viscous_steps or tau")
    if c.tau is not None and c.tau <= 0.5:
        _fail("tau", c.tau, "must be > 0.5")
    cells_da = c.cells_per_db / c.size_ratio
    if cells_da < 4:
        _fail("cells_per_db", c.cells_per_db, f"gives d_a = {cells_da:g} cells; at least 4 cells per d_a needed")
    if c.gap_db <= 0:
        _fail("gap_db", c.gap_db, "the release gap must be > 0 (the cylinder would start inside the bed)")
    length_db = c.aspect / c.size_ratio
    if c.orientation == "horizontal" and length_db >= c.domain_db[0]:
        _fail("domain_db", list(c.domain_db), f"a horizontal cylinder of length {length_db:g} d_b does not fit the "
                                              f"periodic x extent {c.domain_db[0]:g} d_b")
    if (n := bed_particle_count(c)) <= 10:
        _fail("bed_depth_db", c.bed_depth_db, f"a {c.domain_db[0]:g} x {c.domain_db[1]:g} d_b bed this deep holds {n} "
                                              "particles; more than 10 needed (z_bs is the mean of the 10 highest)")
    top = c.bed_depth_db + c.gap_db + (length_db if c.orientation == "vertical" else 1.0 / c.size_ratio)
    if top >= c.domain_db[2]:
        _fail("domain_db", list(c.domain_db), f"bed ({c.bed_depth_db:g} d_b) + gap + cylinder reach {top:g} d_b, "
                                              f"above the domain height {c.domain_db[2]:g} d_b")
    if c.bed_shape == "cylinder" and (loose := cylinder_bed_depth_db(c)) >= c.bed_depth_db + c.gap_db:
        _fail("gap_db", c.gap_db, f"the cylinder is released {c.gap_db:g} d_b above the sphere bed's surface "
                                  f"({c.bed_depth_db:g} d_b), but the loose cylinder bed of as many particles stands "
                                  f"≈ {loose:.3g} d_b high (φ = {CYLINDER_BED_PHI:g}): it would start inside the bed")


def lattice_figures(c: DerksenCase) -> dict:
    """Lattice-unit figures of a case: sizes (cells), ν, τ, g, node counts; SI d_a, dx, dt.

    ν = d_b²/viscous_steps (or (τ − ½)/3), g = Ar ν²/((γ − 1) d_a³); the base case gives ν = 0.01,
    τ = 0.53, d_a = 32, g ≈ 3.36·10⁻⁴ and 256·256·448 nodes.
    """
    d_b = c.cells_per_db
    d_a = d_b / c.size_ratio
    nu = d_b**2 / c.viscous_steps if c.viscous_steps is not None else (c.tau - 0.5) / 3.0
    tau = 3.0 * nu + 0.5
    g = c.archimedes * nu**2 / ((c.gamma - 1.0) * d_a**3)
    shape = tuple(int(round(v * d_b)) for v in c.domain_db)
    d_a_si = (c.archimedes * WATER_VISCOSITY**2 / ((c.gamma - 1.0) * G)) ** (1.0 / 3.0)
    dx = d_a_si / d_a
    dt = nu * dx**2 / WATER_VISCOSITY
    return {"d_b": d_b, "d_a": d_a, "length_a": c.aspect * d_a, "nu": nu, "tau": tau, "gravity": g,
            "shape": shape, "nodes": math.prod(shape), "d_a_si": d_a_si, "dx": dx, "dt": dt,
            "bed_spheres": bed_particle_count(c)}


SPHERE_BED_PHI = 0.62
CYLINDER_BED_PHI = 0.55  # the paper's loose cylinder bed, settled through liquid (shaken: 0.59)


def bed_particle_count(c: DerksenCase, phi: float = SPHERE_BED_PHI) -> int:
    """Particles of a sphere bed of depth h = `bed_depth_db` d_b at packing fraction φ (default the paper's
    0.62): n = φ L_x L_y h/((π/6) d_b³), 4850 at 16·16 d_b and 16 d_b deep (the paper's count).

    A cylinder bed holds the same number of particles (the paper: "the number of cylinders is the same
    as the number of spheres"), each with the volume of a d_b sphere (d_c = ℓ_c = (2/3)^⅓ d_b); being
    looser (φ ≈ 0.55) it stands higher, ≈ h · 0.62/0.55 (`cylinder_bed_depth_db`).
    """
    lx, ly, _ = c.domain_db
    return int(round(phi * lx * ly * c.bed_depth_db / (math.pi / 6.0)))


def cylinder_bed_depth_db(c: DerksenCase) -> float:
    """Estimated depth (d_b) of the loose cylinder bed of `bed_particle_count` particles: the sphere bed's
    depth × φ_sphere/φ_cylinder = h · 0.62/0.55 (≈ 18.0 d_b for the 16 d_b base; the paper's Fig. 1 shows
    the cylinder bed's surface higher)."""
    return c.bed_depth_db * SPHERE_BED_PHI / CYLINDER_BED_PHI


def release_surface(c: DerksenCase, z_bs: float) -> float:
    """The height (lattice units) the release gap h is measured from: the bed's own surface z_bs over a
    sphere bed; over a cylinder bed the surface of the sphere bed of the same box and particle count,
    estimated at its depth `bed_depth_db` d_b (the count of `bed_particle_count` at φ = 0.62 fills
    exactly that depth). So the cylinder starts at the same location in the domain as over the sphere
    bed and, the cylinder bed standing higher, falls less far and impacts slower (the paper, §5.5:
    Re_i = 400 against 480 for the horizontal γ = 4 cylinder).
    """
    return c.bed_depth_db * c.cells_per_db if c.bed_shape == "cylinder" else z_bs


def base_duration(c: DerksenCase) -> float:
    """Physical run time (s): the paper's ≈ 3·10⁴ steps from release to rest at its resolution
    (d_a = 32Δx, ν = 0.01), i.e. 3·10⁴ · 0.01 (d_a/32)²/ν_water, for the case's d_a."""
    d_a_si = lattice_figures(c)["d_a_si"]
    return 3.0e4 * 0.01 * (d_a_si / 32.0) ** 2 / WATER_VISCOSITY


def impact_speed_bound(c: DerksenCase) -> float:
    """Upper bound (m/s) of the cylinder's speed when it reaches the bed, the Mach scale of the scene.

    Free fall from rest over the gap h with buoyancy and added mass but no drag:
    u = √(2 g h (γ − 1)/(γ + C_a)), C_a = 1 broadside (horizontal; the 2-D cylinder's added mass),
    C_a = 0 vertical (the small axial added mass neglected, which only raises the bound); capped at
    the Schiller–Naumann terminal speed of a sphere of the cylinder's volume (the generic estimate,
    which alone gives Mach 0.45 at the base case against the paper's impact Mach ≈ 0.19).
    """
    fig = lattice_figures(c)
    d_a = fig["d_a_si"]
    h = c.gap_db * c.size_ratio * d_a
    added = 1.0 if c.orientation == "horizontal" else 0.0
    fall = math.sqrt(2.0 * G * h * (c.gamma - 1.0) / (c.gamma + added))
    d_eq = (1.5 * c.aspect) ** (1.0 / 3.0) * d_a  # sphere of volume π/4 d_a² ℓ_a
    return min(fall, settling_speed(d_eq, c.gamma * WATER_DENSITY, WATER_DENSITY, WATER_VISCOSITY, G))


def derksen_scene(c: DerksenCase, *, seed: int = 0, cache_dir=None, duration: float | None = None,
                  records: int = 300, progress: bool = False, bed_coupling: dict | None = None) -> dict:
    """The generic scene (a dict for `load_scene`, SI units) of a case, with its bed built or loaded.

    The bed (n particles of `bed_particle_count`) is grown, settled (dry, or wet: `bed_settling`) and cached by
    `jaxbed.bed.prepare_bed` at the case's lattice resolution and gravity; the alien cylinder is
    released at rest with its lowest point `gap_db` d_b above the sphere bed's surface (`release_surface`:
    the bed's z_bs, or over a cylinder bed the sphere bed's estimated one), centred laterally (shifted by
    `offset_db` along x). Groups "bed" and "alien"; the walls take μ_bb (bed) and μ_ab (alien).
    A cylinder bed is prepared in a box as high as its grown (loose) sphere packing needs, which can
    exceed the domain; it settles well below `bed_depth_db` + the release height. `bed_coupling`: the
    immersed-boundary coupling a wet settling uses (`bed_spec`).
    """
    fig = lattice_figures(c)
    bed = derksen_bed(c, seed=seed, cache_dir=cache_dir, progress=progress, coupling=bed_coupling)
    dx = fig["dx"]
    bed_kind = "cylinder" if bed.kind == "cylinder" else "sphere"
    particles = []
    for x, q, fixed in zip(bed.positions, bed.quaternions, bed.fixed):
        p = {"shape": bed_kind, "diameter": bed.diameter * dx, "density": c.bed_density * WATER_DENSITY,
             "position": [float(v) * dx for v in x], "fixed": bool(fixed), "group": "bed"}
        if bed_kind == "cylinder":
            p.update(length=bed.length * dx, orientation=[float(v) for v in q])
        particles.append(p)
    if bed_kind == "cylinder":  # released over the sphere bed's surface: the taller bed must stay below
        lowest = release_surface(c, bed.z_bs) + c.gap_db * fig["d_b"]
        reach = bed.positions[:, 2].max() + 0.5 * math.hypot(bed.diameter, bed.length)  # circumscribed sphere
        if reach >= lowest:
            _fail("gap_db", c.gap_db, f"the cylinder bed reaches {reach / fig['d_b']:.3g} d_b, above the alien's "
                                      f"lowest point {lowest / fig['d_b']:.3g} d_b (released {c.gap_db:g} d_b above "
                                      f"the sphere bed's surface, {c.bed_depth_db:g} d_b); raise gap_db")
    return scene_dict(c, particles, bed.z_bs, duration=duration, records=records)


def derksen_bed(c: DerksenCase, *, seed: int = 0, cache_dir=None, progress: bool = False,
                coupling: dict | None = None):
    """The case's bed (`jaxbed.bed.PreparedBed`, lattice units), prepared by `jaxbed.bed.prepare_bed` at the
    case's resolution and gravity or loaded from `cache_dir`."""
    return prepare_bed(bed_spec(c, seed=seed, coupling=coupling), cache_dir=cache_dir, progress=progress)


WET_COUPLING_KEYS = ("marker_spacing", "solid_fraction_samples", "virtual_mass")


def bed_spec(c: DerksenCase, *, seed: int = 0, coupling: dict | None = None) -> BedSpec:
    """The `jaxbed.bed.BedSpec` of the case's bed: its particle count, d_b, gravity and τ at the case's
    resolution, the lateral box, ρ_b/ρ, μ_bb, the stiffness rule, factor and spring range δ₀ of the run, the
    shape, shaking and settling; the domain height is the case's for spheres and the packing's own for cylinders.
    `coupling` (keys of `WET_COUPLING_KEYS`: the bed group's marker spacing and solid-fraction sub-samples and
    the virtual mass of the run) is the coupling a wet settling uses; a dry settling has none."""
    fig = lattice_figures(c)
    height_db = None if c.bed_shape == "cylinder" else c.domain_db[2]
    wet = {} if c.bed_settling != "wet" or not coupling else dict(coupling)
    unknown = set(wet) - set(WET_COUPLING_KEYS)
    if unknown:
        raise ValueError(f"bed_spec: coupling keys {sorted(unknown)}; valid: {WET_COUPLING_KEYS}")
    return BedSpec(fig["bed_spheres"], fig["d_b"], lateral_db=c.domain_db[:2], height_db=height_db,
                   density_ratio=c.bed_density, gravity=fig["gravity"], mu=c.mu_bb, stiffness_rule=c.stiffness_rule,
                   seed=seed, shape=c.bed_shape, shake=c.shaken, settling=c.bed_settling, tau=fig["tau"],
                   collision=c.collision, stiffness_factor=stiffness_factor(c),
                   contact_range=contact_ranges(c).get("spring_range", 0.1), **wet)


def stiffness_factor(c: DerksenCase) -> float:
    """k / (the paper's weight rule in lattice units): stiffness_factor × (16/cells_per_db if
    stiffness_scaling = "paper_resolution")."""
    scale = PAPER_CELLS_PER_DB / c.cells_per_db if c.stiffness_scaling == "paper_resolution" else 1.0
    return c.stiffness_factor * scale


def contact_ranges(c: DerksenCase) -> dict:
    """The spring and lubrication ranges (cells) of the scene's [contact] table when
    `contact_reference_cells_per_db` keeps them in units of d_b (δ₀ = 0.1 n/n_ref, and δ_d = n/n_ref unless
    `contact_reference_ranges` = "spring": then δ_d = Δx, at least δ₀); empty for the paper's rule (the scene
    defaults 0.1Δx and Δx)."""
    ref = c.contact_reference_cells_per_db
    return {} if ref is None else reference_ranges(c.cells_per_db, ref, c.contact_reference_ranges)


def reference_ranges(cells: float, ref: float, ranges: str = "spring_and_lubrication") -> dict:
    """Spring and lubrication ranges (cells) at `cells` per d_b of the paper's 0.1Δx and Δx taken at `ref` cells per
    d_b and kept in units of d_b: δ₀ = 0.1 cells/ref, δ_d = cells/ref, or with `ranges` = "spring" δ_d = Δx (at
    least δ₀)."""
    ratio = cells / ref
    if ranges == "spring":
        return {"spring_range": 0.1 * ratio, "lubrication_range": max(1.0, 0.1 * ratio)}
    return {"spring_range": 0.1 * ratio, "lubrication_range": ratio}


def scene_dict(c: DerksenCase, bed_particles: list, z_bs: float, *, duration: float | None = None,
               records: int = 300) -> dict:
    """The generic scene dict of a case around given bed particle tables (SI) and bed surface z_bs
    (lattice units): the alien cylinder's lowest point `gap_db` d_b above `release_surface(c, z_bs)`, the
    domain, fluid, numerics, contacts and run. `derksen_scene` passes the prepared bed; a preview passes
    one representative particle."""
    fig = lattice_figures(c)
    d_b, d_a, ell = fig["d_b"], fig["d_a"], fig["length_a"]
    nx, ny, nz = fig["shape"]
    dx, dt = fig["dx"], fig["dt"]
    half = 0.5 * ell if c.orientation == "vertical" else 0.5 * d_a
    centre = [(0.5 * nx + c.offset_db * d_b) % nx, 0.5 * ny, release_surface(c, z_bs) + c.gap_db * d_b + half]
    particles = list(bed_particles)
    particles.append({"shape": "cylinder", "diameter": d_a * dx, "length": ell * dx,
                      "density": c.gamma * WATER_DENSITY, "position": [v * dx for v in centre],
                      "orientation": c.orientation, "group": "alien"})
    duration = base_duration(c) if duration is None else duration
    numerics = {"dx": dx, "collision": c.collision, "precision": c.precision, "velocity_scale": impact_speed_bound(c)}
    numerics.update({"dt": dt} if c.tau is None else {"tau": fig["tau"]})
    return {
        "name": "derksen",
        "origin": "derksen",
        "description": (f"Derksen: {c.orientation} cylinder, Ar = {c.archimedes:g}, gamma = {c.gamma:g}, "
                        f"mu_bb = {c.mu_bb:g}, mu_ab = {c.mu_ab:g}, {c.cells_per_db:g} cells per d_b"),
        "domain": {"size": [nx * dx, ny * dx, nz * dx],
                   "boundaries": {"x": "periodic", "y": "periodic", "z": "free_slip"}},
        "fluid": {"density": WATER_DENSITY, "viscosity": WATER_VISCOSITY, "gravity": [0.0, 0.0, -G]},
        "numerics": numerics,
        "particle": particles,
        "contact": {"friction": c.mu_bb, "stiffness": "weight_rule", "stiffness_rule_prefactor": c.stiffness_rule,
                    "stiffness_factor": stiffness_factor(c), "mode": c.contact_mode, "pairing": c.contact_pairing,
                    "friction_pairs": {"alien-bed": c.mu_ab, "alien-wall": c.mu_ab, "bed-wall": c.mu_bb},
                    **contact_ranges(c)},
        "run": {"duration": duration, "record_interval": duration / records, "track": ["alien"]},
    }
