import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

import jaxskel
from jaxskel import laplacian as lap


def _dense_cot_laplacian(v, f):
    """Reference: the cotangent Laplacian assembled face by face."""
    n = len(v)
    rows, cols, vals = [], [], []
    for a, b, c in f:
        for i, j, o in ((a, b, c), (b, c, a), (c, a, b)):
            e1, e2 = v[i] - v[o], v[j] - v[o]
            cot = e1 @ e2 / np.linalg.norm(np.cross(e1, e2))
            rows += [i, j]
            cols += [j, i]
            vals += [cot, cot]
    W = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).toarray()
    return W - np.diag(W.sum(1))


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=2)
    rng = np.random.default_rng(1)
    v = m.vertices + 0.02 * rng.normal(size=m.vertices.shape)  # irregular, some obtuse angles
    g = jaxskel.load((v, m.faces))
    return g, lap.from_graph(g)


def _dense(g, nb, w):
    W = np.zeros((g.n, g.n))
    i, k = np.nonzero(np.asarray(nb.ring_mask))
    np.add.at(W, (i, np.asarray(nb.ring)[i, k]), np.asarray(w)[i, k])
    return W - np.diag(W.sum(1))


def test_matches_reference_and_is_symmetric(sphere):
    g, nb = sphere
    w = lap.cotangent_weights(jnp.asarray(g.positions), nb)
    L = _dense(g, nb, w)
    ref = _dense_cot_laplacian(g.positions, g.faces)
    # Weights are clamped to be non-negative; everything else is exact.
    refw = ref - np.diag(np.diag(ref))
    refw = np.clip(refw, 0, None)
    refw = refw - np.diag(refw.sum(1))
    np.testing.assert_allclose(L, refw, atol=1e-10)
    np.testing.assert_allclose(L, L.T, atol=1e-12)
    np.testing.assert_allclose(L @ np.ones(g.n), 0, atol=1e-10)


def test_apply_transpose_and_diagonal(sphere, rng):
    g, nb = sphere
    x = jnp.asarray(g.positions)
    w = lap.cotangent_weights(x, nb)
    L = _dense(g, nb, w)
    y = rng.normal(size=(g.n, 3))
    np.testing.assert_allclose(lap.apply(w, nb, jnp.asarray(y)), L @ y, atol=1e-10)
    np.testing.assert_allclose(lap.apply_transpose(w, nb, jnp.asarray(y)), L.T @ y, atol=1e-10)
    d = rng.uniform(0.5, 2.0, size=g.n)
    np.testing.assert_allclose(lap.normal_diagonal(w, nb, jnp.asarray(d)),
                               np.diag(L.T @ np.diag(d) @ L), rtol=1e-10)


@pytest.mark.parametrize("padded", [False, True])
def test_transpose_of_non_symmetric_slot_weights(sphere, rng, padded):
    # Random weights per slot make L far from symmetric: Lᵀ must read each slot's reverse.
    g, nb = sphere
    if padded:
        nb = lap.from_graph(g, g.n + 9, nb.ring.shape[1] + 2)
    n = nb.ring.shape[0]
    w = jnp.asarray(np.where(np.asarray(nb.ring_mask), rng.uniform(0.1, 2.0, nb.ring.shape), 0.0))
    L = np.zeros((n, n))
    i, k = np.nonzero(np.asarray(nb.ring_mask))
    np.add.at(L, (i, np.asarray(nb.ring)[i, k]), np.asarray(w)[i, k])
    L -= np.diag(L.sum(1))
    assert np.abs(L - L.T).max() > 0.5
    y = rng.normal(size=(n, 3))
    np.testing.assert_allclose(lap.apply(w, nb, jnp.asarray(y)), L @ y, atol=1e-12)
    np.testing.assert_allclose(lap.apply_transpose(w, nb, jnp.asarray(y)), L.T @ y, atol=1e-12)
    d = rng.uniform(0.5, 2.0, size=n)
    np.testing.assert_allclose(lap.normal_diagonal(w, nb, jnp.asarray(d)),
                               np.diag(L.T @ np.diag(d) @ L), rtol=1e-12)
    # Unused slots name the appended zero.
    assert (np.asarray(nb.reverse)[~np.asarray(nb.ring_mask)] == nb.ring.size).all()


