import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import ContractionParams, ContractionWarning, contraction, shapes
from jaxskel.contraction import REASONS, size_bucket

from .conftest import figure


@pytest.fixture(scope="module")
def cylinder():
    f = figure("cylinder", 30)
    g = jaxskel.load((f.vertices, f.faces))
    return f, g, jaxskel.contract(g)


def test_cylinder_contracts_onto_its_axis(cylinder):
    f, g, r = cylinder
    x = np.asarray(r.positions)
    assert np.isfinite(x).all()
    axis = f.axes[0]
    a, b = axis[0], axis[-1]
    t = (b - a) / np.linalg.norm(b - a)
    radial = np.linalg.norm((x - a) - ((x - a) @ t)[:, None] * t, axis=1)
    radius = float(f.axis_radii[0][0])
    assert np.median(radial) < 0.1 * radius and radial.max() < 0.35 * radius
    # It contracts across, not along: the contracted set still spans most of the length.
    along = (x - a) @ t
    assert np.ptp(along) > 0.7 * np.linalg.norm(b - a)


def test_diagnostics_are_reported(cylinder):
    _, _, r = cylinder
    it = int(r.iterations)
    assert 1 <= it <= 8
    assert r.reason_name in REASONS[1:]
    h = r.history
    active = np.asarray(h.active)
    assert active.sum() >= it and np.all(np.asarray(h.cg_iterations)[active] > 0)
    ratios = np.asarray(h.area_ratio)[active]
    assert ratios[-1] < 0.1 and np.all(np.isfinite(ratios))


def test_torus_contracts_to_a_loop_near_its_core():
    f = figure("torus", 20)
    r = jaxskel.contract(jaxskel.load((f.vertices, f.faces)))
    x = np.asarray(r.positions)
    rho = np.linalg.norm(x[:, [0, 1]], axis=1)
    # Shrinks across the tube (radius 0.3) far more than along the core circle (radius 1).
    assert np.ptp(x[:, 2]) < 0.2 and np.median(rho) > 0.6
    assert np.percentile(np.abs(rho - np.median(rho)), 90) < 0.1


def test_units_rigid_motion_and_padding_do_not_change_the_result(cylinder, rng):
    f, g, r = cylinder
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = (f.vertices @ q.T) * 1000.0 + 12345.0
    r2 = jaxskel.contract(jaxskel.load((moved, f.faces)))
    x1 = np.asarray(r.positions) @ q.T * 1000.0 + 12345.0
    np.testing.assert_allclose(np.asarray(r2.positions), x1, atol=1e-5 * 1000)
    # A model whose principal axes are distinct (the cylinder's two equal ones leave its frame
    # free up to CG's tolerance): equal to rounding.
    y = shapes.y_shape(resolution=24).vertices
    y = y * [1.0, 1.3, 0.8]
    fy = shapes.y_shape(resolution=24).faces
    a = jaxskel.contract(jaxskel.load((y, fy)))
    b = jaxskel.contract(jaxskel.load(((y @ q.T) * 1000.0 + 12345.0, fy)))
    np.testing.assert_allclose(np.asarray(b.positions),
                               np.asarray(a.positions) @ q.T * 1000.0 + 12345.0, atol=1e-7)
    # Padding changes the order of the sums: equal to rounding in float64, to the CG tolerance
    # in float32 (the default).
    r3 = jaxskel.contract(g, pad=False)
    np.testing.assert_allclose(np.asarray(r3.positions), np.asarray(r.positions), atol=2e-5)
    p64 = ContractionParams(dtype="float64")
    np.testing.assert_allclose(np.asarray(jaxskel.contract(g, p64, pad=False).positions),
                               np.asarray(jaxskel.contract(g, p64).positions), atol=1e-8)


