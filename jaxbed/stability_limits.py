"""The measured stability map applied to a scene before it runs (docs/design.md §5).

The tables below are the unstable corners found by `jaxbed bench stability` (float32, the figures and
the command are in benchmarks/RESULTS.md, "Stability map"); `jaxbed.bench.stability.limits(report)`
regenerates them from a new run. Each check assumes the map's monotone trend — lower τ and higher
Mach are worse for the fluid, lighter and coarser is worse for a free particle, fewer steps per
contact is worse for springs — so a scene is flagged when a measured unstable point is at least as
benign as the scene. Between the map's points nothing is known: a setting between a measured
unstable and a measured stable point is not flagged.

Fluid and particle findings are warnings (the map's flows are test flows; a bed held by contacts is
steadier than a free sphere). A frictional contact resolved by fewer steps than the map saw go
unstable is refused: that limit comes from the explicit integration of the springs and holds for
any scene.
"""

from __future__ import annotations

import math

from .scene_schema import SceneError

# operator → measured unstable (τ, Mach) corners of the 3D Taylor–Green vortex (n = 16 and 32, 10
# convective times at Mach 0.05): a scene at τ ≤ τ_u and Mach ≥ Ma_u of a corner is flagged
FLUID_UNSTABLE: dict[str, tuple[tuple[float, float], ...]] = {
    "bgk": ((0.5005, 0.05), (0.501, 0.1), (0.505, 0.35)),
    "trt": ((0.501, 0.05), (0.505, 0.2), (0.51, 0.35)),
    "regularized": ((0.5005, 0.2), (0.501, 0.35)),
}
# operator → measured unstable (ρ_p/ρ, cells per diameter) corners of a free settling sphere (Ga = 30,
# τ = 0.53, d = 4 and 6): a free particle at ρ_p/ρ ≤ ρ_u and d ≤ d_u of a corner is flagged
PARTICLE_UNSTABLE: dict[str, tuple[tuple[float, float], ...]] = {
    "bgk": ((1.1, 4.0),),
    "trt": ((1.5, 6.0), (3.0, 4.0)),
    "regularized": ((1.05, 6.0), (1.5, 4.0)),
}
# the same map with the virtual-mass stabilisation at C_V = VIRTUAL_MASS_MAPPED (`--virtual-mass`); a scene
# with numerics.virtual_mass ≥ that value is checked against it, a smaller C_V against the table above
VIRTUAL_MASS_MAPPED = 1.0
PARTICLE_UNSTABLE_VIRTUAL_MASS: dict[str, tuple[tuple[float, float], ...]] = {
    "trt": ((1.1, 4.0),),
}
# steps per binary contact π√(m*/k): the most at which a frictional dry bed went unstable (k = 10 k_paper
# at d = 4), and the fewest at which every frictional bed of the map stayed stable (k = 3 k_paper, d = 4)
CONTACT_STEPS_UNSTABLE: float | None = 3.89
CONTACT_STEPS_STABLE: float | None = 7.11
SOURCE = "jaxbed bench stability (benchmarks/RESULTS.md, 'Stability map')"


def fluid_warning(operator: str, tau: float, mach: float) -> str | None:
    """A warning if (τ, Mach) is no better than a measured unstable point of `operator`."""
    worse = [(t, m) for t, m in FLUID_UNSTABLE.get(operator, ()) if tau <= t and mach >= m]
    if not worse:
        return None
    t, m = max(worse)
    return (f"numerics.tau = {tau:.6g} with numerics.collision = {operator!r} at predicted Mach {mach:.3g} is in "
            f"the measured unstable region: the 3D Taylor-Green vortex went unstable at tau = {t:g}, Mach {m:g} "
            f"({SOURCE}); raise tau, lower the velocity scale, or use collision = 'regularized'")


