"""HOST first homology of a closed triangle surface over GF(2): cohomology labels of its edges.

The surgery (:mod:`jaxskel.simplify`) asks, of a loop on the surface, which class of
``H1(S; Z2)`` it carries. A tree–cotree decomposition answers for every loop at once (Eppstein
2003; Erickson & Whittlesey 2005): take a spanning tree T of the vertices, a spanning tree C of
the faces across the edges not in T; the 2g edges in neither are the leftover edges, and each
closes one basis loop. Every edge gets a label of 2g bits such that the labels around each face
sum to zero (a cocycle), tree edges get 0 and leftover edge ``k`` gets bit ``k``; the cotree
edges then follow, peeling C from its leaves. The class of any loop is the sum (XOR) of the
labels of its edges, and it is 0 exactly where the loop bounds on the surface.

Labels are packed in ``uint64`` words, ``ceil(2g / 64)`` per edge (at least one), so that sums
of labels are elementwise XORs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

__all__ = ["Cocycles", "Span", "surface_cocycles"]


@dataclass(frozen=True)
class Cocycles:
    """Cohomology labels of the edges of a closed surface.

    Attributes
    ----------
    keys : (E,) int64
        Sorted keys ``a·n + b`` (a < b) of the surface's edges.
    labels : (E, W) uint64
        The label of each edge, bit ``k`` of word ``k // 64`` for basis class ``k``.
    rank : int
        ``2g``, the number of basis classes (summed over the components).
    n : int
        Number of vertices the keys count with.
    """

    keys: np.ndarray
    labels: np.ndarray
    rank: int
    n: int

    def of_edges(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(m, W) labels of the edges (a, b), either way round; 0 for pairs that are no edge of
        the surface."""
        key = np.minimum(a, b) * self.n + np.maximum(a, b)
        at = np.minimum(np.searchsorted(self.keys, key), max(len(self.keys) - 1, 0))
        found = (self.keys[at] == key) if len(self.keys) else np.zeros(len(key), dtype=bool)
        return np.where(found[:, None], self.labels[at], np.uint64(0))