def test_jit_and_no_jit_agree():
    m = trimesh.creation.icosphere(subdivisions=1)
    g = jaxskel.load(m)
    for dtype, tol in (("float64", 1e-10), ("float32", 1e-6)):
        p = ContractionParams(max_iterations=1, cg_max_iterations=8, dtype=dtype)
        with pytest.warns(ContractionWarning, match="did not collapse"):
            a = jaxskel.contract(g, p)
            b = jaxskel.contract(g, p, jit=False)
        # (Compiled, XLA fuses and reorders float32 sums that op by op are rounded apart.)
        np.testing.assert_allclose(np.asarray(a.positions), np.asarray(b.positions), atol=tol)
        assert int(a.iterations) == int(b.iterations)


def test_flat_open_sheet_warns_and_stays_finite():
    n = 12
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    verts = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    g = jaxskel.load((verts, faces))
    with pytest.warns(ContractionWarning, match="flat"):
        r = jaxskel.contract(g)
    assert np.isfinite(np.asarray(r.positions)).all()


@pytest.mark.parametrize("preconditioner", ["multigrid", "jacobi"])
def test_gradient_with_respect_to_parameters_is_finite(preconditioner):
    m = trimesh.creation.icosphere(subdivisions=1)
    g = jaxskel.load(m)
    p = ContractionParams(max_iterations=2, cg_max_iterations=50, preconditioner=preconditioner)

    def loss(wl0):
        r = jaxskel.contract(g, p.replace(wl0=wl0))
        return jnp.sum(r.normalised ** 2)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContractionWarning)
        val, grad = jax.value_and_grad(loss)(0.1)
        eps = 1e-5
        fd = (loss(0.1 + eps) - loss(0.1 - eps)) / (2 * eps)
    assert np.isfinite(float(grad)) and float(grad) < 0  # more contraction weight, smaller shape
    np.testing.assert_allclose(float(grad), float(fd), rtol=1e-3)


def test_preconditioners_agree(monkeypatch):
    g = jaxskel.load(trimesh.creation.icosphere(subdivisions=3))
    p = ContractionParams(max_iterations=3, cg_tol=1e-11, cg_max_iterations=1000,
                          preconditioner="multigrid", dtype="float64")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContractionWarning)
        a = jaxskel.contract(g, p)
        b = jaxskel.contract(g, p.replace(preconditioner="jacobi"))
        c = jaxskel.contract(g, p.replace(multigrid_cycles=1, multigrid_gamma=1))
        monkeypatch.setattr(contraction, "MULTIGRID_SMOOTH_MIN_VERTICES", 0)
        s = jaxskel.contract(g, p)
    assert int(np.sum(s.history.cg_iterations)) < int(np.sum(a.history.cg_iterations))
    for r in (a, c, s):
        np.testing.assert_allclose(np.asarray(r.normalised), np.asarray(b.normalised), atol=1e-7)
    for r in (a, b, c, s):
        assert np.all(np.asarray(r.history.cg_residual)[np.asarray(r.history.active)] <= 1e-11)


def test_a_smoothed_finest_level_in_float32_contracts_as_closely(monkeypatch):
    # float32 cycles over a float64 Galerkin product, three levels: as near a tightly solved
    # float64 contraction as the plain hierarchy (1.2e-4 and 1.5e-4), in fewer CG iterations
    # (101 against 131).
    g = jaxskel.load(trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=44))
    p = ContractionParams(preconditioner="multigrid", max_iterations=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContractionWarning)
        exact = jaxskel.contract(g, p.replace(dtype="float64", cg_tol=1e-10,
                                              cg_max_iterations=1000))
        plain = jaxskel.contract(g, p)
        monkeypatch.setattr(contraction, "MULTIGRID_SMOOTH_MIN_VERTICES", 0)
        smooth = jaxskel.contract(g, p)
    counts = [int(np.sum(r.history.cg_iterations)) for r in (plain, smooth)]
    assert counts[1] < 0.9 * counts[0], counts
    for r in (plain, smooth):
        assert np.abs(np.asarray(r.normalised) - np.asarray(exact.normalised)).max() < 5e-4


