import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from jax.test_util import check_grads

import jaxskel  # noqa: F401
from jaxskel.solve import fixed_pcg, spd_solve


def _problem(n=60, seed=0):
    rng = np.random.default_rng(seed)
    # A path-graph Laplacian squared plus a varying diagonal: fourth order, like the contraction.
    L = sp.diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]).toarray()
    h = rng.uniform(0.5, 3.0, n)
    A = 50.0 * L.T @ L + np.diag(h)
    b = rng.normal(size=(n, 3))
    return A, b


def test_matches_scipy_direct_solve():
    A, b = _problem()
    Aj = jnp.asarray(A)
    x, info = spd_solve(lambda v: Aj @ v, jnp.asarray(b), jnp.zeros_like(b),
                        lambda r: r / jnp.diag(Aj)[:, None], tol=1e-12, maxiter=2000)
    ref = spla.spsolve(sp.csc_matrix(A), b)
    np.testing.assert_allclose(x, ref, rtol=1e-8, atol=1e-9)
    assert float(info.residual) <= 1e-12 and 0 < int(info.iterations) < 2000


def test_warm_start_at_solution_takes_no_iteration():
    A, b = _problem()
    ref = np.linalg.solve(A, b)
    Aj = jnp.asarray(A)
    _, info = spd_solve(lambda v: Aj @ v, jnp.asarray(b), jnp.asarray(ref),
                        lambda r: r, tol=1e-8, maxiter=100)
    assert int(info.iterations) == 0


def test_fixed_pcg_is_an_approximate_inverse():
    A, b = _problem()
    Aj = jnp.asarray(A)
    z = fixed_pcg(lambda v: Aj @ v, jnp.asarray(b), 1.0 / jnp.diag(Aj), 60)
    err = np.linalg.norm(np.asarray(z) - np.linalg.solve(A, b)) / np.linalg.norm(
        np.linalg.solve(A, b))
    assert err < 1e-3


def test_gradients_by_implicit_differentiation():
    A, b = _problem(20)

    def f(scale, rhs):
        Aj = jnp.asarray(A) * scale
        x, _ = spd_solve(lambda v: Aj @ v, rhs, jnp.zeros_like(rhs),
                         lambda r: r / jnp.diag(Aj)[:, None], tol=1e-13, maxiter=500)
        return jnp.sum(jnp.sin(x))

    check_grads(f, (1.3, jnp.asarray(b)), order=1, modes=("rev", "fwd"), atol=1e-5, rtol=1e-5)
    g = jax.grad(f)(1.3, jnp.asarray(b))
    assert np.isfinite(float(g))


def test_fixed_pcg_takes_a_callable_preconditioner():
    A, b = _problem()
    Aj = jnp.asarray(A)
    d = 1.0 / jnp.diag(Aj)
    z1 = fixed_pcg(lambda v: Aj @ v, jnp.asarray(b), d, 30)
    z2 = fixed_pcg(lambda v: Aj @ v, jnp.asarray(b), lambda r: d[:, None] * r, 30)
    np.testing.assert_allclose(z1, z2, rtol=1e-12, atol=1e-12)
