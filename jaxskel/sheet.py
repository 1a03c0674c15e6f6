"""HOST skeleton sheets (seed §3.3.1): where the contraction flattens a part of the model into a
two-sided sheet instead of a curve, keep that part as triangles.

With the SDF centring term a wall of non-convex cross-section (the seed's C- and S-shapes)
contracts onto its medial surface: the two sides of the wall meet there and form a double-covered
sheet. :func:`sheet_vertices` finds such places on the contracted mesh by the *original* normals
of each vertex's nearest contracted neighbours: on a sheet they are two antipodal bundles (the
two sides of the wall, one eigenvalue of their second moment and a mean near zero); around a
contracted tube they fan out over a circle (two eigenvalues); on a part that has not met its
opposite side yet they all point one way (a mean near one). :func:`sheet_nodes` clusters the
sheet vertices of both sides into nodes (geodesic Voronoi regions over the mesh edges plus the
links across the wall) and :func:`sheet_complex` maps the sheet's faces onto the nodes: the
triangles of the skeleton's sheet part.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from . import constants as C

__all__ = ["absorbed_nodes", "first_betti", "sheet_complex", "sheet_nodes", "sheet_vertices"]


def _wall_neighbours(contracted: np.ndarray, k: int) -> np.ndarray:
    """(n, k) indices of each vertex's k nearest contracted positions (itself first)."""
    k = min(k, len(contracted))
    return cKDTree(contracted).query(contracted, k)[1].reshape(len(contracted), k)


def sheet_vertices(contracted: np.ndarray, normals: np.ndarray, faces: np.ndarray,
                   k: int = C.SHEET_NEIGHBOURS) -> np.ndarray:
    """Which vertices of a contracted mesh lie on a two-sided sheet.

    Parameters
    ----------
    contracted : (n, 3) float
        Contracted positions (any frame).
    normals : (n, 3) float
        Unit outward normals of the vertices *before* contraction.
    faces : (F, 3) int
        Triangles (for the one-ring majority vote and the size filter).
    k : int
        Contracted neighbours per vertex.

    Returns
    -------
    (n,) bool
        True where the normals of the k nearest contracted positions form two antipodal bundles
        (largest eigenvalue of their second moment ≥ ``SHEET_ALIGNMENT`` of the trace and mean
        length ≤ ``SHEET_BALANCE``), after one majority vote over each one-ring; connected
        pieces smaller than ``SHEET_MIN_VERTICES`` or ``SHEET_MIN_FRACTION`` of the vertices
        are dropped, and holes as small filled.
    """
    n = len(contracted)
    if n < 4 or len(faces) == 0:
        return np.zeros(n, bool)
    nn = normals[_wall_neighbours(contracted, k)]               # (n, k, 3)
    moment = np.einsum("nki,nkj->nij", nn, nn) / nn.shape[1]
    ev = np.linalg.eigvalsh(moment)                              # ascending
    aligned = ev[:, -1] >= C.SHEET_ALIGNMENT * np.maximum(ev.sum(axis=1), C.TINY)
    balanced = np.linalg.norm(nn.mean(axis=1), axis=1) <= C.SHEET_BALANCE
    raw = aligned & balanced
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                        shape=(n, n)).tocsr()
    adj.data[:] = 1.0
    votes = adj @ raw.astype(np.float64) + raw
    total = np.asarray(adj.sum(axis=1)).ravel() + 1.0
    mask = votes > 0.5 * total
    keep = _large_pieces(adj, mask)
    # Small pieces the test missed inside a sheet would be holes in it: they join the sheet.
    return ~_large_pieces(adj, ~keep)


def _large_pieces(adj: sp.csr_matrix, mask: np.ndarray) -> np.ndarray:
    """``mask`` without its connected pieces smaller than ``SHEET_MIN_VERTICES`` or
    ``SHEET_MIN_FRACTION`` of all vertices."""
    keep = np.zeros(len(mask), bool)
    if not mask.any():
        return keep
    _, label = connected_components(adj[mask][:, mask], directed=False)
    size = np.bincount(label)
    least = max(C.SHEET_MIN_VERTICES, C.SHEET_MIN_FRACTION * len(mask))
    keep[np.flatnonzero(mask)[size[label] >= least]] = True
    return keep