def test_chebyshev_cycles_need_fewer_cg_iterations_than_stationary_ones():
    f = figure("double_torus")
    g = jaxskel.load((f.vertices, f.faces))
    counts = []
    for low in (0.0, ContractionParams().multigrid_low):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ContractionWarning)
            r = jaxskel.contract(g, ContractionParams(multigrid_low=low))
        counts.append(int(np.sum(np.asarray(r.history.cg_iterations))))
    assert counts[1] < 0.95 * counts[0], counts


def test_size_buckets():
    assert size_bucket(10) == 256
    for n in (300, 1000, 1793, 5000, 123457):
        b = size_bucket(n)
        assert n <= b < 1.25 * n
    assert size_bucket(1792) == 1792


def test_params_validation():
    with pytest.raises(ValueError, match="wl0"):
        ContractionParams(wl0=-1.0)
    with pytest.raises(ValueError, match="max_iterations"):
        ContractionParams(max_iterations=0)
    with pytest.raises(ValueError, match="preconditioner"):
        ContractionParams(preconditioner="ilu")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        leaves = jax.tree_util.tree_leaves(ContractionParams())
    # wl0, wh0, sl, wh_exponent, wc and sdf_bias are the differentiable leaves
    assert len(leaves) == 6


def test_centring_term_pulls_towards_the_targets_in_least_squares():
    """With a negligible Laplacian weight, eq. 6 gives x′ = (W_H² x + W_C² c) / (W_H² + W_C²)."""
    from jaxskel import laplacian as lap
    from jaxskel.contraction import step

    g = jaxskel.load(jaxskel.shapes.cylinder())
    nb = lap.from_graph(g)
    x = jnp.asarray(g.positions)
    c = x * 0.5
    n = len(x)
    wl = jnp.full(n, 1e-9)
    wh = jnp.full(n, 1.0)
    wc = jnp.full(n, 2.0)
    out, info = step(x, wl, wh, nb, ContractionParams(cg_tol=1e-12), wc=wc, centres=c)
    np.testing.assert_allclose(np.asarray(out), np.asarray((x + 4.0 * c) / 5.0), atol=1e-6)


def test_centring_term_in_a_contraction_stays_finite_and_inside():
    g = jaxskel.load(jaxskel.shapes.cylinder())
    r = jaxskel.contract(g, jaxskel.ContractionParams(wc=0.3))
    x = np.asarray(r.positions)
    assert np.isfinite(x).all()
    assert g.face_tree().inside(x).mean() > 0.99
    with pytest.raises(ValueError, match="wc"):
        jaxskel.ContractionParams(wc=-1.0)


def test_sdf_parameters_are_checked_and_switch_on_together():
    p = jaxskel.ContractionParams.with_sdf()
    assert p.centring and p.sdf_weights and p.sdf_grouping and p.uses_sdf
    q = jaxskel.ContractionParams.with_sdf(centring=False, grouping=False)
    assert not q.centring and q.sdf_weights and q.uses_sdf
    assert not jaxskel.ContractionParams().uses_sdf
    with pytest.raises(ValueError, match="sdf_bias"):
        jaxskel.ContractionParams(sdf_bias=0.0)
    with pytest.raises(ValueError, match="ggt"):
        jaxskel.ContractionParams(ggt=-0.1)


def test_sdf_norm_is_robust_and_neutral_on_uniform_thickness():
    from jaxskel.contraction import sdf_norm

    np.testing.assert_array_equal(sdf_norm(np.full(10, 0.3)), np.ones(10))
    x = np.r_[np.linspace(1.0, 2.0, 200), 1e6]  # one ray escaped through a gap
    y = sdf_norm(x)
    assert y.min() == 0.0 and y.max() == 1.0
    assert 0.4 < y[100] < 0.6  # the outlier does not squeeze the rest towards 0


