"""JIT cotangent Laplacian (seed eq. 1) over fixed padded neighbourhoods, applied matrix-free.

All functions are pure functions of positions and the fixed arrays of a :class:`Neighbourhoods`;
they trace once per shape and stay finite (values and gradients) on degenerate triangles.

Conventions: ``(L x)_i = Σ_k w_ik (x_{ring[i,k]} − x_i)``, so ``L·1 = 0`` and, on a closed mesh
with consistent slots, ``L`` is symmetric negative semi-definite.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import constants as C


class Neighbourhoods(NamedTuple):
    """Fixed arrays the kernels read (a pytree of arrays; build with :func:`from_graph`).

    ring : (n, R) int32, ring_mask : (n, R) bool, faces : (T, 3) int32 (the triangles whose
    angles give the weights), corner : (n, R, P) int32, ring_bias : (n, R) float,
    vertex_mask : (n,) bool (False on rows added to pad ``n`` to a size bucket),
    reverse : (n, R) int32.

    ``corner[i, k, p] = 3t + c`` names the corner of triangle ``t`` that lies opposite slot
    ``(i, k)``'s edge (the ``p``-th such triangle): the corner at ``faces[t, (c + 2) % 3]``,
    facing the edge from ``faces[t, c]`` to ``faces[t, (c + 1) % 3]``. Unused entries hold
    ``3T``.

    The slots are symmetric (``j`` is in ``i``'s ring exactly when ``i`` is in ``j``'s), and
    ``reverse[i, k] = j·R + k′`` is the flat index of the slot ``(j, k′)`` of ``j = ring[i,
    k]`` that names ``i``; ``n·R`` on unused slots. It turns ``Lᵀ`` into gathers over the same
    table (:func:`apply_transpose`).
    """

    ring: jax.Array
    ring_mask: jax.Array
    faces: jax.Array
    corner: jax.Array
    ring_bias: jax.Array
    vertex_mask: jax.Array
    reverse: jax.Array


def from_graph(graph, n_pad: int | None = None, r_pad: int | None = None,
               p_pad: int | None = None, f_pad: int | None = None) -> Neighbourhoods:
    """Host: the kernel arrays of a :class:`~jaxskel.meshgraph.MeshGraph`, padded to
    ``n_pad`` rows, ``r_pad`` slots, ``p_pad`` opposite corners per slot and ``f_pad`` faces.

    Padding rows (``n ≤ i < n_pad``) and slots are masked out and point at their own row;
    padding faces are the degenerate ``(0, 0, 0)``, which no slot names.
    The arrays are numpy's: the kernel's call moves them to the device (a copy, where a
    ``jnp.asarray`` in a fresh process compiles one small program per array).
    """
    n, R = graph.ring.shape
    n_pad = n if n_pad is None else n_pad
    r_pad = R if r_pad is None else r_pad
    P = graph.corner.shape[2] if p_pad is None else p_pad
    nf = len(graph.faces)
    f_pad = nf if f_pad is None else f_pad
    ring = np.repeat(np.arange(n_pad, dtype=np.int32)[:, None], r_pad, axis=1)
    ring[:n, :R] = graph.ring
    ring_mask = np.zeros((n_pad, r_pad), bool)
    ring_mask[:n, :R] = graph.ring_mask
    faces = np.zeros((f_pad, 3), np.int32)
    faces[:nf] = graph.faces
    c = graph.corner
    corner = np.full((n_pad, r_pad, P), 3 * f_pad, np.int32)
    corner[:n, :R, : c.shape[2]] = np.where(c < 3 * nf, c, 3 * f_pad)
    bias = np.zeros((n_pad, r_pad))
    bias[:n, :R] = graph.ring_bias
    vmask = np.zeros(n_pad, bool)
    vmask[:n] = True
    return Neighbourhoods(ring, ring_mask, faces, corner, bias, vmask,
                          _reverse_slots(ring, ring_mask))


def _reverse_slots(ring: np.ndarray, ring_mask: np.ndarray) -> np.ndarray:
    """Host: :attr:`Neighbourhoods.reverse` of a padded table (n, R)."""
    n, R = ring.shape
    i, k = np.nonzero(ring_mask)
    j = ring[i, k].astype(np.int64)
    # Slot (i, k) names the edge i → j; its reverse is the slot of j → i. Sorting both
    # directions by (row, neighbour) pairs them up.
    fwd = np.argsort(i * n + j, kind="stable")
    back = np.argsort(j * n + i, kind="stable")
    if not np.array_equal((i * n + j)[fwd], (j * n + i)[back]):
        raise ValueError("laplacian.from_graph: the ring is not symmetric (some j in i's ring "
                         "without i in j's); build it with meshgraph.neighbourhoods.")
    reverse = np.full((n, R), n * R, np.int32)
    reverse[i[back], k[back]] = (i * R + k)[fwd]
    return reverse


def _safe_norm(v: jax.Array, axis: int = -1) -> jax.Array:
    """‖v‖ with a finite gradient at 0 (jax-md's safe_mask idea)."""
    sq = jnp.sum(v * v, axis=axis)
    safe = jnp.where(sq > C.TINY, sq, 1.0)
    return jnp.where(sq > C.TINY, jnp.sqrt(safe), 0.0)


def _floor(dtype) -> float:
    """A denominator floor for ``dtype``: ``TINY``, or more where ``1/TINY²`` (a cotangent's
    gradient on a face whose vertices coincide) would overflow (float32: 2.3e-13)."""
    return max(C.TINY, float(jnp.finfo(dtype).tiny) ** (1 / 3))


def _corners(x: jax.Array, nb: Neighbourhoods):
    """Edge vectors at every face corner, ``(o→a, o→b)`` for the corner at ``o`` facing the
    edge from ``a`` to ``b`` (the order of :attr:`Neighbourhoods.corner`), each (T, 3, 3)."""
    p = x[nb.faces]
    o = p[:, (2, 0, 1)]
    return p - o, p[:, (1, 2, 0)] - o


def _read_flat(values: jax.Array, index: jax.Array) -> jax.Array:
    """``values`` flattened, read at the flat ``index``; an index one past the end reads 0."""
    return jnp.concatenate([values.reshape(-1), jnp.zeros((1,), values.dtype)])[index]


def _per_slot(values: jax.Array, nb: Neighbourhoods) -> jax.Array:
    """Per-corner ``values`` (T, 3) read at each slot's corners: (n, R, P), 0 on unused ones."""
    return _read_flat(values, nb.corner)


def cotangent_weights(x: jax.Array, nb: Neighbourhoods) -> jax.Array:
    """Slot weights ``w_ik = Σ_p cot∠(i o_p j) + bias`` (seed eq. 1).

    Parameters
    ----------
    x : (n, 3) float
        Current positions.
    nb : Neighbourhoods

    Returns
    -------
    (n, R) float
        Zero on padded slots.

    Notes
    -----
    Departs from the seed: instead of collapsing zero-area faces to a point, cotangents are
    computed as ``a·b / max(‖a×b‖, ε‖a‖‖b‖)`` and clipped to ``±COT_MAX``. A collapsing face then
    ties its edge with a large but finite weight, and gradients stay finite. Each corner's
    cotangent is computed once per face and read by the slots that name it: computed per slot
    (each face twice over, and every padded slot of the widest row), it took 16-20 ms at 10k
    vertices against 3-4 ms.
    """
    a, b = _corners(x, nb)
    dot = jnp.sum(a * b, axis=-1)
    cross = _safe_norm(jnp.cross(a, b))
    scale = _safe_norm(a) * _safe_norm(b)
    denom = jnp.maximum(cross, scale / C.COT_MAX) + _floor(x.dtype)
    cot = jnp.clip(dot / denom, -C.COT_MAX, C.COT_MAX)
    w = jnp.clip(jnp.sum(_per_slot(cot, nb), axis=-1), C.W_MIN, C.W_MAX) + nb.ring_bias
    return jnp.where(nb.ring_mask, w, 0.0)


def one_ring_areas(x: jax.Array, nb: Neighbourhoods) -> jax.Array:
    """(n,) area of the triangles around each vertex (each counted once)."""
    p = x[nb.faces]
    area = 0.5 * _safe_norm(jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    # Each triangle (i, j, o) is seen from two slots of row i: (i→j, o) and (i→o, j).
    return 0.5 * jnp.sum(_per_slot(jnp.repeat(area[:, None], 3, axis=1), nb), axis=(1, 2))


class SlotTable(NamedTuple):
    """A neighbour table laid out for :func:`gather_table`'s loop (a pytree; build with
    :func:`slot_table`): ``table`` (trips, chunk, n) float and ``index`` (trips, chunk, n) int,
    slot-major, padded with zero weights to ``trips · chunk`` slots.

    Built once outside the loops that apply it: XLA's CPU backend does not hoist the transpose
    out of nested while loops, and the multigrid cycles redid it in every product (at 10k
    vertices about thirty transposes of an (n, 8) table and its indices per CG iteration,
    22 µs each)."""

    table: jax.Array
    index: jax.Array


def slot_table(table: jax.Array, index: jax.Array) -> SlotTable:
    """:class:`SlotTable` of ``table`` (n, R) float and ``index`` (n, R) int: chunks of
    ``GATHER_CHUNK`` slots, at least two trips (so that XLA keeps the loop)."""
    table, index = jnp.asarray(table), jnp.asarray(index)
    n, R = table.shape
    chunk = min(C.GATHER_CHUNK, max(1, (R + 1) // 2))
    trips = max(2, -(-R // chunk))
    pad = trips * chunk - R
    return SlotTable(jnp.pad(table, ((0, 0), (0, pad))).T.reshape(trips, chunk, n),
                     jnp.pad(index, ((0, 0), (0, pad))).T.reshape(trips, chunk, n))


def gather_table(st: SlotTable, x: jax.Array) -> jax.Array:
    """``Σ_r table[:, r] · x[index[:, r]]`` (n, d) for a :class:`SlotTable`, reading ``x``
    (m, d) from memory: a loop over the chunks, one gather per slot fused with its
    multiply-add."""
    trips, chunk, n = st.table.shape

    def body(c, acc):
        tc, ic = st.table[c], st.index[c]
        for s in range(chunk):
            acc = acc + tc[s][:, None] * x[ic[s]]
        return acc

    return jax.lax.fori_loop(0, trips, body,
                             jnp.zeros((n,) + x.shape[1:], jnp.result_type(st.table, x)))


def gather_sum(table: jax.Array, index: jax.Array, x: jax.Array,
               materialise: bool = True, about: jax.Array | None = None) -> jax.Array:
    """``Σ_r table[:, r] · x[index[:, r]]``, one gather per slot fused with its multiply-add;
    with ``about``, ``Σ_r table[:, r] · (x[index[:, r]] − about)``.

    On XLA's CPU backend this is 2-3× faster than one (n, R, d) gather contracted by
    ``einsum``, which materialises the gathered block and runs a batched product of tiny
    matrices (n = 8192, R = 12, d = 3: 0.19 against 0.61 ms).

    Parameters
    ----------
    table : (n, R) float
        Slot weights (zero on unused slots).
    index : (n, R) int
        Row of ``x`` each slot reads.
    x : (m, d) float
    materialise : bool
        Read ``x`` from memory: :func:`gather_table` of :func:`slot_table` (a caller applying
        one table many times builds the latter once). Unrolled (``False``), XLA fuses the
        computation that produced ``x`` into each of the R gathers and runs it R times over,
        which made two chained multigrid products 10× slower than one. ``False`` is for an
        ``x`` that is already in memory or cheap to recompute (a CG iterate), where the
        unrolled form saves the loop.
    about : (n, d) float, optional
        Subtracted from every gathered row (unrolled form only).

    Returns
    -------
    (n, d) float
    """
    table, index, x = jnp.asarray(table), jnp.asarray(index), jnp.asarray(x)
    if not materialise:
        def term(r):
            g = x[index[:, r]]
            return table[:, r, None] * (g if about is None else g - about)

        acc = term(0)
        for r in range(1, table.shape[1]):
            acc = acc + term(r)
        return acc
    if about is not None:
        raise ValueError("laplacian.gather_sum: 'about' needs materialise=False.")
    return gather_table(slot_table(table, index), x)


def apply(w: jax.Array, nb: Neighbourhoods, x: jax.Array) -> jax.Array:
    """``L x`` for ``x`` of shape (n, d): gathers only.

    Summed as ``Σ_j w_ij (x_j − x_i)``, not ``Σ_j w_ij x_j − (Σ_j w_ij) x_i``: the positions
    are of order 1 and the edges of order h, and in float32 the second form cancels away
    most of the digits of a fine mesh's ``L x``."""
    return gather_sum(w, nb.ring, x, materialise=False, about=x)


def reversed_weights(w: jax.Array, nb: Neighbourhoods) -> jax.Array:
    """(n, R) ``w_rev[i, k] = w[j, k′]``, the weight with which ``j = ring[i, k]`` reads row
    ``i`` (:attr:`Neighbourhoods.reverse`): column ``i`` of ``L`` laid out in row ``i``'s
    slots. Equal to ``w`` up to rounding on a mesh graph, whose two slots of an edge share
    their opposite corners; 0 on unused slots."""
    return _read_flat(w, nb.reverse)


def transpose_table(w: jax.Array, nb: Neighbourhoods) -> SlotTable:
    """The :class:`SlotTable` of ``Lᵀ``'s off-diagonal: the reversed weights
    (:func:`reversed_weights`) over the ring."""
    return slot_table(reversed_weights(w, nb), nb.ring)


def apply_transpose(w: jax.Array, nb: Neighbourhoods, y: jax.Array,
                    table: SlotTable | None = None) -> jax.Array:
    """``Lᵀ y`` for ``y`` of shape (n, d): gathers over the ring with the reversed weights
    (``table``, :func:`transpose_table`, computed here unless given; a caller applying ``Lᵀ``
    many times for one ``w`` passes it).

    A segment sum over the slots computes the same sums in another order; on XLA's CPU backend
    it took 0.51-0.72 ms at 10k vertices (16 slots per row) where these gathers take 0.22 ms.
    """
    table = transpose_table(w, nb) if table is None else table
    return gather_table(table, y) - jnp.sum(w, axis=1)[:, None] * y


def normal_diagonal(w: jax.Array, nb: Neighbourhoods, wl2: jax.Array) -> jax.Array:
    """(n,) diagonal of ``Lᵀ diag(wl2) L`` (for the Jacobi preconditioner).

    ``(LᵀDL)_jj = D_j (Σ_k w_jk)² + Σ_{(i,k): ring[i,k]=j} D_i w_ik²``, the second sum over
    ``j``'s own slots through the reversed weights.
    """
    own = wl2 * jnp.sum(w, axis=1) ** 2
    w_rev = reversed_weights(w, nb)
    return own + jnp.sum(wl2[nb.ring] * w_rev * w_rev, axis=1)
