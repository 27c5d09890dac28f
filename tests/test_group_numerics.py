"""Cheaper coupling for a dense bed, group by group: coarser markers and fewer solid-fraction
sub-samples for one particle group, the surface-shell sub-sampling of the solid fractions (exact),
and the fused transfers of one direct-forcing pass (exact). Lattice units, float64 unless stated."""

import copy

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed.config import Config
from jaxbed.fluid.boundary import FreeSlip, Periodic
from jaxbed.ibm.forcing import (
    Markers,
    direct_forcing,
    forcing_row_sums,
    overlap_relaxation,
)
from jaxbed.ibm.kernels import Roma3
from jaxbed.ibm.markers import MARKER_RETRACTION
from jaxbed.ibm.transfer import build_stencil, interpolate, spread
from jaxbed.params import Params
from jaxbed.particles import (
    CYLINDER,
    SPHERE,
    ParticleProperties,
    ParticleState,
    quaternion,
)
from jaxbed.particles.hydro import internal_momenta, internal_momentum
from jaxbed.particles.solid_fraction import (
    saturation_distance,
    shell_capacity,
    signed_distance,
    solid_fraction_stencil,
    stencil_box,
)
from jaxbed.scene import SceneError, load_scene
from jaxbed.state import initial_state
from jaxbed.system import add_particles

SHAPE = (20, 18, 16)
PERIODIC = (Periodic(),) * 3



def _internal(rho, u, particles, params, config):
    """Internal-fluid momenta (N, 3) of every particle group of `config`, from ρ and u."""
    pc = config.particles
    return internal_momenta(rho[None] * u, particles, params.particles, pc.groups(), pc.n_particles, config.shape,
                            config.periodic)

def _random_unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_spread_channels_are_independent():
    """A 3-channel spread (scattered through a padded buffer on the CPU) equals the three 1-channel spreads."""
    rng = np.random.default_rng(0)
    pos = jnp.asarray(rng.uniform(-2, 22, (50, 3)))
    values = jnp.asarray(rng.normal(size=(50, 3)))
    st = build_stencil(pos, Roma3(), SHAPE, PERIODIC)
    together = spread(values, st, SHAPE)
    assert together.shape == (3,) + SHAPE
    for c in range(3):
        np.testing.assert_allclose(together[c], spread(values[:, c:c + 1], st, SHAPE)[0], rtol=0, atol=1e-14)