def particle_warning(operator: str, density_ratio: float, cells: float, virtual_mass: float = 0.0) -> str | None:
    """A warning if a free particle (ρ_p/ρ, cells per diameter) is no better than a measured unstable one of
    the map that applies to `virtual_mass` (C_V)."""
    stabilised = virtual_mass >= VIRTUAL_MASS_MAPPED
    table = PARTICLE_UNSTABLE_VIRTUAL_MASS if stabilised else PARTICLE_UNSTABLE
    worse = [(r, d) for r, d in table.get(operator, ()) if density_ratio <= r and cells <= d]
    if not worse:
        return None
    r, d = max(worse, key=lambda p: (p[1], p[0]))
    how = (f"with numerics.virtual_mass = {VIRTUAL_MASS_MAPPED:g}" if stabilised else
           "without the virtual mass")
    advice = ("" if stabilised else
              f", or set numerics.virtual_mass = {VIRTUAL_MASS_MAPPED:g} (light-particle stabilisation)")
    return (f"free particle with density ratio {density_ratio:g} at {cells:.3g} cells per diameter is in the measured "
            f"unstable region of the internal-fluid coupling: a free settling sphere with collision = {operator!r} "
            f"{how} went unstable at density ratio {r:g} and {d:g} cells ({SOURCE}); use more cells per diameter "
            f"(numerics.cells_per_diameter; numerics.cells_per_db in a derksen scene) or a heavier particle{advice} "
            f"(a bed held by contacts may still be stable)")


def steps_per_contact(mass: float, stiffness: float) -> float:
    """π√(m*/k) (lattice time steps) of a binary contact of two equal bodies of mass `mass`: m* = m/2."""
    return math.pi * math.sqrt(0.5 * mass / stiffness)


def contact_check(steps: float, friction: bool) -> str | None:
    """None, or a warning; raises SceneError if frictional springs are resolved by too few steps."""
    if not friction or CONTACT_STEPS_UNSTABLE is None:
        return None
    if steps <= CONTACT_STEPS_UNSTABLE:
        raise SceneError(
            f"contact.stiffness gives {steps:.3g} time steps per contact (pi sqrt(m*/k), lightest free particle) with "
            f"friction on; frictional beds went unstable at {CONTACT_STEPS_UNSTABLE:.3g} steps per contact "
            f"({SOURCE}): lower contact.stiffness, or refine the time step (numerics.tau / numerics.dt)")
    if CONTACT_STEPS_STABLE is not None and steps < CONTACT_STEPS_STABLE:
        return (f"contact.stiffness gives {steps:.3g} time steps per contact with friction on; the measured map is "
                f"stable from {CONTACT_STEPS_STABLE:.3g} and unstable at {CONTACT_STEPS_UNSTABLE:.3g} ({SOURCE})")
    return None


def check(scene, free=None) -> tuple[str, ...]:
    """Warnings for a validated `Scene` (raises SceneError for a refused one). `free`: the particles to
    check as free ones (default: those not fixed; a derksen preview passes its representative bed
    particle, fixed in the skeleton but free in the built scene)."""
    warnings: list[str] = []
    units, n = scene.units, scene.numerics
    if scene.fluid.enabled and scene.tau is not None:
        found = fluid_warning(n.collision, scene.tau, scene.mach)
        if found:
            warnings.append(found)
    free = [p for p in scene.particles if not p.fixed] if free is None else list(free)
    if scene.fluid.enabled:
        seen = set()
        for p in free:
            key = (p.density / scene.fluid.density, p.diameter / units.dx)
            if key in seen:
                continue
            seen.add(key)
            if found := particle_warning(n.collision, *key, n.virtual_mass):
                warnings.append(found)
    if scene.contact.enabled and free:
        mass = min(p.density / scene.fluid.density * p.volume / units.dx**3 for p in free)
        friction = scene.contact.friction > 0 or any(v > 0 for v in scene.contact.friction_pairs.values())
        try:
            stiffness = scene.contact_stiffness()
        except SceneError:  # the weight rule without a net weight: `build` reports it when it is needed
            stiffness = None
        found = stiffness and contact_check(steps_per_contact(mass, stiffness), friction)
        if found:
            warnings.append(found)
    return tuple(warnings)