def test_sdf_weights_hold_thin_parts():
    """Eq. 10: with the SDF weights, thin parts (low SDF) move less in the first solves."""
    f = jaxskel.shapes.thin_limbs()
    g = jaxskel.load((f.vertices, f.faces))
    sdf = jaxskel.shape_diameter(g)
    thin = sdf < np.percentile(sdf, 20)
    p = jaxskel.ContractionParams(max_iterations=3)
    plain = np.asarray(jaxskel.contract(g, p, sdf=sdf).normalised)
    held = np.asarray(jaxskel.contract(g, p.replace(sdf_weights=True), sdf=sdf).normalised)
    move = np.linalg.norm(plain - g.positions, axis=1)
    move_held = np.linalg.norm(held - g.positions, axis=1)
    assert np.isfinite(held).all()
    assert np.median(move_held[thin]) < np.median(move[thin])


def test_float32_kernel_agrees_with_float64():
    f = shapes.y_shape(resolution=30)
    g = jaxskel.load((f.vertices, f.faces))
    a = jaxskel.contract(g)
    b = jaxskel.contract(g, ContractionParams(dtype="float64"))
    assert a.history.cg_residual.dtype == np.float32  # the kernel ran in float32
    assert b.history.cg_residual.dtype == np.float64
    assert a.positions.dtype == np.float64  # turned back to the input's frame in float64
    diag = np.linalg.norm(np.ptp(f.vertices, axis=0))
    err = np.linalg.norm(np.asarray(a.positions) - np.asarray(b.positions), axis=1) / diag
    assert np.median(err) < 1e-4 and err.max() < 1e-2
    assert int(a.iterations) == int(b.iterations) and int(a.reason) == int(b.reason)
    sa = jaxskel.skeletonize(g)
    sb = jaxskel.skeletonize(g, ContractionParams(dtype="float64"))
    assert (sa.cycle_rank, len(sa.leaves)) == (sb.cycle_rank, len(sb.leaves)) == (0, f.limbs)
    with pytest.raises(ValueError, match="dtype"):
        ContractionParams(dtype="float16")


def test_the_contraction_does_not_depend_on_the_scale_of_its_input(cylinder):
    # W_L⁰ = wl0 ρ² / h² is dimensionless: the graph's frame posed three times larger (its own
    # unit left at the rest's scale) contracts to the same shape, three times larger.
    f, g, r = cylinder
    big = jaxskel.contract(g.posed(3.0 * g.input_vertices))
    centre = g.input_vertices.mean(axis=0)
    want = 3.0 * (np.asarray(r.positions) - centre)
    got = np.asarray(big.positions) - 3.0 * centre
    diag = np.linalg.norm(np.ptp(want, axis=0))
    assert int(big.iterations) == int(r.iterations)
    assert np.max(np.linalg.norm(got - want, axis=1)) < 1e-3 * diag


def test_an_iteration_that_raises_the_area_is_discarded():
    # Real bodies stall when their attraction catches up with the contraction (a sheet whose
    # rim W_H holds); the quadruped does so with W_H growing as (A⁰/A)²: the kept iterations'
    # area ratios fall, and the result is the smallest area reached.
    f = figure("quadruped")
    g = jaxskel.load((f.vertices, f.faces))
    r = jaxskel.contract(g, ContractionParams(wh_exponent=2.0, max_iterations=12))
    assert r.reason_name == "stalled"
    ratio = np.asarray(r.history.area_ratio)[np.asarray(r.history.active)]
    assert np.all(np.diff(ratio) < 0)
    assert int(r.iterations) == len(ratio) < 12
    # The result is the last kept iterate: its area ratio is the last one recorded.
    x = (np.asarray(r.positions) - g.center) / g.scale @ g.axes
    from jaxskel import laplacian
    nb = laplacian.from_graph(g)
    area = float(np.sum(laplacian.one_ring_areas(jnp.asarray(x), nb)))
    area0 = float(np.sum(laplacian.one_ring_areas(jnp.asarray(g.positions), nb)))
    assert area / area0 == pytest.approx(ratio[-1], rel=1e-3)