def surface_cocycles(n: int, faces: np.ndarray) -> Cocycles | None:
    """Cohomology labels of a closed surface (every edge in exactly two faces), or None if the
    faces do not close up.

    Parameters
    ----------
    n : int
        Number of vertices (indices of ``faces`` are below it).
    faces : (F, 3) int
        Triangles; orientation is not used.
    """
    f = np.asarray(faces, dtype=np.int64)
    side = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    keys, edge_of_side, count = np.unique(side[:, 0] * n + side[:, 1], return_inverse=True,
                                          return_counts=True)
    if len(f) == 0 or np.any(count != 2):
        return None
    ends = np.stack([keys // n, keys % n], axis=1)
    face_edges = edge_of_side.reshape(3, len(f)).T  # (F, 3)

    # Spanning forest of the vertices (breadth first from the lowest vertex of each component).
    graph = sp.coo_matrix((np.ones(len(keys)), (ends[:, 0], ends[:, 1])), shape=(n, n)).tocsr()
    tree = np.zeros(len(keys), dtype=bool)
    for root in _roots(graph, np.unique(f)):
        order, pred = breadth_first_order(graph, root, directed=False, return_predecessors=True)
        v = order[1:]
        tree[np.searchsorted(keys, np.minimum(v, pred[v]) * n + np.maximum(v, pred[v]))] = True

    # Spanning forest of the faces across the other edges; the edge to its parent per face.
    by_edge = np.argsort(edge_of_side, kind="stable")
    first, second = by_edge[0::2] % len(f), by_edge[1::2] % len(f)
    cross = ~tree
    dual = sp.coo_matrix((np.flatnonzero(cross) + 1.0, (first[cross], second[cross])),
                         shape=(len(f), len(f))).tocsr()
    dual = dual + dual.T
    parent_edge = np.full(len(f), -1, dtype=np.int64)
    depth = np.zeros(len(f), dtype=np.int64)
    cotree = np.zeros(len(keys), dtype=bool)
    for root in _roots(dual, np.arange(len(f))):
        order, pred = breadth_first_order(dual, root, directed=False, return_predecessors=True)
        child = order[1:]
        edge = np.asarray(dual[child, pred[child]]).ravel().astype(np.int64) - 1
        parent_edge[child] = edge
        cotree[edge] = True
        depth[order] = _depths(pred)[order]

    leftover = np.flatnonzero(~tree & ~cotree)
    rank = len(leftover)
    words = max(1, -(-rank // 64))
    labels = np.zeros((len(keys), words), dtype=np.uint64)
    bit = np.arange(rank)
    labels[leftover, bit // 64] = np.left_shift(np.uint64(1), (bit % 64).astype(np.uint64))
    # Peel the face forest from its leaves: a face's edge to its parent takes the sum of the
    # labels of its other two edges (tree, leftover, or edges to children already labelled).
    for d in range(int(depth.max()), 0, -1):
        at = np.flatnonzero(depth == d)
        own = parent_edge[at]
        total = np.zeros((len(at), words), dtype=np.uint64)
        for k in range(3):
            e = face_edges[at, k]
            total ^= np.where((e != own)[:, None], labels[e], np.uint64(0))
        labels[own] = total
    return Cocycles(keys, labels, rank, n)


def _roots(graph, used: np.ndarray) -> np.ndarray:
    """The lowest used node of each connected component of ``graph``."""
    _, label = connected_components(graph, directed=False)
    first = np.full(label.max() + 1, -1, dtype=np.int64)
    used = np.asarray(used)[::-1]
    first[label[used]] = used  # the last write per component is its lowest used node
    return first[first >= 0]


def _depths(pred: np.ndarray) -> np.ndarray:
    """Depth of every node in the forest given by breadth-first predecessors (negative at the
    roots and at nodes not reached), by pointer doubling: O(n log depth), no loop per node."""
    n = len(pred)
    jump = np.where(pred >= 0, pred, np.arange(n))
    depth = (pred >= 0).astype(np.int64)
    while True:
        nxt = jump[jump]
        if np.array_equal(nxt, jump):
            return depth
        depth = depth + depth[jump] * (jump != nxt)
        jump = nxt


class Span:
    """A subspace of GF(2)^(64·W), kept as rows in reduced echelon form (every pivot bit is
    set in its own row only), so that one pass over the rows reduces any vector."""

    def __init__(self, words: int):
        self.rows = np.zeros((0, words), dtype=np.uint64)
        self.pivots: list[tuple[int, int]] = []

    @property
    def rank(self) -> int:
        return len(self.pivots)

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """(m, W) vectors less their part in the span: zero rows lie in it."""
        x = np.array(x, dtype=np.uint64, copy=True)
        for row, (w, b) in zip(self.rows, self.pivots, strict=True):
            hit = (x[:, w] >> np.uint64(b)) & np.uint64(1)
            x ^= np.where(hit[:, None] == 1, row, np.uint64(0))
        return x

    def add(self, x: np.ndarray) -> int:
        """Add (m, W) vectors one after another; return how many raised the rank."""
        added = 0
        for v in np.asarray(x, dtype=np.uint64):
            v = self.reduce(v[None])[0]
            nonzero = np.flatnonzero(v)
            if nonzero.size == 0:
                continue
            w = int(nonzero[0])
            b = (int(v[w]) & -int(v[w])).bit_length() - 1
            hit = (self.rows[:, w] >> np.uint64(b)) & np.uint64(1)
            self.rows ^= np.where(hit[:, None] == 1, v, np.uint64(0))
            self.rows = np.concatenate([self.rows, v[None]])
            self.pivots.append((w, b))
            added += 1
        return added
