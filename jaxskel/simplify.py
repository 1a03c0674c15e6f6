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
solid's first Betti number, the genus). Given the positions before contraction and the solid
(``collapse(..., original=..., solid=...)``), each 3-cycle (i, j, k) that is not a face is
*realised* before contraction as the closed 9-gon c_i, u, v, c_j, u', v', c_k, u'', v'', where
c_i is the original centroid of the vertices collapsed into i and (u, v) the original edge, u in
i and v in j, that joins the two nodes (of those that do, the one whose midpoint is nearest the
midpoint of c_i and c_j). The polygon follows the surface between the nodes, so it winds around
a hole whenever the cycle does, even where straight chords between centroids would pass beside
it. The cycle *spans a disc* when the fan of triangles from the polygon's centre lies inside the
solid and the surface crosses none of them (:func:`_spans_disc`).

The geometry is asked only where the surface's homology leaves the question open. A closed
surface of genus g has 2g classes of loops over GF(2), and the skeleton is to keep g of them:
the meridians die, the loops round the handles and holes stay. Every input vertex carries a
potential, the class of a path inside its node from the node's root (:mod:`jaxskel.homology`
labels the edges), so each 3-cycle has a class: the labels of its joining edges plus the
potentials at their ends. A cycle whose class is 0, or a sum of classes that died before,
bounds in what is left and may always die; once g independent classes have died, no other
may; until then a cycle of a new class may die only if it spans a disc. A forbidden collapse is
not proposed; the vertex proposes its cheapest allowed one, or none.

