"""Derksen scene files: `scenario = "derksen"` (docs/design.md §4), read, previewed cheaply, or built in full.

A derksen scene has the top-level keys name, description, scenario and three tables:

    [derksen]   the paper's dimensionless inputs, the `DerksenCase` fields: archimedes, gamma,
                bed_density, aspect, size_ratio, mu_bb, mu_ab, gap_db, domain_db, bed_depth_db,
                orientation, offset_db, bed_shape, shaken (defaults: the base case)
    [numerics]  cells_per_db, viscous_steps (d_b²/(νΔt)) or tau, collision, precision, stiffness_rule
                ("text" | "formula"), stiffness_scaling ("lattice" | "paper_resolution"), stiffness_factor and
                contact_reference_cells_per_db and contact_reference_ranges (contact ranges kept in units of d_b;
                see `DerksenCase`),
                bed_settling ("dry": damped, fast — the default; "wet": through the liquid),
                and the generic IBM/lattice keys passed through unchanged:
                lattice, trt_magic, ibm_kernel, ibm_iterations, ibm_overlap_limit, marker_spacing, marker_retraction,
                mach_limit, mach_warn, velocity_scale (m/s; default below), virtual_mass, solid_fraction_samples
                and [numerics.groups.bed] / [numerics.groups.alien] (the group's own marker_spacing and
                solid_fraction_samples). `viscous_steps = "none"` (or
                `tau = "none"`) clears a value the file gives, so `--set numerics.viscous_steps=none
                --set numerics.tau=0.6` switches a built-in scene to a given τ.
    [run]       duration (s) or steps (lattice steps; default: the paper's ≈ 3·10⁴ steps from release
                to rest, scaled to the case's d_a, `base_duration`), records (samples of the particle
                series over the run, default 300), fields (velocity-field snapshots, default 0),
                chunk_steps, checkpoint, max_mass_drift (as in a generic scene), seed (bed
                realization, default 0), bed_cache (folder of the cached beds, default below).

Bed cache: `[run] bed_cache`, else `$JAXBED_CACHE/beds`, else `$XDG_CACHE_HOME/jaxbed/beds`, else
`~/.cache/jaxbed/beds`. A bed is stored under a hash of all its parameters (`jaxbed.bed.prepare_bed`).

Two paths. `preview(spec)` validates everything and gives the figures (nodes, particles, markers,
steps, memory, estimated run time) without building the bed: it resolves a skeleton generic scene
(the alien plus one representative bed particle, z_bs taken as bed_depth_db) so that the lattice,
Mach and run figures are the generic resolver's own. `resolve(spec)` builds (or loads) the bed with
`derksen_scene` and resolves the full generic scene that `jaxbed run` executes.

Mach: the velocity scale is `derksen.impact_speed_bound`, the drag-free fall over the gap h (Mach
0.24 at the base case, the paper's impact Mach ≈ 0.19), not the generic estimate — the terminal speed
of a sphere of the cylinder's volume (Mach 0.45), which the cylinder never reaches before the bed.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from ...bed import equal_volume_cylinder_diameter
from ...estimate import (
    BASIS,
    IBM_SECONDS_PER_MARKER,
    SECONDS_PER_SUB_SAMPLE,
    format_bytes,
    format_seconds,
    memory_bytes,
    step_cost,
)
from ...ibm.markers import marker_count
from ...particles.rigid import CYLINDER, SPHERE
from ...particles.solid_fraction import sub_samples
from ...scene import LATTICE_Q, resolve_scene
from ...scene_schema import SceneError, Table, dumps, fail, format_value
from ...stability_limits import check, steps_per_contact
from .case import (
    NUMERICS_FIELDS,
    PAPER_CELLS_PER_DB,
    WATER_DENSITY,
    DerksenCase,
    base_duration,
    bed_particle_count,
    derksen_scene,
    lattice_figures,
    read_case_options,
    scene_dict,
    stiffness_factor,
)

DERKSEN_TOP_KEYS = ("name", "description", "scenario", "derksen", "numerics", "run")
DERKSEN_KEYS = tuple(f.name for f in dataclasses.fields(DerksenCase) if f.name not in NUMERICS_FIELDS)
PASSED_NUMERICS_KEYS = ("lattice", "trt_magic", "ibm_kernel", "ibm_iterations", "ibm_overlap_limit",
                        "marker_spacing", "marker_retraction", "mach_limit", "mach_warn", "velocity_scale",
                        "virtual_mass", "solid_fraction_samples", "groups")
DERKSEN_NUMERICS_KEYS = NUMERICS_FIELDS + PASSED_NUMERICS_KEYS
PASSED_RUN_KEYS = ("chunk_steps", "checkpoint", "checkpoint_interval", "max_mass_drift")
PAPER_VISCOUS_STEPS = 25600.0
TAU_WARN = 0.51  # below it the preview suggests the viscous_steps of the paper's Mach number
# the light bed (ρ_b/ρ ≤ 1.1) at a reduced resolution and τ ≤ 0.515 (6 cells per d_b, the paper's Ar) ran away
# without the virtual mass (benchmarks/RESULTS.md, reduced-scale reproduction at the paper's Archimedes number)
LIGHT_BED_TAU, LIGHT_BED_DENSITY = 0.515, 1.1
MARKER_PAIR_LIGHT_BED = 1.5  # ρ_b/ρ at or below which the marker-pair mode asks for the virtual mass
CONTACT_OMEGA_ACCURATE = 0.3  # ω_c Δt above which the leapfrog springs are inaccurate (`jaxbed.bed.settle`)
DERKSEN_RUN_KEYS = ("duration", "steps", "records", "fields", "seed", "bed_cache") + PASSED_RUN_KEYS
_DEFAULTS = DerksenCase()


def default_bed_cache() -> Path:
    """$JAXBED_CACHE/beds, else $XDG_CACHE_HOME/jaxbed/beds, else ~/.cache/jaxbed/beds."""
    if os.environ.get("JAXBED_CACHE"):
        return Path(os.environ["JAXBED_CACHE"]).expanduser() / "beds"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "jaxbed" / "beds"


@dataclass(frozen=True)
class DerksenSpec:
    """A read derksen scene: the case, the run options (SI duration, record and field counts, bed seed
    and cache folder) and the generic numerics/run keys passed through to the built scene."""

    name: str
    description: str
    case: DerksenCase
    duration: float
    records: int
    fields: int
    seed: int
    bed_cache: Path
    numerics: dict
    run: dict

    @property
    def figures(self) -> dict:
        return lattice_figures(self.case)


def _optional_number(t: Table, key: str, default, **bounds):
    """A number, or None when the key is absent with default None or given as the string "none"."""
    if t.data.get(key) == "none":
        return None
    return t.number(key, default, **bounds)


def read_spec(data: dict, default_name: str = "scene") -> DerksenSpec:
    """Check a derksen scene dict (after overrides) and read it; raises SceneError naming the field."""
    if not isinstance(data, dict):
        fail("scene", data, "expected a table")
    for key in data:
        if key not in DERKSEN_TOP_KEYS:
            raise SceneError(f"unknown key {key} = {format_value(data[key])} in a derksen scene: valid keys at top "
                             f"level are {', '.join(DERKSEN_TOP_KEYS)} (the domain, fluid, particles and contacts "
                             f"are built from [derksen])")
    top = Table(data, "", DERKSEN_TOP_KEYS)
    d = top.table("derksen", DERKSEN_KEYS)
    case = read_case_options(d, "derksen")
    case["domain_db"] = d.vector("domain_db", _DEFAULTS.domain_db, unit="d_b")

    n = top.table("numerics", DERKSEN_NUMERICS_KEYS)
    case.update(read_case_options(n, "numerics"))
    case["contact_reference_cells_per_db"] = _optional_number(n, "contact_reference_cells_per_db", None, gt=0)
    tau = _optional_number(n, "tau", None)
    given_steps = n.has("viscous_steps")
    viscous = _optional_number(n, "viscous_steps", _DEFAULTS.viscous_steps if tau is None else None)
    if tau is not None and viscous is not None and not given_steps:
        viscous = None
    case.update(viscous_steps=viscous, tau=tau)
    c = DerksenCase(**case)  # the case's own checks (field, value, valid range)
    numerics = {k: n.data[k] for k in PASSED_NUMERICS_KEYS if n.has(k)}

    r = top.table("run", DERKSEN_RUN_KEYS)
    if r.has("duration") and r.has("steps"):
        raise SceneError(f"run: give at most one of duration (s) or steps; got run.duration = "
                         f"{format_value(r.data['duration'])} and run.steps = {format_value(r.data['steps'])}")
    steps = r.integer("steps", None, ge=1)
    dt = lattice_figures(c)["dt"]
    duration = steps * dt if steps is not None else r.number("duration", base_duration(c), gt=0, unit="s")
    records, fields = r.integer("records", 300, ge=1), r.integer("fields", 0, ge=0)
    seed = r.integer("seed", 0, ge=0)
    cache = r.string("bed_cache", "") or None
    return DerksenSpec(top.string("name", default_name), top.string("description", ""), c, duration, records,
                       fields, seed, Path(cache).expanduser() if cache else default_bed_cache(), numerics,
                       {k: r.data[k] for k in PASSED_RUN_KEYS if r.has(k)})


def _finish(spec: DerksenSpec, data: dict) -> dict:
    """The generic scene dict of `derksen_scene`/`scene_dict` with the spec's name and passed keys."""
    data["name"] = spec.name
    data["description"] = spec.description or data["description"]
    data["numerics"].update(spec.numerics)
    if spec.fields:
        data["run"]["field_interval"] = spec.duration / spec.fields
    data["run"].update(spec.run)
    return data


