"""HOST graph conversion (seed §3.1, "Graph Conversion"): clean the input, bridge touching
components, drop spurious edges, normalise scale, and fix the padded neighbourhoods the jitted
kernels use unchanged through every contraction iteration.

The neighbourhood of vertex ``i`` is a padded row of *slots*. Slot ``(i, k)`` names a neighbour
``j = ring[i, k]`` and up to ``P`` vertices ``o = opposite[i, k, p]`` such that ``(i, j, o)`` is a
triangle. The cotangent weight of the slot is ``Σ_p cot∠(i o j) + ring_bias[i, k]`` (seed eq. 1),
which the kernels recompute from the current positions. Meshes fill the opposites from their faces
(so the operator is symmetric); point clouds fill them from local Delaunay rings; bridge edges
between components have no opposites and a constant ``ring_bias``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import constants as C
from .errors import InputError
from .io import read, unique_rows, unique_values

#: On a mesh, at most this many triangles per edge contribute opposite angles; the rest of a
#: non-manifold fan is ignored (such inputs are better served by the point path, whose
#: triangulation keeps every triangle).
MAX_OPPOSITES = 4


@dataclass(frozen=True, eq=False)
class MeshGraph:
    """A cleaned mesh with fixed padded neighbourhoods, in normalised coordinates.

    Attributes
    ----------
    positions : (n, 3) float64
        Graph vertices, centred on their mean and divided by their RMS radius (unit-free).
    faces : (F, 3) int64
        Triangles over ``positions``, consistently indexed, no duplicates or degenerates.
    ring : (n, R) int32
        Neighbour of each slot; padded slots point at the row's own vertex.
    ring_mask : (n, R) bool
    ring_bias : (n, R) float64
        Constant weight added to each slot (non-zero on bridge edges only).
    corner : (n, R, P) int64
        The face corners facing each slot's edge, ``3f + c`` for the corner of ``faces[f]`` at
        ``faces[f, (c + 2) % 3]``, which faces the edge ``faces[f, c]``–``faces[f, (c + 1) % 3]``;
        ``3F`` on padding (:attr:`jaxskel.laplacian.Neighbourhoods.corner`). The third vertices
        of the triangles on each slot's edge, :attr:`opposite` with :attr:`opposite_mask`,
        are read from it.
    center : (3,) float64
    scale : float
        ``input units = positions * scale + center``.
    input_vertices : (N, 3) float64
        The input's vertices, untouched, in its units and order.
    vertex_of_input : (N,) int64
        Graph vertex of each input vertex (welded duplicates share one; unreferenced vertices take
        the nearest graph vertex).
    bridges : (B, 2) int64
        Edges added between nearly touching components.
    report : dict
        What cleaning did: counts of welded, degenerate, duplicate, spurious-edge faces, components.
        Point clouds (:mod:`jaxskel.cloud`) have ``report["cloud"] = True``.
    normals : (n, 3) float64 or None
        Outward unit normals of a point cloud's points (None for meshes, whose normals come
        from the faces).
    outliers : (N,) bool or None
        Input points a point cloud left out of its neighbourhoods as outliers; they map to the
        graph vertex of their nearest inlier but do not shape the skeleton.
    """

    positions: np.ndarray
    faces: np.ndarray
    ring: np.ndarray
    ring_mask: np.ndarray
    ring_bias: np.ndarray
    corner: np.ndarray
    center: np.ndarray
    scale: float
    input_vertices: np.ndarray
    vertex_of_input: np.ndarray
    bridges: np.ndarray
    report: dict = field(default_factory=dict)
    normals: np.ndarray | None = None
    outliers: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of graph vertices."""
        return len(self.positions)

    @cached_property
    def _opposites(self) -> tuple[np.ndarray, np.ndarray]:
        return opposites(self.faces, self.corner)

    @property
    def opposite(self) -> np.ndarray:
        """(n, R, P) int32 third vertex of each triangle on a slot's edge (of :attr:`corner`);
        padding points at the row's own vertex."""
        return self._opposites[0]

    @property
    def opposite_mask(self) -> np.ndarray:
        """(n, R, P) bool, the real entries of :attr:`opposite`."""
        return self._opposites[1]

    @property
    def vertices(self) -> np.ndarray:
        """(n, 3) float64 graph vertices in the input's units."""
        return self.positions * self.scale + self.center

    def to_input_units(self, points: np.ndarray) -> np.ndarray:
        """Map ``(..., 3)`` normalised coordinates back to the input's units."""
        return np.asarray(points) * self.scale + self.center

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal in the input's units."""
        v = self.vertices
        return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))

    @cached_property
    def axes(self) -> np.ndarray:
        """(3, 3) rotation whose columns are the principal axes of the graph's vertices: the
        kernels and the host's ray frames work in ``positions @ axes``, a frame that moves with
        the model, so a rigid motion of the input moves the skeleton with it to rounding (see
        :func:`principal_axes`)."""
        return principal_axes(self.positions)

    @cached_property
    def _pose_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Each graph vertex in a frame of three input vertices: ``anchor`` (n, 3) their indices
        a, b, c (a the nearest; b, c the pair of the next nearest that spans the widest
        triangle with it) and ``coords`` (n, 3) the vertex's coordinates along ``b − a``,
        ``c − a`` and ``m = (b − a) × (c − a) / √|(b − a) × (c − a)|``, whose length scales
        with the model as the edges do (see :func:`_from_frames`). A graph vertex on an input
        vertex has coordinates 0 there."""
        pts = self.input_vertices
        k = min(C.POSE_FRAME_NEIGHBOURS, len(pts))
        _, near = cKDTree(pts).query(self.vertices, k=k)
        near = near.reshape(self.n, k)
        a = near[:, 0]
        if k < 3:
            return np.stack([a, a, a], axis=1), np.zeros((self.n, 3))
        i, j = np.triu_indices(k - 1, 1)
        base = pts[a][:, None]
        cross = np.cross(pts[near[:, 1 + i]] - base, pts[near[:, 1 + j]] - base)
        pick = np.argmax(np.linalg.norm(cross, axis=2), axis=1)
        anchor = np.stack([a, near[np.arange(self.n), 1 + i[pick]],
                           near[np.arange(self.n), 1 + j[pick]]], axis=1)
        basis = _frames(pts, anchor)
        # Collinear neighbours (no triangle) leave the frame singular: the vertex then follows
        # its nearest input vertex alone.
        ok = np.abs(np.linalg.det(basis)) > 1e-12 * np.maximum(
            np.linalg.norm(basis, axis=(1, 2)) ** 3, C.TINY)
        coords = np.zeros((self.n, 3))
        coords[ok] = np.linalg.solve(basis[ok], (self.vertices - pts[a])[ok][..., None])[..., 0]
        return anchor, coords

    @cached_property
    def _tree(self):
        from .bvh import FaceTree

        return FaceTree(self.vertices, self.faces)

    def face_tree(self):
        """The :class:`jaxskel.bvh.FaceTree` of the faces, in the input's units (built once)."""
        return self._tree

    @cached_property
    def orientation(self) -> float:
        """+1 when the stored triangles face outwards (positive enclosed volume), else -1."""
        v, f = self.positions, self.faces
        volume = np.einsum("ij,ij->", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])) / 6.0
        return 1.0 if volume >= 0 else -1.0

    def inward_normals(self) -> np.ndarray:
        """(n, 3) unit area-weighted vertex normals pointing into the model, in the input's frame.

        "Into" is decided by :attr:`orientation`, so a closed mesh stored with inward-facing
        triangles gets the same normals as its outward-facing copy.
        """
        if self.normals is not None:
            return -self.normals
        return -self.orientation * vertex_normals(self.positions, self.faces)

    def edges(self) -> np.ndarray:
        """(E, 2) int64 unique undirected edges of the neighbourhood graph (faces and bridges)."""
        i = np.repeat(np.arange(self.n), self.ring.shape[1])[self.ring_mask.ravel()]
        j = self.ring[self.ring_mask].astype(np.int64)
        keep = i < j
        return np.stack([i[keep], j[keep]], axis=1)

    def posed(self, input_vertices) -> MeshGraph:
        """The same graph in another pose of the input (same connectivity, same vertex order).

        Parameters
        ----------
        input_vertices : (N, 3) array
            The pose's vertices in the input's units, one per input vertex.

        Returns
        -------
        MeshGraph
            Same neighbourhoods and faces; each graph vertex moves with its input vertex. A
            decimated graph's vertex, which lies between input vertices, keeps its coordinates
            in the frame of three input vertices near it (:attr:`_pose_frames`), so that a
            rigid motion or a change of units of the pose moves the graph with it exactly,
            to rounding, and an articulated pose turns it with its part. The pose keeps this
            graph's scale, centred on its own mean.
        """
        pose = np.asarray(input_vertices, dtype=np.float64)
        if self.report.get("cloud"):
            raise InputError("MeshGraph.posed: a point cloud's points have no correspondence "
                             "between scans; load each scan on its own.")
        if pose.shape != self.input_vertices.shape:
            raise InputError(f"MeshGraph.posed: the pose must have one row per input vertex, "
                             f"shape {self.input_vertices.shape}; got {pose.shape}.")
        if not np.isfinite(pose).all():
            raise InputError("MeshGraph.posed: the pose contains NaN or inf.")
        anchor, coords = self._pose_frames
        moved = _from_frames(pose, anchor, coords)
        center = moved.mean(axis=0)
        return replace(self, positions=(moved - center) / self.scale, center=center,
                       input_vertices=pose)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals of triangles ``faces`` (F, 3) over ``vertices``
    (n, 3), on the side the triangles face; zero at a vertex of no (or only degenerate) faces."""
    v, f = vertices, faces
    fn = 0.5 * np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v, dtype=np.float64)
    for c in range(3):
        np.add.at(vn, f[:, c], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.where(norm > 0, vn / np.where(norm > 0, norm, 1.0), 0.0)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) a third of the area of the triangles ``faces`` (F, 3) around each of ``vertices``
    (n, 3): the surface each vertex stands for."""
    v, f = vertices, faces
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1)
    return np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(v))


