"""Connectivity surgery: turn a contracted mesh into a curve skeleton (Au et al. 2008 §4.1-4.2).

HOST code (numpy). A contracted mesh has almost no volume: its vertices lie close to a curve, but
it is still a triangulated surface. :func:`collapse` removes every triangle by half-edge collapses
ordered by Au's cost F = w_a·F_a + w_b·F_b and keeps what is left, a graph, as the skeleton.
:func:`refine_embedding` moves the nodes back towards the centre of the original surface.

Au et al. collapse one edge at a time from a priority queue. Here the collapses are applied in
*rounds*: each round prices every candidate half-edge at once, lets every vertex propose its
cheapest collapse, accepts a large set of proposals that do not interact, and applies them all
with array relabelling. Nothing loops over vertices or collapses in Python, and the number of
rounds grows slowly with the mesh size (about 20 for a million vertices).

Which proposals may share a round. A half-edge collapse i → j merges the edges (i, k) and (j, k)
for every common neighbour k of i and j: where (i, j, k) is a triangle this flattens it, and
where it is not, it kills the 3-cycle (i, j, k). A round accepts collapses that

1. share no vertex: a proposal is taken when it is the cheapest of the remaining proposals at
   both of its vertices (a greedy matching in order of cost), and
2. are never the opposite sides of a chordless 4-cycle: i → j and i' → j' with i ~ i', j ~ j'
   but i ≁ j', j ≁ i' (or the crossed version) are not taken together; the dearer one waits.

Under these two conditions the round equals applying its collapses one after another, in any
order, with each one merging (the image of) what it would merge alone and nothing more: the only
way another collapse of the round could give i and j a new common neighbour is by merging a
neighbour of i with a neighbour of j, which is exactly the 4-cycle excluded by 2. So a round kills
no cycle that a single one of its collapses would not kill by itself; in particular two collapses
never shorten one 4-cycle to nothing together. Which 3-cycles die is decided by the cost, as in
Au et al.: the cheapest collapse around each vertex goes first, and collapses across a contracted
tube (short edges whose far end lies close to the lines of the source's other edges) cost orders
of magnitude less than collapses along it, so the tiny meridian loops of a tube die and the long
loops around a handle stay. The shape cost of a collapse depends only on its own two vertices,
so taking non-interacting collapses together does not change it; only the sampling term sees
neighbours move.

Solid-aware link condition. The cost alone cannot tell the cross-section of a contracted
tube from a hole in a contracted *plate* (a thick plate contracts to a shrunken sheet, not to
curves): both end as short non-face 3-cycles. What tells them apart is the solid the surface
bounds: a tube's meridian bounds a disc inside it, a loop around a hole does not, and the curve
skeleton should keep exactly the loops that bound no disc inside the solid (it is to have the
solid's first Betti number, the genus). Given the positions before contraction and an inside
test of the solid (``collapse(..., original=..., inside=...)``), each 3-cycle (i, j, k) that is
not a face is tested on the flat triangle spanned by the original centroids of the vertices
collapsed into i, j and k: its centroid and its three edge midpoints. The fraction of those
samples outside the solid is the cycle's *hole score*, and a collapse may kill the cycle only if
the score is 0. A forbidden collapse is not proposed; the vertex proposes its cheapest allowed
one, or none. Should a round have no allowed collapse while triangles are left (every edge kills
a loop that looks like a hole), that round makes the single cheapest collapse among the edges of
the smallest worst score, so every round collapses something and collapsing always ends with no
triangle; the loops such a round kills are lost.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = ["Collapse", "collapse", "refine_embedding"]

# --- tolerances ------------------------------------------------------------------------------
#: Edges shorter than this (in units of the mean edge length of the input) have no direction and
#: add nothing to the shape quadrics: Au's K matrix needs a unit edge vector.
ZERO_EDGE_RELATIVE = 1e-12
#: Upper bound on the greedy passes that build one round's set of collapses. Each pass accepts the
#: proposals that are cheaper than every undecided proposal sharing a vertex with them; on the
#: test meshes the set stops growing after 3-4 passes.
MAX_PASSES = 8
#: Solid-aware link condition: barycentric coordinates of the samples of a non-face 3-cycle's
#: spanning triangle (centroid and edge midpoints) that the inside test sees.
LOOP_SAMPLES = np.array([[1 / 3, 1 / 3, 1 / 3], [0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]])

_NONE = np.iinfo(np.int64).max
# Keys pack up to four indices below 2⁶³ (pairs of collapses times 16 in _select).
_MAX_VERTICES = 2**29
_LOW32 = np.int64(0xFFFFFFFF)


@dataclass(frozen=True)
class Collapse:
    """The curve skeleton left when every triangle of a contracted mesh has been collapsed.

    Attributes
    ----------
    node_of_vertex : (n,) int64
        Skeleton node, in ``[0, K)``, into which each mesh vertex was collapsed.
    nodes : (K, 3) float64
        Node positions in contracted space: each node sits where its surviving vertex sits in
        ``contracted``. Nodes are ordered by the index of their surviving vertex.
    edges : (E, 2) int64
        Unique undirected skeleton edges, ``edges[:, 0] < edges[:, 1]``, without self loops,
        sorted lexicographically.
    rounds : int
        Number of collapse rounds performed.
    forced : int
        Rounds in which every remaining collapse killed a loop that the inside test saw as a
        hole, so that one such loop was lost (0 without an inside test).
    """

    node_of_vertex: np.ndarray
    nodes: np.ndarray
    edges: np.ndarray
    rounds: int
    forced: int = 0


def collapse(
    contracted: np.ndarray,
    faces: np.ndarray,
    *,
    shape_weight: float = 1.0,
    sampling_weight: float = 0.1,
    original: np.ndarray | None = None,
    inside: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Collapse:
    """Collapse a contracted triangle mesh into a curve skeleton (Au et al. 2008 §4.1).

    The cost of the half-edge collapse i → j (i merges into j, j keeps its position) is
    ``F = shape_weight·F_a + sampling_weight·F_b`` with

    - the shape cost ``F_a = p_jᵀ (Q_i + Q_j) p_j``, ``p_j = (v_j, 1)``, where
      ``Q_i = Σ_{k ∈ N(i)} K_ikᵀ K_ik`` and ``K_ik = [[â×], −(â × v_i)]`` (3×4) for the unit
      edge direction ``â = (v_k − v_i)/‖v_k − v_i‖``; ``p_jᵀ K_ikᵀ K_ik p_j`` is the squared
      distance of ``v_j`` from the line through the edge (i, k). After the collapse
      ``Q_j ← Q_i + Q_j``;
    - the sampling cost ``F_b = ‖v_i − v_j‖ · Σ_{k ∈ N(i)} ‖v_i − v_k‖``, which keeps the nodes
      evenly spaced.

    Only edges that belong to at least one triangle are collapsed. A collapse redirects the edges
    and faces of i to j, turns the faces that contain both i and j into edges, and removes
    duplicate edges and faces. Collapsing stops when no triangle is left; the remaining edges are
    the skeleton.

    Departures from Au et al.: collapses are applied in rounds of non-interacting collapses,
    each the cheapest proposal at both of its vertices, instead of one at a time from a global
    queue (see the module docstring); and costs are compared at single precision (about 7
    significant digits) with ties broken by vertex index, so the result does not depend on the
    input's vertex order except through ties.

    Parameters
    ----------
    contracted : (n, 3) float
        Vertex positions of the contracted mesh (any length unit).
    faces : (m, 3) int
        Triangles as vertex indices. Repeated or degenerate triangles are allowed: a triangle
        with a repeated vertex contributes its edge. Orientation is ignored.
    shape_weight : float, optional
        ``w_a``, weight of the shape cost (Au et al.: 1.0).
    sampling_weight : float, optional
        ``w_b``, weight of the sampling cost (Au et al.: 0.1).
    original : (n, 3) float, optional
        Vertex positions before contraction, same indexing as ``contracted``, in any unit that
        ``inside`` takes. Given together with ``inside``.
    inside : callable, optional
        ``inside(points (P, 3)) -> (P,) bool``: whether points, in the units of ``original``, lie
        inside the solid the mesh bounded before contraction. With it, a collapse may kill a
        3-cycle that is not a face only if the triangle spanned by the original centroids of its
        three nodes lies inside the solid (see the module docstring): the holes of a plate that
        contracted to a sheet survive as skeleton loops, the meridians of tubes do not. Without
        it, which 3-cycles die is left to the cost (Au et al.).

    Returns
    -------
    Collapse
        ``node_of_vertex`` (n,), ``nodes`` (K, 3), ``edges`` (E, 2) and ``rounds``.

    Raises
    ------
    InputError
        If the arrays have the wrong shape, contain non-finite positions or out-of-range
        indices, or a weight is negative.

    Examples
    --------
    A tetrahedron squeezed onto a segment collapses to that segment:

    >>> import numpy as np
    >>> v = np.array([[0.0, 0, 0], [1, 0.01, 0], [2, 0, 0.01], [3, 0, 0]])
    >>> f = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    >>> c = collapse(v, f)
    >>> c.edges, c.nodes[:, 0], c.node_of_vertex
    (array([[0, 1]]), array([0., 3.]), array([0, 1, 1, 1]))
    """
    pos, tri = _validate(contracted, faces, shape_weight, sampling_weight)
    if (original is None) != (inside is None):
        raise InputError("collapse(original=..., inside=...): pass both or neither; the inside "
                         "test sees the original positions.")
    if original is not None:
        original = np.asarray(original, dtype=np.float64)
        if original.shape != pos.shape or not np.all(np.isfinite(original)):
            raise InputError(
                f"collapse(original=...) must be finite with the shape of contracted {pos.shape}, "
                f"got {original.shape}; pass the positions before contraction, same indexing."
            )
    surgery = _Surgery(pos, tri, (float(shape_weight), float(sampling_weight)), original,
                       inside)
    while surgery.faces.shape[1]:
        surgery.step()
    return surgery.result()


def refine_embedding(
    node_of_vertex: np.ndarray,
    nodes: np.ndarray,
    contracted: np.ndarray,
    original: np.ndarray,
) -> np.ndarray:
    """Move skeleton nodes back towards the centre of their part of the surface (Au §4.2).

    Each node moves by the mean displacement, original minus contracted, of the vertices
    collapsed into it:
    ``node_k + mean_{i : node_of_vertex[i] = k} (original_i − contracted_i)``.
    Contraction pulls a tube's vertices towards its axis but may also shift them sideways;
    adding the mean displacement undoes the shift. This is the unweighted form of Au's
    refinement (their demo weights by boundary length) and omits the merging of junction
    nodes, which belongs to the skeleton post-processing. A node with no vertices stays put.

    Parameters
    ----------
    node_of_vertex : (n,) int
        Node index of each vertex, in ``[0, K)``, as returned by :func:`collapse`.
    nodes : (K, 3) float
        Node positions in contracted space.
    contracted : (n, 3) float
        Contracted vertex positions.
    original : (n, 3) float
        Original (uncontracted) vertex positions, same units.

    Returns
    -------
    (K, 3) float64
        Refined node positions, in the units of the inputs.

    Raises
    ------
    InputError
        If the shapes disagree or an index is out of range.

    Examples
    --------
    >>> import numpy as np
    >>> refine_embedding(np.array([0, 0]), np.zeros((1, 3)),
    ...                  np.zeros((2, 3)), np.array([[1.0, 0, 0], [3.0, 0, 0]]))
    array([[2., 0., 0.]])
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    contracted = np.asarray(contracted, dtype=np.float64)
    original = np.asarray(original, dtype=np.float64)
    owner = np.asarray(node_of_vertex)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise InputError(f"refine_embedding(nodes=...) must have shape (K, 3), got {nodes.shape}.")
    n = owner.shape[0]
    if owner.ndim != 1 or contracted.shape != (n, 3) or original.shape != (n, 3):
        raise InputError(
            "refine_embedding: node_of_vertex must have shape (n,) and contracted and original "
            f"shape (n, 3); got {owner.shape}, {contracted.shape} and {original.shape}. Pass the "
            "vertex arrays of the same mesh that was given to collapse()."
        )
    if not np.issubdtype(owner.dtype, np.integer):
        raise InputError(
            f"refine_embedding(node_of_vertex=...) must be integer, got dtype {owner.dtype}."
        )
    k = nodes.shape[0]
    if n and (owner.min() < 0 or owner.max() >= k):
        raise InputError(
            f"refine_embedding(node_of_vertex=...) has indices outside [0, {k}); pass the "
            "node_of_vertex and nodes of the same Collapse."
        )
    count = np.bincount(owner, minlength=k).astype(np.float64)
    shift = original - contracted
    mean = np.stack(
        [np.bincount(owner, weights=shift[:, d], minlength=k) for d in range(3)], axis=1
    )
    mean /= np.maximum(count, 1.0)[:, None]
    return nodes + mean