def bed_coupling(spec: DerksenSpec) -> dict:
    """The run's coupling of the bed group — its marker spacing and solid-fraction sub-samples (the group's own,
    else [numerics]) and the virtual mass — as the resolved scene gives them (checked there): a wet-settled bed
    settles with it."""
    n = resolve_scene(_skeleton(spec), spec.name).numerics
    return {"marker_spacing": n.marker_spacing_of("bed"), "solid_fraction_samples": n.solid_fraction_samples_of("bed"),
            "virtual_mass": n.virtual_mass}


def generic_data(spec: DerksenSpec, progress: bool = False) -> dict:
    """The full generic scene dict: builds (or loads from `spec.bed_cache`) the bed — minutes at full size."""
    data = derksen_scene(spec.case, seed=spec.seed, cache_dir=spec.bed_cache, duration=spec.duration,
                         records=spec.records, progress=progress, bed_coupling=bed_coupling(spec))
    return _finish(spec, data)


def resolve(spec: DerksenSpec, progress: bool = True):
    """The runnable `Scene` (generic, bed included); says on stderr that the bed is being prepared and, while a new
    one settles, how fast its fastest particle still moves (every `jaxbed.bed.settle.PROGRESS_EVERY_S`)."""
    print(f"jaxbed: derksen scene {spec.name!r}: preparing the bed ({preview(spec).n_bed} particles; built once, "
          f"then loaded from {spec.bed_cache})", file=sys.stderr, flush=True)
    return resolve_scene(generic_data(spec, progress), spec.name)


