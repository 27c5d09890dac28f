"""Run-time and memory estimates of a coupled scene on this project's 2-core CPU, from a stated cost model.

Per step, t = nodes · c_fluid + markers · c_ibm + samples · c_sample + c_contact(N), with constants
from `benchmarks/RESULTS.md` (2 cores of an AVX-512 Xeon, jax 0.10.2):

- c_fluid = 1/MLUPS of the collision operator and precision, interpolated in log(nodes) between the
  64³, 96³ and 128³ rows of the fluid table (clamped outside: lattices above 128³ take the 128³ figure).
  TRT was not benchmarked and takes the regularized figures. The regularized rows are the BGK rows
  scaled by the regularized/BGK ratio measured in one run after Π^neq was materialized (2026-12-17).
- c_ibm = 0.4 µs per marker per step (interpolation, direct forcing with the overlap limit,
  spreading, loads) and c_sample = 1.1 ns per solid-fraction sub-point of a free particle per step
  (the internal-fluid momentum; `particles.solid_fraction.sub_samples` counts them): a least-squares
  fit, without intercept, to the reduced base case's coupled step at four bed settings (bed markers
  0.6/1.0 cells apart, 4/2 sub-samples per cell axis; residuals −26 … +21 %), RESULTS.md "The coupling
  cost of a bed".
- c_contact(N): the dry contact step, 1.84 / 11.3 / 50.4 ms at 10³ / 5·10³ / 2·10⁴ spheres,
  interpolated log-log (extrapolated with the end slopes); neighbour-list rebuilds are not counted. In the
  marker-pair mode add 0.23 µs per marker pair evaluated (`Scene.marker_pair_estimate`): the reduced base
  case's coupled step took 0.647 s in that mode against 0.182 s in the analytic one, for ≈ 2.0·10⁶ estimated
  marker pairs (RESULTS.md, "The two contact modes").

Compilation is paid once per distinct chunk of the run (`Scene.chunk_shapes`), about as long as XLA takes
for one step of that kind, which depends on what the step contains far more than on its size: 4.9 s for a
fluid step, 20.6 s for the coupled step with contacts, 5.8 s for a dry contact step (`derksen_mini`'s,
analytic contacts, RESULTS.md "What a scene requires"; ±2× across scenes). `jaxbed show --compile`
measures it for the scene itself.

The machine is shared and noisy (±20 % in RESULTS, more under load); the coupled Derksen bed of RESULTS
ran its fluid-only step at ≈ 8.5 MLUPS against ≈ 15 in the periodic table, so read the figure as ±2×.
`measure_scale` times a 64³ fluid step now and returns measured/table time, a factor applied to all
three terms (the machine's present load).

Memory: populations 2 · Q · nodes · itemsize, plus particle arrays — per marker 14 values (template
points and area, owner, world position, target velocity, force), per particle 30 values (pose,
velocities, forces, properties) and 60 of contact pairs (capacity 10 per particle · 6), plus the IBM
stencil temporaries (27 nodes · index and weight per marker) that XLA holds during a step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import jax
import numpy as np
from jax import lax

from .config import Config
from .fluid.collision import make_collision
from .params import Params
from .state import initial_state
from .step import step

SIZES = (64, 96, 128)
FLUID_MLUPS = {  # RESULTS.md "Fluid throughput", jaxbed rows, D3Q19, periodic, medians of 5
    ("bgk", "float32"): (49.4, 35.3, 27.9),
    ("bgk", "float64"): (19.1, 16.1, 9.7),
    # the BGK row times the measured regularized/BGK speed ratio of the same-day run in RESULTS.md
    # "Regularized collision with Π^neq materialized once" (that machine ran BGK slower than this table)
    ("regularized", "float32"): (36.5, 23.5, 22.8),
    ("regularized", "float64"): (16.5, 9.4, 7.8),
}
IBM_SECONDS_PER_MARKER = 0.4e-6
SECONDS_PER_SUB_SAMPLE = 1.1e-9
CONTACT_STEP = ((1000, 1.84e-3), (5000, 11.3e-3), (20000, 50.4e-3))  # (spheres, s per dry step)
SECONDS_PER_MARKER_PAIR = (0.647 - 0.182) / 2.01e6
COMPILE_SECONDS = {"fluid": 4.9, "coupled": 20.6, "dry": 5.8}  # per distinct chunk (module docstring)
MARKER_VALUES, PARTICLE_VALUES, PAIR_VALUES, STENCIL_VALUES = 14, 30, 60, 54
BASIS = ("benchmarks/RESULTS.md on this 2-core CPU: fluid MLUPS of the 64³-128³ table, "
         f"{IBM_SECONDS_PER_MARKER * 1e6:g} µs per marker-step, {SECONDS_PER_SUB_SAMPLE * 1e9:g} ns per solid-fraction "
         "sub-point, "
         "dry contact step 1.84/11.3/50.4 ms at 1e3/5e3/2e4 spheres, compile 4.9/20.6/5.8 s per distinct chunk "
         "(fluid/coupled/dry; --compile measures it); ±2x, bed preparation not included")


def _interp_log(x: float, xs, ys) -> float:
    """Piecewise-linear interpolation of log y against log x, extrapolated with the end segments."""
    lx = [math.log(v) for v in xs]
    ly = [math.log(v) for v in ys]
    t = math.log(max(x, 1e-300))
    k = 0 if t <= lx[1] else len(xs) - 2 if t >= lx[-2] else next(i for i in range(len(xs) - 1) if t <= lx[i + 1])
    slope = (ly[k + 1] - ly[k]) / (lx[k + 1] - lx[k])
    return math.exp(ly[k] + slope * (t - lx[k]))


def fluid_mlups(collision: str, precision: str, nodes: int) -> float:
    """Table MLUPS for a lattice of `nodes` (log-interpolated between 64³ and 128³, clamped outside)."""
    rates = FLUID_MLUPS[("regularized" if collision == "trt" else collision, precision)]
    cubes = [n**3 for n in SIZES]
    if nodes <= cubes[0]:
        return rates[0]
    if nodes >= cubes[-1]:
        return rates[-1]
    return _interp_log(nodes, cubes, rates)


def compile_seconds(chunk_shapes: int, fluid: bool, particles: bool) -> float:
    """Compile time (s) of a run with `chunk_shapes` distinct chunks (`COMPILE_SECONDS`)."""
    kind = ("coupled" if fluid else "dry") if particles else "fluid"
    return chunk_shapes * COMPILE_SECONDS[kind]


def contact_seconds(n_particles: int) -> float:
    """Dry contact step (s) for N particles, log-log through the RESULTS points."""
    if n_particles <= 0:
        return 0.0
    return _interp_log(n_particles, [n for n, _ in CONTACT_STEP], [t for _, t in CONTACT_STEP])


@dataclass(frozen=True)
class StepCost:
    """Seconds per step by stage, the compilation, and the whole run (steps plus compilation)."""

    fluid: float
    ibm: float
    contacts: float
    steps: int
    scale: float
    solid_fractions: float = 0.0
    compile: float = 0.0

    @property
    def per_step(self) -> float:
        return self.fluid + self.ibm + self.solid_fractions + self.contacts

    @property
    def total(self) -> float:
        return self.per_step * self.steps + self.compile


def step_cost(nodes: int, markers: int, particles: int, steps: int, collision: str, precision: str,
              scale: float = 1.0, contacts: bool = True, sub_samples: int = 0, chunk_shapes: int = 0,
              marker_pairs: int = 0) -> StepCost:
    """The cost model of the module docstring; `scale` multiplies every term (from `measure_scale`);
    `sub_samples` is the solid-fraction sub-points per step of the free particles; `chunk_shapes` the
    distinct chunks the run compiles; `marker_pairs` those evaluated per step in the marker-pair mode."""
    fluid = nodes / (fluid_mlups(collision, precision, nodes) * 1e6) if nodes else 0.0
    return StepCost(scale * fluid, scale * markers * IBM_SECONDS_PER_MARKER,
                    scale * ((contact_seconds(particles) + marker_pairs * SECONDS_PER_MARKER_PAIR) if contacts else 0.0),
                    int(steps), scale,
                    scale * sub_samples * SECONDS_PER_SUB_SAMPLE,
                    scale * compile_seconds(chunk_shapes, nodes > 0, particles > 0))


def memory_bytes(nodes: int, q: int, markers: int, particles: int, precision: str) -> dict:
    """Bytes of the populations, the particle arrays and the IBM stencil temporaries (module docstring)."""
    item = 4 if precision == "float32" else 8
    out = {"populations": 2 * q * nodes * item,
           "particles": (MARKER_VALUES * markers + (PARTICLE_VALUES + PAIR_VALUES) * particles) * item,
           "stencils": STENCIL_VALUES * markers * item}
    out["total"] = sum(out.values())
    return out


def format_bytes(n: float) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def format_seconds(s: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.3g} s"


def measure_scale(collision: str = "regularized", size: int = 64, steps: int = 20, repeats: int = 3) -> float:
    """Time `steps` fluid steps of a periodic `size`³ float32 lattice now; return measured / table time.

    Compile time is excluded; the median of `repeats` runs is used. The table figure is the 64³ row of
    the collision operator (TRT: regularized), so a factor above 1 means the machine is slower (busier)
    now than in RESULTS.md."""
    config = Config((size, size, size), collision=make_collision(collision), precision="float32")
    params, state = Params.create(0.6), initial_state(config)
    run = jax.jit(lambda s, p: lax.scan(lambda s, _: (step(s, p, config), None), s, None, length=steps)[0].f)
    jax.block_until_ready(run(state, params))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(run(state, params))
        times.append(time.perf_counter() - t)
    mlups = size**3 * steps / float(np.median(times)) / 1e6
    return fluid_mlups(collision, "float32", size**3) / mlups