Should a round have no allowed collapse while triangles are left (every edge would kill a loop
that spans no disc), the round removes triangles without merging vertices, by *elementary
collapses* that keep the complex's homotopy type: every triangle with a free edge (one in no
other triangle) goes, together with its longest free edge. Loops that ran along a removed edge
now run around the other two sides. Only a closed pocket of triangles has no free edge; then its
smallest triangle goes alone, which removes the 2-cycle of the pocket and no loop. So collapsing
always ends with no triangle, and no loop that spans no disc dies. (Departure from Au et al.,
whose surgery only collapses edges.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import InputError
from .homology import Span, surface_cocycles

__all__ = ["Collapse", "Solid", "collapse", "refine_embedding"]

# --- tolerances ------------------------------------------------------------------------------
#: Edges shorter than this (in units of the mean edge length of the input) have no direction and
#: add nothing to the shape quadrics: Au's K matrix needs a unit edge vector.
ZERO_EDGE_RELATIVE = 1e-12
#: Upper bound on the greedy passes that build one round's set of collapses. Each pass accepts the
#: proposals that are cheaper than every undecided proposal sharing a vertex with them; on the
#: test meshes the set stops growing after 3-4 passes.
MAX_PASSES = 8
#: Solid-aware link condition: the fan of a cycle's realising polygon is scaled by this factor
#: about the polygon's centre before the crossing test, so that the polygon's corners on the
#: surface (the ends of the joining edges) do not touch it. Loops kept on tendocat's genus-65
#: filigree at 0.9 / 0.97 / 0.99 / 0.999: 63 / 63 / 64 / 64.
LOOP_SHRINK = 0.99
#: The centre of a fan that meets no surface counts as inside the solid where |winding number|
#: exceeds this level: a point on the surface (winding 1/2) counts as inside, so a fan lying in
#: a flat face does not hinge on rounding.
INSIDE_LEVEL = 0.25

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
    removed : int
        Triangles removed by elementary collapses with one of their free edges, in rounds where
        every collapse would have killed a loop that spans no disc (0 without a solid).
    opened : int
        Triangles of closed pockets removed alone in such rounds.
    """

    node_of_vertex: np.ndarray
    nodes: np.ndarray
    edges: np.ndarray
    rounds: int
    removed: int = 0
    opened: int = 0


class Solid(Protocol):
    """The solid a closed mesh bounded before contraction, as the surgery asks about it
    (:class:`jaxskel.bvh.FaceTree` is one)."""

    def inside(self, points: np.ndarray, level: float = 0.5) -> np.ndarray:
        """(P,) bool for (P, 3) points: |winding number| above ``level``."""

    def crosses(self, triangles: np.ndarray) -> np.ndarray:
        """(T,) bool for (T, 3, 3) triangles: whether the surface meets each of them."""


def collapse(
    contracted: np.ndarray,
    faces: np.ndarray,
    *,
    shape_weight: float = 1.0,
    sampling_weight: float = 0.1,
    original: np.ndarray | None = None,
    solid: Solid | None = None,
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
        Vertex positions before contraction, same indexing as ``contracted``, in the frame and
        units of ``solid``. Given together with ``solid``.
    solid : Solid, optional
        The solid the mesh bounded before contraction, such as a
        :class:`~jaxskel.bvh.FaceTree` of the original surface. With it, a collapse may kill a
        3-cycle that is not a face only if the cycle bounds in what is left of the surface's
        homology or, while fewer than g classes have died, spans a disc inside the solid when
        realised on the original surface (see the module docstring): the holes of a plate that
        contracted to a sheet survive as skeleton loops, the meridians of tubes do not. Without
        it, which 3-cycles die is left to the cost (Au et al.).

    Returns
    -------
    Collapse
        ``node_of_vertex`` (n,), ``nodes`` (K, 3), ``edges`` (E, 2), ``rounds`` and the
        counts of elementary collapses.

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
    if (original is None) != (solid is None):
        raise InputError("collapse(original=..., solid=...): pass both or neither; the solid "
                         "is asked about the original positions.")
    if original is not None:
        original = np.asarray(original, dtype=np.float64)
        if original.shape != pos.shape or not np.all(np.isfinite(original)):
            raise InputError(
                f"collapse(original=...) must be finite with the shape of contracted {pos.shape}, "
                f"got {original.shape}; pass the positions before contraction, same indexing."
            )
    surgery = _Surgery(pos, tri, (float(shape_weight), float(sampling_weight)), original, solid)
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
    input vertex was merged into (itself if none); ``solid`` the solid, or None, and then
    ``original`` (n, 3) the input positions before contraction, ``centre`` (3, m) the sums of
    the original positions of the input vertices merged into each working vertex, ``count``
    (m,) their number, ``owner`` (n,) the working vertex of each input vertex, ``joins``
    (2, J) the input's edges (the candidates for the edge that realises a skeleton edge) and
    ``live`` (J,) whether each still realises one (not an edge removed by an elementary
    collapse); with the surface's homology, ``cocycles``, ``phi`` (n, W) the class of a path
    inside its node from the node's root to each input vertex, and ``killed`` the span of the
    classes killed so far.
    """

    def __init__(
        self,
        pos: np.ndarray,
        tri: np.ndarray,
        weights: tuple[float, float],
        original: np.ndarray | None = None,
        solid: Solid | None = None,
    ):
        n = pos.shape[0]
        self.pos, self.weights, self.rounds, self.m = pos, weights, 0, n
        self.removed = self.opened = 0
        self.solid, self.judged = solid, None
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
        if solid is not None:
            self.original = original
            self.centre = np.ascontiguousarray(original.T)
            self.count = np.ones(n)
            self.owner = np.arange(n, dtype=np.int64)
            joins = np.concatenate([self.face_keys, self.pure])
            self.joins = np.stack([joins // max(n, 1), joins % max(n, 1)])
            self.live = np.ones(joins.size, dtype=bool)
            # The surface's homology (None if the faces do not close up): classes of loops,
            # the potentials that carry them inside each node, and the span of the classes
            # killed so far, which is to end as the g meridian classes.
            self.cocycles = surface_cocycles(n, tri)
            if self.cocycles is not None:
                self.phi = np.zeros((n, self.cocycles.labels.shape[1]), dtype=np.uint64)
                self.killed = Span(self.cocycles.labels.shape[1])
            self.cycles = None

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
        """Run one round; return its collapses (sources, targets) in the old working indices,
        none if no collapse was allowed and the round made elementary collapses instead."""
        self.rounds += 1
        allowed = None if self.solid is None else ~self._kills_a_loop()
        src, dst = _select(self.xyz, self.quadric, self.face_keys, self.pure, self.m,
                           self.weights, allowed)
        if src.size == 0:
            self._elementary()
            return src, dst
        if self.solid is not None and self.cocycles is not None:
            self._record_kills(src, dst)
        self.parent[self.ids[src]] = self.ids[dst]
        _merge_quadrics(self.quadric, src, dst, self.xyz[:, dst] - self.xyz[:, src])
        self.faces, self.face_keys, self.pure, self.m, relabel = _apply(
            self.faces, self.pure, src, dst, self.m
        )
        keep = np.ones(self.ids.shape[0], dtype=bool)
        keep[src] = False
        self.ids = self.ids[keep]
        self.xyz = np.compress(keep, self.xyz, axis=1)
        self.quadric = np.compress(keep, self.quadric, axis=1)
        if self.solid is not None:
            # A round's collapses share no vertex, so each target takes one source.
            self.centre[:, dst] += self.centre[:, src]
            self.count[dst] += self.count[src]
            self.centre = np.compress(keep, self.centre, axis=1)
            self.count = self.count[keep]
            self.owner = relabel[self.owner]
        return src, dst

    def _kills_a_loop(self) -> np.ndarray:
        """(len(face_keys),) bool: whether collapsing each face edge, either way, kills a
        3-cycle that is not a face and may not die.

        With the surface's homology, a cycle whose class is 0 or a sum of classes killed
        before may always die (it bounds in what is left); once g independent classes have
        died, no other may. Until then a cycle of a new class may die only if it spans a disc
        inside the solid."""
        m, fkeys = self.m, self.face_keys
        keys = np.sort(np.concatenate([fkeys, self.pure]))
        c = _sorted_faces(_three_cycles(keys, m))
        # Triangles compare by (index of their edge (lo, mid), hi): keys below 3m·m < 2⁶³.
        face = np.sort(np.searchsorted(keys, self.faces[0] * m + self.faces[1]) * m
                       + self.faces[2])
        want = np.searchsorted(keys, c[0] * m + c[1]) * m + c[2]
        c = c[:, np.isin(want, face, assume_unique=True, invert=True)]
        kills = np.zeros(fkeys.size, dtype=bool)
        self.cycles = None
        if not (fkeys.size and c.size):
            return kills
        joined = self._joining(c)
        ask = np.ones(c.shape[1], dtype=bool)
        hole = np.zeros(c.shape[1], dtype=bool)
        if self.cocycles is not None:
            new = self.killed.reduce(self._classes(joined))
            self.cycles = (c, new)
            ask = new.any(axis=1)
            if self.killed.rank >= self.cocycles.rank // 2:
                hole, ask = ask, np.zeros_like(ask)
        # Cycles already judged since the last collapse keep their verdict: their nodes, and so
        # their realisations, have not changed (elementary rounds only remove triangles).
        fresh = ask.copy()
        if self.judged is not None and self.judged[0] == self.m:
            at = _find_columns(self.judged[1], c)
            seen = ask & (at >= 0)
            hole[seen] = self.judged[2][at[seen]]
            fresh &= at < 0
        if fresh.any():
            polygon = self._realise(c[:, fresh], [(u[fresh], v[fresh]) for u, v in joined])
            hole[fresh] = ~_spans_disc(polygon, self.solid)
        self.judged = (self.m, c[:, ask], hole[ask])
        edge = np.concatenate([c[0] * m + c[1], c[1] * m + c[2], c[0] * m + c[2]])
        at = np.minimum(np.searchsorted(fkeys, edge), fkeys.size - 1)
        hit = (fkeys[at] == edge) & np.tile(hole, 3)
        kills[at[hit]] = True
        return kills

    def _joining(self, c: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per side (p, q) of the 3-cycles ``c`` (3, T): the input edge (u in p, v in q) that
        joins the two nodes, of those that do the one whose midpoint is nearest the midpoint of
        their centroids (a geometric choice, so the input's vertex order does not matter)."""
        m = self.m
        centroid = (self.centre / self.count).T
        a, b = self.owner[self.joins]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        key = lo * m + hi
        sides = [(c[0], c[1]), (c[1], c[2]), (c[2], c[0])]
        want = _unique_sorted(np.concatenate([np.minimum(p, q) * m + np.maximum(p, q)
                                              for p, q in sides]))
        pos = np.searchsorted(want, key)
        use = np.flatnonzero((want[np.minimum(pos, want.size - 1)] == key) & self.live)
        x = self.original
        mid = 0.5 * (x[self.joins[0, use]] + x[self.joins[1, use]])
        gap = mid - 0.5 * (centroid[lo[use]] + centroid[hi[use]])
        order = np.lexsort((np.einsum("ij,ij->i", gap, gap), key[use]))
        first = order[np.concatenate([[True], key[use][order][1:] != key[use][order][:-1]])]
        rep_key, rep = key[use][first], use[first]
        out = []
        for p, q in sides:
            e = rep[np.searchsorted(rep_key, np.minimum(p, q) * m + np.maximum(p, q))]
            u, v = self.joins[0, e], self.joins[1, e]
            swap = self.owner[u] != p
            out.append((np.where(swap, v, u), np.where(swap, u, v)))
        return out

    def _classes(self, joined) -> np.ndarray:
        """(T, W) homology classes of the 3-cycles whose joining edges are ``joined``: per side,
        the edge's label and the potentials of its ends in their nodes."""
        total = 0
        for u, v in joined:
            total = total ^ self.cocycles.of_edges(u, v) ^ self.phi[u] ^ self.phi[v]
        return total

    def _record_kills(self, src: np.ndarray, dst: np.ndarray) -> None:
        """Before the collapses ``src → dst`` are applied: add the classes of the 3-cycles they
        kill to the killed span, and carry every source node's potentials into its target
        through one input edge that joins them."""
        m = self.m
        pair = _unique_sorted(np.minimum(src, dst) * m + np.maximum(src, dst))
        if self.cycles is not None:
            c, new = self.cycles
            dead = np.zeros(c.shape[1], dtype=bool)
            for p, q in ((c[0], c[1]), (c[1], c[2]), (c[0], c[2])):
                dead |= np.isin(p * m + q, pair)
            dead &= new.any(axis=1)
            if dead.any():
                self.killed.add(new[dead])
        slot = np.full(m, -1, dtype=np.int64)
        slot[src] = np.arange(src.size)
        target = np.full(m, -1, dtype=np.int64)
        target[dst] = np.arange(dst.size)
        a, b = self.owner[self.joins]
        ends = [(a, b, self.joins[0], self.joins[1]), (b, a, self.joins[1], self.joins[0])]
        shift = np.zeros((src.size, self.phi.shape[1]), dtype=np.uint64)
        for p, q, u, v in ends:
            hit = np.flatnonzero((slot[p] >= 0) & (slot[p] == target[q]) & self.live)
            k = slot[p[hit]]
            first = np.unique(k, return_index=True)[1]
            u, v = u[hit[first]], v[hit[first]]
            shift[k[first]] = self.phi[u] ^ self.cocycles.of_edges(u, v) ^ self.phi[v]
        moved = np.flatnonzero(slot[self.owner] >= 0)
        self.phi[moved] ^= shift[slot[self.owner[moved]]]

    def _realise(self, c: np.ndarray, joined) -> np.ndarray:
        """(T, 9, 3) polygons that realise the 3-cycles ``c`` (3, T) on the original surface:
        per side (p, q) of the cycle, the centroid of p and the two ends of the input edge
        ``joined`` that joins p to q (see the module docstring)."""
        centroid = (self.centre / self.count).T
        x = self.original
        polygon = []
        for (p, _), (u, v) in zip(((c[0], c[1]), (c[1], c[2]), (c[2], c[0])), joined,
                                  strict=True):
            polygon += [centroid[p], x[u], x[v]]
        return np.stack(polygon, axis=1)

    def _elementary(self) -> None:
        """Remove triangles without merging vertices (every collapse would kill a loop): each
        triangle with a free edge goes with its longest free edge; if there is none, the
        smallest triangle goes alone (see the module docstring)."""
        t, m = self.faces, self.m
        side = np.stack([t[0] * m + t[1], t[1] * m + t[2], t[0] * m + t[2]])  # (3, F)
        _, inverse, count = np.unique(side, return_inverse=True, return_counts=True)
        free = count[inverse.reshape(side.shape)] == 1
        ends = ((t[0], t[1]), (t[1], t[2]), (t[0], t[2]))
        length = np.stack([np.linalg.norm(self.xyz[:, i] - self.xyz[:, j], axis=0)
                           for i, j in ends])
        gone = free.any(axis=0)
        if gone.any():
            longest = np.argmax(np.where(free, length, -1.0), axis=0)
            cut = np.sort(side[longest[gone], np.flatnonzero(gone)])
            self.removed += int(gone.sum())
        else:
            gone = np.arange(t.shape[1]) == np.argmin(length.sum(axis=0))
            cut = np.zeros(0, dtype=np.int64)
            self.opened += 1
        edges = _minus(_unique_sorted(np.concatenate([self.face_keys, self.pure])), cut)
        if self.solid is not None and cut.size:
            # The input edges that realised a removed edge realise nothing any more: after
            # later merges they could join two nodes along another way round.
            a, b = self.owner[self.joins]
            self.live &= ~np.isin(np.minimum(a, b) * m + np.maximum(a, b), cut)
        self.faces = t[:, ~gone]
        self.face_keys = _unique_sorted(_face_edge_keys(self.faces, m))
        self.pure = _minus(edges, self.face_keys)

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
            removed=self.removed,
            opened=self.opened,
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


def _find_columns(table: np.ndarray, query: np.ndarray) -> np.ndarray:
    """(B,) index of each column of ``query`` (3, B) among the columns of ``table`` (3, A)
    (which has no repeats), -1 where absent."""
    both = np.concatenate([table, query], axis=1)
    order = np.lexsort(both[::-1])
    same = np.all(both[:, order[1:]] == both[:, order[:-1]], axis=0)
    out = np.full(query.shape[1], -1, dtype=np.int64)
    first, second = order[:-1][same], order[1:][same]
    # A repeat pairs one table column with one query column (neither side repeats itself).
    lo, hi = np.minimum(first, second), np.maximum(first, second)
    out[hi - table.shape[1]] = lo
    return out


def _spans_disc(polygon: np.ndarray, solid: Solid) -> np.ndarray:
    """(T,) bool: whether each closed polygon (T, P, 3) spans a disc inside ``solid``: the fan
    of triangles from its centre to its sides, scaled by ``LOOP_SHRINK`` about the centre,
    meets no surface and lies inside.

    A fan that meets no surface lies wholly inside or wholly outside, so its centre decides;
    points on the surface count as inside, so a fan lying in a flat face is not decided by
    rounding.
    """
    t, p = polygon.shape[:2]
    centre = polygon.mean(axis=1, keepdims=True)
    ring = centre + LOOP_SHRINK * (polygon - centre)
    fan = np.stack([np.broadcast_to(centre, ring.shape), ring, np.roll(ring, -1, axis=1)],
                   axis=2)  # (T, P, 3 corners, 3)
    fan = fan.reshape(-1, 3, 3)
    # Where a node is one vertex, its centroid is the end of both of its joining edges and
    # some fan triangles are flat: they meet nothing, so they are not asked about.
    area = np.cross(fan[:, 1] - fan[:, 0], fan[:, 2] - fan[:, 0])
    flat = np.einsum("ij,ij->i", area, area) == 0.0
    met = np.zeros(len(fan), dtype=bool)
    met[~flat] = solid.crosses(fan[~flat])
    spans = ~met.reshape(t, p).any(axis=1)
    spans[spans] = solid.inside(centre[spans, 0], INSIDE_LEVEL)
    return spans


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


def _select(xyz, quadric, fkeys, pure, m, weights, allowed=None):
    """One round's collapses: (sources, targets) in working indices, empty if none is allowed.

    Every vertex of a triangle proposes its cheapest collapse over the edges of its triangles.
    Proposals that share a vertex conflict; the accepted set is built greedily in order of
    increasing cost, in parallel passes: a proposal is accepted once it is the cheapest of the
    undecided proposals at both of its vertices, and ruled out once one of its vertices is
    taken (with enough passes this is the sequential greedy matching; the passes are capped at
    ``MAX_PASSES`` and whatever is undecided waits for the next round). Then, of every two
    accepted collapses that are the opposite sides of a chordless 4-cycle, the dearer one is
    dropped (see the module docstring for why).

    ``allowed`` (len(fkeys),) bool, if given, marks the face edges that may be collapsed (the
    solid-aware link condition); only those are proposed.
    """
    fa, fb = fkeys // m, fkeys % m
    ea = np.concatenate([fa, pure // m])
    eb = np.concatenate([fb, pure % m])
    best = _proposals(xyz, quadric, fa, fb, ea, eb, m, weights, allowed)
    und = np.flatnonzero(best != _NONE)
    if und.size == 0:
        return und, und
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
    return src, dst


def _apply(t, pure, src, dst, m):
    """Apply the collapses ``src → dst`` at once and drop the sources from the working indices.

    Returns the new faces (sorted (3, F'), unique), their sorted unique edge keys, the sorted
    unique keys of the edges in no face, the new vertex count, and the new working index of
    every old one (m,). Keys are ``a·m' + b`` with a < b in the new working indices.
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
    return t, fkeys, cand, m_new, relabel