def test_reverse_slots_need_a_symmetric_ring():
    ring = np.array([[1, 2], [0, 1], [0, 2]], np.int32)
    mask = np.array([[True, True], [True, False], [False, False]])  # 0 → 2 without 2 → 0
    with pytest.raises(ValueError, match="not symmetric"):
        lap._reverse_slots(ring, mask)
    mask[2, 0] = True
    rev = lap._reverse_slots(ring, mask)
    assert rev[0].tolist() == [1 * 2 + 0, 2 * 2 + 0] and rev[1, 0] == 0 and rev[2, 0] == 1


def test_rotation_and_scale_invariance_of_weights(sphere, rng):
    g, nb = sphere
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    x = jnp.asarray(g.positions)
    w1 = lap.cotangent_weights(x, nb)
    w2 = lap.cotangent_weights(7.5 * x @ q.T, nb)
    np.testing.assert_allclose(w1, w2, atol=1e-9)


def test_degenerate_triangles_stay_finite_with_finite_gradients(sphere):
    g, nb = sphere
    x = np.asarray(g.positions).copy()
    f = g.faces[0]
    x[f[1]] = x[f[0]]  # a zero-length edge and a zero-area face
    x[g.faces[5, 2]] = 0.5 * (x[g.faces[5, 0]] + x[g.faces[5, 1]])  # a flat face
    x = jnp.asarray(x)
    w = lap.cotangent_weights(x, nb)
    assert np.isfinite(np.asarray(w)).all()
    area = lap.one_ring_areas(x, nb)
    assert np.isfinite(np.asarray(area)).all()
    grad = jax.grad(lambda y: jnp.sum(lap.cotangent_weights(y, nb) ** 2)
                    + jnp.sum(lap.one_ring_areas(y, nb)))(x)
    assert np.isfinite(np.asarray(grad)).all()


def test_one_ring_areas_sum_to_three_times_area():
    m = trimesh.creation.icosphere(subdivisions=2)
    g = jaxskel.load(m)
    nb = lap.from_graph(g)
    a = lap.one_ring_areas(jnp.asarray(g.positions), nb)
    np.testing.assert_allclose(float(a.sum()), 3 * trimesh.Trimesh(g.positions, g.faces).area,
                               rtol=1e-12)


def test_padding_rows_are_inert(sphere):
    g, nb = sphere
    nbp = lap.from_graph(g, g.n + 40, nb.ring.shape[1] + 3)
    x = jnp.zeros((g.n + 40, 3)).at[: g.n].set(g.positions)
    w = lap.cotangent_weights(x, nbp)
    np.testing.assert_allclose(w[: g.n, : nb.ring.shape[1]], lap.cotangent_weights(
        jnp.asarray(g.positions), nb), atol=1e-12)
    assert float(jnp.abs(w[g.n:]).max()) == 0.0
    assert float(jnp.abs(lap.apply(w, nbp, x)[g.n:]).max()) == 0.0


@pytest.mark.parametrize("slots", [1, 3, 8, 11])
@pytest.mark.parametrize("materialise", [True, False])
def test_gather_sum_matches_dense_product_and_chains(slots, materialise, rng):
    m, n = 50, 40
    table = rng.normal(size=(n, slots))
    index = rng.integers(0, m, size=(n, slots)).astype(np.int32)
    x = rng.normal(size=(m, 3))
    dense = np.zeros((n, m))
    np.add.at(dense, (np.repeat(np.arange(n), slots), index.ravel()), table.ravel())
    got = jax.jit(lambda t, i, v: lap.gather_sum(t, i, v, materialise))(table, index, x)
    np.testing.assert_allclose(got, dense @ x, atol=1e-12)
    # Chained inside one computation (where XLA would fuse the first into the second).
    sq = index[:, :] % n
    chain = jax.jit(lambda v: lap.gather_sum(table, sq, 2.0 * lap.gather_sum(
        table, index, v, materialise), materialise))(x)
    dense_sq = np.zeros((n, n))
    np.add.at(dense_sq, (np.repeat(np.arange(n), slots), sq.ravel()), table.ravel())
    np.testing.assert_allclose(chain, dense_sq @ (2.0 * dense @ x), atol=1e-12)
    # float32 values with float64 weights promote.
    assert lap.gather_sum(table, index, x.astype(np.float32), materialise).dtype == jnp.float64
    # Differences from a per-row centre (the form laplacian.apply uses): unrolled form only.
    about = rng.normal(size=(n, 3))
    if materialise:
        with pytest.raises(ValueError, match="about"):
            lap.gather_sum(table, index, x, materialise, about=about)
    else:
        np.testing.assert_allclose(lap.gather_sum(table, index, x, False, about=about),
                                   dense @ x - table.sum(axis=1)[:, None] * about, atol=1e-12)


