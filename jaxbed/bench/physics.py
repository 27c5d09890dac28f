"""'Model only what a scene requires', measured: the step of a reduced Derksen scene with each physics
piece on and off (docs/design.md §5).

    jaxbed bench physics [--scene derksen_mini] [--steps 5] [--dry-steps 50] [--repeats 5]
                         [--out out.json] [--markdown out.md]

The scene (default `derksen_mini`: 47 bed spheres, 31 of them fixed, one vertical cylinder, 24×24×48
D3Q19 regularized float32) is built once (`jaxbed.build.build`); every variant is derived from it by
changing only what the variant names, so differences are the cost of that piece:

  wet (fluid + IBM + contacts), baseline `all_on` = the scene as built
    no_lubrication       contacts rebuilt with `lubrication=False` (law compiled out, shorter reach)
    no_friction          `friction=False`: no tangential springs in the state, no friction law
    sphere_alien         the cylinder replaced by a sphere of its diameter: no cylinder code anywhere
                         (`has_cylinders` False in the particle and contact configs)
    sphere_alien_cyl_code  the same spheres with the cylinder code forced on: sphere_alien_cyl_code −
                         sphere_alien is what a scene without cylinders would pay if it were not compiled out
    fixed_evaluated      fixed particles' internal-fluid momentum evaluated as for free ones (the
                         behaviour before this benchmark's fix; they are skipped now)
    no_contacts          `Config.contacts = None`
    fluid_only           the lattice alone (no particles): the floor of every wet step
  dry (bed preparation: no populations), baseline `dry_all_on`
    dry_no_lubrication, dry_no_friction, dry_sphere_alien, dry_sphere_alien_cyl_code as above

Each case is a `lax.scan` of `--steps` (wet) or `--dry-steps` (dry) steps, jitted and compiled ahead of
time (compile seconds reported apart), called once to warm up, then timed `--repeats` times with the
cases interleaved (each call forced with `block_until_ready`); the median ms per step is quoted, with
its ratio to the baseline of its group measured in the same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..build import build
from ..particles import SPHERE
from ..rollout import advance
from ..scene import load_scene
from ..system import add_contacts, add_particles, dry_system
from .contacts import _compile, _measure
from .output import publish

WET = ("all_on", "no_lubrication", "no_friction", "sphere_alien", "sphere_alien_cyl_code", "fixed_evaluated",
       "no_contacts", "fluid_only")
DRY = ("dry_all_on", "dry_no_lubrication", "dry_no_friction", "dry_sphere_alien", "dry_sphere_alien_cyl_code")


def _strip(config, state):
    """The fluid-only Config and State of a wet simulation."""
    return (dataclasses.replace(config, particles=None, contacts=None),
            dataclasses.replace(state, particles=None, coupling=None, contacts=None))


def _recontact(config, params, state, contact_params, grid, lubrication, friction):
    """Contacts (re-)added with the given flags; skin, pair and cell capacities from the scene's
    neighbour `grid` (the same pair slots in every variant), walls from `config.contacts`."""
    walls = None if config.contacts is None else config.contacts.walls
    config = dataclasses.replace(config, contacts=None)
    state = dataclasses.replace(state, contacts=None)
    return add_contacts(config, params, state, contact_params, skin=grid.skin, lubrication=lubrication,
                        friction=friction, walls=walls, capacity=grid.capacity, cell_capacity=grid.cell_capacity)


def _sphere_alien(props, bodies):
    """(props, bodies) with every cylinder replaced by a sphere of its diameter (identity orientation)."""
    kind = jnp.full_like(props.kind, SPHERE)
    props = dataclasses.replace(props, kind=kind, length=jnp.zeros_like(props.length))
    bodies = dataclasses.replace(bodies, quaternion=jnp.zeros_like(bodies.quaternion).at[:, 0].set(1.0))
    return props, bodies


def _force_cylinder_code(config):
    """The same Config with the cylinder code compiled in (particle groups and contacts)."""
    pc, cc = config.particles, config.contacts
    if pc is not None:
        groups = tuple(g._replace(has_cylinders=True) for g in pc.solid_groups)
        pc = dataclasses.replace(pc, has_cylinders=True, solid_groups=groups)
    if cc is not None:
        cc = dataclasses.replace(cc, has_cylinders=True)
    return dataclasses.replace(config, particles=pc, contacts=cc)


def variants(sim, scene):
    """{name: (config, params, state)} of the wet and dry variants (module docstring)."""
    config, params, state = sim.config, sim.params, sim.state
    cc, pc, n = config.contacts, config.particles, scene.numerics
    cp, grid = params.contacts, cc.grid
    props, bodies = params.particles, state.particles
    fluid_config, fluid_state = _strip(config, state)
    fluid_params = dataclasses.replace(params, particles=None, markers=None, contacts=None)

    def wet(props_, bodies_, lubrication=cc.lubrication, friction=cc.friction):
        c, p, s = add_particles(fluid_config, fluid_params, fluid_state, props_, bodies_, kernel=pc.kernel,
                                iterations=pc.iterations, spacing=n.marker_spacing, retraction=n.marker_retraction,
                                virtual_mass=pc.virtual_mass)
        return _recontact(c, p, s, cp, grid, lubrication, friction)

    def dry(props_, bodies_, lubrication=cc.lubrication, friction=cc.friction):
        c, p, s = dry_system(config.shape, props_, bodies_, params.gravity, config.boundaries, config.precision)
        c = dataclasses.replace(c, contacts=cc)  # walls of the wet scene
        return _recontact(c, p, s, cp, grid, lubrication, friction)

    sphere = _sphere_alien(props, bodies)
    out = {"all_on": (config, params, state),
           "no_lubrication": _recontact(config, params, state, cp, grid, False, cc.friction),
           "no_friction": _recontact(config, params, state, cp, grid, cc.lubrication, False),
           "sphere_alien": wet(*sphere)}
    c, p, s = out["sphere_alien"]
    out["sphere_alien_cyl_code"] = (_force_cylinder_code(c), p, s)
    unfixed = dataclasses.replace(props, fixed=props.fixed & False)
    c_free, _, _ = add_particles(fluid_config, fluid_params, fluid_state, unfixed, bodies, kernel=pc.kernel,
                                 iterations=pc.iterations, spacing=n.marker_spacing, retraction=n.marker_retraction,
                                 virtual_mass=pc.virtual_mass)
    out["fixed_evaluated"] = (dataclasses.replace(config, particles=c_free.particles), params, state)
    out["no_contacts"] = (dataclasses.replace(config, contacts=None), params, dataclasses.replace(state, contacts=None))
    out["fluid_only"] = (fluid_config, fluid_params, fluid_state)
    out["dry_all_on"] = dry(props, bodies)
    out["dry_no_lubrication"] = dry(props, bodies, lubrication=False)
    out["dry_no_friction"] = dry(props, bodies, friction=False)
    out["dry_sphere_alien"] = dry(*sphere)
    c, p, s = out["dry_sphere_alien"]
    out["dry_sphere_alien_cyl_code"] = (_force_cylinder_code(c), p, s)
    return out


def describe(config) -> dict:
    """The static flags of a variant, for the report."""
    pc, cc = config.particles, config.contacts
    return {"fluid": config.fluid, "particles": pc is not None, "contacts": cc is not None,
            "lubrication": bool(cc and cc.lubrication), "friction": bool(cc and cc.friction),
            "cylinder_code": bool((pc and pc.has_cylinders) or (cc and cc.has_cylinders)),
            "solid_groups": [len(g[0]) for g in pc.solid_groups] if pc is not None else []}


def run(scene_name="derksen_mini", steps=5, dry_steps=50, repeats=5) -> dict:
    scene = load_scene(scene_name)
    sim = build(scene)
    cases, rows = {}, {}
    for name, (config, params, state) in variants(sim, scene).items():
        k = dry_steps if name.startswith("dry") else steps
        fn = (lambda cfg, k: lambda s, p: advance(s, p, cfg, k))(config, k)
        compiled, compile_s = _compile(fn, (state, params))
        out = compiled(state, params)
        finite = bool(all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(out.particles)
                          if out.particles is not None)) if out.particles is not None else True
        cases[name] = (compiled, (state, params), k)
        rows[name] = {"name": name, "steps_per_call": k, "compile_s": compile_s, "finite": finite,
                      **describe(config)}
    for name, ms in _measure(cases, repeats).items():
        rows[name]["step_ms"] = ms
    for name, row in rows.items():
        base = rows["dry_all_on" if name.startswith("dry") else "all_on"]["step_ms"]
        row["ratio_to_baseline"] = row["step_ms"] / base
    pc = sim.config.particles
    fixed = np.asarray(sim.params.particles.fixed)
    return {"benchmark": "physics", "scene": scene_name, "device": str(jax.devices()[0]), "jax": jax.__version__,
            "python": platform.python_version(), "dtype": sim.config.precision, "shape": list(sim.config.shape),
            "particles": int(pc.n_particles), "fixed": int(fixed.sum()),
            "markers": int(sim.params.markers.owner.shape[0]), "repeats": repeats,
            "cases": [rows[n] for n in WET + DRY]}


def markdown(report) -> str:
    lines = [f"Step cost of `{report['scene']}` ({report['particles']} particles, {report['fixed']} fixed, "
             f"{report['markers']} markers, {'×'.join(map(str, report['shape']))} {report['dtype']}) with each "
             f"physics piece on/off; ms per step, median of {report['repeats']} interleaved repeats after "
             f"compilation, {report['device']}, jax {report['jax']}", "",
             "| case | fluid | lub. | friction | cylinder code | ms/step | × baseline | compile s |",
             "|---|---|---|---|---|---|---|---|"]
    yn = lambda b: "on" if b else "off"  # noqa: E731
    for r in report["cases"]:
        lines.append(f"| {r['name']} | {yn(r['fluid'])} | {yn(r['lubrication'])} | "
                     f"{yn(r['friction'])} | {yn(r['cylinder_code'])} | {r['step_ms']:.3f} | "
                     f"{r['ratio_to_baseline']:.3f} | {r['compile_s']:.1f} |")
    lines.append("\nBaselines: `all_on` for the wet cases, `dry_all_on` for the dry ones (same run).")
    return "\n".join(lines)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(prog="jaxbed bench physics", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="derksen_mini", help="built-in scene name or scene file")
    p.add_argument("--steps", type=int, default=5, help="wet steps per timed call")
    p.add_argument("--dry-steps", type=int, default=50, help="dry steps per timed call")
    p.add_argument("--repeats", type=int, default=5, help="timed calls per case; the median is quoted")
    p.add_argument("--out", "--json", dest="out", help="write the JSON report here")
    p.add_argument("--markdown", help="also write the Markdown table here")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    report = run(args.scene, args.steps, args.dry_steps, args.repeats)
    report["wall_s"] = time.perf_counter() - t0
    return publish(report, markdown(report), args.out, args.markdown)


if __name__ == "__main__":
    main()