def test_direct_forcing_pass_is_uhlmanns_formula():
    """One pass with the overlap limit: f_l = 2ρ_l r_l (U_l − I[u](X_l)) ΔV_l, F = S[f], r_l = min(1, θ/a_l),
    written out with separate transfers of ρ and u."""
    rng = np.random.default_rng(1)
    m = 120  # crowded into a few cells, so that the row sums a_l exceed θ for some markers
    pos = jnp.asarray(rng.uniform(6, 10, (m, 3)))
    u = jnp.asarray(rng.normal(0, 0.01, (3,) + SHAPE))
    rho = jnp.asarray(1 + rng.normal(0, 0.01, SHAPE))
    u_m = jnp.asarray(rng.normal(0, 0.01, (m, 3)))
    markers = Markers(jnp.zeros((m, 3)), jnp.asarray(rng.uniform(0.2, 0.5, m)), jnp.zeros(m, jnp.int32))
    field, force = direct_forcing(u, rho, pos, u_m, markers, Roma3(), SHAPE, PERIODIC, 1, 0.5)
    st = build_stencil(pos, Roma3(), SHAPE, PERIODIC)
    r = overlap_relaxation(forcing_row_sums(st, markers.volume, SHAPE), 0.5)
    assert float(jnp.min(r)) < 1.0 and float(jnp.max(r)) == 1.0  # the limit acts on some markers, not all
    want = 2 * interpolate(rho[None], st)[:, 0, None] * r[:, None] * (u_m - interpolate(u, st)) * markers.volume[:, None]
    np.testing.assert_allclose(force, want, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(field, spread(want, st, SHAPE), rtol=1e-12, atol=1e-16)


def test_marker_spacing_per_particle():
    """Coarser markers carry larger areas: each template's Σ ΔA is the nominal surface π d² whatever the
    spacing (the markers sit on the retracted shell), and the count falls as 1/h² (within 15 %)."""
    d = 6.0
    m = Markers.from_shapes(["sphere", "sphere"], [d, d], [0.0, 0.0], [0.6, 1.0], MARKER_RETRACTION, jnp.float64)
    owner, volume = np.asarray(m.owner), np.asarray(m.volume)
    area = np.pi * d**2
    for i in (0, 1):
        assert abs(volume[owner == i].sum() / area - 1) < 1e-9
    ratio = (owner == 0).sum() / (owner == 1).sum()
    assert abs(ratio / (1.0 / 0.6) ** 2 - 1) < 0.15, ratio


@pytest.mark.parametrize("kind, d, ell, n_sub", [(SPHERE, 16.0, 0.0, 2), (CYLINDER, 12.0, 24.0, 4),
                                                 (CYLINDER, 4.0, 16.0, 2)])
def test_shell_sub_sampling_is_exact(kind, d, ell, n_sub):
    """Sub-sampling only the `shell_capacity` cells nearest the surface gives the whole box's φ (to
    rounding) and the same tangent in the pose; no pose puts more cells inside the saturation distance
    than the capacity (the Steiner bound)."""
    rng = np.random.default_rng(2)
    n = 4
    props = ParticleProperties.create([kind] * n, d, ell, 1.5, dtype=jnp.float64)
    box = stencil_box(props)
    cap = shell_capacity(kind, d, ell, n_sub, box)
    assert cap < box**3
    pos = jnp.asarray(rng.uniform(30, 34, (n, 3)))
    q = jnp.asarray(_random_unit_quaternions(rng, n))
    cyl = kind == CYLINDER

    def phi(p, shell):
        return solid_fraction_stencil(p, q, props, (64,) * 3, box, n_sub, (True,) * 3, has_cylinders=cyl,
                                      shell=shell)[1]

    full, shell = phi(pos, None), phi(pos, cap)
    np.testing.assert_allclose(shell, full, rtol=0, atol=1e-13)
    tangent = jnp.asarray(rng.normal(size=(n, 3)))
    _, t_full = jax.jvp(lambda p: phi(p, None), (pos,), (tangent,))
    _, t_shell = jax.jvp(lambda p: phi(p, cap), (pos,), (tangent,))
    assert float(jnp.max(jnp.abs(t_full))) > 0.1
    np.testing.assert_allclose(t_shell, t_full, rtol=0, atol=1e-12)
    index = np.asarray(solid_fraction_stencil(pos, q, props, (64,) * 3, box, n_sub, (True,) * 3)[0])
    centres = np.stack([index // 64**2, (index // 64) % 64, index % 64], -1) + 0.5
    s = np.asarray(jax.vmap(lambda c, p, o: signed_distance(c, p, o, kind, d, ell))(jnp.asarray(centres), pos, q))
    assert np.max((np.abs(s) < saturation_distance(n_sub)).sum(axis=1)) <= cap


def test_groups_split_by_samples_and_long_cylinders_use_the_shell():
    """Per-particle n_sub gives one solid-fraction group per sub-sampling; each group's internal-fluid
    momentum is `internal_momentum` at its own n_sub; a long cylinder's group sub-samples its surface
    shell only, a small sphere's the whole box."""
    rng = np.random.default_rng(3)
    shape = (32, 32, 32)
    u = jnp.asarray(rng.normal(0, 0.01, (3, *shape)))
    config = Config(shape, precision="float64", boundaries=(Periodic(), Periodic(), FreeSlip()))
    params = Params.create(0.6, dtype=jnp.float64)
    kinds = [SPHERE] * 4 + [CYLINDER]
    props = ParticleProperties.create(kinds, [6.0] * 4 + [8.0], [0.0] * 4 + [16.0], density=1.1, dtype=jnp.float64)
    x = np.column_stack([rng.uniform(8, 24, 5), rng.uniform(8, 24, 5), rng.uniform(12, 20, 5)])
    q = np.tile(np.asarray(quaternion.from_axis_angle(jnp.array([1.0, 0.3, 0.0]), 0.7)), (5, 1))
    ps = ParticleState.create(x, quaternion=q, dtype=jnp.float64)
    n_sub = [4, 2, 2, 4, 4]
    config, params, state = add_particles(config, params, initial_state(config, u=u), props, ps, n_sub=n_sub)
    groups = config.particles.solid_groups
    assert sorted((g.indices, g.n_sub) for g in groups) == [((0, 3), 4), ((1, 2), 2), ((4,), 4)]
    assert all(g.shell is None for g in groups if not g.has_cylinders)
    assert [g.shell is not None for g in groups if g.has_cylinders] == [True]
    rho = jnp.ones(shape, jnp.float64)
    p_int, l_int = _internal(rho, u, state.particles, params, config)
    for i in (1, 4):  # a sphere at n_sub = 2 and the cylinder (shell) at 4
        one = jax.tree.map(lambda a: a[i:i + 1], props)
        box = stencil_box(one)
        p_i, l_i = internal_momentum(rho[None] * u, state.particles.position[i:i + 1],
                                     state.particles.quaternion[i:i + 1], one, shape, box, config.periodic,
                                     n_sub[i], kinds[i] == CYLINDER)
        np.testing.assert_allclose(p_int[i], p_i[0], rtol=1e-11, atol=1e-15)
        np.testing.assert_allclose(l_int[i], l_i[0], rtol=1e-11, atol=1e-15)


SCENE = {
    "name": "two groups",
    "domain": {"size": [24e-4, 24e-4, 24e-4]},
    "fluid": {"density": 1000.0, "viscosity": 1e-6},
    "numerics": {"dx": 1e-4, "tau": 0.8},
    "run": {"duration": 1e-3},
    "particle": [{"shape": "sphere", "diameter": 6e-4, "density": 1100.0, "position": [6e-4, 6e-4, 6e-4],
                  "group": "bed"},
                 {"shape": "sphere", "diameter": 6e-4, "density": 1100.0, "position": [16e-4, 16e-4, 16e-4],
                  "group": "intruder"}],
}


def test_scene_group_numerics_build_and_round_trip():
    """[numerics.groups.<group>] gives that group its marker spacing and sub-samples; the other group keeps
    [numerics]'s; the resolved scene's TOML loads back equal."""
    from jaxbed.build import build

    data = copy.deepcopy(SCENE)
    data["numerics"]["groups"] = {"bed": {"marker_spacing": 1.0, "solid_fraction_samples": 2}}
    scene = load_scene(data)
    n = scene.numerics
    assert (n.marker_spacing_of("bed"), n.marker_spacing_of("intruder")) == (1.0, 0.6)
    assert (n.solid_fraction_samples_of("bed"), n.solid_fraction_samples_of("intruder")) == (2, 4)
    sim = build(scene)
    owner = np.asarray(sim.params.markers.owner)
    assert 2.2 < (owner == 1).sum() / (owner == 0).sum() < 3.3  # (1.0/0.6)² ≈ 2.8
    assert sorted((g.indices, g.n_sub) for g in sim.config.particles.solid_groups) == [((0,), 2), ((1,), 4)]
    assert load_scene(__import__("tomllib").loads(scene.to_toml())) == scene


@pytest.mark.parametrize("groups, fragments", [
    ({"wall": {"marker_spacing": 1.0}}, ("numerics.groups.wall", "valid keys in [numerics.groups] are bed, intruder")),
    ({"bed": {"spacing": 1.0}}, ("numerics.groups.bed.spacing", "marker_spacing, solid_fraction_samples")),
    ({"bed": {"marker_spacing": 2.0}}, ("numerics.groups.bed.marker_spacing = 2", "<= 1.5")),
    ({"bed": {"solid_fraction_samples": 1}}, ("numerics.groups.bed.solid_fraction_samples = 1", ">= 2 and <= 8")),
    ({"bed": {"solid_fraction_samples": 2.5}}, ("solid_fraction_samples", "expected an integer")),
    ({"bed": 1.0}, ("numerics.groups.bed", "expected a table")),
])
def test_scene_group_numerics_refused(groups, fragments):
    data = copy.deepcopy(SCENE)
    data["numerics"]["groups"] = groups
    with pytest.raises(SceneError) as info:
        load_scene(data)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in: {info.value}"


def test_cost_model_counts_the_sub_points_evaluated():
    """The estimator's sub-point count follows the evaluation: the whole 8³ box of a d = 6 sphere, the
    surface shell of a d = 12, ℓ = 24 cylinder's 29³ box, times n_sub³."""
    from jaxbed.particles.solid_fraction import shell_or_box, sub_samples

    assert sub_samples(SPHERE, 6.0, 0.0, 4) == 8**3 * 4**3 and sub_samples(SPHERE, 6.0, 0.0, 2) == 8**3 * 2**3
    shell = shell_or_box(CYLINDER, 12.0, 24.0, 4, 29)
    assert shell is not None and shell < 0.25 * 29**3
    assert sub_samples(CYLINDER, 12.0, 24.0, 4) == shell * 4**3