@pytest.mark.parametrize("slots", [1, 3, 8, 11])
def test_slot_table_layout_and_its_loop(slots, rng):
    m, n = 50, 40
    table = rng.normal(size=(n, slots))
    index = rng.integers(0, m, size=(n, slots)).astype(np.int32)
    st = lap.slot_table(table, index)
    trips, chunk, rows = st.table.shape
    assert st.index.shape == st.table.shape and rows == n
    assert trips >= 2 and chunk <= lap.C.GATHER_CHUNK and trips * chunk >= slots
    # Slot r of row i sits at (r // chunk, r % chunk, i); the padding slots weigh nothing.
    flat_t = np.asarray(st.table).reshape(trips * chunk, n).T
    flat_i = np.asarray(st.index).reshape(trips * chunk, n).T
    np.testing.assert_array_equal(flat_t[:, :slots], table)
    np.testing.assert_array_equal(flat_i[:, :slots], index)
    assert (flat_t[:, slots:] == 0).all()
    x = rng.normal(size=(m, 2))
    dense = np.zeros((n, m))
    np.add.at(dense, (np.repeat(np.arange(n), slots), index.ravel()), table.ravel())
    np.testing.assert_allclose(jax.jit(lap.gather_table)(st, x), dense @ x, atol=1e-12)
    # Built outside a compiled loop and applied inside it, as the multigrid cycles do.
    sq = lap.slot_table(table, index % n)
    dense_sq = np.zeros((n, n))
    np.add.at(dense_sq, (np.repeat(np.arange(n), slots), (index % n).ravel()), table.ravel())
    looped = jax.jit(lambda s, v: jax.lax.fori_loop(
        0, 3, lambda _, y: 0.5 * lap.gather_table(s, y), v))(sq, x[:n])
    np.testing.assert_allclose(looped, np.linalg.matrix_power(0.5 * dense_sq, 3) @ x[:n],
                               atol=1e-12)


def test_transpose_table_given_or_built(sphere, rng):
    g, nb = sphere
    w = lap.cotangent_weights(jnp.asarray(g.positions), nb)
    y = jnp.asarray(rng.normal(size=(g.n, 3)))
    given = lap.apply_transpose(w, nb, y, lap.transpose_table(w, nb))
    np.testing.assert_array_equal(given, lap.apply_transpose(w, nb, y))


def test_each_slot_names_the_face_corner_opposite_its_edge(sphere):
    g, nb = sphere
    faces, corner = np.asarray(nb.faces), np.asarray(nb.corner)
    i, k, p = np.nonzero(g.opposite_mask)
    t, c = np.divmod(corner[i, k, p], 3)
    # The named corner sits at the slot's opposite vertex, and its face is the slot's triangle.
    assert np.array_equal(faces[t, (c + 2) % 3], g.opposite[i, k, p])
    tri = np.sort(np.stack([i, g.ring[i, k], g.opposite[i, k, p]], 1), axis=1)
    assert np.array_equal(np.sort(faces[t], axis=1), tri)
    # Unused entries name the zero past the last corner; a slot's two corners are distinct.
    assert np.all(corner[~np.asarray(g.opposite_mask)] == 3 * len(faces))
    both = g.opposite_mask.all(axis=2) & g.ring_mask
    assert np.all(corner[both][:, 0] != corner[both][:, 1])
