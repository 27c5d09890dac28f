"""Immersed-boundary building blocks: delta kernels, marker templates, interpolation/spreading."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

from jaxbed.fluid import FreeSlip, NoSlip, Periodic
from jaxbed.ibm import (
    Peskin4,
    Roma3,
    TwoPoint,
    build_stencil,
    cylinder_markers,
    interpolate,
    make_kernel,
    marker_count,
    sphere_markers,
    spread,
)

# Jitted once per (kernel, shape, boundaries, sizes): op-by-op eager dispatch compiles every
# primitive separately and is far slower than one compiled program.
_build = jax.jit(build_stencil, static_argnums=(1, 2, 3))
_interp = jax.jit(interpolate)
_spread = jax.jit(spread, static_argnums=2)

KERNELS = [TwoPoint(), Roma3(), Peskin4()]
IDS = [k.name for k in KERNELS]
SHAPE = (16, 12, 10)
PERIODIC = (Periodic(), Periodic(), Periodic())
WALL_Z = (Periodic(), Periodic(), FreeSlip())


def _rng(seed=0):
    return np.random.default_rng(seed)


# --------------------------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_kernel_moments_and_support(kernel):
    x = jnp.asarray(_rng().uniform(-0.5, 0.5, 200))
    i = jnp.arange(-4, 5)
    r = x[:, None] - i[None, :]
    phi = jax.jit(kernel.phi)(r)
    np.testing.assert_allclose(phi.sum(1), 1.0, atol=1e-14)
    np.testing.assert_allclose((r * phi).sum(1), 0.0, atol=1e-14)
    assert float(phi.min()) >= 0.0
    # Never more than `support` nodes with non-zero weight, none beyond S/2.
    assert int((phi > 0).sum(1).max()) <= kernel.support
    half = 0.5 * kernel.support
    outside = jnp.asarray(_rng(1).uniform(half, half + 3.0, 100))
    assert float(jnp.abs(kernel.phi(outside)).max()) == 0.0
    assert float(jnp.abs(kernel.phi(-outside)).max()) == 0.0
    assert float(kernel.phi(jnp.asarray(half - 1e-3))) > 0.0


def test_kernel_known_values():
    np.testing.assert_allclose(Roma3().phi(jnp.asarray(0.0)), 2.0 / 3.0, rtol=1e-14)
    np.testing.assert_allclose(Peskin4().phi(jnp.asarray(0.0)), 0.5, rtol=1e-14)
    np.testing.assert_allclose(Peskin4().phi(jnp.asarray(1.0)), 0.25, rtol=1e-14)
    np.testing.assert_allclose(Peskin4().phi(jnp.asarray(1.5)), (2.0 - np.sqrt(2.0)) / 8.0, rtol=1e-14)
    np.testing.assert_allclose(TwoPoint().phi(jnp.asarray(0.25)), 0.75, rtol=1e-14)
    # Σ φ² conditions: 1/2 for Roma3, 3/8 for Peskin4, at any offset.
    x = jnp.asarray(_rng().uniform(-0.5, 0.5, 50))[:, None] - jnp.arange(-3, 4)[None, :]
    np.testing.assert_allclose((Roma3().phi(x) ** 2).sum(1), 0.5, atol=1e-14)
    np.testing.assert_allclose((Peskin4().phi(x) ** 2).sum(1), 0.375, atol=1e-14)


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_kernel_gradient_finite_at_breakpoints(kernel):
    r = jnp.asarray([-2.5, -2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 7.0])
    g = jax.jit(jax.vmap(jax.grad(kernel.phi)))(r)
    assert bool(jnp.all(jnp.isfinite(g)))
    g2 = jax.jit(jax.vmap(jax.grad(jax.grad(kernel.phi))))(r)
    assert bool(jnp.all(jnp.isfinite(g2)))


def test_make_kernel():
    assert make_kernel("roma3") == Roma3()
    assert make_kernel("2point") == TwoPoint() and make_kernel("Peskin4") == Peskin4()
    assert hash(Roma3()) == hash(make_kernel("roma3"))
    with pytest.raises(ValueError, match="valid.*2point.*peskin4.*roma3"):
        make_kernel("cosine4")


# --------------------------------------------------------------------------------------------- transfer


def _random_markers(m, boundaries, seed=0):
    """Markers all over the box, some across periodic seams (outside [0, n)), some hugging walls."""
    rng = _rng(seed)
    pos = np.empty((m, 3))
    for a, (n, b) in enumerate(zip(SHAPE, boundaries)):
        if b.is_wall:
            near = rng.uniform(0.0, 2.0, m)
            pos[:, a] = np.where(rng.random(m) < 0.5, near, n - near)
            pos[: m // 4, a] = rng.uniform(0.0, n, m // 4)
        else:
            pos[:, a] = rng.uniform(-3.0, n + 3.0, m)
    return jnp.asarray(pos)


@pytest.mark.parametrize("boundaries", [PERIODIC, WALL_Z], ids=["periodic", "wall_z"])
@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_adjoint(kernel, boundaries):
    rng = _rng(2)
    pos = _random_markers(60, boundaries)
    st = _build(pos, kernel, SHAPE, boundaries)
    u = jnp.asarray(rng.normal(size=(3,) + SHAPE))
    f = jnp.asarray(rng.normal(size=(60, 3)))
    lhs = jnp.vdot(_interp(u, st), f)
    rhs = jnp.vdot(u, _spread(f, st, SHAPE))
    assert abs(float(lhs - rhs)) <= 1e-12 * max(1.0, abs(float(lhs)))
    assert st.index.dtype == jnp.int32 and st.index.shape == (60, kernel.support**3)
    assert int(st.index.min()) >= 0 and int(st.index.max()) < np.prod(SHAPE)


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_stencil_matches_direct_sum(kernel):
    """Spread of one marker equals δ_h(x_n − X) evaluated on every node (periodic images summed)."""
    pos = jnp.asarray([[15.8, -0.3, 4.27]])
    st = _build(pos, kernel, SHAPE, PERIODIC)
    got = _spread(jnp.ones((1, 1)), st, SHAPE)[0]
    grids = np.meshgrid(*[np.arange(n) + 0.5 for n in SHAPE], indexing="ij")
    want = np.zeros(SHAPE)
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            shift = np.array([sx * SHAPE[0], sy * SHAPE[1], 0.0])
            r = np.stack([g - (p + s) for g, p, s in zip(grids, np.asarray(pos[0]), shift)], -1)
            want += np.asarray(jax.jit(kernel.weight)(jnp.asarray(r)))
    np.testing.assert_allclose(got, want, atol=1e-15)


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_uniform_and_linear_fields(kernel):
    rng = _rng(3)
    pos = _random_markers(40, PERIODIC)
    st = _build(pos, kernel, SHAPE, PERIODIC)
    const = jnp.asarray([1.5, -2.0, 0.25])[:, None, None, None] * jnp.ones((3,) + SHAPE)
    np.testing.assert_allclose(_interp(const, st), np.broadcast_to([1.5, -2.0, 0.25], (40, 3)), rtol=1e-14)
    # Linear field u_c = a_c · x + b_c, markers at least S/2 + 1 from the periodic seams.
    half = 0.5 * kernel.support + 1.0
    inner = jnp.asarray(np.stack([rng.uniform(half, n - half, 40) for n in SHAPE], 1))
    st = _build(inner, kernel, SHAPE, PERIODIC)
    a, b = rng.normal(size=(3, 3)), rng.normal(size=3)
    x = np.stack(np.meshgrid(*[np.arange(n) + 0.5 for n in SHAPE], indexing="ij"))
    u = jnp.asarray(np.einsum("cd,d...->c...", a, x) + b[:, None, None, None])
    np.testing.assert_allclose(_interp(u, st), np.asarray(inner) @ a.T + b, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_wall_truncation(kernel):
    """Documented wall choice: weights beyond a wall are dropped, partition of unity holds inside."""
    nz = SHAPE[2]
    z = [0.2, nz - 0.1, 5.4, 0.5 * kernel.support]
    pos = jnp.asarray([[3.3, 4.1, zi] for zi in z])
    st = _build(pos, kernel, SHAPE, (Periodic(), Periodic(), NoSlip()))
    total = np.asarray(st.weight.sum(1))
    assert total[0] < 1.0 - 1e-3 and total[1] < 1.0 - 1e-3
    np.testing.assert_allclose(total[2:], 1.0, rtol=1e-14)
    assert int(st.index.min()) >= 0 and int(st.index.max()) < np.prod(SHAPE)


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_spread_conserves_total(kernel):
    rng = _rng(4)
    pos = _random_markers(50, PERIODIC)
    f = jnp.asarray(rng.normal(size=(50, 3)))
    out = _spread(f, _build(pos, kernel, SHAPE, PERIODIC), SHAPE)
    assert out.shape == (3,) + SHAPE
    np.testing.assert_allclose(out.sum((1, 2, 3)), f.sum(0), rtol=1e-12, atol=1e-12)
    unit = _spread(jnp.ones((1, 1)), _build(pos[:1], kernel, SHAPE, PERIODIC), SHAPE)
    np.testing.assert_allclose(float(unit.sum()), 1.0, rtol=1e-14)


def test_mask_zeroes_padding():
    pos = _random_markers(10, PERIODIC)
    mask = jnp.arange(10) < 6
    st = _build(pos, Roma3(), SHAPE, PERIODIC, mask=mask)
    assert float(jnp.abs(st.weight[6:]).max()) == 0.0
    np.testing.assert_allclose(st.weight[:6].sum(1), 1.0, rtol=1e-14)


def test_gradient_matches_finite_differences():
    rng = _rng(5)
    kernel = Roma3()
    # Fractional parts in [0.15, 0.85]: away from the Roma3 breakpoints (|r| = 1/2, 3/2 ⇔ X integer).
    pos = np.floor(rng.uniform(1.0, 9.0, (8, 3))) + rng.uniform(0.15, 0.85, (8, 3))
    pos[:3] += [14.0, 0.0, 0.0]  # across the x seam
    x = np.stack(np.meshgrid(*[2 * np.pi * (np.arange(n) + 0.5) / n for n in SHAPE], indexing="ij"))
    u = jnp.asarray(np.stack([np.sin(x[0]) * np.cos(x[1]), np.cos(x[2]) + x[0] * 0, np.sin(x[1] + x[2])]))
    u = u + 0.1 * jnp.asarray(rng.normal(size=u.shape))

    @jax.jit
    def loss(p):
        return jnp.sum(interpolate(u, build_stencil(p, kernel, SHAPE, WALL_Z)) ** 2)

    g = np.asarray(jax.jit(jax.grad(loss))(jnp.asarray(pos)))
    h = 1e-5
    fd = np.zeros_like(pos)
    for idx in np.ndindex(*pos.shape):  # host-side check, 24 evaluations
        e = np.zeros_like(pos)
        e[idx] = h
        fd[idx] = (float(loss(jnp.asarray(pos + e))) - float(loss(jnp.asarray(pos - e)))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())


@pytest.mark.parametrize("kernel", KERNELS, ids=IDS)
def test_gradient_finite_at_breakpoints(kernel):
    """Markers on integer and half-integer coordinates, at walls: gradients finite (double-where)."""
    pos = jnp.asarray([[3.0, 4.5, 0.0], [0.0, 6.0, 10.0], [7.5, 11.5, 5.0], [16.0, 0.5, 1.0]])
    u = jnp.asarray(_rng(6).normal(size=(3,) + SHAPE))

    def loss(p):
        return jnp.sum(interpolate(u, build_stencil(p, kernel, SHAPE, WALL_Z)) ** 2)

    assert bool(jnp.all(jnp.isfinite(jax.jit(jax.grad(loss))(pos))))


def test_jit_and_no_marker_loop():
    kernel = Peskin4()
    fn = jax.jit(build_stencil, static_argnums=(1, 2, 3))
    pos = _random_markers(30, WALL_Z)
    eager = build_stencil(pos, kernel, SHAPE, WALL_Z)
    jitted = fn(pos, kernel, SHAPE, WALL_Z)
    np.testing.assert_array_equal(eager.index, jitted.index)
    np.testing.assert_allclose(eager.weight, jitted.weight, rtol=1e-12, atol=1e-15)
    u = jnp.ones((3,) + SHAPE)

    def roundtrip(p, f):
        st = build_stencil(p, kernel, SHAPE, WALL_Z)
        return spread(f, st, SHAPE), interpolate(u, st)

    def n_eqns(m):
        return len(jax.make_jaxpr(roundtrip)(jnp.zeros((m, 3)), jnp.zeros((m, 3))).jaxpr.eqns)

    assert n_eqns(3) == n_eqns(300)  # program size independent of the marker count
    out = jax.jit(roundtrip)(pos, jnp.ones((30, 3)))
    assert out[0].shape == (3,) + SHAPE and out[1].shape == (30, 3)


# --------------------------------------------------------------------------------------------- markers


def _nn(points):
    dist, _ = cKDTree(points).query(points, k=2)
    return dist[:, 1]


@pytest.mark.parametrize("d", [8, 16, 32])
def test_sphere_markers(d):
    h = 0.6
    pts, areas = sphere_markers(d, spacing=h)
    assert len(pts) == round(np.pi * d**2 / h**2) == marker_count("sphere", d, spacing=h)
    np.testing.assert_allclose(areas.sum(), np.pi * d**2, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), d / 2, rtol=1e-12)
    np.testing.assert_allclose(pts.mean(0), 0.0, atol=0.05)  # no clustering to one side
    nn = _nn(pts)
    assert abs(np.median(nn) / h - 1.0) < 0.2
    assert nn.min() > 0.5 * h


def test_sphere_retraction():
    d, rt = 10.0, 0.3
    pts, areas = sphere_markers(d, retraction=rt)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), d / 2 - rt, rtol=1e-12)
    np.testing.assert_allclose(areas.sum(), np.pi * d**2, rtol=1e-12)  # nominal surface
    assert len(pts) == round(np.pi * (d - 2 * rt) ** 2 / 0.36)
    with pytest.raises(ValueError):
        sphere_markers(1.0, retraction=0.5)


@pytest.mark.parametrize("d, length, rt", [(8, 16, 0.0), (16, 8, 0.0), (32, 32, 0.0), (8, 20, 0.3)])
def test_cylinder_markers(d, length, rt):
    h = 0.6
    pts, areas = cylinder_markers(d, length, spacing=h, retraction=rt)
    assert len(pts) == marker_count("cylinder", d, length, spacing=h, retraction=rt)
    np.testing.assert_allclose(areas.sum(), np.pi * d * length + 2 * np.pi * d**2 / 4, rtol=1e-12)
    assert areas.min() > 0
    big_r, half = d / 2 - rt, length / 2 - rt
    rho, z = np.hypot(pts[:, 0], pts[:, 1]), pts[:, 2]
    tol = 1e-12 * d
    on_side = (np.abs(rho - big_r) < tol) & (np.abs(z) <= half + tol)
    on_cap = (np.abs(np.abs(z) - half) < tol) & (rho <= big_r + tol)
    assert np.all(on_side | on_cap)
    rim = on_side & on_cap
    n_theta = round(2 * np.pi * big_r / h)
    for sign in (-1, 1):
        assert np.sum(rim & (np.sign(z) == sign)) == n_theta  # both edges exactly present
        cap = on_cap & ~rim & (np.sign(z) == sign)
        assert np.sum(cap & (rho < tol)) == 1  # centre point
        assert np.sum(cap) > 0.5 * np.pi * big_r**2 / h**2
    assert np.sum(on_side & ~rim) > 0.5 * 2 * np.pi * big_r * 2 * half / h**2
    nn = _nn(pts)
    assert nn.min() > 0.5 * h  # no duplicates, no clusters
    assert abs(np.median(nn) / h - 1.0) < 0.2
    # Nearly uniform: every marker's area close to h² (nominal-to-retracted scaling aside).
    scale = areas / h**2
    assert np.median(scale) == pytest.approx(1.0, rel=0.25)


def test_marker_count_errors():
    with pytest.raises(ValueError, match="valid"):
        marker_count("cube", 4.0)
    with pytest.raises(ValueError, match="length"):
        marker_count("cylinder", 4.0)
    assert marker_count("sphere", 4.0, spacing=0.5) == round(np.pi * 16 / 0.25)


# ------------------------------------------------------------------------- direct forcing where shells overlap


def _cluster_markers(diameter, overlap, spacing=0.6):
    """Markers (world positions, volumes) of three spheres whose pairwise overlap is `overlap` d."""
    from jaxbed.ibm import Markers
    from jaxbed.ibm.markers import MARKER_RETRACTION

    sep = diameter * (1.0 - overlap)
    c = np.array([12.13, 12.13, 12.13])
    centres = np.array([c - [0, sep / 2, 0], c + [0, sep / 2, 0], c + [0, 0, sep * 3**0.5 / 2]])
    m = Markers.from_shapes(["sphere"] * 3, [diameter] * 3, [0.0] * 3, spacing, MARKER_RETRACTION, jnp.float64)
    return jnp.asarray(centres)[m.owner] + m.points, m.volume


def _forcing_operator(x, volume, shape=(24, 24, 24)):
    """A e = I[S[ΔV e]], the change of the marker slip per forcing pass (ibm.forcing), as a function."""
    st = _build(x, Roma3(), shape, PERIODIC)
    return lambda e: _interp(_spread(e[:, None] * volume[:, None], st, shape), st)[:, 0]


def _spectral_radius(op, m, iterations=150):
    e = jnp.ones(m)
    for _ in range(iterations):
        e2 = op(e)
        lam, e = float(jnp.linalg.norm(e2) / jnp.linalg.norm(e)), e2 / jnp.linalg.norm(e2)
    return lam


def test_overlap_limit_bounds_the_forcing_operator_of_overlapping_shells():
    """Three spheres (d = 6) overlapping by 0.3 d: the one-pass forcing operator's spectral radius exceeds 1
    (the next step's slip (1 − 2A)e grows); scaled by r = min(1, θ/a) its radius is ≤ θ (Gershgorin-type
    bound on diag(r)·A, which has the same spectrum as A·diag(r))."""
    from jaxbed.ibm.forcing import overlap_relaxation

    x, volume = _cluster_markers(6.0, 0.3)
    op = _forcing_operator(x, volume)
    rows = op(jnp.ones(x.shape[0]))
    assert _spectral_radius(op, x.shape[0]) > 1.2
    theta = 0.9
    r = overlap_relaxation(rows, theta)
    assert float(jnp.min(r)) < 0.5  # the limit acts
    scaled = _spectral_radius(lambda e: op(r * e), x.shape[0])
    assert scaled <= theta * (1 + 1e-9)


@pytest.mark.parametrize("shape, d, length", [("sphere", 4, 0.0), ("sphere", 6, 0.0), ("sphere", 12, 0.0),
                                               ("cylinder", 8, 16.0), ("cylinder", 12, 24.0)])
def test_overlap_limit_leaves_a_lone_shell_unchanged(shape, d, length):
    """A lone shell's row sums stay below θ = 0.9 (Roma 3-point, markers 0.6Δ apart, retracted 0.4Δ): every
    factor is exactly 1, so a particle that overlaps none is forced as without the limit."""
    from jaxbed.ibm import Markers
    from jaxbed.ibm.forcing import IBM_OVERLAP_LIMIT, overlap_relaxation
    from jaxbed.ibm.markers import MARKER_RETRACTION

    m = Markers.from_shapes([shape], [d], [length], 0.6, MARKER_RETRACTION, jnp.float64)
    n = int(max(d, length)) + 8
    rows = _forcing_operator(m.points + n / 2 + 0.17, m.volume, (n, n, n))(jnp.ones(m.owner.shape[0]))
    assert float(jnp.max(rows)) < IBM_OVERLAP_LIMIT
    np.testing.assert_array_equal(np.asarray(overlap_relaxation(rows, IBM_OVERLAP_LIMIT)), 1.0)


def test_overlap_limited_forcing_is_differentiable_in_the_marker_positions():
    """The limited forcing (factors < 1 on many markers of the overlapping cluster) has finite forward- and
    reverse-mode derivatives in the marker positions that match central differences (float64)."""
    from jaxbed.ibm.forcing import Markers, direct_forcing

    x, volume = _cluster_markers(6.0, 0.3)
    shape = (24, 24, 24)
    markers = Markers(x, volume, jnp.zeros(x.shape[0], jnp.int32))
    u = 1e-3 * jnp.asarray(_rng(3).standard_normal((3,) + shape))
    rho = jnp.ones(shape)
    direction = jnp.asarray(_rng(4).standard_normal(x.shape))

    def loss(s):
        field, force = direct_forcing(u, rho, x + s * direction, jnp.zeros_like(x), markers, Roma3(), shape,
                                      PERIODIC, 1, 0.9)
        return jnp.sum(force**2) + jnp.sum(field**2)

    s0, h = 0.05, 1e-5
    fd = (loss(s0 + h) - loss(s0 - h)) / (2 * h)
    _, tangent = jax.jvp(loss, (s0,), (1.0,))
    grad = jax.grad(loss)(s0)
    assert np.isfinite(float(tangent)) and abs(float(fd)) > 0
    np.testing.assert_allclose(float(tangent), float(fd), rtol=1e-5)
    np.testing.assert_allclose(float(grad), float(tangent), rtol=1e-10)


def test_limited_forcing_applies_the_row_sums_of_the_forcing_operator():
    """The row sums that `direct_forcing` gathers together with ρ and u* are a_l = (A·1)_l of the one-pass operator
    A e = I[S[ΔV e]]: its marker forces equal 2ρ_l r_l (U_l − I[u*]_l) ΔV_l with r = min(1, θ/a) built from A
    (float64, the overlapping three-sphere cluster, where r < 1 on many markers)."""
    from jaxbed.ibm.forcing import Markers, direct_forcing, overlap_relaxation

    x, volume = _cluster_markers(6.0, 0.3)
    shape = (24, 24, 24)
    markers = Markers(x, volume, jnp.zeros(x.shape[0], jnp.int32))
    u = 1e-3 * jnp.asarray(_rng(5).standard_normal((3,) + shape))
    rho = 1.0 + 1e-3 * jnp.asarray(_rng(6).standard_normal(shape))
    target = 1e-3 * jnp.asarray(_rng(7).standard_normal(x.shape))
    _, force = direct_forcing(u, rho, x, target, markers, Roma3(), shape, PERIODIC, 1, 0.9)
    st = _build(x, Roma3(), shape, PERIODIC)
    r = overlap_relaxation(_forcing_operator(x, volume, shape)(jnp.ones(x.shape[0])), 0.9)
    assert float(jnp.min(r)) < 0.9
    expected = 2.0 * _interp(rho[None], st) * r[:, None] * (target - _interp(u, st)) * volume[:, None]
    np.testing.assert_allclose(np.asarray(force), np.asarray(expected), rtol=1e-12, atol=1e-20)