def principal_axes(points: np.ndarray) -> np.ndarray:
    """(3, 3) proper rotation whose columns are the principal axes of ``points`` (m, 3), by
    decreasing variance, each pointing to the side where the points' third moment along it is
    positive (the last one completes a right-handed frame).

    Coordinates in this frame, ``(points - mean) @ axes``, do not change when the points are
    moved rigidly, so computations that are not exactly rotation-equivariant (CG stopped at a
    tolerance on each coordinate separately, ray frames chosen from the coordinate axes) give
    the same answer for every placement. Where two variances are equal (a sphere, a symmetric
    torus) the axes in their plane are arbitrary, and so is that part of the frame.
    """
    x = np.asarray(points, dtype=np.float64)
    x = x - x.mean(axis=0)
    _, vecs = np.linalg.eigh(x.T @ x)
    axes = vecs[:, ::-1].copy()
    skew = np.sum((x @ axes) ** 3, axis=0)
    axes[:, :2] *= np.where(skew[:2] < 0, -1.0, 1.0)
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return axes


def centre_and_scale(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The mean of ``points`` (m, 3) and their RMS distance from it: the normalised frame's
    origin and unit."""
    center = points.mean(axis=0)
    return center, float(np.sqrt(np.mean(np.sum((points - center) ** 2, axis=1))))


def snap(x: np.ndarray) -> np.ndarray:
    """``x`` rounded to multiples of ``C.SNAP`` (an absolute grid, for coordinates of a frame
    whose RMS radius is 1).

    Two placements of one model reach that frame with coordinates that differ in their last
    bits; on the grid they are the same numbers, unless one falls within that difference
    (about 1e-15) of a grid boundary (a chance of 1e-15 / 1.5e-8 per coordinate). The step is
    far below any mesh's resolution, so the geometry does not change.
    """
    return np.round(np.asarray(x, dtype=np.float64) / C.SNAP) * C.SNAP


class Frame(NamedTuple):
    """A similarity from the input's frame into a model's own: ``y = (x − center) / scale @
    axes`` on the grid of :func:`snap` (:meth:`into`), and back (:meth:`back`)."""

    axes: np.ndarray      # (3, 3) principal axes as columns
    scale: float          # RMS radius, input units
    center: np.ndarray    # (3,) mean, input units

    @classmethod
    def of(cls, points: np.ndarray) -> Frame:
        center, scale = centre_and_scale(points)
        return cls(principal_axes(points), scale, center)

    def into(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) input coordinates in this frame, snapped."""
        return snap((np.asarray(x) - self.center) / self.scale @ self.axes)

    def back(self, y: np.ndarray) -> np.ndarray:
        """(..., 3) coordinates of this frame in the input's."""
        return (np.asarray(y) @ self.axes.T) * self.scale + self.center


def _frames(points: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """(n, 3, 3) frames whose columns are ``b − a``, ``c − a`` and ``(b − a) × (c − a)``
    divided by the square root of its length, for the anchor rows ``(a, b, c)``."""
    a, b, c = (points[anchor[:, t]] for t in range(3))
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    n = n / np.sqrt(np.maximum(np.linalg.norm(n, axis=1), C.TINY))[:, None]
    return np.stack([e1, e2, n], axis=2)


def _from_frames(points: np.ndarray, anchor: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Positions (n, 3) at ``coords`` in the frames of ``points``' anchors: exact to rounding
    under rigid motions and uniform scaling of ``points``."""
    return points[anchor[:, 0]] + np.einsum("nij,nj->ni", _frames(points, anchor), coords)


def canonical(graph: MeshGraph) -> tuple[MeshGraph, Frame]:
    """The graph in its model's own frame: principal axes, RMS radius 1, every coordinate on
    the grid of :func:`snap`. Returns the twin and the :class:`Frame` that maps it back.

    Two placements (rigid motions, changes of units) of one model give twins with the same
    bits, so everything computed on the twin, by any arithmetic, is the same for both; only
    the final turn back into the input's frame rounds differently. (Where two principal
    variances are equal, the axes in their plane follow the placement, and so does the twin.)
    """
    frame = Frame(graph.axes, graph.scale, graph.center)
    normals = None if graph.normals is None else graph.normals @ frame.axes
    twin = replace(graph, positions=snap(graph.positions @ frame.axes),
                   input_vertices=frame.into(graph.input_vertices),
                   center=np.zeros(3), scale=1.0, normals=normals)
    return twin, frame


def _weld(vertices: np.ndarray, tol: float) -> np.ndarray:
    """Map each vertex to a representative among vertices closer than ``tol`` (transitively)."""
    pairs = cKDTree(vertices).query_pairs(tol, output_type="ndarray")
    n = len(vertices)
    if len(pairs) == 0:
        return np.arange(n)
    adj = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    # Representative = lowest original index in the group, so the map is order-stable.
    rep = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep, label, np.arange(n))
    return rep[label]


def _face_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def _undirected_edges(faces: np.ndarray):
    """Edges of the faces: ``keys (E, 2)`` and the edge of each face corner's side,
    ``inverse (3F,)`` (side ``c`` of face ``f``, from ``faces[f, c]`` to ``faces[f, (c + 1) % 3]``,
    at ``3f + c``)."""
    if len(faces) == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    a = faces[:, [0, 1, 2]].ravel()
    b = faces[:, [1, 2, 0]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return unique_rows(np.stack([lo, hi], axis=1), return_inverse=True)


def _spurious_faces(v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces holding an edge far longer than the other edges at both of its ends (seed §3.1)."""
    keys, inverse = _undirected_edges(faces)
    length = np.linalg.norm(v[keys[:, 0]] - v[keys[:, 1]], axis=1)
    loglen = np.log(np.maximum(length, 1e-300))
    n = len(v)
    deg = np.bincount(keys.ravel(), minlength=n).astype(np.float64)
    s = np.bincount(keys.ravel(), weights=np.repeat(loglen, 2), minlength=n)
    # Geometric mean of the *other* edges at each end.
    others = np.maximum(deg[keys] - 1.0, 1.0)
    gm = np.exp((s[keys] - loglen[:, None]) / others)
    lonely = (deg[keys] <= 1.0).any(axis=1)
    bad_edge = (length > C.SPURIOUS_EDGE_RELATIVE * gm.max(axis=1)) & ~lonely
    return bad_edge[inverse].reshape(-1, 3).any(axis=1)


def _bridges(v: np.ndarray, faces: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, int]:
    """Edges between vertices of different components that nearly touch."""
    n = len(v)
    adj = sp.coo_matrix((np.ones(len(keys)), (keys[:, 0], keys[:, 1])), shape=(n, n))
    ncomp, label = connected_components(adj, directed=False)
    if ncomp == 1:
        return np.zeros((0, 2), np.int64), 1
    length = np.linalg.norm(v[keys[:, 0]] - v[keys[:, 1]], axis=1)
    deg = np.bincount(keys.ravel(), minlength=n)
    total = np.bincount(keys.ravel(), weights=np.repeat(length, 2), minlength=n)
    local = total / np.maximum(deg, 1)
    radius = C.BRIDGE_GAP_RELATIVE * local.max()
    pairs = cKDTree(v).query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64), ncomp
    i, j = pairs[:, 0], pairs[:, 1]
    gap = np.linalg.norm(v[i] - v[j], axis=1)
    ok = (label[i] != label[j]) & (gap < C.BRIDGE_GAP_RELATIVE * 0.5 * (local[i] + local[j]))
    pairs = np.sort(pairs[ok], axis=1)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    both = np.concatenate([keys, pairs])
    adj2 = sp.coo_matrix((np.ones(len(both)), (both[:, 0], both[:, 1])), shape=(n, n))
    return pairs.astype(np.int64), int(connected_components(adj2, directed=False)[0])


def neighbourhoods(n: int, faces: np.ndarray, extra_edges: np.ndarray, bias: float,
                   max_opposites: int | None = MAX_OPPOSITES, edges=None):
    """Fixed padded slots over faces plus extra (bridge) edges.

    ``max_opposites`` bounds the triangles per edge whose opposite angles count (the first ones
    in face order); ``None`` keeps them all, so that the weights are those of the whole
    triangle set, whatever order its faces and vertices come in. ``edges``: the faces'
    ``(keys, inverse)`` of :func:`_undirected_edges`, where the caller has them already.

    Returns
    -------
    ring, ring_mask, ring_bias, corner : see :class:`MeshGraph`.
    """
    keys, inverse = _undirected_edges(faces) if edges is None else edges
    ne = len(keys)
    # Opposites per undirected edge, ranked within the edge.
    order = np.argsort(inverse, kind="stable")
    e_sorted = inverse[order]
    start = np.searchsorted(e_sorted, np.arange(ne))
    rank = np.arange(len(order)) - start[e_sorted]
    count = np.bincount(inverse, minlength=ne)
    P = max(2, int(count.max(initial=0)))
    P = P if max_opposites is None else min(P, max_opposites)
    keep = rank < P
    edge_corner = np.full((ne + len(extra_edges), P), 3 * len(faces), dtype=np.int64)
    edge_corner[e_sorted[keep], rank[keep]] = order[keep]
    all_keys = np.concatenate([keys, extra_edges.reshape(-1, 2)]) if len(extra_edges) else keys
    edge_bias = np.zeros(len(all_keys))
    edge_bias[ne:] = bias
    # Directed slots: each undirected edge gives i->j and j->i sharing the same opposites.
    src = np.concatenate([all_keys[:, 0], all_keys[:, 1]])
    dst = np.concatenate([all_keys[:, 1], all_keys[:, 0]])
    scorner = np.concatenate([edge_corner, edge_corner])
    sbias = np.concatenate([edge_bias, edge_bias])
    order = np.lexsort((dst, src))
    src, dst, sbias, scorner = (a[order] for a in (src, dst, sbias, scorner))
    rowstart = np.searchsorted(src, np.arange(n))
    slot = np.arange(len(src)) - rowstart[src]
    R = int(max(1, slot.max(initial=0) + 1))
    self_idx = np.arange(n)
    ring = np.repeat(self_idx[:, None], R, axis=1)
    ring_mask = np.zeros((n, R), bool)
    ring_bias = np.zeros((n, R))
    ring[src, slot] = dst
    ring_mask[src, slot] = True
    ring_bias[src, slot] = sbias
    corner = np.full((n, R, P), 3 * len(faces), dtype=np.int64)
    corner[src, slot] = scorner
    return ring.astype(np.int32), ring_mask, ring_bias, corner


def opposites(faces: np.ndarray, corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The opposite vertex of each ``corner`` entry (see :class:`MeshGraph`): (n, R, P) int32,
    the row's own index where there is none, and the (n, R, P) bool mask of real entries."""
    flat = np.asarray(faces, np.int64).reshape(-1)
    has = corner < len(flat)
    t, c = np.divmod(np.where(has, corner, 0), 3)
    own = np.broadcast_to(np.arange(corner.shape[0])[:, None, None], corner.shape)
    vertex = flat[3 * t + (c + 2) % 3] if len(flat) else own
    return np.where(has, vertex, own).astype(np.int32), has


def build(vertices: np.ndarray, faces: np.ndarray, *, bridge: bool = True,
          max_vertices: int | None = None) -> MeshGraph:
    """Clean a validated triangle mesh and fix its neighbourhoods.

    Parameters
    ----------
    vertices : (N, 3) float64
        In any units.
    faces : (F, 3) int64
    bridge : bool
        Join nearly touching components with bridge edges.
    max_vertices : int, optional
        Decimate a cleaned mesh with more vertices than this (:mod:`jaxskel.decimate`); input
        vertices then map to the decimated vertex they were collapsed into.

    Returns
    -------
    MeshGraph
    """
    report: dict = {"input_vertices": len(vertices), "input_faces": len(faces)}
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    if not diag > 0:
        raise InputError(
            "jaxskel.load: all vertices coincide; there is no shape to skeletonize."
        )
    rep = _weld(vertices, C.WELD_RELATIVE * diag)
    report["welded"] = int((rep != np.arange(len(vertices))).sum())
    f = rep[faces]
    # Degenerate faces: repeated indices after welding, or (near) zero area.
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    degenerate |= _face_areas(vertices, f) <= C.DEGENERATE_AREA_RELATIVE * diag**2
    f = f[~degenerate]
    report["degenerate_faces"] = int(degenerate.sum())
    # Duplicate faces (same vertex set, either orientation): keep the first.
    _, first = unique_rows(np.sort(f, axis=1), return_index=True)
    report["duplicate_faces"] = int(len(f) - len(first))
    f = f[np.sort(first)]
    if len(f):
        bad = _spurious_faces(vertices, f)
        report["spurious_edge_faces"] = int(bad.sum())
        f = f[~bad]
    if len(f) == 0:
        raise InputError(
            "jaxskel.load: no usable triangle remains after removing degenerate and duplicate "
            "faces. The mesh has no area to contract."
        )
    used = unique_values(f)
    graph_of_vertex = np.full(len(vertices), -1, dtype=np.int64)
    graph_of_vertex[used] = np.arange(len(used))
    faces_g = graph_of_vertex[f]
    pos = vertices[used]
    # Every input vertex maps to a graph vertex: welded ones through their representative,
    # unreferenced ones to the nearest graph vertex.
    vertex_of_input = graph_of_vertex[rep]
    missing = vertex_of_input < 0
    report["unreferenced_vertices"] = int(missing.sum())
    if missing.any():
        vertex_of_input[missing] = cKDTree(pos).query(vertices[missing])[1]
    if max_vertices is not None and len(pos) > max_vertices:
        from .decimate import decimate

        # In the model's own frame, on the grid: quadric collapse follows rounding (the order of
        # near-equal costs), so a turned copy of the mesh would otherwise decimate differently.
        own = Frame.of(pos)
        coarse = decimate(own.into(pos), faces_g, int(max_vertices))
        if coarse is not None:
            report["decimated_from"] = len(pos)
            pos, faces_g, mapping = coarse
            pos = own.back(pos)
            vertex_of_input = mapping[vertex_of_input]
    center, scale = centre_and_scale(pos)
    positions = (pos - center) / scale
    keys, inverse = _undirected_edges(faces_g)
    per_edge = np.bincount(inverse, minlength=len(keys))
    directed = unique_rows(faces_g[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2))
    # Closed and consistently oriented: every edge in two faces, every half-edge once.
    report["closed"] = bool(np.all(per_edge == 2) and len(directed) == 3 * len(faces_g))
    if bridge:
        bridges, ncomp = _bridges(positions, faces_g, keys)
    else:
        bridges = np.zeros((0, 2), np.int64)
        n = len(positions)
        adj = sp.coo_matrix((np.ones(len(keys)), (keys[:, 0], keys[:, 1])), shape=(n, n))
        ncomp = int(connected_components(adj, directed=False)[0])
    report["bridges"] = len(bridges)
    report["components"] = ncomp
    ring, ring_mask, ring_bias, corner = neighbourhoods(
        len(positions), faces_g, bridges, C.BRIDGE_WEIGHT, edges=(keys, inverse)
    )
    return MeshGraph(
        positions=positions,
        faces=faces_g,
        ring=ring,
        ring_mask=ring_mask,
        ring_bias=ring_bias,
        corner=corner,
        center=center,
        scale=scale,
        input_vertices=vertices,
        vertex_of_input=vertex_of_input,
        bridges=bridges,
        report=report,
    )


def load(source, *, bridge: bool = True, max_vertices: int | None = None, points="auto",
         k: int | None = None) -> MeshGraph:
    """Read and convert any mesh or point cloud into a :class:`MeshGraph`.

    Parameters
    ----------
    source : path, trimesh.Trimesh, trimesh.PointCloud, (vertices, faces), (N, 3) array or MeshGraph
        Meshes in any format trimesh reads; point clouds as ``.xyz .txt .csv .pts .asc .npy``,
        a PLY without faces, or an array (see :func:`jaxskel.io.read_points`).
    bridge : bool
        Join mesh components that nearly touch (gap below half the local edge length).
    max_vertices : int, optional
        Decimate larger meshes to about this many vertices (needs ``jaxskel[large]``), and
        subsample larger point clouds to at most this many points; by default the graph keeps
        every vertex.
    points : "auto", True or False
        How to treat a mesh: ``"auto"`` (default) takes the point path (:mod:`jaxskel.cloud`)
        for a mesh that is not a closed manifold after cleaning (open, non-manifold,
        multi-component, soup) and the mesh path otherwise; True always takes the point path
        on the mesh's vertices, False never. Point clouds always take the point path.
    k : int, optional
        Neighbours per point on the point path (default ``0.02·n`` clamped to [8, 12]).

    Returns
    -------
    MeshGraph
        ``report["cloud"]`` tells which path was taken.

    Raises
    ------
    InputError
        On unreadable or empty input, missing faces, non-finite coordinates, bad indices, too
        few points.

    Examples
    --------
    >>> import jaxskel, trimesh
    >>> g = jaxskel.load(trimesh.creation.icosphere(subdivisions=2))
    >>> g.positions.shape, g.ring.shape[0]
    ((162, 3), 162)
    """
    if isinstance(source, MeshGraph):
        return source
    return from_read(read(source, "jaxskel.load"), bridge=bridge, max_vertices=max_vertices,
                     points=points, k=k)


def from_read(item, *, bridge: bool = True, max_vertices: int | None = None, points="auto",
              k: int | None = None) -> MeshGraph:
    """The :class:`MeshGraph` of what :func:`jaxskel.io.read` returned (``("mesh", vertices,
    faces)`` or ``("points", points, normals)``), with the options of :func:`load`: for
    callers that read a source once and need both its arrays and its graph."""
    from .cloud import cloud_graph, mesh_cloud

    if points not in ("auto", True, False):
        raise InputError(f"jaxskel.load(points={points!r}): use 'auto', True or False.")
    kind, a, b = item
    if kind == "points":
        if points is False:
            raise InputError("jaxskel.load(points=False): the input is a point cloud, which "
                             "has no faces for the mesh path; leave points='auto'.")
        return cloud_graph(a, b, k=k, max_points=max_vertices)
    if points is True:
        return mesh_cloud(a, b, k=k, max_points=max_vertices)
    try:
        graph = build(a, b, bridge=bridge, max_vertices=max_vertices)
    except InputError as exc:
        diag = float(np.linalg.norm(np.ptp(a, axis=0)))
        if points is False or "no usable triangle" not in str(exc) or \
                _face_areas(a, b).sum() <= C.DEGENERATE_AREA_RELATIVE * diag**2:
            raise
        # Every face was dropped as degenerate or spurious (slivers of a CAD mesh, a soup of
        # long triangles): the point path still has the vertices and the faces' area.
        return mesh_cloud(a, b, k=k, max_points=max_vertices,
                          report={"mesh_report": {"error": str(exc)}})
    if points == "auto" and not graph.report.get("closed"):
        return mesh_cloud(a, b, k=k, max_points=max_vertices,
                          report={"mesh_report": graph.report})
    return graph