def _skeleton(spec: DerksenSpec) -> dict:
    """The generic scene with one representative bed particle (z_bs taken as bed_depth_db d_b)."""
    c, fig = spec.case, spec.figures
    d_b, dx = fig["d_b"], fig["dx"]
    rep = {"shape": "sphere", "diameter": d_b * dx, "density": c.bed_density * WATER_DENSITY,
           "position": [d_b * dx, d_b * dx, d_b * dx], "fixed": True, "group": "bed"}
    if c.bed_shape == "cylinder":
        d_c = equal_volume_cylinder_diameter(d_b)
        rep.update(diameter=d_c * dx, length=d_c * dx, shape="cylinder")
    data = scene_dict(c, [rep], c.bed_depth_db * d_b, duration=spec.duration, records=spec.records)
    return _finish(spec, data)


@dataclass(frozen=True)
class DerksenPreview:
    """The figures of a derksen scene without its bed: `skeleton` is the resolved generic scene with one
    representative bed particle (its lattice, run, Mach and warnings are the full scene's)."""

    spec: DerksenSpec
    skeleton: object
    n_bed: int
    bed_markers: int
    alien_markers: int
    scale: float = 1.0

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def n_particles(self) -> int:
        return self.n_bed + 1

    @property
    def n_markers(self) -> int:
        return self.n_bed * self.bed_markers + self.alien_markers

    @property
    def n_steps(self) -> int:
        return self.skeleton.n_steps

    @property
    def warnings(self) -> tuple:
        """The skeleton scene's warnings, the stability map's with the bed particle free (as in the built
        scene), plus those of a reduced resolution, each with the setting that fixes it: τ close to ½, a light
        bed at small τ − ½ without the virtual mass, a contact spring that lets a load overlap more of d_b
        than at the paper's 16 cells per d_b, springs resolved by too few time steps, and marker-pair contacts
        over a light bed without the virtual mass."""
        c, s, out = self.spec.case, self.skeleton, list(self.skeleton.warnings)
        out += [w for w in check(s, free=s.particles) if w not in out]
        tau = s.tau
        if tau < TAU_WARN:
            keep = PAPER_VISCOUS_STEPS * c.cells_per_db / PAPER_CELLS_PER_DB
            tau_keep = 0.5 + 3.0 * c.cells_per_db**2 / keep
            given = (f"numerics.viscous_steps = {c.viscous_steps:g}" if c.viscous_steps is not None else
                     f"numerics.tau = {c.tau:g}")
            out.append(f"tau = {tau:.5g} is close to 0.5 (tau - 1/2 = {tau - 0.5:.3g}; {given} at {c.cells_per_db:g} "
                       f"cells per d_b): the fluid may be unstable; numerics.viscous_steps = {keep:g} keeps the "
                       f"Mach number of the paper's resolution at tau = {tau_keep:.4g}")
        if (c.cells_per_db < PAPER_CELLS_PER_DB and tau <= LIGHT_BED_TAU and c.bed_density <= LIGHT_BED_DENSITY
                and s.numerics.virtual_mass < 1.0):
            out.append(f"light bed (rho_b/rho = {c.bed_density:g}) at tau = {tau:.5g} and {c.cells_per_db:g} cells per "
                       f"d_b without the virtual mass: at 6 cells per d_b, tau = 0.51-0.515 and the paper's Ar the bed "
                       f"spheres under the approaching cylinder ran away (benchmarks/RESULTS.md); set "
                       f"numerics.virtual_mass = 1")
        if c.contact_mode == "marker_pair" and c.bed_density <= MARKER_PAIR_LIGHT_BED and s.numerics.virtual_mass < 1.0:
            out.append(f"marker-pair contacts over a light bed (rho_b/rho = {c.bed_density:g}) without the virtual mass: "
                       f"the stiffness the marker pairs sum to drives the light-particle instability of the explicit "
                       f"internal-fluid term (reduced_base_case, rho_b/rho = 1.1: a bed sphere under the cylinder ran "
                       f"away after impact and the run stopped on the Mach limit; benchmarks/RESULTS.md); set "
                       f"numerics.virtual_mass = 1")
        out += self._contact_warnings(out)
        return tuple(out)

    def _contact_warnings(self, found: list) -> list:
        """The weight-rule springs at this resolution: the overlap one bed-particle weight W_b causes, in
        units of d_b, against the paper's 0.6 δ₀ = 0.06 Δx at 16 cells per d_b (= 0.00375 d_b); and the
        bed–bed contact frequency ω_c = √(k/m*), m* = m_b/2, against the leapfrog's accuracy ω_c Δt ≲ 0.3."""
        c, s, out = self.spec.case, self.skeleton, []
        delta0 = s.contact.spring_range  # δ₀ in cells
        overlap = 0.6 * delta0 / (stiffness_factor(c) * c.cells_per_db)  # per W_b, in d_b
        paper = 0.6 * delta0 / PAPER_CELLS_PER_DB
        if overlap > paper * (1.0 + 1e-9):
            fig = self.spec.figures
            v_alien = 0.25 * math.pi * fig["d_a"] ** 2 * fig["length_a"]
            v_bed = math.pi / 6.0 * fig["d_b"] ** 3
            loads = (c.gamma - 1.0) * v_alien / ((c.bed_density - 1.0) * v_bed)
            out.append(f"contact stiffness: one bed-particle weight compresses a contact by {overlap:.3g} d_b "
                       f"({overlap / paper:.3g}x the paper's {paper:.3g} d_b at 16 cells per d_b; numerics."
                       f"stiffness_scaling = {c.stiffness_scaling!r}, stiffness_factor = {c.stiffness_factor:g}), and "
                       f"the alien cylinder weighs {loads:.3g} of them: at 6 cells per d_b the lattice-units rule "
                       f"let it press the bed spheres under it 0.4 d_b into each other and the run failed "
                       f"(benchmarks/RESULTS.md); set numerics.stiffness_scaling = 'paper_resolution' (k x "
                       f"16/cells_per_db, the paper's overlap in units of d_b) or raise numerics.stiffness_factor")
        if s.contact.enabled and not any("time steps per contact" in w for w in found):
            m_bed = c.bed_density * math.pi / 6.0 * c.cells_per_db**3
            steps = steps_per_contact(m_bed, s.contact_stiffness())
            if steps < math.pi / CONTACT_OMEGA_ACCURATE:
                out.append(f"contact stiffness k = {s.contact_stiffness():.4g} (lattice units) gives a bed-bed contact "
                           f"frequency omega_c = {math.pi / steps:.3g} per time step ({steps:.3g} steps per contact; the "
                           f"springs are integrated accurately for omega_c <~ {CONTACT_OMEGA_ACCURATE:g}): omega_c^2 "
                           f"grows with the lattice gravity g = Ar nu^2/((gamma - 1) d_a^3) and with "
                           f"numerics.stiffness_factor (and 'paper_resolution' scaling, x 16/cells_per_db); raise "
                           f"numerics.viscous_steps (lower nu) or lower numerics.stiffness_factor")
        return out

    @property
    def spacing_text(self) -> str:
        """Marker spacing and retraction (cells) and solid-fraction sub-samples, per group where they differ."""
        n = self.skeleton.numerics

        def per_group(of):
            bed, alien = of("bed"), of("alien")
            return f"{bed:g}" if bed == alien else f"{bed:g} (bed), {alien:g} (alien)"

        return (f"spacing {per_group(n.marker_spacing_of)}, retraction {n.marker_retraction:g} cells; "
                f"solid-fraction sub-samples {per_group(n.solid_fraction_samples_of)} per cell axis")

    @property
    def sub_samples(self) -> int:
        """Solid-fraction sub-points per step, every bed particle counted as free (an upper bound: the
        bed's bottom layer is fixed and evaluates none)."""
        s, fig, n = self.skeleton, self.spec.figures, self.skeleton.numerics
        bed = s.particles[0]
        kind = CYLINDER if bed.shape == "cylinder" else SPHERE
        d, ell = bed.diameter / n.dx, (bed.length or 0.0) / n.dx
        return (self.n_bed * sub_samples(kind, d, ell, n.solid_fraction_samples_of("bed"))
                + sub_samples(CYLINDER, fig["d_a"], fig["length_a"], n.solid_fraction_samples_of("alien")))

    def cost(self):
        s = self.skeleton
        return step_cost(s.n_cells, self.n_markers, self.n_particles, s.n_steps, s.numerics.collision,
                         s.numerics.precision, scale=self.scale, sub_samples=self.sub_samples,
                         chunk_shapes=len(s.chunk_shapes()),
                         marker_pairs=s.marker_pair_estimate(self.spec.figures["d_b"], self.n_particles)[1])

    def memory(self) -> dict:
        s = self.skeleton
        return memory_bytes(s.n_cells, LATTICE_Q[s.numerics.lattice], self.n_markers, self.n_particles,
                            s.numerics.precision)

    def summary(self) -> str:
        c, fig, s, n = self.spec.case, self.spec.figures, self.skeleton, self.skeleton.numerics
        nx, ny, nz = s.shape
        time_from = "tau" if c.tau is not None else f"viscous_steps d_b^2/(nu dt) = {c.viscous_steps:g}"
        bed = f"{'cylinder' if c.bed_shape == 'cylinder' else 'sphere'} bed{' (shaken)' if c.shaken else ''}"
        kind = "cylinders" if c.bed_shape == "cylinder" else "spheres"
        cost, mem = self.cost(), self.memory()
        scale = f", rescaled x{self.scale:.3g} by --measure" if self.scale != 1.0 else ""
        source = "numerics.velocity_scale" if "velocity_scale" in self.spec.numerics else \
            "the drag-free fall over h (impact speed bound)"
        lines = [
            f"scene {self.name!r}" + (f": {self.spec.description}" if self.spec.description else ""),
            f"  scenario   derksen: {c.orientation} cylinder, Ar = {c.archimedes:g}, gamma = {c.gamma:g}, "
            f"rho_b/rho = {c.bed_density:g}, l_a/d_a = {c.aspect:g}, d_b/d_a = {c.size_ratio:g}, "
            f"mu_bb = {c.mu_bb:g}, mu_ab = {c.mu_ab:g}, h = {c.gap_db:g} d_b, x offset {c.offset_db:g} d_b, "
            f"{bed} {c.bed_depth_db:g} d_b deep",
            f"  lattice    {n.lattice}, {nx} x {ny} x {nz} = {s.n_cells} nodes "
            f"({' x '.join(f'{v:g}' for v in c.domain_db)} d_b), d_b = {fig['d_b']:g}, d_a = {fig['d_a']:g}, "
            f"l_a = {fig['length_a']:g} cells; dx = {n.dx:.6g} m, dt = {n.dt:.6g} s, {n.precision}",
            f"  fluid      τ (tau) = {s.tau:.6g}, ν_lattice = {s.nu_lattice:.6g} (from {time_from}), "
            f"g = {fig['gravity']:.4g} (lattice), collision {n.collision}",
            f"  Mach       {s.mach:.3g} predicted (limit {n.mach_limit:g}, warn {n.mach_warn:g}) from {source} "
            f"{s.velocity_scale:.4g} m/s",
            f"  particles  {self.n_particles} = {self.n_bed} bed {kind} + 1 alien cylinder",
            f"  markers    {self.n_markers} = {self.n_bed} x {self.bed_markers} (bed) + {self.alien_markers} "
            f"(alien); {self.spacing_text}"
            + (f"; virtual mass C_V = {n.virtual_mass:g}" if n.virtual_mass else ""),
            f"  contacts   mode {s.contact_mode_line(fig['d_b'], self.n_particles)}",
            f"  steps      {s.n_steps} ({s.run.duration:.4g} s), {s.n_steps // s.record_every} records every "
            f"{s.record_every} steps" + (f", field snapshot every {s.field_every} steps" if s.field_every else ""),
            f"  memory     {format_bytes(mem['total'])}: populations {format_bytes(mem['populations'])}, particle "
            f"arrays {format_bytes(mem['particles'])}, IBM stencil temporaries {format_bytes(mem['stencils'])}",
            f"  estimate   {format_seconds(cost.total)} on this machine (estimate for the 2-core CPU{scale}): "
            f"{format_seconds(cost.per_step)} per step = fluid {format_seconds(cost.fluid)} + IBM "
            f"{format_seconds(cost.ibm)} + solid fractions {format_seconds(cost.solid_fractions)} + contacts "
            f"{format_seconds(cost.contacts)}; compile {format_seconds(cost.compile)} "
            f"({len(s.chunk_shapes())} distinct chunk{'s' if len(s.chunk_shapes()) > 1 else ''})",
            f"             cost model: nodes x 1/MLUPS + markers x {IBM_SECONDS_PER_MARKER * 1e6:g} µs + "
            f"solid-fraction sub-points x {SECONDS_PER_SUB_SAMPLE * 1e9:g} ns (bed counted as free) + contact "
            f"step(N); basis {BASIS}",
            f"  bed        seed {self.spec.seed}, cache {self.spec.bed_cache} (built on first run: "
            f"{c.bed_settling} settling, minutes at full size{', longer wet' if c.bed_settling == 'wet' else ''})",
        ]
        warnings = self.warnings
        lines += ["  warnings:"] + [f"    - {w}" for w in warnings] if warnings else ["  warnings   none"]
        return "\n".join(lines)

    def to_toml(self) -> str:
        """The derksen scene with every default filled in (a scene file that reads back the same)."""
        sp, c = self.spec, self.spec.case
        case = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(c).items()}
        numerics = {k: case.pop(k) for k in NUMERICS_FIELDS}
        numerics.update(sp.numerics)
        run = {"duration": sp.duration, "records": sp.records, "fields": sp.fields, "seed": sp.seed,
               "bed_cache": None if sp.bed_cache == default_bed_cache() else str(sp.bed_cache), **sp.run}
        data = {"name": sp.name, "description": sp.description, "scenario": "derksen", "derksen": case,
                "numerics": numerics, "run": run}
        return dumps(data, f"jaxbed derksen scene (defaults filled in): {self.n_particles} particles, "
                           f"{self.skeleton.n_cells} nodes, {self.n_steps} steps")


def preview(spec: DerksenSpec, scale: float = 1.0) -> DerksenPreview:
    """Validate and count without building the bed (fast: no JAX, no settling)."""
    skeleton = resolve_scene(_skeleton(spec), spec.name)
    c, fig, n = spec.case, spec.figures, skeleton.numerics
    bed = skeleton.particles[0]
    bed_markers = marker_count(bed.shape, bed.diameter / n.dx, None if bed.length is None else bed.length / n.dx,
                               spacing=n.marker_spacing_of("bed"), retraction=n.marker_retraction)
    alien = marker_count("cylinder", fig["d_a"], fig["length_a"], spacing=n.marker_spacing_of("alien"),
                         retraction=n.marker_retraction)
    return DerksenPreview(spec, skeleton, bed_particle_count(c), bed_markers, alien, scale)