def sheet_nodes(contracted: np.ndarray, faces: np.ndarray, interior: np.ndarray, cell: float,
                k: int = C.SHEET_NEIGHBOURS) -> tuple[np.ndarray, np.ndarray]:
    """Cluster the interior sheet vertices into sheet nodes.

    Seeds are the vertices nearest to the centres of the occupied cells of a grid of side
    ``cell``; every interior vertex joins its nearest seed along the graph of mesh edges and
    contracted-neighbour links (both sides of the wall are linked, so each cluster spans the
    wall), with contracted edge lengths as weights. The clusters are connected, which a plain
    grid clustering does not guarantee (it would give a sheet with spurious holes).

    Parameters
    ----------
    contracted : (n, 3) float
    faces : (F, 3) int
    interior : (n,) bool
        Vertices to cluster.
    cell : float
        Cluster spacing in the units of ``contracted``.

    Returns
    -------
    node_of_vertex : (n,) int64
        Sheet node of each interior vertex, -1 elsewhere.
    nodes : (S, 3) float64
        Cluster means of the contracted positions.
    """
    n = len(contracted)
    node = np.full(n, -1, dtype=np.int64)
    idx = np.flatnonzero(interior)
    if len(idx) == 0:
        return node, np.zeros((0, 3))
    x = contracted[idx]
    local = np.full(n, -1, dtype=np.int64)
    local[idx] = np.arange(len(idx))
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = local[e]
    e = e[(e >= 0).all(axis=1)]
    near = _wall_neighbours(x, k)
    links = np.stack([np.repeat(np.arange(len(x)), near.shape[1]), near.ravel()], axis=1)
    pairs = np.concatenate([e, links])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    length = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) + C.TINY
    m = len(x)
    graph = sp.coo_matrix((length, (pairs[:, 0], pairs[:, 1])), shape=(m, m)).tocsr()
    key = np.floor((x - x.min(axis=0)) / cell).astype(np.int64)
    centre = (key + 0.5) * cell + x.min(axis=0)
    gap = np.linalg.norm(x - centre, axis=1)
    cells, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    order = np.lexsort((gap, inverse))
    first = order[np.searchsorted(inverse[order], np.arange(len(cells)))]
    seeds = np.sort(first)
    _, _, source = dijkstra(graph, directed=False, indices=seeds, min_only=True,
                            return_predecessors=True)
    # A vertex cut off from every seed (cannot happen on a connected piece) forms its own node.
    lonely = source < 0
    source[lonely] = np.flatnonzero(lonely)
    labels, cluster = np.unique(source, return_inverse=True)
    cluster = cluster.ravel()
    count = np.bincount(cluster, minlength=len(labels))
    nodes = np.stack([np.bincount(cluster, weights=x[:, d], minlength=len(labels))
                      for d in range(3)], axis=1) / count[:, None]
    node[idx] = cluster
    return node, nodes


def absorbed_nodes(contracted: np.ndarray, node_of_vertex: np.ndarray, interior: np.ndarray,
                   cell: float) -> np.ndarray:
    """Curve nodes of the surgery that sit on the sheet.

    Parameters
    ----------
    contracted : (n, 3) float
    node_of_vertex : (n,) int
        Surgery node of each vertex (interior sheet vertices are nodes of their own).
    interior : (n,) bool
        Interior sheet vertices.
    cell : float
        Sheet node spacing: a node whose mean contracted position is within half of it of an
        interior sheet vertex is on the sheet.

    Returns
    -------
    (K,) bool over the surgery's nodes.
    """
    k = int(node_of_vertex.max()) + 1 if len(node_of_vertex) else 0
    out = np.zeros(k, bool)
    if not interior.any():
        return out
    curve = ~interior
    cnt = np.bincount(node_of_vertex[curve], minlength=k)
    mean = np.stack([np.bincount(node_of_vertex[curve], weights=contracted[curve, d], minlength=k)
                     for d in range(3)], axis=1) / np.maximum(cnt, 1)[:, None]
    has = cnt > 0
    d, _ = cKDTree(contracted[interior]).query(mean[has])
    out[np.flatnonzero(has)[d < 0.5 * cell]] = True
    return out


def sheet_complex(faces: np.ndarray, node_of_vertex: np.ndarray, sheet_faces: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Triangles and edges of the sheet over skeleton nodes.

    Parameters
    ----------
    faces : (F, 3) int
        Mesh triangles.
    node_of_vertex : (n,) int
        Skeleton node of every mesh vertex (sheet nodes inside the sheet, curve nodes around it).
    sheet_faces : (F,) bool
        Faces that belong to the sheet.

    Returns
    -------
    triangles : (T, 3) int64
        Distinct node triples of the sheet faces, sorted within each row and lexicographically;
        both sides of the wall map onto the same triples and count once.
    edges : (E, 2) int64
        The node pairs of all sheet-face edges with distinct ends (the triangles' edges and
        those of faces that collapse to an edge), unique, ``i < j``.
    """
    from .skeleton import unique_edges

    t = np.sort(node_of_vertex[faces[sheet_faces]], axis=1)
    e = unique_edges(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [0, 2]]]))
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2])]
    t = np.unique(t, axis=0) if len(t) else np.zeros((0, 3), np.int64)
    return t.astype(np.int64), e


def first_betti(n_nodes: int, edges: np.ndarray, triangles: np.ndarray) -> int:
    """Number of independent loops of a complex of nodes, edges and triangles that no triangle
    fills: ``E − V + C − rank ∂₂`` (over the reals), with the triangles' edges counted among
    the edges.

    ``rank ∂₂`` is the number of triangles minus the closed pockets they enclose; it is taken
    from a dense matrix of the sheet (skeleton sheets have hundreds of triangles), and is the
    number of triangles when there are none.
    """
    from .skeleton import unique_edges

    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    tri = np.unique(np.sort(tri, axis=1), axis=0) if len(tri) else tri
    e = unique_edges(np.concatenate([np.asarray(edges, np.int64).reshape(-1, 2),
                                     tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]))
    k = n_nodes
    if k == 0:
        return 0
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(k, k)) if len(e) \
        else sp.eye(k)
    comps = connected_components(adj, directed=False)[0]
    rank = 0
    if len(tri):
        # Boundary matrix restricted to the edges of the triangles (others have zero rows).
        te = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
        keys, inv = np.unique(te, axis=0, return_inverse=True)
        inv = inv.ravel().reshape(3, -1)
        d = np.zeros((len(keys), len(tri)))
        cols = np.arange(len(tri))
        d[inv[0], cols] = 1.0
        d[inv[1], cols] = 1.0
        d[inv[2], cols] = -1.0  # (a,b) + (b,c) − (a,c) for a < b < c
        rank = int(np.linalg.matrix_rank(d))
    return int(len(e) - k + comps - rank)
