"""`system.check_compatible`: a Params edited after the Config was derived from it is refused, with the
field named, before anything runs silently wrong (docs/design.md §3, the three trees)."""

from __future__ import annotations

from types import SimpleNamespace

import equinox as eqx
import jax.numpy as jnp
import pytest

from jaxbed.calibration import FitParameter
from jaxbed.calibration.fitting import check_structure
from jaxbed.config import Config
from jaxbed.contacts import ContactParams
from jaxbed.fluid import FreeSlip, Periodic
from jaxbed.params import Params
from jaxbed.particles import CYLINDER, SPHERE, ParticleProperties, ParticleState
from jaxbed.state import initial_state
from jaxbed.system import (
    add_contacts,
    add_particles,
    check_compatible,
    dry_simulation,
    interaction_reach,
)


def _wet(kinds=(SPHERE, SPHERE), fixed=(False, True)):
    config = Config((24, 24, 24), boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.6)
    props = ParticleProperties.create(list(kinds), 5.0, [0.0 if k == SPHERE else 10.0 for k in kinds],
                                      density=1.5, fixed=list(fixed))
    bodies = ParticleState.create(jnp.asarray([[8.0, 12.0, 8.0], [16.0, 12.0, 8.0]]))
    config, params, state = add_particles(config, params, initial_state(config), props, bodies)
    return add_contacts(config, params, state, ContactParams.create(1.0, friction=0.2, viscosity=0.1 / 3))


def test_a_fresh_simulation_is_compatible():
    config, params, _ = _wet()
    check_compatible(config, params)
    props = ParticleProperties.create([SPHERE] * 2, 6.0, density=2.0)
    config, params, _ = dry_simulation((30, 30, 30), props, ParticleState.create([[10, 15, 15], [20, 15, 15]]),
                                       ContactParams.create(1.0, friction=0.3))
    check_compatible(config, params)


def test_a_freed_particle_outside_the_solid_fraction_groups_is_refused():
    config, params, _ = _wet()
    freed = eqx.tree_at(lambda p: p.particles.fixed, params, jnp.asarray([False, False]))
    with pytest.raises(ValueError, match=r"free particles of Params are \[0, 1\].*fixed"):
        check_compatible(config, freed)


def test_a_cylinder_in_sphere_only_code_is_refused():
    config, params, _ = _wet()
    cyl = eqx.tree_at(lambda p: p.particles.kind, params, jnp.asarray([SPHERE, CYLINDER], jnp.int32))
    with pytest.raises(ValueError, match="has_cylinders = False"):
        check_compatible(config, cyl)


def test_a_lubrication_range_beyond_the_grid_reach_is_refused():
    config, params, _ = _wet()
    reach = config.contacts.grid.reach
    assert reach == pytest.approx(interaction_reach(params.contacts))
    within = eqx.tree_at(lambda p: p.contacts.lubrication_range, params, jnp.asarray(0.9 * reach, jnp.float32))
    check_compatible(config, within)
    beyond = eqx.tree_at(lambda p: p.contacts.lubrication_range, params, jnp.asarray(1.5 * reach, jnp.float32))
    with pytest.raises(ValueError, match="beyond the neighbour grid's reach"):
        check_compatible(config, beyond)


def test_a_smoothed_law_that_is_not_compiled_is_refused():
    config, params, _ = _wet()
    smooth = eqx.tree_at(lambda p: p.contacts.friction_width, params, jnp.asarray(0.1, jnp.float32))
    with pytest.raises(ValueError, match="friction_width > 0"):
        check_compatible(config, smooth)


def test_trees_without_particles_or_contacts_on_one_side_are_refused():
    config, params, _ = _wet()
    with pytest.raises(ValueError, match="Config.contacts and Params.contacts disagree"):
        check_compatible(config, eqx.tree_at(lambda p: p.contacts, params, None, is_leaf=lambda x: x is None))
    with pytest.raises(ValueError, match="Config.particles and Params.particles disagree"):
        check_compatible(Config((24, 24, 24)), params)


def test_a_fit_that_drives_the_lubrication_range_past_the_reach_stops_with_the_values():
    config, params, _ = _wet()
    target = SimpleNamespace(name="t", config=config, params=params, groups=("bed",))  # what the check reads
    reach = config.contacts.grid.reach
    ok = FitParameter("lubrication_range", initial=0.5 * reach, lower=0.1, upper=4 * reach)
    theta = jnp.asarray([ok.to_unconstrained(0.5 * reach)])
    check_structure(theta, (target,), (ok,))
    far = jnp.asarray([ok.to_unconstrained(2.0 * reach)])
    with pytest.raises(ValueError, match=r"fit: target 't' at the values \[.*beyond the neighbour grid's reach"):
        check_structure(far, (target,), (ok,))
