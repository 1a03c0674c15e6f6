"""Tests for jaxskel.multigrid: hierarchy invariants, Galerkin operators, an SPD cycle, and CG
iteration counts against Jacobi-CG on cotangent Laplacians (mesh-size independence included)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

import jaxskel
from jaxskel import laplacian as lap
from jaxskel import multigrid as mg
from jaxskel.contraction import size_bucket
from jaxskel.errors import InputError
from jaxskel.solve import spd_solve

TOL = 1e-8
#: Coarsest level of the test hierarchies: small enough for several levels on these meshes.
COARSEST = 256
_weights = jax.jit(lap.cotangent_weights)


class Case:
    """A mesh graph with its neighbourhoods, cotangent weights and hierarchy. ``padded``: rows
    and slots padded, and the hierarchy bucketed, as the contraction pads them."""

    def __init__(self, mesh, padded=False, smooth=False):
        g = self.graph = jaxskel.load(mesh)
        self.n = size_bucket(g.n) if padded else g.n
        self.nb = lap.from_graph(g, self.n, max(8, g.ring.shape[1]) if padded else None)
        self.w = _weights(jnp.zeros((self.n, 3)).at[: g.n].set(g.positions), self.nb)
        self.h = mg.build_hierarchy(self.nb.ring, self.nb.ring_mask, coarsest=COARSEST,
                                    bucket=size_bucket if padded else None, smooth=smooth)
        self.mean_diag = float(jnp.mean(jnp.sum(self.w[: g.n], axis=1)))


#: Test meshes: constructor and whether rows, slots and the hierarchy are padded.
_MESHES = {
    "ico4": (lambda: trimesh.creation.icosphere(subdivisions=4), True),  # 2562 in 3072 rows
    "ico6": (lambda: trimesh.creation.icosphere(subdivisions=6), False),
    # two cap centres of degree 40: table entries overflow on every level
    "fan": (lambda: trimesh.creation.cylinder(1.0, 3.0, sections=40).subdivide(), True),
    "torus": (lambda: trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=32),
              False),
}


@functools.cache
def case(name: str) -> Case:
    """``name``, or ``name+smooth`` for the same mesh with its finest prolongator smoothed."""
    base, _, smooth = name.partition("+")
    make, padded = _MESHES[base]
    return Case(make(), padded=padded, smooth=smooth == "smooth")


def _matvec(w, nb, c):
    return lambda x: c[:, None] * x - lap.apply(w, nb, x)


@jax.jit
def _mg_solve(h, nb, w, c, b):
    return mg.solve(mg.setup(h, w, c), _matvec(w, nb, c), b, tol=TOL, maxiter=200)


@jax.jit
def _cycle(h, w, c, r):
    return mg.vcycle(mg.setup(h, w, c), r)


@jax.jit
def _jacobi_solve(nb, w, c, b):
    inv = 1.0 / (c + jnp.sum(w, axis=1))
    return spd_solve(_matvec(w, nb, c), b, jnp.zeros_like(b), lambda r: inv[:, None] * r,
                     tol=TOL, maxiter=5000)


def _rhs(n, d=3, seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, d)))


def _operator(cs: Case, kind: str):
    """(w, c) of the named test operator ``diag(c) − L(w)``."""
    w, n, m = cs.w, cs.n, cs.mean_diag
    if kind == "hard":  # condition number ~ 10³
        c = np.full(n, 1e-3 * m)
    elif kind == "easy":
        c = np.ones(n)
    elif kind == "varying":  # c over four orders of magnitude, vertex by vertex
        c = m * 10.0 ** np.random.default_rng(1).uniform(-4.0, 0.0, n)
    elif kind == "stiff":  # the contraction's late iterations: W_L large against W_H = 1
        w, c = 1e3 * w, np.ones(n)
    return w, jnp.asarray(c)


def _dense_operator(cs: Case, w, c):
    """``diag(c) − L`` assembled with scipy from the slots (symmetrised)."""
    ring, mask = np.asarray(cs.nb.ring), np.asarray(cs.nb.ring_mask)
    i, k = np.nonzero(mask)
    W = sp.coo_matrix((np.asarray(w)[i, k], (i, ring[i, k])), shape=(cs.n, cs.n)).toarray()
    W = 0.5 * (W + W.T)
    return np.diag(np.asarray(c) + W.sum(1)) - W


def _level_dense(lv: mg.Levels, lvl: int):
    e = np.asarray(lv.hierarchy.edges[lvl])
    a = np.asarray(lv.weight[lvl][:-1])
    A = np.diag(np.asarray(lv.diag[lvl]))
    np.add.at(A, (e[:, 0], e[:, 1]), -a)
    np.add.at(A, (e[:, 1], e[:, 0]), -a)
    return A


# --- host: hierarchy ---------------------------------------------------------------------------
def _entries(h: mg.Hierarchy, lvl: int):
    """(node, neighbour, edge) of every real entry of a level: its table, then its overflow."""
    nbr, ne, e = np.asarray(h.nbr[lvl]), np.asarray(h.nbr_edge[lvl]), np.asarray(h.edges[lvl])
    i, k = np.nonzero(ne < len(e))
    oe = np.asarray(h.over_edge[lvl])
    real = oe < len(e)
    return (np.r_[i, np.asarray(h.over_row[lvl])[real]],
            np.r_[nbr[i, k], np.asarray(h.over_nbr[lvl])[real]], np.r_[ne[i, k], oe[real]])


@pytest.mark.parametrize("name", ["ico4", "torus", "fan", "ico4+smooth", "fan+smooth"])
def test_hierarchy_is_consistent(name):
    h = case(name).h
    smooth = h.smooth is not None
    assert smooth == name.endswith("+smooth")
    n_levels = len(h.agg)
    assert n_levels >= (1 if name.startswith("fan") else 2) and h.nbr[-1].shape[0] <= COARSEST
    live = np.ones(h.nbr[0].shape[0], bool)  # nodes that stand for input rows
    for lvl in range(n_levels + 1):
        # table and overflow list every edge once in each direction; padding edges are inert
        e = np.asarray(h.edges[lvl])
        assert h.nbr[lvl].shape[1] <= (mg.SMOOTHED_TABLE_WIDTH if smooth and lvl else
                                       mg.TABLE_WIDTH)
        i, j, ne = _entries(h, lvl)
        used = np.unique(ne)
        assert np.all(e[used, 0] < e[used, 1])
        np.testing.assert_array_equal(np.sort(np.c_[i, j], axis=1), e[ne])
        assert len(i) == 2 * len(used)
        assert np.all(np.diff(np.asarray(h.over_row[lvl])[np.asarray(h.over_edge[lvl]) <
                                                           len(e)]) >= 0)
        assert np.all(live[i]) and np.all(e[np.setdiff1d(np.arange(len(e)), used)] == 0)
        if lvl == n_levels:
            break
        agg, members = np.asarray(h.agg[lvl]), np.asarray(h.members[lvl])
        nf, nc = len(agg), members.shape[0]
        # members lists exactly the live nodes of each aggregate
        i, k = np.nonzero(members < nf)
        np.testing.assert_array_equal(agg[members[i, k]], i)
        np.testing.assert_array_equal(np.sort(members[i, k]), np.flatnonzero(live))
        live_c = np.zeros(nc, bool)
        live_c[i] = True
        assert live.sum() >= 3 * live_c.sum(), "coarsening factor below 3"
        em = np.asarray(h.edge_coarse[lvl])
        ce = np.asarray(h.edges[lvl + 1])
        if smooth and lvl == 0:
            assert np.all(em == len(ce))  # the smoothed product replaces the edge map
            live = live_c
            continue
        # each fine edge lands on the coarse edge joining its ends' aggregates, or inside one
        fe = e[used]
        ends, emu = np.sort(agg[fe], axis=1), em[used]
        inside = emu == len(ce)
        np.testing.assert_array_equal(ends[inside, 0], ends[inside, 1])
        np.testing.assert_array_equal(ends[~inside], ce[emu[~inside]])
        assert np.all(np.delete(em, used) == len(ce))  # padding edges add nowhere
        live = live_c


@pytest.mark.parametrize("name", ["ico4", "fan"])
def test_smoothed_prolongator_has_the_pattern_of_its_product(name):
    # Unbucketed, so that every entry is real: each node's row of P holds its own aggregate and
    # its neighbours', and level 1's edges are the off-diagonal pattern of Pᵀ A P.
    nb = case(name).nb
    h = mg.build_hierarchy(nb.ring, nb.ring_mask, coarsest=COARSEST, smooth=True)
    s, agg, edges = h.smooth, np.asarray(h.agg[0]), np.asarray(h.edges[0])
    n, nc = len(agg), h.nbr[1].shape[0]
    row, col = np.asarray(s.row), np.asarray(s.col)
    assert np.all(np.diff(row) >= 0)
    pairs = {(i, agg[i]) for i in range(n)}
    pairs |= {(i, agg[j]) for u, v in edges for i, j in ((u, v), (v, u))}
    assert pairs == set(zip(row.tolist(), col.tolist(), strict=True)) and len(row) == len(pairs)
    np.testing.assert_array_equal(row[np.asarray(s.self_entry)], np.arange(n))
    np.testing.assert_array_equal(col[np.asarray(s.self_entry)], agg)
    a = sp.coo_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]],
                                                  np.r_[edges[:, 1], edges[:, 0]])),
                      shape=(n, n)) + sp.eye(n)
    p = sp.coo_matrix((np.ones(len(row)), (row, col)), shape=(n, nc))
    pat = sp.triu((p.T @ a @ p).tocsr(), 1).tocoo()
    coarse = np.asarray(h.edges[1])
    assert set(map(tuple, coarse.tolist())) == set(zip(pat.row.tolist(), pat.col.tolist(),
                                                       strict=True))
    assert len(coarse) == pat.nnz > 2 * len(_aggregate_edges(edges, agg))


def _aggregate_edges(edges, agg):
    a, b = np.sort(agg[edges], axis=1).T
    return np.unique(np.c_[a, b][a != b], axis=0)


def test_hierarchy_is_deterministic():
    cs = case("torus")
    g = cs.graph
    for weights, smooth in ((None, False), (np.asarray(cs.w), False), (None, True)):
        a = mg.build_hierarchy(g.ring, g.ring_mask, weights, smooth=smooth)
        b = mg.build_hierarchy(g.ring.copy(), g.ring_mask.copy(), weights, smooth=smooth)
        la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
        assert len(la) == len(lb)
        for x, y in zip(la, lb, strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("smooth", [False, True])
def test_bucketed_hierarchies_share_shapes(smooth):
    # Two meshes in one size bucket (2562 and 2816 vertices, both valence 6) compile once.
    h = case("ico4+smooth" if smooth else "ico4").h
    other = Case(trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=44),
                 padded=True, smooth=smooth)
    assert case("ico4").n == other.n == 3072
    shapes = [[a.shape for a in jax.tree_util.tree_leaves(t)] for t in (h, other.h)]
    assert shapes[0] == shapes[1]
    # the coarse levels are padded, and keep the unbucketed hierarchy's depth
    assert h.nbr[1].shape[0] > len(np.unique(np.asarray(h.agg[0])))
    assert len(mg.build_hierarchy(case("ico4").nb.ring, case("ico4").nb.ring_mask).agg) == len(
        h.agg)


def test_bad_input_raises():
    with pytest.raises(InputError, match="same"):
        mg.build_hierarchy(np.zeros((3, 2), int), np.ones((3, 3), bool))
    with pytest.raises(InputError, match="outside"):
        mg.build_hierarchy(np.array([[1], [5]]), np.ones((2, 1), bool))
    with pytest.raises(InputError, match="weights"):
        mg.build_hierarchy(np.array([[1], [0]]), np.ones((2, 1), bool), np.ones((2, 2)))
    with pytest.raises(ValueError, match="alpha"):  # checked before the levels are read
        mg.vcycle(None, jnp.zeros((4, 3)), alpha=2.5)


# --- jit: numbers and the cycle ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ico4", "fan", "ico4+smooth", "fan+smooth"])
def test_setup_is_galerkin(name):
    cs = case(name)
    w, c = _operator(cs, "varying")
    lv = jax.jit(mg.setup)(cs.h, w, c)
    A = _dense_operator(cs, w, c)
    np.testing.assert_allclose(_level_dense(lv, 0), A, atol=1e-12 * np.abs(A).max())
    for lvl, agg in enumerate(cs.h.agg):
        agg = np.asarray(agg)
        P = np.zeros((len(agg), cs.h.nbr[lvl + 1].shape[0]))
        P[np.arange(len(agg)), agg] = 1.0
        if lvl == 0 and cs.h.smooth is not None:
            # (I − ω D⁻¹A) T, ω = 4 / (3 λ), λ the Gershgorin bound of D⁻¹A
            d = np.diag(A)
            lam = np.max(np.abs(A).sum(1) / d)
            np.testing.assert_allclose(float(lv.lam[0]), lam, rtol=1e-12)
            np.testing.assert_allclose(float(mg._omega(lv.lam[0])), 4.0 / (3.0 * lam),
                                       rtol=1e-12)
            P = P - 4.0 / (3.0 * lam) * (A / d[:, None]) @ P
            assert (P != 0).sum() > 2 * len(agg)  # (isolated padded rows: one entry)
        A = P.T @ A @ P
        np.testing.assert_allclose(_level_dense(lv, lvl + 1), A, atol=1e-10 * np.abs(A).max())
        # the products the cycle runs (table gathers + overflow sums) are the same operator
        x = np.random.default_rng(lvl).normal(size=(len(A), 3))
        np.testing.assert_allclose(np.asarray(mg.level_matvec(lv, lvl + 1, jnp.asarray(x))),
                                   A @ x, atol=1e-10 * np.abs(A).max())
    live = np.flatnonzero(np.diag(A) > 0)  # bucket padding leaves empty coarse rows
    assert len(live) < len(A)
    inv = np.asarray(lv.coarse_inverse)[np.ix_(live, live)]
    np.testing.assert_allclose(inv @ A[np.ix_(live, live)], np.eye(len(live)), atol=1e-8)


def _pcg(A, B, b, tol, maxiter):
    """Reference preconditioned CG in numpy (one right-hand side)."""
    x = np.zeros_like(b)
    r = b.copy()
    z = B @ r
    p, rz = z.copy(), r @ z
    for k in range(1, maxiter + 1):
        ap = A @ p
        a = rz / (p @ ap)
        x, r = x + a * p, r - a * ap
        if np.linalg.norm(r) <= tol * np.linalg.norm(b):
            return x, k
        z = B @ r
        rz, rz_old = r @ z, rz
        p = z + rz / rz_old * p
    return x, maxiter + 1


@pytest.mark.parametrize("smooth", [False, True])
def test_cycle_is_spd_on_components_and_padded_rows(smooth):
    # Two spheres far apart (two components, no bridge), padded with isolated rows as the
    # contraction pads them; small enough to form B, with three levels.
    s = trimesh.creation.icosphere(subdivisions=2)
    t = s.copy()
    t.apply_translation([10.0, 0.0, 0.0])
    g = jaxskel.load(trimesh.util.concatenate([s, t]))
    assert g.report["components"] == 2 and len(g.bridges) == 0
    n, N = g.n, g.n + 60
    nb = lap.from_graph(g, N, g.ring.shape[1] + 2)
    h = mg.build_hierarchy(nb.ring, nb.ring_mask, coarsest=16, smooth=smooth)
    assert len(h.agg) >= 3 and h.nbr[-1].shape[0] <= 16
    w = _weights(jnp.zeros((N, 3)).at[:n].set(g.positions), nb)
    c = jnp.full(N, 1e-3 * float(jnp.mean(jnp.sum(w[:n], 1))))
    B = np.asarray(_cycle(h, w, c, jnp.eye(N)))
    assert np.abs(B - B.T).max() <= 1e-12 * np.abs(B).max()
    assert np.linalg.eigvalsh(0.5 * (B + B.T)).min() > 0
    # Spectrum of B A: positive, below alpha = 1.5 (see the module notes), condition modest.
    W = np.zeros((N, N))
    i, k = np.nonzero(np.asarray(nb.ring_mask))
    W[i, np.asarray(nb.ring)[i, k]] = np.asarray(w)[i, k]
    A = np.diag(np.asarray(c) + W.sum(1)) - W
    mu = np.sort(np.linalg.eigvals(B @ A).real)
    assert mu[0] > 0 and mu[-1] < 1.5 + 1e-9 and mu[-1] / mu[0] < 10
    b = np.asarray(_rhs(N, 1))[:, 0]
    x, it = _pcg(A, B, b, TOL, 30)
    assert it <= 20
    np.testing.assert_allclose(x[n:], b[n:] / np.asarray(c)[n:], rtol=1e-7)  # isolated: b / c
    # A zero mass on the isolated rows leaves them singular: the cycle stays finite there.
    assert bool(jnp.all(jnp.isfinite(_cycle(h, w, c.at[n:].set(0.0), jnp.asarray(B)))))


@pytest.mark.parametrize("kind", ["hard", "varying", "stiff"])
def test_cycle_is_symmetric_and_positive(kind):
    cs = case("torus")
    w, c = _operator(cs, kind)
    r = _rhs(cs.n, seed=2)
    u, v = r[:, :1], r[:, 1:2]
    br = _cycle(cs.h, w, c, r)
    bu, bv = br[:, :1], br[:, 1:2]
    scale = float(jnp.linalg.norm(u) * jnp.linalg.norm(bv))
    assert abs(float(jnp.vdot(u, bv) - jnp.vdot(v, bu))) <= 1e-10 * scale
    assert float(jnp.vdot(u, bu)) > 0 and float(jnp.vdot(v, bv)) > 0
    assert bool(jnp.all(jnp.isfinite(bu)))


@pytest.mark.parametrize("name", ["ico4", "torus", "ico4+smooth", "torus+smooth"])
@pytest.mark.parametrize("kind", ["hard", "easy", "varying", "stiff"])
def test_pcg_converges_far_faster_than_jacobi(name, kind):
    cs = case(name)
    w, c = _operator(cs, kind)
    b = _rhs(cs.n)
    x, info = _mg_solve(cs.h, cs.nb, w, c, b)
    _, jac = _jacobi_solve(cs.nb, w, c, b)
    it, it_jac = int(info.iterations), int(jac.iterations)
    # the residual is real: recompute it independently
    A = _dense_operator(cs, w, c)
    res = np.linalg.norm(A @ np.asarray(x) - np.asarray(b), axis=0) / np.linalg.norm(b, axis=0)
    assert res.max() <= 1.01 * TOL
    # Jacobi needs ~30-40 (easy), ~50 (varying: most rows are diagonally dominant), 100-1000
    # (hard, stiff).
    limit, ratio = {"easy": (12, 2), "varying": (15, 3)}.get(kind, (25, 5))
    assert it <= limit and it * ratio < it_jac, (it, it_jac)


@pytest.mark.parametrize("name", ["ico4", "torus"])
@pytest.mark.parametrize("kind", ["hard", "stiff"])
def test_a_smoothed_prolongator_needs_fewer_iterations(name, kind):
    its = []
    for cs in (case(name), case(name + "+smooth")):
        w, c = _operator(cs, kind)
        b = _rhs(cs.n)
        x, info = _mg_solve(cs.h, cs.nb, w, c, b)
        res = np.linalg.norm(_dense_operator(cs, w, c) @ np.asarray(x) - np.asarray(b), axis=0)
        assert res.max() <= 1.01 * TOL * np.linalg.norm(np.asarray(b), axis=0).min()
        its.append(int(info.iterations))
    assert its[1] < its[0], its  # plain / smoothed, W-cycles: 13-14 / 10


@pytest.mark.parametrize("suffix", ["", "+smooth"])
def test_iterations_do_not_grow_with_mesh_size(suffix):
    its = []
    for name in ("ico4", "ico6"):  # 2562 and 40962 vertices
        cs = case(name + suffix)
        w, c = _operator(cs, "hard")
        its.append(int(_mg_solve(cs.h, cs.nb, w, c, _rhs(cs.n))[1].iterations))
    assert its[1] <= its[0] + 3 and its[1] <= 20, its  # Jacobi-CG: 108 and 300


def test_jit_vmap_and_columns():
    cs = case("torus")
    r = _rhs(cs.n, seed=2)
    w, c = _operator(cs, "hard")
    ws = jnp.stack([w, 3.0 * w])
    cb = jnp.stack([c, jnp.ones(cs.n)])
    batched = jax.jit(jax.vmap(_cycle, in_axes=(None, 0, 0, None)))(cs.h, ws, cb, r)
    one = _cycle(cs.h, w, c, r)
    # Each compilation may order the coarsest inverse's block products differently: rounding.
    np.testing.assert_allclose(batched[0], one, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(batched[1], _cycle(cs.h, ws[1], cb[1], r), rtol=1e-9,
                               atol=1e-12)
    assert not np.allclose(batched[0], batched[1])
    # columns are independent, and a vector is a single column
    np.testing.assert_allclose(_cycle(cs.h, w, c, r[:, 1]), one[:, 1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_cycle(cs.h, w, c, 2.0 * r[:, ::-1])[:, ::-1], 2.0 * one,
                               rtol=1e-9, atol=1e-12)


def test_dense_inverse_matches_numpy():
    rng = np.random.default_rng(4)
    for n in (7, 32, 100, 256):
        b = rng.normal(size=(n, n))
        a = b @ b.T * 1e-3 + np.diag(rng.uniform(1e-3, 1e3, n))  # condition ~10⁶
        inv = np.asarray(jax.jit(mg._spd_inverse)(jnp.asarray(a)))
        np.testing.assert_allclose(inv @ a, np.eye(n), atol=1e-8)


@pytest.mark.parametrize("variant", [dict(), dict(degree=3), dict(gamma=1, alpha=1.0),
                                     dict(low=mg.CHEBYSHEV_LOW), dict(low=0.3, gamma=1, alpha=1.0)])
@pytest.mark.parametrize("name", ["torus", "torus+smooth"])
def test_repeated_cycles_are_spd_and_converge(variant, name):
    cs = case(name)
    w, c = _operator(cs, "hard")
    r = _rhs(cs.n, seed=3)
    lv = jax.jit(mg.setup)(cs.h, w, c)
    x_ref, _ = _mg_solve(cs.h, cs.nb, w, c, r)
    mv = _matvec(w, cs.nb, c)

    def energy(e):  # the cycles contract the error in the operator's norm
        return float(jnp.sqrt(jnp.sum(e * mv(e))))

    errs = []
    for k in (1, 2, 4):
        z = jax.jit(lambda lv, r, k=k: mg.apply_inverse(lv, r, k, **variant))(lv, r)
        errs.append(energy(z - x_ref) / energy(x_ref))
        u, v = r[:, :1], r[:, 1:2]
        scale = float(jnp.linalg.norm(u) * jnp.linalg.norm(z[:, 1:2]))
        assert abs(float(jnp.vdot(u, z[:, 1:2]) - jnp.vdot(v, z[:, :1]))) <= 1e-10 * scale
        assert float(jnp.vdot(u, z[:, :1])) > 0
    if "low" in variant and name.endswith("+smooth"):
        # Chebyshev cycles minimise the largest error factor on [low, hi], not the error at
        # each count: with the smoothed cycle's spectrum well above low = 0.2, two cycles leave
        # more error than one on this torus (0.36 against 0.29); four still beat one.
        assert errs[2] < errs[0]
    else:
        assert errs[0] > errs[1] > errs[2]
    cycle = {k: v for k, v in variant.items() if k != "low"}
    np.testing.assert_allclose(mg.apply_inverse(lv, r[:, 0], 1, **variant),
                               mg.vcycle(lv, r, **cycle)[:, 0], rtol=1e-9, atol=1e-12)


def test_a_chebyshev_interval_must_lie_under_the_cycles_bound():
    cs = case("torus")
    lv = jax.jit(mg.setup)(cs.h, *_operator(cs, "hard"))
    with pytest.raises(ValueError, match="low"):
        mg.apply_inverse(lv, _rhs(cs.n), 2, low=1.6)


def test_repeated_v_cycles_need_alpha_at_most_one():
    cs = case("torus")
    lv = jax.jit(mg.setup)(cs.h, *_operator(cs, "hard"))
    with pytest.raises(ValueError, match="alpha"):
        mg.apply_inverse(lv, _rhs(cs.n), 2, gamma=1)
