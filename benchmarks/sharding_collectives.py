"""How the compiler partitions today's fluid step over a mesh of lateral slabs, and what it communicates.

    XLA_FLAGS=--xla_force_host_platform_device_count=4 python benchmarks/sharding_collectives.py [--out f.json]

The populations (Q arrays (nx, ny, nz)) are sharded along x over N devices with `jax.sharding`
(`NamedSharding(mesh, P("x"))`) and one fluid step (stream → moments → collide, regularized D3Q19,
walls in z) is jitted with the compiler's automatic partitioning (GSPMD/Shardy), unchanged code.
Reported: the collective operations in the compiled HLO of one step (collective-permutes, all-gathers,
all-reduces, all-to-alls), the bytes a collective-permute moves per step against the halo a hand-written
exchange needs (the populations with c_x ≠ 0, one plane each way: 10 of 19 planes of ny·nz values), and
whether the sharded step equals the single-device step; the same for the coupled step with a few free
spheres (the rigid bodies and markers replicated, the IBM interpolation and spreading left to the
compiler), and for x·y pencils. On CPU devices (fake, one process) the timing
says nothing about a GPU interconnect and is not reported.
"""

from __future__ import annotations

import argparse
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxbed.bench.output import publish
from jaxbed.config import Config
from jaxbed.fluid import FreeSlip, Periodic, Regularized
from jaxbed.params import Params
from jaxbed.particles import SPHERE, ParticleProperties, ParticleState
from jaxbed.state import initial_state
from jaxbed.step import step
from jaxbed.system import add_particles

COLLECTIVES = ("collective-permute", "all-gather", "all-reduce", "all-to-all", "reduce-scatter")


def collective_counts(hlo: str) -> dict:
    """Number of each collective in an HLO module's text (start/done pairs of async ones counted once)."""
    counts = {}
    for name in COLLECTIVES:
        ops = re.findall(rf"= [^ ]+ {name}(-start)?\(", hlo)
        counts[name] = len(ops)
    return counts


def collective_shapes(hlo: str) -> dict:
    """{collective: [result shape, ...]} of the all-reduces, all-gathers and all-to-alls of a module."""
    out = {}
    for name in ("all-reduce", "all-gather", "all-to-all", "reduce-scatter"):
        shapes = re.findall(rf"= ([^ ]+) {name}(?:-start)?\(", hlo)
        if shapes:
            out[name] = shapes
    return out


def permute_bytes(hlo: str) -> int:
    """Bytes moved by the collective-permutes of the module (their operand shapes)."""
    total = 0
    for shape in re.findall(r"= (f32|f64)\[([\d,]*)\][^ ]* collective-permute(?:-start)?\(", hlo):
        dtype, dims = shape
        n = int(np.prod([int(d) for d in dims.split(",") if d])) if dims else 1
        total += n * (4 if dtype == "f32" else 8)
    return total


def _sharded_state(state, mesh, spec):
    sharding = NamedSharding(mesh, spec)
    f = tuple(jax.device_put(a, sharding) for a in state.f)
    return type(state)(f, state.step, state.particles, state.coupling, state.contacts)


def measure(mesh_shape: tuple, shape=(64, 32, 32), spheres: int = 0) -> dict:
    """Collectives of one step with the populations sharded over a mesh of `mesh_shape` devices along
    (x,) or (x, y), and its difference to the one-device step."""
    n_devices = int(np.prod(mesh_shape))
    axes = ("x", "y")[: len(mesh_shape)]
    mesh = Mesh(np.array(jax.devices()[:n_devices]).reshape(mesh_shape), axes)
    config = Config(shape, collision=Regularized(), boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.6, body_force=(1e-6, 0.0, 0.0), gravity=(0.0, 0.0, -1e-5))
    rng = np.random.default_rng(0)
    state = initial_state(config, u=jnp.asarray(rng.normal(0.0, 0.01, (3, *shape)), jnp.float32))
    if spheres:
        props = ParticleProperties.create([SPHERE] * spheres, 6.0, density=1.5)
        centres = np.column_stack([rng.uniform(8, shape[0] - 8, spheres), rng.uniform(8, shape[1] - 8, spheres),
                                   np.linspace(8, shape[2] - 8, spheres)])
        config, params, state = add_particles(config, params, state, props, ParticleState.create(centres))
    sharded = _sharded_state(state, mesh, P(*axes))
    fn = jax.jit(lambda s, p: step(s, p, config))
    hlo = fn.lower(sharded, params).compile().as_text()
    out_sharded = fn(sharded, params)
    out_single = jax.jit(lambda s, p: step(s, p, config))(state, params)
    diff = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(out_sharded.f, out_single.f))
    c = np.asarray(config.lattice.c)
    local = [n // m for n, m in zip(shape, mesh_shape)] + list(shape[len(mesh_shape):])
    # a hand-written halo: per cut axis, the populations leaving through each face, one plane each way
    halo = sum(int(np.sum(c[:, a] != 0)) * int(np.prod([local[b] for b in range(3) if b != a])) * 4
               for a in range(len(mesh_shape)))
    return {"mesh": list(mesh_shape), "shape": list(shape), "spheres": spheres,
            "markers": 0 if not spheres else int(params.markers.owner.shape[0]),
            "collectives": collective_counts(hlo), "collective_shapes": collective_shapes(hlo),
            "permute_bytes_per_device": permute_bytes(hlo), "halo_bytes_per_device": halo,
            "max_abs_difference_to_one_device": diff}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None)
    ap.add_argument("--quick", action="store_true", help="a 32·16·16 lattice, the 4-slab cases only (the CI test)")
    a = ap.parse_args(argv)
    available = len(jax.devices())
    cases = [((4,), 0), ((4,), 2)] if a.quick else [((2,), 0), ((4,), 0), ((2, 2), 0), ((4,), 8)]
    shape = (32, 16, 16) if a.quick else (64, 32, 32)
    rows = [measure(m, shape, spheres=n) for m, n in cases if int(np.prod(m)) <= available]
    result = {"backend": jax.default_backend(), "devices_available": available, "jax": jax.__version__, "rows": rows}
    return publish(result, json.dumps(result, indent=1), a.out)


if __name__ == "__main__":
    main()
