"""Gradients through the contraction: implicit differentiation of the CG solves, checked
against finite differences (``jax.test_util.check_grads``, float64) in forward and reverse
mode, with respect to the float parameters and to the input positions."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from jax.test_util import check_grads

import jaxskel
from jaxskel import ContractionParams, ContractionWarning, contraction, shapes
from jaxskel import laplacian as lap

#: Tight solves (finite differences see the solver's error) and stopping tests that never fire
#: within the checked iterations (a stop is a discrete decision: a step of a finite difference
#: must not cross one).
EXACT = dict(cg_tol=1e-13, cg_max_iterations=2000, area_ratio=1e-12, volume_ratio=1e-12,
             stall_ratio=10.0, preconditioner="jacobi", dtype="float64")


@pytest.fixture(scope="module")
def small_mesh():
    return jaxskel.load(trimesh.creation.icosphere(subdivisions=2))


@pytest.fixture(scope="module")
def small_cloud():
    f = shapes.cylinder()
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(f.vertices, f.faces), 400, seed=0)
    return jaxskel.load(pts)


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContractionWarning)
        yield


def _weights(x):
    return jnp.sin(3.0 * x[:, 0]) + x[:, 1] * x[:, 2]


def test_one_step_against_finite_differences(small_mesh):
    g = small_mesh
    nb = lap.from_graph(g)
    p = ContractionParams(**EXACT)
    x0 = jnp.asarray(g.positions)
    wh = jnp.ones(g.n)

    @jax.jit
    def f(x, wl, wh):
        out, _ = contraction.step(x, jnp.full(g.n, wl), wh, nb, p)
        return jnp.sum(_weights(out) * out[:, 0])

    check_grads(f, (x0, 3.0, wh), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-6)


def _contracted(graph, params, positions=None, sdf=None):
    return jaxskel.contract(graph, params, positions=positions, sdf=sdf).normalised


@pytest.mark.parametrize("kind", ["mesh", "cloud"])
def test_whole_contraction_against_finite_differences(kind, small_mesh, small_cloud):
    g = small_mesh if kind == "mesh" else small_cloud
    base = ContractionParams(max_iterations=3, **EXACT)

    def f(wl0, wh0, sl, x):
        y = _contracted(g, base.replace(wl0=wl0, wh0=wh0, sl=sl), positions=x)
        return jnp.sum(_weights(y) * y[:, 1])

    args = (0.1, 1.0, 2.0, jnp.asarray(g.positions))
    # A small step: the clipped cotangent weights (constants.W_MIN, W_MAX, COT_MAX) and capped
    # attraction weights make the map piecewise smooth, and a cloud's irregular rings reach
    # the clips; steps of 1e-4 straddle kinks (the finite differences converge to the JVP as
    # the step shrinks: 336.7, 281.86, 281.835 for steps 1e-5, 1e-6, 1e-7 against 281.8345).
    check_grads(f, args, order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5, eps=1e-7)


def test_sdf_parameters_against_finite_differences(small_mesh):
    g = small_mesh
    sdf = jaxskel.shape_diameter(g)
    base = ContractionParams.with_sdf(grouping=False).replace(max_iterations=2, **EXACT)

    def f(wc, bias):
        y = _contracted(g, base.replace(wc=wc, sdf_bias=bias), sdf=sdf)
        return jnp.sum(_weights(y) * y[:, 2])

    check_grads(f, (4.0, 0.05), order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5)


def test_forward_and_reverse_mode_agree(small_mesh):
    g = small_mesh
    base = ContractionParams(max_iterations=3, **EXACT)

    def f(theta):
        y = _contracted(g, base.replace(wl0=theta[0], wh0=theta[1], sl=theta[2]))
        return jnp.stack([jnp.sum(y ** 2), jnp.sum(_weights(y))])

    theta = jnp.array([0.1, 1.0, 2.0])
    np.testing.assert_allclose(np.asarray(jax.jacfwd(f)(theta)),
                               np.asarray(jax.jacrev(f)(theta)), rtol=1e-8, atol=1e-10)


def test_gradients_stay_finite_on_degenerate_triangles(small_mesh):
    """Start positions where a triangle has collapsed to a point and another to a segment:
    the seed's degenerate faces, which the cotangent weights skip."""
    g = small_mesh
    f0 = g.faces[0]
    x = np.array(g.positions)
    x[f0[1]] = x[f0[2]] = x[f0[0]]                      # a face collapsed to a point
    f1 = g.faces[len(g.faces) // 2]
    x[f1[2]] = 0.5 * (x[f1[0]] + x[f1[1]])              # a face collapsed to a segment
    p = ContractionParams(max_iterations=3, preconditioner="jacobi")

    def loss(wl0, x):
        return jnp.sum(_contracted(g, p.replace(wl0=wl0), positions=x) ** 2)

    value, grads = jax.value_and_grad(loss, argnums=(0, 1))(0.1, jnp.asarray(x))
    assert np.isfinite(float(value))
    assert np.isfinite(float(grads[0])) and np.isfinite(np.asarray(grads[1])).all()


def test_gradient_through_a_batch_of_poses(small_mesh):
    g = small_mesh
    poses = np.stack([g.input_vertices, 1.3 * g.input_vertices[:, [1, 0, 2]]])
    base = ContractionParams(max_iterations=2, **EXACT)

    def f(wl0):
        r = jaxskel.contract_batch(g, poses, base.replace(wl0=wl0))
        return jnp.sum(r.normalised ** 2)

    check_grads(f, (0.1,), order=1, modes=("fwd", "rev"), atol=1e-5, rtol=1e-5)