class _Surgery:
    """The state of :func:`collapse` between rounds, in working indices ``0 … m-1``.

    Attributes: ``faces`` (3, F) sorted unique triangles; ``face_keys`` the sorted unique keys
    ``a·m + b`` (a < b) of their edges; ``pure`` the sorted keys of the edges in no triangle;
    ``xyz`` (3, m) positions in units of the input's mean edge length; ``quadric`` (10, m);
    ``ids`` (m,) the input index of each working vertex; ``parent`` (n,) the input vertex each
    input vertex was merged into (itself if none); ``inside`` the solid's inside test, or None,
    and then ``centre`` (3, m) the sums of the original positions of the input vertices merged
    into each working vertex and ``count`` (m,) their number.
    """

    def __init__(
        self,
        pos: np.ndarray,
        tri: np.ndarray,
        weights: tuple[float, float],
        original: np.ndarray | None = None,
        inside: Callable[[np.ndarray], np.ndarray] | None = None,
    ):
        n = pos.shape[0]
        self.pos, self.weights, self.rounds, self.m = pos, weights, 0, n
        self.forced = 0
        self.inside = inside
        if inside is not None:
            self.centre = np.ascontiguousarray(original.T)
            self.count = np.ones(n)
        self.ids = np.arange(n, dtype=np.int64)
        self.parent = np.arange(n, dtype=np.int64)
        # Faces are kept as three sorted index rows (lo, mid, hi) so that row operations are
        # contiguous 1-d ones. A face with a repeated vertex is an edge.
        t = _sorted_faces(tri.T)
        flat = (t[0] == t[1]) | (t[1] == t[2])
        pure = t[0, flat] * n + t[2, flat]
        self.faces = _unique_faces(t[:, ~flat], n)
        self.face_keys = _unique_sorted(_face_edge_keys(self.faces, n))
        # Edges in no face ("pure" edges) are final skeleton edges, up to renumbering.
        self.pure = _minus(_unique_sorted(pure[(pure // n) != (pure % n)]), self.face_keys)

        # Work in units of the mean edge length, about the centroid, so that costs compare at
        # single precision whatever the input's units and placement. (The initial quadrics
        # only hold edge directions, which do not depend on the unit.)
        xyz = np.ascontiguousarray((pos - pos.mean(axis=0)).T) if n else np.zeros((3, 0))
        ea, eb = self.edges().T
        self.quadric, scale = _initial_quadrics(xyz, ea, eb)
        self.xyz = xyz / scale

    def edges(self) -> np.ndarray:
        """(E, 2) current edges in working indices, face edges first, each sorted by key."""
        keys = np.concatenate([self.face_keys, self.pure])
        return np.stack([keys // max(self.m, 1), keys % max(self.m, 1)], axis=1)

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Run one round; return its collapses (sources, targets) in the old working indices."""
        self.rounds += 1
        score = None
        if self.inside is not None:
            score = _hole_score(self.centre / self.count, self.inside, self.faces,
                                self.face_keys, self.pure, self.m)
        src, dst, forced = _select(
            self.xyz, self.quadric, self.face_keys, self.pure, self.m, self.weights, score
        )
        self.forced += forced
        self.parent[self.ids[src]] = self.ids[dst]
        _merge_quadrics(self.quadric, src, dst, self.xyz[:, dst] - self.xyz[:, src])
        self.faces, self.face_keys, self.pure, self.m = _apply(
            self.faces, self.pure, src, dst, self.m
        )
        keep = np.ones(self.ids.shape[0], dtype=bool)
        keep[src] = False
        self.ids = self.ids[keep]
        self.xyz = np.compress(keep, self.xyz, axis=1)
        self.quadric = np.compress(keep, self.quadric, axis=1)
        if self.inside is not None:
            # A round's collapses share no vertex, so each target takes one source.
            self.centre[:, dst] += self.centre[:, src]
            self.count[dst] += self.count[src]
            self.centre = np.compress(keep, self.centre, axis=1)
            self.count = self.count[keep]
        return src, dst

    def result(self) -> Collapse:
        """The skeleton as it stands (a pure graph once no face is left)."""
        # Resolve chains of merges by pointer jumping (depth ≤ rounds: ≤ log2(rounds) steps).
        parent = self.parent
        while True:
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
        node_index = np.full(parent.shape[0], -1, dtype=np.int64)
        node_index[self.ids] = np.arange(self.m, dtype=np.int64)
        return Collapse(
            node_of_vertex=node_index[parent],
            nodes=self.pos[self.ids],
            edges=self.edges()[self.face_keys.shape[0] :],
            rounds=self.rounds,
            forced=self.forced,
        )


# --- validation ------------------------------------------------------------------------------


def _validate(contracted, faces, shape_weight, sampling_weight):
    pos = np.asarray(contracted, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise InputError(f"collapse(contracted=...) must have shape (n, 3), got {pos.shape}.")
    if not np.all(np.isfinite(pos)):
        raise InputError(
            "collapse(contracted=...) contains NaN or inf; check the contraction result "
            "before collapsing it."
        )
    tri = np.asarray(faces)
    if tri.size == 0:
        tri = tri.reshape(0, 3)
    if tri.ndim != 2 or tri.shape[1] != 3:
        raise InputError(f"collapse(faces=...) must have shape (m, 3), got {tri.shape}.")
    if not np.issubdtype(tri.dtype, np.integer):
        raise InputError(f"collapse(faces=...) must be integer, got dtype {tri.dtype}.")
    tri = tri.astype(np.int64)
    if tri.size and (tri.min() < 0 or tri.max() >= pos.shape[0]):
        raise InputError(
            f"collapse(faces=...) indexes vertices outside [0, {pos.shape[0]}); faces must "
            "refer to rows of contracted."
        )
    if pos.shape[0] >= _MAX_VERTICES:
        raise InputError(
            f"collapse: meshes with {_MAX_VERTICES} or more vertices are not supported "
            "(packed integer keys would overflow); split the mesh into components."
        )
    for name, w in (("shape_weight", shape_weight), ("sampling_weight", sampling_weight)):
        if not np.isfinite(w) or w < 0:
            raise InputError(f"collapse({name}={w}) must be a finite number ≥ 0.")
    return pos, tri


# --- sorted-key set operations ----------------------------------------------------------------


def _unique_sorted(keys: np.ndarray) -> np.ndarray:
    """Sorted unique values of an int64 array (np.sort is much faster than np.unique here)."""
    keys = np.sort(keys)
    if keys.size:
        keys = keys[np.concatenate([[True], keys[1:] != keys[:-1]])]
    return keys


def _minus(keys: np.ndarray, other: np.ndarray) -> np.ndarray:
    """The sorted keys that are not in the sorted array ``other``."""
    if keys.size == 0 or other.size == 0:
        return keys
    at = np.minimum(np.searchsorted(other, keys), other.size - 1)
    return keys[other[at] != keys]


def _sorted_faces(t: np.ndarray) -> np.ndarray:
    """(3, F) faces with the indices of each face sorted: rows lo, mid, hi."""
    a, b, c = t[0], t[1], t[2]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    return np.stack([lo, a + b + c - lo - hi, hi])


def _face_edge_keys(t: np.ndarray, m: int) -> np.ndarray:
    """Keys ``a·m + b`` (a < b) of the three edges of each sorted face, with repeats."""
    return np.concatenate([t[0] * m + t[1], t[1] * m + t[2], t[0] * m + t[2]])


def _unique_faces(t: np.ndarray, m: int) -> np.ndarray:
    """Unique faces of a sorted (3, F) face array (in their order if there are no repeats)."""
    if m < 2_000_000:  # m³ < 2⁶³: one packed key per face
        key = np.sort((t[0] * m + t[1]) * m + t[2])
        repeat = key[1:] == key[:-1]
        if not repeat.any():
            return t
        key = key[np.concatenate([[True], ~repeat])]
        return np.stack([key // (m * m), (key // m) % m, key % m])
    t = t[:, np.lexsort(t[::-1])]
    new = np.concatenate([[True], np.any(t[:, 1:] != t[:, :-1], axis=0)])
    return t[:, new]


# --- costs -----------------------------------------------------------------------------------


def _initial_quadrics(xyz: np.ndarray, ea: np.ndarray, eb: np.ndarray):
    """Au's shape quadric of every vertex, ``Q_i = Σ_k K_ikᵀ K_ik``, centred on the vertex.

    ``‖K_ik p‖² = ‖â × (x − v_i)‖²`` is the squared distance of x from the line through the
    edge (i, k), so ``pᵀ Q_i p = s + 2 g·(x − v_i) + (x − v_i)ᵀ A (x − v_i)``. The quadric is
    stored in this form, as (10, n) rows ``A00 A01 A02 A11 A12 A22 g0 g1 g2 s``, expanded about
    the vertex's own position: for the initial quadrics ``A = Σ_k (I − ââᵀ)`` and g = s = 0.
    Zero-length edges have no direction and contribute nothing.

    Returns the (10, n) quadrics and the mean edge length (1 if there is none or it is 0).
    """
    n = xyz.shape[1]
    d = [xyz[k][eb] - xyz[k][ea] for k in range(3)]
    length = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    scale = float(length.mean()) if length.size else 0.0
    scale = scale if scale > 0 else 1.0
    ok = length > ZERO_EDGE_RELATIVE * scale
    inv = np.divide(1.0, length, out=np.zeros_like(length), where=ok)
    u = [dk * inv for dk in d]
    q = np.zeros((10, n))
    for r, (p, k) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        term = ok - u[p] * u[k] if p == k else -u[p] * u[k]
        q[r] = np.bincount(ea, weights=term, minlength=n) + np.bincount(
            eb, weights=term, minlength=n
        )
    return q, scale


def _shift_cost(q: np.ndarray, d: np.ndarray, sign: float = 1.0) -> np.ndarray:
    """``pᵀQp`` at ``v + sign·d`` for (10, h) centred quadrics at v and (3, h) offsets d."""
    quad = np.einsum("ij,ij->j", d, _sym_apply(q[:6], d))
    return q[9] + quad + (2.0 * sign) * np.einsum("ij,ij->j", q[6:9], d)


def _merge_quadrics(q: np.ndarray, src: np.ndarray, dst: np.ndarray, d: np.ndarray) -> None:
    """``Q_j ← Q_i + Q_j`` in place, re-centring Q_i from v_i to v_j = v_i + d.

    Targets must be distinct (they are within a round).
    """
    qi = np.take(q, src, axis=1)
    q[9, dst] += _shift_cost(qi, d)
    q[6:9, dst] += qi[6:9] + _sym_apply(qi[:6], d)
    q[:6, dst] += qi[:6]


def _sym_apply(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A x`` for symmetric 3×3 blocks given as (6, h) rows A00 A01 A02 A11 A12 A22."""
    return np.stack(
        [
            a[0] * x[0] + a[1] * x[1] + a[2] * x[2],
            a[1] * x[0] + a[3] * x[1] + a[4] * x[2],
            a[2] * x[0] + a[4] * x[1] + a[5] * x[2],
        ]
    )


def _pack(cost: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Order-preserving int64 keys for min-reductions: cost (single precision), then index.

    The bit pattern of a non-negative float32 orders like the number, so the key compares by
    cost first and by index on (single-precision) ties.
    """
    c = np.minimum(np.maximum(cost, 0.0), np.finfo(np.float32).max).astype(np.float32)
    return (c.view(np.uint32).astype(np.int64) << 32) | index


# --- one round -------------------------------------------------------------------------------


def _three_cycles(keys: np.ndarray, m: int) -> np.ndarray:
    """Every 3-cycle of the graph with the sorted unique edge keys ``a·m + b``: (3, T) int64.

    Each edge is directed from the endpoint of lower (degree, index) to the higher one; a cycle
    is found once, from its lowest vertex u, as a pair (v, w) of u's out-neighbours joined by an
    edge. The out-degree is then at most √(2E), so this takes O(E√E) in the worst case and
    about 6E on a mesh.
    """
    if keys.size == 0:
        return np.zeros((3, 0), dtype=np.int64)
    a, b = keys // m, keys % m
    deg = np.bincount(a, minlength=m) + np.bincount(b, minlength=m)
    rank = np.empty(m, dtype=np.int64)
    rank[np.lexsort((np.arange(m), deg))] = np.arange(m)
    flip = rank[a] > rank[b]
    u, v = np.where(flip, b, a), np.where(flip, a, b)
    order = np.argsort(u, kind="stable")
    u, v = u[order], v[order]
    start = np.searchsorted(u, np.arange(m))
    local = np.arange(u.size) - start[u]  # position of each out-edge in its vertex's list
    later = np.bincount(u, minlength=m)[u] - 1 - local  # out-edges after it
    first = np.repeat(np.arange(u.size), later)
    second = first + 1 + np.arange(first.size) - np.repeat(np.cumsum(later) - later, later)
    p, q = v[first], v[second]
    want = np.minimum(p, q) * m + np.maximum(p, q)
    at = np.minimum(np.searchsorted(keys, want), keys.size - 1)
    hit = keys[at] == want
    return np.stack([u[first[hit]], p[hit], q[hit]])


def _hole_score(centre, inside, faces, fkeys, pure, m):
    """Worst loop killed by collapsing each face edge: (len(fkeys),) float64 in [0, 1].

    Collapsing the edge (i, j), either way, kills every 3-cycle (i, j, k) that is not a face.
    The value is the largest hole score of those cycles (0 if there is none): the fraction of
    the ``LOOP_SAMPLES`` of the triangle spanned by the cycle's ``centre`` (3, m) positions, by
    working index, that ``inside`` finds outside the solid.
    """
    keys = np.sort(np.concatenate([fkeys, pure]))
    c = _sorted_faces(_three_cycles(keys, m))
    # Triangles compare by (index of their edge (lo, mid), hi): keys below 3m·m < 2⁶³.
    face = np.sort(np.searchsorted(keys, faces[0] * m + faces[1]) * m + faces[2])
    want = np.searchsorted(keys, c[0] * m + c[1]) * m + c[2]
    c = c[:, np.isin(want, face, assume_unique=True, invert=True)]
    worst = np.zeros(fkeys.size)
    if not (fkeys.size and c.size):
        return worst
    corners = np.take(centre, c, axis=1)  # (3 xyz, 3 corners, T)
    samples = np.einsum("sc,xct->stx", LOOP_SAMPLES, corners).reshape(-1, 3)
    outside = ~np.asarray(inside(samples), dtype=bool).reshape(len(LOOP_SAMPLES), -1)
    score = outside.mean(axis=0)
    edge = np.concatenate([c[0] * m + c[1], c[1] * m + c[2], c[0] * m + c[2]])
    at = np.minimum(np.searchsorted(fkeys, edge), fkeys.size - 1)
    hit = fkeys[at] == edge
    np.maximum.at(worst, at[hit], np.tile(score, 3)[hit])
    return worst


def _proposals(xyz, quadric, fa, fb, ea, eb, m, weights, allowed=None):
    """Cheapest collapse of every vertex of a triangle: (m,) packed keys, ``_NONE`` elsewhere.

    The key packs the cost above the target index, so that the minimum over a vertex's
    half-edges names its cheapest target, ties going to the lower index. ``allowed`` (nf,)
    bool, if given, masks out the face edges that may not be collapsed either way.
    """
    w_shape, w_sampling = weights
    # Σ_k ‖v_i − v_k‖ over all current neighbours (F_b).
    d_all = np.take(xyz, eb, axis=1) - np.take(xyz, ea, axis=1)
    length = np.sqrt(np.einsum("ij,ij->j", d_all, d_all))
    ring = np.bincount(ea, weights=length, minlength=m)
    ring += np.bincount(eb, weights=length, minlength=m)

    # F_a(i → j) = p_jᵀ Q_i p_j + p_jᵀ Q_j p_j = s_i ± 2 g_i·d + dᵀ A_i d + s_j for the offset
    # ±d = v_j − v_i (centred quadrics, see _initial_quadrics).
    nf = fa.shape[0]
    dx, dy, dz = d_all[0, :nf], d_all[1, :nf], d_all[2, :nf]
    dd = (dx * dx, 2 * dx * dy, 2 * dx * dz, dy * dy, 2 * dy * dz, dz * dz)
    sampling = w_sampling * length[:nf]
    best = np.full(m, _NONE, dtype=np.int64)
    for i, j, sign in ((fa, fb, 2.0), (fb, fa, -2.0)):
        lin = quadric[6][i] * dx + quadric[7][i] * dy + quadric[8][i] * dz
        shape = quadric[9][i] + quadric[9][j] + sign * lin
        for r in range(6):
            shape += quadric[r][i] * dd[r]
        key = _pack(w_shape * shape + sampling * ring[i], j)
        if allowed is None:
            np.minimum.at(best, i, key)
        else:
            np.minimum.at(best, i[allowed], key[allowed])
    return best


def _select(xyz, quadric, fkeys, pure, m, weights, score=None):
    """One round's collapses: (sources, targets) in working indices, and whether the round was
    forced to kill a loop that looks like a hole.

    Every vertex of a triangle proposes its cheapest collapse over the edges of its triangles.
    Proposals that share a vertex conflict; the accepted set is built greedily in order of
    increasing cost, in parallel passes: a proposal is accepted once it is the cheapest of the
    undecided proposals at both of its vertices, and ruled out once one of its vertices is
    taken (with enough passes this is the sequential greedy matching; the passes are capped at
    ``MAX_PASSES`` and whatever is undecided waits for the next round). Then, of every two
    accepted collapses that are the opposite sides of a chordless 4-cycle, the dearer one is
    dropped (see the module docstring for why).

    ``score`` (len(fkeys),) float, if given, is the worst hole score of each face edge (see
    :func:`_hole_score`); only edges of score 0 are proposed (the solid-aware link condition).
    If that leaves no proposal, the round makes the one cheapest collapse among the edges of the
    smallest score present, so that it still collapses something.
    """
    fa, fb = fkeys // m, fkeys % m
    ea = np.concatenate([fa, pure // m])
    eb = np.concatenate([fb, pure % m])
    allowed = None if score is None else score <= 0.0
    best = _proposals(xyz, quadric, fa, fb, ea, eb, m, weights, allowed)
    forced = bool(score is not None and fkeys.size and np.all(best == _NONE))
    if forced:
        # Stuck: every edge would kill a loop that looks like a hole. Lose as few as possible:
        # only the cheapest collapse among the edges of the smallest score goes ahead.
        best = _proposals(xyz, quadric, fa, fb, ea, eb, m, weights, score <= score.min())
        best = np.where(np.arange(m) == np.argmin(best), best, _NONE)

    und = np.flatnonzero(best != _NONE)
    target = best[und] & _LOW32
    key = (best[und] >> 32 << 32) | und  # cost, then source index
    used = np.zeros(m, dtype=bool)
    taken = []
    for _ in range(MAX_PASSES):
        if und.size == 0:
            break
        low = np.full(m, _NONE, dtype=np.int64)  # the cheapest proposal at each vertex
        low[und] = key
        np.minimum.at(low, target, key)
        won = (low[und] == key) & (low[target] == key)
        taken.append((und[won], target[won], key[won]))
        used[und[won]] = True
        used[target[won]] = True
        rest = ~used[und] & ~used[target]
        und, target, key = und[rest], target[rest], key[rest]
    src, dst, key = (np.concatenate(x) for x in zip(*taken, strict=True))

    # Pairs of accepted collapses joined by edges. For the pair (c, c') with c < c', bit
    # 2·role_c + role_c' is set for each edge between them (role 0: source, 1: target).
    # Exactly {source–source, target–target} (9) or {source–target, target–source} (6) is a
    # chordless 4-cycle with the two collapse edges on opposite sides.
    count = src.shape[0]
    owner = np.full(m, -1, dtype=np.int64)
    owner[src] = np.arange(count)
    owner[dst] = np.arange(count)
    role = np.zeros(m, dtype=np.int64)
    role[dst] = 1
    ca, cb = owner[ea], owner[eb]
    between = (ca >= 0) & (cb >= 0) & (ca != cb)
    ca, cb = ca[between], cb[between]
    ra, rb = role[ea[between]], role[eb[between]]
    swap = ca > cb
    ca, cb = np.where(swap, cb, ca), np.where(swap, ca, cb)
    ra, rb = np.where(swap, rb, ra), np.where(swap, ra, rb)
    pairs = np.sort(((ca * count + cb) << 4) | (1 << (2 * ra + rb)))
    if pairs.size:
        pair = pairs >> 4
        start = np.flatnonzero(np.concatenate([[True], pair[1:] != pair[:-1]]))
        bits = np.bitwise_or.reduceat(pairs & 15, start)
        bad = pair[start[(bits == 9) | (bits == 6)]]
        c1, c2 = bad // count, bad % count
        keep = np.ones(count, dtype=bool)
        keep[np.where(key[c1] > key[c2], c1, c2)] = False
        src, dst = src[keep], dst[keep]
    return src, dst, forced


def _apply(t, pure, src, dst, m):
    """Apply the collapses ``src → dst`` at once and drop the sources from the working indices.

    Returns the new faces (sorted (3, F'), unique), their sorted unique edge keys, the sorted
    unique keys of the edges in no face, and the new vertex count. Keys are ``a·m' + b`` with
    a < b in the new working indices.
    """
    keep = np.ones(m, dtype=bool)
    keep[src] = False
    relabel = np.arange(m, dtype=np.int64)
    relabel[src] = dst
    relabel = (np.cumsum(keep) - 1)[relabel]
    m_new = m - src.shape[0]

    # Faces without a source or target are only renumbered (order-preserving): they stay
    # unique, and their edges keep a face. The others may flatten into edges or merge.
    touched = ~keep
    touched[dst] = True
    near = touched[t[0]] | touched[t[1]] | touched[t[2]]
    far = relabel[t[:, ~near]]
    moved = _sorted_faces(relabel[t[:, near]])
    flat = (moved[0] == moved[1]) | (moved[1] == moved[2])
    # A flattened face leaves the edge (lo, hi). Only such edges, and the old pure edges, can be
    # in no face now: any other edge is the image of an edge with a surviving face.
    cand = moved[0, flat] * m_new + moved[2, flat]
    t = np.concatenate([far, _unique_faces(moved[:, ~flat], m_new)], axis=1)
    fkeys = _unique_sorted(_face_edge_keys(t, m_new))

    a, b = relabel[pure // m], relabel[pure % m]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    cand = _unique_sorted(np.concatenate([cand, (lo * m_new + hi)[lo != hi]]))
    cand = _minus(cand, fkeys)
    return t, fkeys, cand, m_new
