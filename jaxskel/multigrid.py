"""HOST aggregation hierarchy + JIT algebraic multigrid for ``M = diag(c) + Lap_w``.

``Lap_w`` is the (positive semi-definite) graph Laplacian of non-negative edge weights, so ``M``
is a symmetric M-matrix, positive definite when ``c > 0``. This is the form of
``W_H + W_L^½ (−L) W_L^½``, whose square preconditions the contraction's normal equations
(:func:`jaxskel.contraction.step`) and whose condition number grows like ``W_L λ_max / W_H``.

The split follows the rest of the package:

* :func:`build_hierarchy` (host, numpy, once per graph) coarsens the *graph* by repeated pairwise
  matching and stores fixed index arrays: fine→coarse maps, coarse edge lists and padded
  neighbour tables.
* :func:`setup` (jit) computes the *numbers* from the current slot weights: Galerkin coarse
  operators ``A_{l+1} = Pᵀ A_l P`` for piecewise-constant aggregation ``P`` (coarse edge weight =
  sum of the fine edge weights between two aggregates, coarse ``c`` = sum over the aggregate),
  with ``segment_sum`` over the fixed maps, and the inverse of the coarsest operator.
* :func:`vcycle` (jit) applies one multigrid cycle: a fixed, symmetric positive definite linear
  map ``r ↦ z ≈ M⁻¹ r``, usable as a CG preconditioner; :func:`solve` runs that CG.

Method: unsmoothed (plain) aggregation with double pairwise matching, as in Notay's AGMG
(Notay 2010, "An aggregation-based algebraic multigrid method", ETNA 37), with two departures:
the matching sees only the graph, optionally guided by representative weights (the weights change
every contraction iteration, the graph does not), and the K-cycle (inner *flexible* CG at each
level, a non-linear map) is replaced by a fixed cycle: at each coarse level the coarse cycle is
repeated ``gamma`` times as a stationary iteration (a W-cycle for ``gamma = 2``) and the coarse
correction is over-corrected by ``alpha`` (the usual remedy for plain aggregation, whose
piecewise-constant coarse space underestimates smooth errors' energy). Smoothing is
Jacobi-preconditioned Chebyshev, the same polynomial before and after the coarse correction.

Measured on cotangent Laplacians with ``c = 10⁻³·mean diagonal`` (condition ~10³), CG reaches
10⁻⁸ in 13–26 W-cycle iterations from 2.5k to 1M vertices (22 → 26 on torus grids from 10k to
1M), where the V-cycle's count grows with the number of levels (28 → 44) and Jacobi-CG needs
100–400.

Optionally (``build_hierarchy(..., smooth=True)``, which the contraction takes from
``MULTIGRID_SMOOTH_MIN_VERTICES`` vertices on) the finest level's prolongator is smoothed as in
smoothed aggregation (Vaněk, Mandel & Brezina 1996, "Algebraic multigrid by smoothed
aggregation for second and fourth order elliptic problems", Computing 56): ``P = (I − ω D⁻¹A) T``
over the same aggregates, ``ω = 4 / (3 λ)``, and the level below is the Galerkin product
``Pᵀ A P``, formed in float64 from index arrays fixed on the host (its pattern couples
aggregates up to three fine edges apart: about 17 entries per row where plain aggregation has
6-7). That level is visited once per cycle and not over-corrected; the levels below it stay
plain. The cycle applies ``P`` and ``Pᵀ`` as one product with ``A`` each (``P e = T e −
ω D⁻¹A T e``, ``Pᵀ r = Tᵀ (r − ω A D⁻¹ r)``), so no entry of ``P`` is stored for it. Fewer CG
iterations at a higher cost per cycle: a gain from about 15k vertices on
(docs/benchmarks.md, *Speed*).

Why the cycle is SPD. Write ``μ(B)`` for the spectrum of ``B A`` at a level. The smoother's error
propagation ``S = I − q(D⁻¹A)D⁻¹A`` has eigenvalues in ``(−1, 1)``, since the Chebyshev interval
ends at a Gershgorin bound of ``λ(D⁻¹A)``; ``S`` is A-self-adjoint. The coarsest map is an exact
(slightly shifted) inverse: ``μ ⊂ (0, 1]``. If the level below has ``μ ⊂ (0, 2)``, its
``γ``-fold repetition ``C = (1 − (1 − BA)^γ) A⁻¹`` is SPD, with ``μ ⊂ (0, 1]`` for even ``γ``,
so ``Π = P C Pᵀ A`` is A-self-adjoint with eigenvalues in ``[0, 1]`` and the error propagation
``E = S (I − αΠ) S`` has eigenvalues in ``(1 − α, 1)``: the level's map ``(I − E) A⁻¹`` is SPD
with ``μ ⊂ (0, α)``, inside ``(0, 2)`` for ``α < 2``. (For ``γ = 1`` any ``α > 0`` gives an SPD
map; for odd ``γ`` likewise.) A smoothed finest level is the case ``γ = 1``, ``α = 1`` with the
level below's ``μ ⊂ (0, α)``: ``Π`` has eigenvalues in ``[0, α)``, and the level's ``μ`` lies in
``(0, α)`` as well. In floating point the map is symmetric to rounding.

Usage, for an SPD ``matvec`` of ``diag(c) − L(w)`` over neighbourhoods ``nb``::

    h = build_hierarchy(nb.ring, nb.ring_mask)          # host, once per graph
    levels = setup(h, w, c)                              # jit, whenever w or c change
    x, info = solve(levels, matvec, b, tol=1e-8)         # CG preconditioned by the cycle
    z = vcycle(levels, r)                                # or the cycle alone, as a preconditioner
    z = apply_inverse(levels, r, 2)                      # or two stationary cycles (still SPD)

:func:`jaxskel.contraction.step` uses the last form for each ``P⁻¹`` of its preconditioner.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError
from .io import unique_values
from .laplacian import gather_table, slot_table
from .solve import SolveInfo, spd_solve

#: Matching sweeps per pairwise round: each sweep matches every edge that is the heaviest free
#: edge at both of its ends; a few sweeps make the matching (nearly) maximal on mesh graphs.
MATCH_SWEEPS = 16
#: Pairwise matching rounds per level (two rounds: aggregates of about four nodes, AGMG's choice).
ROUNDS_PER_LEVEL = 2
#: Matching priorities are compared in bins of 2^(1/STRENGTH_BINS) (a quarter octave).
STRENGTH_BINS = 4
#: :func:`build_hierarchy` coarsens until at most this many nodes remain; the coarsest level is
#: solved by a dense inverse, set up once per solve. Two levels above a dense solve of up to 640
#: nodes cost less than three above one of 256: each W-cycle visits the level below the finest
#: twice and the next four times, and at a few hundred nodes a sparse level costs its kernels'
#: overhead rather than its work (a product on 512 nodes took a sixth of one on 10240). On r88 and
#: camel ×4 (decimated to 10k vertices), contraction alone, eight interleaved calls each:
#: 0.80-0.94 s against 0.90-1.03 s and 1.51-1.97 s against 1.81-2.18 s, CG iterations 63 → 62
#: and 150 → 147; the dense set-up grows from about 3 to 6 ms.
COARSEST = 640
#: Largest coarsest level :func:`build_hierarchy` accepts (its inverse is a dense matrix).
COARSEST_MAX = 4096
#: Width of each level's neighbour table: the entries of a node beyond its first TABLE_WIDTH go to
#: an overflow list of (row, neighbour, edge) triples. A mesh graph's degrees are mostly 5-7 but
#: a decimated mesh has a few of 12-16, and a table as wide as the largest degree spent 60% of
#: every product on padding (decimated camel, 10k vertices: mean degree 5.9, table width 16).
TABLE_WIDTH = 8
#: Table width of the levels below a smoothed prolongator, whose operators couple more
#: aggregates: about 17 entries per row on level 1 of the decimated camel (10k vertices).
SMOOTHED_TABLE_WIDTH = 24
#: Lower end of the interval on which :func:`jaxskel.contraction.step` accelerates its cycles by
#: Chebyshev (:func:`apply_inverse`). One W-cycle maps the contraction's ``P`` onto about
#: ``[0.27, 1.48]`` (Lanczos, camel ×4 and the quadruped r88 decimated to 10k vertices), but the
#: outer CG, which sees each approximate ``P⁻¹`` twice, came out best with a lower end below
#: that: total CG iterations of r88 / camel ×4 75 / 188 stationary, 65 / 159 at 0.27, 63 / 150
#: at 0.2, 65 / 151 at 0.15, 69 / 158 at 0.1.
CHEBYSHEV_LOW = 0.2
#: Relative shift added to the coarsest diagonal before inverting it, so that a component with
#: ``c = 0`` (singular Laplacian block) still gives a finite inverse.
COARSEST_SHIFT = 1e-12


class Prolongator(NamedTuple):
    """Index arrays of the finest level's smoothed prolongator ``P = (I − ω D⁻¹A) T`` (``T``
    the aggregates' piecewise-constant one), of ``B = A P`` and of the Galerkin product
    ``Pᵀ B`` (a pytree; :func:`build_hierarchy` with ``smooth=True``). ``K``, ``K_B``, ``T_B``
    and ``T_C`` count entries and product terms, padded when the hierarchy is bucketed; padding
    entries hold zero values and padding terms add into a dropped slot (index ``K``, ``K_B`` or
    ``n_1 + E_1``).

    Attributes
    ----------
    row, col : (K,) int32
        Fine row and aggregate of each entry of ``P``, sorted by (row, col): the aggregates of
        a node and of its neighbours.
    self_entry : (n_0,) int32
        Entry ``(i, agg_i)`` of each node.
    dir_row, dir_edge, dir_entry : (2 E_0',) int32
        Each level-0 edge in both directions: its row ``i``, the edge, and the entry
        ``(i, agg_j)`` of ``P`` that its weight smooths into.
    b_row : (K_B,) int32
        Row of each entry of ``B`` (the pattern of ``A P``).
    b_of_entry : (K,) int32
        Entry of ``B`` that the diagonal term ``d_i P_iJ`` of each entry adds to.
    b_term, b_edge, b_p : (T_B,) int32
        Off-diagonal terms of ``B``: ``B[b_term] −= a[b_edge] · P[b_p]``.
    c_p, c_b, c_target : (T_C,) int32
        Terms of ``Pᵀ B`` with ``I ≤ J``: ``P[c_p] · B[c_b]`` adds to diagonal ``I`` (target
        ``I``) or to level-1 edge ``e`` (target ``n_1 + e``).
    """

    row: jax.Array
    col: jax.Array
    self_entry: jax.Array
    dir_row: jax.Array
    dir_edge: jax.Array
    dir_entry: jax.Array
    b_row: jax.Array
    b_of_entry: jax.Array
    b_term: jax.Array
    b_edge: jax.Array
    b_p: jax.Array
    c_p: jax.Array
    c_b: jax.Array
    c_target: jax.Array


class Hierarchy(NamedTuple):
    """Fixed index arrays of the aggregation hierarchy (a pytree; build with
    :func:`build_hierarchy`). Level 0 is the input graph, level ``L = len(agg)`` the coarsest;
    sizes are the arrays' shapes, so the pytree holds no Python numbers. With ``bucket``, the
    counts below include inert padding: edges ``(0, 0)`` that nothing adds to, and coarse nodes
    that are nobody's aggregate (their own ``agg`` is 0 and they are in no ``members`` row).

    Attributes
    ----------
    slot_edge : (n·R,) int32
        Level-0 edge of each input slot (row-major over ``ring``); ``E_0`` for padded and
        self slots.
    edges : tuple of (E_l, 2) int32, levels 0..L
        Undirected edges ``(u, v)``, ``u < v``, each once: the pattern of each level's
        operator (below a smoothed level wider than the aggregates' graph the matching saw).
    nbr, nbr_edge : tuples of (n_l, R_l) int32, levels 0..L
        Padded neighbour table of each level (its first ``R_l ≤ TABLE_WIDTH`` neighbours per
        node, ``SMOOTHED_TABLE_WIDTH`` below a smoothed level) and the edge of each entry;
        padding points at the row itself with edge ``E_l`` (an appended zero weight).
    over_row, over_nbr, over_edge : tuples of (m_l,) int32, levels 0..L
        The neighbours beyond a node's first ``R_l``, as (node, neighbour, edge) sorted by
        node; padding entries are ``(0, 0, E_l)``.
    agg : tuple of (n_l,) int32, levels 0..L−1
        Aggregate (node of level l+1) of each node.
    members : tuple of (n_{l+1}, m_l) int32, levels 0..L−1
        Nodes of each aggregate, padded with ``n_l`` (an appended zero row).
    edge_coarse : tuple of (E_l,) int32, levels 0..L−1
        Edge of level l+1 each edge adds to; ``E_{l+1}`` when both ends share an aggregate
        (and for every edge of a smoothed level 0, whose product ``smooth`` describes).
    smooth : Prolongator or None
        The finest level's smoothed prolongator (``build_hierarchy(..., smooth=True)``).
    """

    slot_edge: jax.Array
    edges: tuple
    nbr: tuple
    nbr_edge: tuple
    over_row: tuple
    over_nbr: tuple
    over_edge: tuple
    agg: tuple
    members: tuple
    edge_coarse: tuple
    smooth: Prolongator | None = None


class Levels(NamedTuple):
    """Numbers of the hierarchy for one set of weights (from :func:`setup`).

    Attributes
    ----------
    hierarchy : Hierarchy
    weight : tuple of (E_l + 1,) float
        Edge weights of each level, with a trailing 0 for padded table entries.
    diag : tuple of (n_l,) float
        Diagonal ``c + Σ_e w_e`` of each level's operator.
    inv_diag : tuple of (n_l,) float
        ``1 / diag`` where ``diag > 0``, else 0.
    lam : tuple of () float
        Upper bound of the spectrum of ``D⁻¹A`` at each level (Gershgorin, ≤ 2).
    coarse_inverse : (n_L, n_L) float
        Inverse of the coarsest operator, symmetrised.
    table : tuple of laplacian.SlotTable
        Each level's neighbour table (``nbr``) with the weight of each entry (``weight``
        gathered through ``nbr_edge`` once, so that each product with a level's operator
        gathers only the vector), in the chunked layout of its products' loop.
    over : tuple of (m_l,) float
        Weight of each overflow entry (through ``over_edge``).
    """

    hierarchy: Hierarchy
    weight: tuple
    diag: tuple
    inv_diag: tuple
    lam: tuple
    coarse_inverse: jax.Array
    table: tuple
    over: tuple


# --- host: graph coarsening ----------------------------------------------------------------------
def _unique_edges(u: np.ndarray, v: np.ndarray, n: int):
    """Undirected edges of the pairs ``(u, v)``, ``u ≠ v``: ``(E, 2)``, and each pair's edge."""
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    key = lo.astype(np.int64) * n + hi
    uniq, inv = np.unique(key, return_inverse=True)
    return np.stack([uniq // n, uniq % n], axis=1), inv.reshape(-1)


def _pair_round(n: int, edges: np.ndarray, strength: np.ndarray, seed: int) -> np.ndarray:
    """One round of deterministic pairwise aggregation. Returns the representative (n,) int64.

    Heavy-edge matching: an edge's priority is its relative strength ``s_uv / √(s_u s_v)``
    (``s_uv`` the sum of the strengths of the input edges it stands for, ``s_u`` the sum over a
    node's edges), ties broken by a fixed pseudo-random order. Nodes left unmatched join the
    matched neighbour of highest priority; isolated nodes are paired in index order (their coarse
    correction is harmless, and it lets padded rows and collapsed components coarsen away).
    """
    rep = np.arange(n, dtype=np.int64)
    E = len(edges)
    deg = np.bincount(edges.reshape(-1), minlength=n) if E else np.zeros(n, np.int64)
    if E:
        tie = np.random.default_rng(seed).permutation(E)
        d = np.bincount(edges.reshape(-1), weights=np.repeat(strength, 2), minlength=n)
        d = np.where(d > 0, d, 1.0)
        rel = strength / np.sqrt(d[edges[:, 0]] * d[edges[:, 1]])
        # Quantise, so that smoothly varying strengths tie and the random order decides: a
        # strict order along a chain would match only its end in each sweep.
        rel = np.floor(STRENGTH_BINS * np.log2(np.maximum(rel, 1e-300)))
        # Sorts by (rel, tie) and by (u, k) as one int64 key each: the same orders as
        # np.lexsort (both keys are unique), 3-6× faster.
        key = np.empty(E, np.int64)
        key[np.argsort((rel - rel.min()).astype(np.int64) * E + tie)] = np.arange(E)
        u = np.concatenate([edges[:, 0], edges[:, 1]])
        v = np.concatenate([edges[:, 1], edges[:, 0]])
        k = np.concatenate([key, key])
        order = np.argsort(u * E + k)
        u, v, k = u[order], v[order], k[order]
        mate = np.full(n, -1, np.int64)
        for _ in range(MATCH_SWEEPS):
            free = (mate[u] < 0) & (mate[v] < 0)
            if not free.any():
                break
            uf, vf, kf = u[free], v[free], k[free]
            last = np.r_[uf[1:] != uf[:-1], True]  # rows are sorted by key: last is heaviest
            best = np.full(n, -1, np.int64)
            best[uf[last]] = kf[last]
            pick = (best[uf] == kf) & (best[vf] == kf)
            mate[uf[pick]] = vf[pick]
        matched = mate >= 0
        rep[matched] = np.minimum(np.flatnonzero(matched), mate[matched])
        # Leftovers join the heaviest matched neighbour's pair.
        join = (~matched[u]) & matched[v]
        uj, vj = u[join], v[join]
        last = np.r_[uj[1:] != uj[:-1], True]
        rep[uj[last]] = rep[vj[last]]
    iso = np.flatnonzero(deg == 0)
    rep[iso] = iso[(np.arange(len(iso)) // 2) * 2]
    return rep


def _aggregate_pattern(edges: np.ndarray, agg: np.ndarray, nc: int):
    """The edges ``(E_c, 2)`` joining the aggregates ``agg`` (of ``nc``) of ``edges``' ends, and
    each edge's coarse edge (−1 inside an aggregate)."""
    a, b = agg[edges[:, 0]], agg[edges[:, 1]]
    keep = a != b
    coarse, inv = _unique_edges(a[keep], b[keep], nc)
    emap = np.full(len(edges), -1, np.int64)
    emap[keep] = inv
    return coarse, emap


def _coarsen(n: int, edges: np.ndarray, strength: np.ndarray, seed: int):
    """Compose ``ROUNDS_PER_LEVEL`` pairwise rounds: ``agg (n,)``, coarse size, coarse edges,
    their strengths, and each fine edge's coarse edge (−1 inside an aggregate)."""
    agg = np.arange(n, dtype=np.int64)
    emap = np.arange(len(edges), dtype=np.int64)
    nc, ce, cm = n, edges, strength
    for r in range(ROUNDS_PER_LEVEL):
        rep = _pair_round(nc, ce, cm, seed + r)
        uniq, step = np.unique(rep, return_inverse=True)
        nc_new = len(uniq)
        ce_new, emap_step = _aggregate_pattern(ce, step, nc_new)
        keep = emap_step >= 0
        cm_new = np.bincount(emap_step[keep], weights=cm[keep], minlength=len(ce_new))
        ok = emap >= 0
        emap[ok] = emap_step[emap[ok]]
        agg = step[agg]
        nc, ce, cm = nc_new, ce_new, cm_new
        if nc == n:  # nothing to coarsen (cannot happen with n > 1, kept as a guard)
            break
    return agg, nc, ce, cm, emap


def _table(n: int, edges: np.ndarray, dummy: int, width=None, overflow=None,
           cap: int = TABLE_WIDTH):
    """Padded neighbour table ``(n, R)`` and edge index of each entry (padding: own row, dummy),
    and the entries beyond ``cap`` as (row, neighbour, edge) arrays sorted by row.
    ``width`` rounds ``R`` up (``None``: exact); ``overflow`` rounds the overflow count up
    (padding: ``(0, 0, dummy)``)."""
    E = len(edges)
    u = np.concatenate([edges[:, 0], edges[:, 1]])
    v = np.concatenate([edges[:, 1], edges[:, 0]])
    e = np.concatenate([np.arange(E), np.arange(E)])
    order = np.argsort(u, kind="stable")
    u, v, e = u[order], v[order], e[order]
    deg = np.bincount(u, minlength=n)
    R = max(int(deg.max()) if n else 1, 1)
    R = min(R if width is None else width(R), cap)
    start = np.concatenate([[0], np.cumsum(deg)[:-1]])
    pos = np.arange(len(u)) - start[u]
    main = pos < R
    nbr = np.repeat(np.arange(n)[:, None], R, axis=1)
    nbr_edge = np.full((n, R), dummy, np.int64)
    nbr[u[main], pos[main]] = v[main]
    nbr_edge[u[main], pos[main]] = e[main]
    m = int(np.count_nonzero(~main))
    m_pad = m if overflow is None else max(int(overflow(m)), m)
    over = np.zeros((3, m_pad), np.int64)
    over[2] = dummy
    over[:, :m] = u[~main], v[~main], e[~main]
    return nbr, nbr_edge, over


def _members(agg: np.ndarray, nc: int, rows: int, dummy: int, width=None) -> np.ndarray:
    """Fine nodes of each aggregate, ``(rows ≥ nc, m)`` padded with ``dummy``."""
    n = len(agg)
    order = np.argsort(agg, kind="stable")
    size = np.bincount(agg, minlength=nc)
    start = np.concatenate([[0], np.cumsum(size)[:-1]])
    pos = np.arange(n) - start[agg[order]]
    m = max(int(size.max()), 1)
    out = np.full((rows, m if width is None else width(m)), dummy, np.int64)
    out[agg[order], pos] = order
    return out


def _expand(starts: np.ndarray, counts: np.ndarray):
    """For each ``k``, the indices ``starts[k] .. starts[k] + counts[k] − 1``: (owner, index)."""
    owner = np.repeat(np.arange(len(counts)), counts)
    first = np.cumsum(counts) - counts
    return owner, starts[owner] + np.arange(int(counts.sum())) - first[owner]


def _smoothed(n: int, edges: np.ndarray, agg: np.ndarray, nc: int):
    """Host: the patterns of the smoothed prolongator of a level (graph ``edges``, aggregates
    ``agg`` of ``nc`` coarse nodes), of ``B = A P`` and of ``Pᵀ B``: a dict of the
    :class:`Prolongator` arrays (unpadded; ``c_target`` offsets edges by ``nc``) and the coarse
    operator's edges ``(E_1, 2)``."""
    E = len(edges)
    du = np.concatenate([edges[:, 0], edges[:, 1]])
    dv = np.concatenate([edges[:, 1], edges[:, 0]])
    de = np.concatenate([np.arange(E), np.arange(E)])
    own = np.arange(n, dtype=np.int64) * nc + agg
    pk = unique_values(np.concatenate([own, du * nc + agg[dv]]))
    row, col = pk // nc, pk % nc
    plen = np.bincount(row, minlength=n)
    pstart = np.cumsum(plen) - plen
    # B = A P: row i gathers the rows of P of its neighbours (off-diagonal terms) and its own.
    t_dir, t_p = _expand(pstart[dv], plen[dv])
    b_keys = du[t_dir] * nc + col[t_p]
    bk = unique_values(np.concatenate([pk, b_keys]))
    brow, bcol = bk // nc, bk % nc
    blen = np.bincount(brow, minlength=n)
    bstart = np.cumsum(blen) - blen
    # Pᵀ B: entry (i, I) of P meets entry (i, J) of B; the upper triangle I ≤ J only.
    c_p, c_b = _expand(bstart[row], blen[row])
    ci, cj = col[c_p], bcol[c_b]
    upper = ci <= cj
    c_p, c_b, ci, cj = c_p[upper], c_b[upper], ci[upper], cj[upper]
    off = ci < cj
    coarse_edges, inv = _unique_edges(ci[off], cj[off], nc)
    target = ci.copy()
    target[off] = nc + inv
    return dict(row=row, col=col, self_entry=np.searchsorted(pk, own), dir_row=du,
                dir_edge=de, dir_entry=np.searchsorted(pk, du * nc + agg[dv]), b_row=brow,
                b_of_entry=np.searchsorted(bk, pk), b_term=np.searchsorted(bk, b_keys),
                b_edge=de[t_dir], b_p=t_p, c_p=c_p, c_b=c_b, c_target=target), coarse_edges


def build_hierarchy(ring, ring_mask, weights=None, *, coarsest: int = COARSEST,
                    max_levels: int = 12, bucket=None, smooth: bool = False) -> Hierarchy:
    """Host: coarsen the graph of a neighbourhood table into a fixed aggregation hierarchy.

    Parameters
    ----------
    ring : (n, R) int
        Neighbour of each slot (as :class:`jaxskel.laplacian.Neighbourhoods`).
    ring_mask : (n, R) bool
        Valid slots. Rows with no valid slot (isolated or padded vertices) are allowed.
    weights : (n, R) float, optional
        Representative slot weights (for instance the cotangent weights of the input shape) to
        guide the matching towards strongly coupled pairs; the hierarchy then still serves any
        later weights on the same graph. Default: the graph alone (every edge counts as 1).
    coarsest : int
        Coarsen until at most this many nodes remain (the coarsest level is inverted densely).
    max_levels : int
        Upper bound on the number of coarsening steps.
    bucket : callable, optional
        ``int -> int`` rounding up a size (for instance
        :func:`jaxskel.contraction.size_bucket`). When given, coarse node and edge counts are
        padded to buckets, table widths to multiples of 4, and the number of levels depends on
        ``n`` alone where the coarsening allows (``⌈log₄(n / coarsest)⌉``), so that meshes of
        similar size share one compilation. Padded coarse nodes and edges are inert (no members,
        zero weights); the cycle on the input's rows is unchanged.
    smooth : bool
        Smooth the finest level's prolongator (:class:`Prolongator`; the levels below keep
        plain aggregation). False: plain aggregation throughout.

    Returns
    -------
    Hierarchy
        Deterministic: the same graph always gives the same arrays.

    Raises
    ------
    InputError
        If the arrays are malformed, or ``max_levels`` stops the coarsening above
        ``COARSEST_MAX`` nodes.

    Examples
    --------
    >>> import numpy as np
    >>> ring = np.array([[1, 0], [0, 2], [1, 2]]); mask = np.array([[1, 0], [1, 1], [1, 0]], bool)
    >>> h = build_hierarchy(ring, mask, coarsest=1)
    >>> [len(a) for a in h.agg], h.edges[0].tolist()
    ([3], [[0, 1], [1, 2]])
    """
    ring = np.asarray(ring)
    ring_mask = np.asarray(ring_mask, bool)
    if ring.ndim != 2 or ring.shape != ring_mask.shape:
        raise InputError(f"multigrid.build_hierarchy: ring {ring.shape} and ring_mask "
                         f"{ring_mask.shape} must be two arrays of the same (n, R) shape.")
    n, R = ring.shape
    if n == 0:
        raise InputError("multigrid.build_hierarchy: the graph has no vertices.")
    if coarsest < 1 or max_levels < 0:
        raise InputError("multigrid.build_hierarchy: coarsest must be >= 1 and max_levels >= 0.")
    rows = np.repeat(np.arange(n, dtype=np.int64), R)
    cols = ring.reshape(-1).astype(np.int64)
    ok = ring_mask.reshape(-1) & (cols != rows)
    if np.any(ok & ((cols < 0) | (cols >= n))):
        raise InputError("multigrid.build_hierarchy: ring holds indices outside [0, n); pad "
                         "unused slots with the row's own index and mask them out.")
    edges, inv = _unique_edges(rows[ok], cols[ok], n)
    slot_edge = np.full(n * R, len(edges), np.int64)
    slot_edge[ok] = inv

    if weights is None:
        strength = np.ones(len(edges))
    else:
        sw = np.asarray(weights, np.float64)
        if sw.shape != ring.shape or not np.all(np.isfinite(sw[ring_mask])):
            raise InputError(f"multigrid.build_hierarchy: weights {sw.shape} must be finite and "
                             f"shaped like ring {ring.shape}, or None to coarsen by graph alone.")
        strength = 0.5 * np.bincount(slot_edge[ok], weights=np.maximum(sw.reshape(-1)[ok], 0.0),
                                     minlength=len(edges))
    sizes, all_edges, aggs, emaps = [n], [edges], [], []
    min_levels = 0
    if bucket is not None and n > coarsest:
        min_levels = int(np.ceil(np.log(n / coarsest) / np.log(4.0)))
    nl, el = n, edges
    while (nl > coarsest or len(aggs) < min_levels) and len(aggs) < max_levels:
        agg, nc, ce, strength, emap = _coarsen(nl, el, strength, seed=len(aggs))
        if nc == nl:
            break
        aggs.append(agg)
        emaps.append(emap)
        sizes.append(nc)
        all_edges.append(ce)
        nl, el = nc, ce
    if nl > COARSEST_MAX:
        raise InputError(f"multigrid.build_hierarchy: {len(aggs)} levels leave {nl} nodes, more "
                         f"than the coarsest dense solve allows ({COARSEST_MAX}); raise "
                         "max_levels or lower coarsest.")
    prolong = None
    if smooth and aggs:
        # The operators below the smoothed level are wider than the aggregates' graphs: level 1
        # couples aggregates up to three fine edges apart, and each plain level below couples
        # the aggregates of its operator's pattern. The matching above still saw the
        # aggregates' graphs.
        prolong, pattern = _smoothed(n, edges, aggs[0], sizes[1])
        all_edges, emaps = [edges, pattern], [np.full(len(edges), -1, np.int64)]
        for lvl in range(1, len(aggs)):
            pattern, emap = _aggregate_pattern(pattern, aggs[lvl], sizes[lvl + 1])
            all_edges.append(pattern)
            emaps.append(emap)
    return _package(slot_edge, sizes, all_edges, aggs, emaps, bucket, prolong)


def _round_up(step: int):
    def up(k: int) -> int:
        return -(-k // step) * step

    return up


def _package(slot_edge, sizes, all_edges, aggs, emaps, bucket, prolong=None) -> Hierarchy:
    """The :class:`Hierarchy` arrays, padded to ``bucket`` sizes when given."""
    n_lev = len(sizes)
    if bucket is None:
        n_pad = list(sizes)
        widths = [None] * n_lev
        e_pad = [len(e) for e in all_edges]
    else:
        # Node counts to buckets; table widths to multiples of 4 (input level, like the
        # contraction's ring) or 8; edge counts to their bound n·width/2, so that every shape
        # follows from the padded node counts and widths.
        n_pad = [sizes[0]] + [max(int(bucket(k)), k) for k in sizes[1:]]
        widths = [_round_up(4)] + [_round_up(8)] * (n_lev - 1)
        degree = [np.bincount(e.reshape(-1), minlength=k) for e, k in zip(all_edges, sizes,
                                                                          strict=True)]
        e_pad = [n_pad[i] * widths[i](max(int(d.max()) if len(d) else 1, 1)) // 2
                 for i, d in enumerate(degree)]

    def i32(a):  # numpy: the kernel's call moves it to the device
        return np.asarray(a, np.int32)

    def pad_rows(a, rows, value):
        out = np.full((rows,) + a.shape[1:], value, np.int64)
        out[: len(a)] = a
        return out

    caps = [TABLE_WIDTH] + [TABLE_WIDTH if prolong is None else SMOOTHED_TABLE_WIDTH] * (n_lev - 1)
    tables = [_table(n_pad[i], e, e_pad[i], widths[i], None if bucket is None else
                     lambda m: bucket(max(m, 1)), caps[i]) for i, e in enumerate(all_edges)]
    # Padded nodes of a level join coarse node 0 (they hold zeros, and are left out of members).
    agg = [pad_rows(a, n_pad[i], 0) for i, a in enumerate(aggs)]
    members = [_members(a, sizes[i + 1], n_pad[i + 1], n_pad[i], widths[i + 1])
               for i, a in enumerate(aggs)]
    coarse = [pad_rows(np.where(m >= 0, m, e_pad[i + 1]), e_pad[i], e_pad[i + 1])
              for i, m in enumerate(emaps)]
    return Hierarchy(
        slot_edge=i32(np.where(slot_edge < len(all_edges[0]), slot_edge, e_pad[0])),
        edges=tuple(i32(pad_rows(e.reshape(-1, 2), e_pad[i], 0))
                    for i, e in enumerate(all_edges)),
        nbr=tuple(i32(t[0]) for t in tables),
        nbr_edge=tuple(i32(t[1]) for t in tables),
        over_row=tuple(i32(t[2][0]) for t in tables),
        over_nbr=tuple(i32(t[2][1]) for t in tables),
        over_edge=tuple(i32(t[2][2]) for t in tables),
        agg=tuple(i32(a) for a in agg),
        members=tuple(i32(m) for m in members),
        edge_coarse=tuple(i32(c) for c in coarse),
        smooth=None if prolong is None else _package_prolongator(prolong, sizes, n_pad, e_pad,
                                                                 bucket),
    )


def _package_prolongator(s: dict, sizes, n_pad, e_pad, bucket) -> Prolongator:
    """:class:`Prolongator` of :func:`_smoothed`'s arrays, padded to ``bucket`` sizes when given
    (padding entries on the last row)."""
    up = (lambda k: k) if bucket is None else (lambda k: max(int(bucket(max(k, 1))), k))
    k, k_b = len(s["row"]), len(s["b_row"])
    kp, kbp = up(k), up(k_b)
    drop_c = n_pad[1] + e_pad[1]

    def pad(a, size, fill):
        out = np.full(size, fill, np.int64)
        out[: len(a)] = a
        return np.asarray(out, np.int32)

    target = np.where(s["c_target"] < sizes[1], s["c_target"],
                      s["c_target"] - sizes[1] + n_pad[1])
    # Directed edges: both directions of level 0's padded edge list, a size set by the padded
    # node count and table width; the other counts are bucketed.
    n_dir = 2 * e_pad[0] if bucket is not None else len(s["dir_row"])
    n_b, n_c = up(len(s["b_term"])), up(len(s["c_p"]))
    return Prolongator(
        row=pad(s["row"], kp, n_pad[0] - 1), col=pad(s["col"], kp, 0),
        self_entry=pad(s["self_entry"], n_pad[0], kp),
        dir_row=pad(s["dir_row"], n_dir, 0), dir_edge=pad(s["dir_edge"], n_dir, e_pad[0]),
        dir_entry=pad(s["dir_entry"], n_dir, kp), b_row=pad(s["b_row"], kbp, n_pad[0] - 1),
        b_of_entry=pad(s["b_of_entry"], kp, kbp), b_term=pad(s["b_term"], n_b, kbp),
        b_edge=pad(s["b_edge"], n_b, e_pad[0]), b_p=pad(s["b_p"], n_b, 0),
        c_p=pad(s["c_p"], n_c, 0), c_b=pad(s["c_b"], n_c, 0), c_target=pad(target, n_c, drop_c))


def _sweep_inverse(a: jax.Array) -> jax.Array:
    """Inverse of a small SPD matrix by Gauss–Jordan sweeps without pivoting (stable for SPD:
    every pivot is a diagonal entry of a Schur complement, hence positive)."""
    n = a.shape[0]
    idx = jnp.arange(n)

    def sweep(k, a):
        col = a[:, k]
        d = col[k]
        e = idx == k
        scaled = jnp.where(e, -1.0, col) / d
        a = jnp.where(e[:, None] | e[None, :], 0.0, a - jnp.outer(col, col) / d)
        return (a + jnp.where(e[None, :], scaled[:, None], 0.0)
                + jnp.where(e[:, None] & ~e[None, :], scaled[None, :], 0.0))

    return -jax.lax.fori_loop(0, n, sweep, a)


def _spd_inverse(a: jax.Array, base: int = 32) -> jax.Array:
    """Inverse of an SPD matrix by recursive 2×2 blocking (Schur complements), sweeps on blocks
    of at most ``base`` rows.

    The work is matrix products, which XLA runs itself; LAPACK's Cholesky (``jnp.linalg``) goes
    through the host BLAS, whose threads stall when the cores are shared (measured 130–180 ms for
    a 256×256 factorisation on a loaded two-core machine, against 2 ms here).
    """
    n = a.shape[0]
    if n <= base:
        return _sweep_inverse(a)
    m = n // 2
    a11, a12, a22 = a[:m, :m], a[:m, m:], a[m:, m:]
    i11 = _spd_inverse(a11, base)
    x = i11 @ a12
    i22 = _spd_inverse(a22 - a12.T @ x, base)
    y = x @ i22
    return jnp.block([[i11 + y @ x.T, -y], [-y.T, i22]])


# --- jit: numbers --------------------------------------------------------------------------------
def setup(h: Hierarchy, w: jax.Array, c: jax.Array) -> Levels:
    """Galerkin coarse operators of ``M = diag(c) + Lap_w`` for the current weights.

    Parameters
    ----------
    h : Hierarchy
    w : (n, R) float
        Slot weights, ``≥ 0``, zero on padded slots: ``M x = c·x − L x`` with ``L`` as in
        :func:`jaxskel.laplacian.apply`. The edge ``{i, j}`` gets ``½ (w_ij + w_ji)``, summed
        over the slots that name it: the symmetric part of ``−L``'s off-diagonal (exact for mesh
        graphs, whose two slots of an edge carry the same weight).
    c : (n,) float
        Diagonal mass, ``≥ 0`` (``> 0`` on every connected component for ``M`` to be
        definite).

    Returns
    -------
    Levels

    Examples
    --------
    >>> import jax.numpy as jnp, numpy as np
    >>> ring = np.array([[1], [0]]); h = build_hierarchy(ring, np.ones((2, 1), bool))
    >>> lv = setup(h, jnp.ones((2, 1)), jnp.ones(2))
    >>> np.round(np.asarray(lv.coarse_inverse) * 3, 6).tolist()
    [[2.0, 1.0], [1.0, 2.0]]
    """
    dtype = jnp.result_type(w.dtype, c.dtype, jnp.float32)
    # The smoothed Galerkin product sums terms of both signs, which cancel down to the mass
    # (c ≈ 10⁻⁵ of the diagonal in late contraction iterations): it runs in float64, and the
    # levels are cast to the cycle's type at the end.
    work = jnp.float64 if h.smooth is not None else dtype
    n_lev = len(h.edges)
    a = 0.5 * jax.ops.segment_sum(w.reshape(-1).astype(work), h.slot_edge,
                                  num_segments=h.edges[0].shape[0] + 1)[:-1]
    cl = c.astype(work)
    weights, diags, invs, lams, tables, overs = [], [], [], [], [], []
    for lvl in range(n_lev):
        a_ext = jnp.concatenate([a, jnp.zeros((1,), work)])
        tab = a_ext[h.nbr_edge[lvl]]
        over = a_ext[h.over_edge[lvl]]
        tables.append(slot_table(tab.astype(dtype), h.nbr[lvl]))
        overs.append(over)
        deg = jnp.sum(tab, axis=1) + _overflow_sum(h, lvl, over)
        d = cl + deg
        ok = d > 0
        inv = jnp.where(ok, 1.0 / jnp.where(ok, d, 1.0), 0.0)
        weights.append(a_ext)
        diags.append(d)
        invs.append(inv)
        # ρ(D⁻¹A) ≤ ‖D⁻¹A‖_∞ = 1 + max_i Σ_j |w_ij| / d_i, ≤ 2 for the non-negative weights of
        # a plain hierarchy; the Galerkin product of a smoothed one has weights of both signs.
        if h.smooth is not None:
            deg = jnp.sum(jnp.abs(tab), axis=1) + _overflow_sum(h, lvl, jnp.abs(over))
        lams.append(1.0 + jnp.max(deg * inv))
        if lvl + 1 < n_lev:
            n1, ne = h.nbr[lvl + 1].shape[0], h.edges[lvl + 1].shape[0]
            if lvl == 0 and h.smooth is not None:
                a, cl = _smoothed_galerkin(h.smooth, a_ext, d, inv, _omega(lams[0]), n1,
                                           h.edges[1])
            else:
                a = jax.ops.segment_sum(a, h.edge_coarse[lvl], num_segments=ne + 1)[:-1]
                cl = jax.ops.segment_sum(cl, h.agg[lvl], num_segments=n1)
    # Coarsest: dense, shifted slightly so that a singular block (c = 0) stays invertible.
    d = diags[-1]
    e = h.edges[-1]
    scale = jnp.max(d)
    dd = jnp.where(d > 0, d, jnp.where(scale > 0, scale, 1.0)) + COARSEST_SHIFT * scale
    dense = jnp.diag(dd)
    we = weights[-1][:-1]
    dense = dense.at[e[:, 0], e[:, 1]].add(-we).at[e[:, 1], e[:, 0]].add(-we)
    inv_c = _spd_inverse(dense.astype(dtype))
    inv_c = 0.5 * (inv_c + inv_c.T)

    def cast(xs):
        return tuple(x.astype(dtype) for x in xs)

    return Levels(h, cast(weights), cast(diags), cast(invs), cast(lams), inv_c, tuple(tables),
                  cast(overs))


def _omega(lam):
    """Damping of the smoothed prolongator: ``4 / (3 λ)`` for ``λ`` a bound of ``ρ(D⁻¹A)``,
    the usual choice of smoothed aggregation (Vaněk, Mandel & Brezina 1996)."""
    return 4.0 / (3.0 * lam)


def _smoothed_galerkin(s: Prolongator, a_ext, d, inv_diag, omega, n1: int, edges1):
    """The level-1 operator ``Pᵀ A P`` for ``P = (I − ω D⁻¹A) T``, the level-0 weights
    ``a_ext`` (E_0 + 1,) and diagonal ``d`` (n_0,): as edge weights (minus its off-diagonal,
    E_1,) and row sums (n_1,), the form the plain levels below take."""
    k, k_b = s.row.shape[0], s.b_row.shape[0]
    # P_iJ = (1 − ω)[agg_i = J] + ω Σ_{j ~ i, agg_j = J} a_ij / d_i.
    p = jax.ops.segment_sum(omega * a_ext[s.dir_edge] * inv_diag[s.dir_row], s.dir_entry,
                            num_segments=k + 1)
    p = p.at[s.self_entry].add(1.0 - omega)[:-1]
    # B = A P: d_i P_iJ − Σ_{j ~ i} a_ij P_jJ.
    b = jax.ops.segment_sum(jnp.concatenate([d[s.row] * p, -a_ext[s.b_edge] * p[s.b_p]]),
                            jnp.concatenate([s.b_of_entry, s.b_term]), num_segments=k_b + 1)
    ne = edges1.shape[0]
    pab = jax.ops.segment_sum(p[s.c_p] * b[s.c_b], s.c_target, num_segments=n1 + ne + 1)
    a1 = -pab[n1:n1 + ne]
    rowsum = pab[:n1] - jax.ops.segment_sum(jnp.concatenate([a1, a1]),
                                            jnp.concatenate([edges1[:, 0], edges1[:, 1]]),
                                            num_segments=n1)
    return a1, rowsum


# --- jit: the cycle ------------------------------------------------------------------------------
def _overflow_sum(h: Hierarchy, lvl: int, values: jax.Array) -> jax.Array:
    """Per node of level ``lvl``, the sum of its overflow entries' ``values`` (m_l, ...)."""
    return jax.ops.segment_sum(values, h.over_row[lvl], num_segments=h.nbr[lvl].shape[0],
                               indices_are_sorted=True)


def level_matvec(levels: Levels, lvl: int, x: jax.Array) -> jax.Array:
    """``A_l x`` for ``x`` (n_l, d): gathers over the table, a sorted segment sum over the
    overflow."""
    h = levels.hierarchy
    off = gather_table(levels.table[lvl], x) + _overflow_sum(
        h, lvl, levels.over[lvl][:, None] * x[h.over_nbr[lvl]])
    return levels.diag[lvl][:, None] * x - off


def _chebyshev_steps(degree: int, lo, hi):
    """The three-term Chebyshev recurrence on ``[lo, hi]`` (Saad, *Iterative Methods*,
    Alg. 12.1): ``θ``, the first step's divisor, and ``(old_k, new_k)`` of the ``degree − 1``
    later steps ``dx ← old_k·dx + new_k·B(res)``. ``lo``, ``hi`` may be traced."""
    theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
    sigma = theta / delta
    rho = 1.0 / sigma
    steps = []
    for _ in range(degree - 1):
        rho_new = 1.0 / (2.0 * sigma - rho)
        steps.append((rho_new * rho, 2.0 * rho_new / delta))
        rho = rho_new
    return theta, steps


def _chebyshev(levels: Levels, lvl: int, r: jax.Array, degree: int, ratio: float,
               residual: bool = True):
    """Jacobi–Chebyshev smoothing from zero (:func:`_chebyshev_steps` with ``B = D⁻¹``) on
    ``[λ/ratio, λ]``: returns ``x = q(D⁻¹A) D⁻¹ r`` and, if ``residual``, ``r − A x`` (else
    None; it costs one more product)."""
    hi = levels.lam[lvl]
    theta, steps = _chebyshev_steps(degree, hi / ratio, hi)
    inv = levels.inv_diag[lvl][:, None]
    dx = inv * r / theta
    x = dx
    res = r
    for old, new in steps:
        res = res - level_matvec(levels, lvl, dx)
        dx = old * dx + new * inv * res
        x = x + dx
    return x, (res - level_matvec(levels, lvl, dx) if residual else None)


def _cycle(levels: Levels, lvl: int, r: jax.Array, degree: int, ratio: float, gamma: int,
           alpha: float) -> jax.Array:
    h = levels.hierarchy
    if lvl == len(h.agg):
        return levels.coarse_inverse @ r
    x, res = _chebyshev(levels, lvl, r, degree, ratio)
    smoothed = lvl == 0 and h.smooth is not None
    if smoothed:  # Pᵀ = Tᵀ (I − ω A D⁻¹): one more product, then the aggregates' sums
        omega = _omega(levels.lam[0])
        res = res - omega * level_matvec(levels, 0, levels.inv_diag[0][:, None] * res)
    # Restriction Tᵀ: sum over each aggregate. Padded coarse nodes' rows of the operator are
    # zero, so the residual is zero there and their join to node 0 adds nothing.
    rc = jax.ops.segment_sum(res, h.agg[lvl], num_segments=h.nbr[lvl + 1].shape[0])
    # A smoothed level is visited once (a V-cycle there) and not over-corrected: its coarse
    # space already holds the smooth errors' energy that plain aggregation underestimates.
    if gamma == 1 or smoothed or lvl + 1 == len(h.agg):
        ec = _cycle(levels, lvl + 1, rc, degree, ratio, gamma, alpha)
    else:
        # Stationary repetitions from zero; one loop body keeps the trace linear in the depth
        # (the first product with e = 0 is wasted, on a level four times smaller).
        def again(_, e):
            return e + _cycle(levels, lvl + 1, rc - level_matvec(levels, lvl + 1, e), degree,
                              ratio, gamma, alpha)
        ec = jax.lax.fori_loop(0, gamma, again, jnp.zeros_like(rc))
    e = ec[h.agg[lvl]]
    if smoothed:  # P = (I − ω D⁻¹A) T
        x = x + e - omega * levels.inv_diag[0][:, None] * level_matvec(levels, 0, e)
    else:
        x = x + alpha * e
    res = r - level_matvec(levels, lvl, x)
    dx, _ = _chebyshev(levels, lvl, res, degree, ratio, residual=False)
    return x + dx


def vcycle(levels: Levels, r: jax.Array, *, degree: int = 2, ratio: float = 4.0, gamma: int = 2,
           alpha: float = 1.5) -> jax.Array:
    """One multigrid cycle ``z = B r``, a fixed SPD approximation of ``M⁻¹`` (a W-cycle by default;
    the name follows common usage).

    Parameters
    ----------
    levels : Levels
        From :func:`setup`.
    r : (n, d) or (n,) float
        Right-hand sides (columns are independent).
    degree : int
        Chebyshev smoothing steps before and after each coarse correction.
    ratio : float
        The smoother targets ``[λ/ratio, λ]`` of ``D⁻¹A``.
    gamma : int
        Coarse-level repetitions (1: V-cycle, 2: W-cycle), as a fixed stationary iteration.
    alpha : float
        Over-correction of the coarse correction, in ``(0, 2)``.

    Returns
    -------
    (n, d) or (n,) float

    Examples
    --------
    >>> import jax.numpy as jnp, numpy as np
    >>> ring = np.array([[1], [0]]); h = build_hierarchy(ring, np.ones((2, 1), bool))
    >>> lv = setup(h, jnp.ones((2, 1)), jnp.ones(2))
    >>> np.round(np.asarray(vcycle(lv, jnp.array([3.0, 0.0]))), 6).tolist()
    [2.0, 1.0]
    """
    if degree < 1 or gamma < 1:
        raise ValueError("multigrid.vcycle: degree and gamma must be >= 1.")
    if isinstance(alpha, (int, float)) and not 0.0 < alpha < 2.0:
        raise ValueError(f"multigrid.vcycle: alpha must lie in (0, 2), got {alpha}.")
    vec = r.ndim == 1
    z = _cycle(levels, 0, r[:, None] if vec else r, degree, ratio, gamma, alpha)
    return z[:, 0] if vec else z


def apply_inverse(levels: Levels, r: jax.Array, cycles: int = 1, *, low: float | None = None,
                  **cycle) -> jax.Array:
    """``cycles`` multigrid iterations on ``M z = r`` from zero, stationary or
    Chebyshev-accelerated: a fixed SPD approximation of ``M⁻¹`` (``cycles = 1`` is
    :func:`vcycle` itself).

    Write ``μ`` for the spectrum of ``BM`` (``B`` one cycle). The iterations give
    ``(1 − ρ(BM)) M⁻¹`` for a polynomial ``ρ`` of degree ``cycles`` with ``ρ(0) = 1``:

    * stationary (``low=None``): ``ρ(μ) = (1 − μ)^k``, SPD with an error that shrinks in the
      energy norm with each cycle when ``μ ⊂ (0, 2)``;
    * Chebyshev (``low`` given): ``ρ`` is the scaled Chebyshev polynomial of ``[low, hi]``,
      ``hi`` the bound of ``μ`` (``alpha`` for an even ``gamma``, 1 for ``alpha ≤ 1``; see the
      module notes), the smallest ``max |ρ|`` on that interval (Saad, *Iterative Methods*,
      Alg. 12.1, with the cycle in place of the Jacobi step). ``ρ < 1`` on ``(0, low + hi)``,
      which holds the whole spectrum, so the map is SPD for every ``low > 0``; below ``low``
      it converges as the stationary iteration does.

    Both cost ``cycles`` cycles and ``cycles − 1`` products with ``M``. The stationary bound
    holds for an even ``gamma`` with ``alpha < 2`` and for any ``gamma`` with ``alpha ≤ 1``; a
    V-cycle over-corrected by ``alpha > 1`` can reach ``μ > 2``, where repeating it diverges,
    so that combination is refused for ``cycles > 1``.

    Parameters
    ----------
    levels : Levels
    r : (n, d) or (n,) float
    cycles : int
        ``≥ 1``.
    low : float, optional
        Lower end of the Chebyshev interval, in ``(0, hi)``; None: stationary cycles.
    **cycle
        Options of :func:`vcycle`.

    Returns
    -------
    (n, d) or (n,) float
    """
    if cycles < 1:
        raise ValueError("multigrid.apply_inverse: cycles must be >= 1.")
    gamma, alpha = cycle.get("gamma", 2), cycle.get("alpha", 1.5)
    if cycles > 1 and gamma % 2 == 1 and isinstance(alpha, (int, float)) and alpha > 1.0:
        raise ValueError(f"multigrid.apply_inverse: repeating a cycle with odd gamma={gamma} "
                         f"needs alpha <= 1 (got {alpha}); use an even gamma or one cycle.")
    vec = r.ndim == 1
    r2 = r[:, None] if vec else r
    if cycles == 1:  # (one Chebyshev step is the cycle times a constant, which CG ignores)
        z = vcycle(levels, r2, **cycle)
    else:
        old, new = (c.astype(r2.dtype) for c in _iteration_weights(
            cycles, low, alpha if gamma % 2 == 0 else 1.0))

        # Step k: dx ← old_k·dx + new_k·B(res), z ← z + dx, res ← res − M dx. As a loop:
        # one copy of the cycle to compile. The last step's residual is not needed: the
        # conditional skips its product (two of the contraction's ~32 finest-level products
        # per CG iteration).
        def step(k, s):
            z, dx, res = s
            dx = old[k] * dx + new[k] * vcycle(levels, res, **cycle)
            res = jax.lax.cond(k + 1 < cycles, lambda: res - level_matvec(levels, 0, dx),
                               lambda: res)
            return z + dx, dx, res

        zero = jnp.zeros_like(r2)
        z = jax.lax.fori_loop(0, cycles, step, (zero, zero, r2))[0]
    return z[:, 0] if vec else z


def _iteration_weights(cycles: int, low: float | None, hi) -> tuple[jax.Array, jax.Array]:
    """The coefficients ``old_k``, ``new_k`` (cycles,) of :func:`apply_inverse`'s steps:
    0 and 1 for stationary cycles, :func:`_chebyshev_steps` on ``[low, hi]`` otherwise."""
    if low is None:
        return jnp.zeros(cycles), jnp.ones(cycles)
    if not 0.0 < low < hi:
        raise ValueError(f"multigrid.apply_inverse: low must lie in (0, {hi}), got {low}.")
    theta, steps = _chebyshev_steps(cycles, low, hi)
    return (jnp.asarray([0.0] + [old for old, _ in steps]),
            jnp.asarray([1.0 / theta] + [new for _, new in steps]))


def solve(levels: Levels, matvec, b: jax.Array, x0: jax.Array | None = None, *,
          tol: float = 1e-8, maxiter: int = 100, **cycle) -> tuple[jax.Array, SolveInfo]:
    """CG on ``matvec`` preconditioned by :func:`vcycle` (through :func:`jaxskel.solve.spd_solve`,
    so gradients flow by implicit differentiation).

    Parameters
    ----------
    levels : Levels
        From :func:`setup` for (an approximation of) the operator of ``matvec``.
    matvec : callable
        ``(n, d) -> (n, d)``, symmetric positive definite.
    b : (n, d) float
    x0 : (n, d) float, optional
        Warm start (default zero).
    tol, maxiter : float, int
        Stop when every column's relative residual is below ``tol`` or after ``maxiter`` steps.
    **cycle
        Options of :func:`vcycle`.

    Returns
    -------
    x : (n, d) float
    info : SolveInfo

    Examples
    --------
    >>> import jax.numpy as jnp, numpy as np
    >>> ring = np.array([[1], [0]]); h = build_hierarchy(ring, np.ones((2, 1), bool))
    >>> w, c = jnp.ones((2, 1)), jnp.ones(2)
    >>> lv = setup(h, w, c)
    >>> mv = lambda x: c[:, None] * x + jnp.sum(w, 1)[:, None] * x - x[::-1]
    >>> x, info = solve(lv, mv, jnp.array([[3.0], [0.0]]))
    >>> np.round(np.asarray(x[:, 0]), 6).tolist(), int(info.iterations) <= 2
    ([2.0, 1.0], True)
    """
    x0 = jnp.zeros_like(b) if x0 is None else x0
    return spd_solve(matvec, b, x0, lambda r: vcycle(levels, r, **cycle), tol=tol,
                     maxiter=maxiter)
