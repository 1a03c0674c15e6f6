"""The skeleton data model: nodes and edges, the map from input vertices, ordered segments, a
vertex → (segment, position along it) map, and a rooted segment hierarchy.

Later stages build on these fields: skinning binds vertices to nodes along segments; skeleton
texture mapping puts a capsule on each segment and parameterises vertices by
``(vertex_segment, vertex_t, angle)``; matching and the union skeleton compare segment graphs
rooted at ``root``; animation transfer walks ``segment_parent``.
"""

from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, shortest_path

from .errors import InputError


def _adjacency(k: int, edges: np.ndarray) -> list[list[int]]:
    adj: list[list[int]] = [[] for _ in range(k)]
    for a, b in edges.tolist():
        adj[a].append(b)
        adj[b].append(a)
    for row in adj:
        row.sort()
    return adj


def unique_edges(edges: np.ndarray) -> np.ndarray:
    """(E, 2) int64 sorted, deduplicated, self-loops removed."""
    e = np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0) if len(e) else e


def trace_segments(k: int, edges: np.ndarray) -> list[np.ndarray]:
    """Split a graph into maximal chains between nodes of degree ≠ 2.

    A component that is a pure cycle becomes one closed segment whose first and last node are the
    same (it starts at its lowest index). Isolated nodes become one-node segments.

    Returns
    -------
    list of (m,) int64 node index arrays, in a deterministic order.
    """
    adj = _adjacency(k, edges)
    deg = np.array([len(a) for a in adj])
    seen_edge: set[tuple[int, int]] = set()
    segments: list[np.ndarray] = []
    for start in range(k):
        if deg[start] == 2:
            continue
        if deg[start] == 0:
            segments.append(np.array([start]))
            continue
        for nxt in adj[start]:
            key = (min(start, nxt), max(start, nxt))
            if key in seen_edge:
                continue
            path = [start]
            prev, cur = start, nxt
            seen_edge.add(key)
            while deg[cur] == 2:
                path.append(cur)
                a, b = adj[cur]
                step = b if a == prev else a
                seen_edge.add((min(cur, step), max(cur, step)))
                prev, cur = cur, step
            path.append(cur)
            segments.append(np.array(path))
    # Pure cycles.
    for start in range(k):
        if deg[start] != 2:
            continue
        a = adj[start][0]
        if (min(start, a), max(start, a)) in seen_edge:
            continue
        path = [start]
        prev, cur = start, a
        seen_edge.add((min(start, a), max(start, a)))
        while cur != start:
            path.append(cur)
            x, y = adj[cur]
            step = y if x == prev else x
            seen_edge.add((min(cur, step), max(cur, step)))
            prev, cur = cur, step
        path.append(start)
        segments.append(np.array(path))
    return segments


def _graph_distances(nodes: np.ndarray, edges: np.ndarray, sources=None) -> np.ndarray:
    k = len(nodes)
    if len(edges) == 0:
        d = np.full((k if sources is None else len(sources), k), np.inf)
        idx = np.arange(k) if sources is None else np.asarray(sources)
        d[np.arange(len(idx)), idx] = 0
        return d
    length = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    g = sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(k, k)).tocsr()
    return shortest_path(g, directed=False, indices=sources)


def choose_root(nodes: np.ndarray, edges: np.ndarray) -> int:
    """The most central junction (least eccentricity by edge length in its component, ties to
    the lower index), else the most central node of the largest component."""
    k = len(nodes)
    if k == 0:
        return -1
    deg = np.bincount(edges.ravel(), minlength=k) if len(edges) else np.zeros(k, int)
    ncomp, label = connected_components(
        sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(k, k))
        if len(edges) else sp.eye(k), directed=False)
    big = np.argmax(np.bincount(label))
    members = np.flatnonzero(label == big)
    junctions = members[deg[members] >= 3]
    cand = junctions if len(junctions) else members
    d = _graph_distances(nodes, edges, cand)
    d = d[:, members]
    ecc = np.max(np.where(np.isfinite(d), d, 0), axis=1)
    return int(cand[np.argmin(ecc)])


def orient_segments(segments: list[np.ndarray], root: int, k: int):
    """Orient segments away from ``root`` and give each its parent segment (BFS over segments).

    Returns
    -------
    segments : list of (m,) int64, first node nearer the root
    parent : (S,) int64, -1 for segments touching the root and for the first segment of every
        other component.
    """
    by_node: list[list[int]] = [[] for _ in range(k)]
    for s, seg in enumerate(segments):
        by_node[seg[0]].append(s)
        if seg[-1] != seg[0]:
            by_node[seg[-1]].append(s)
    parent = np.full(len(segments), -2, dtype=np.int64)
    out = list(segments)
    order = [root] + [int(s[0]) for s in segments]
    for start in order:
        if start < 0 or all(parent[s] != -2 for s in by_node[start]):
            continue
        queue = deque([(start, -1)])
        visited_nodes = {start}
        while queue:
            node, via = queue.popleft()
            for s in by_node[node]:
                if parent[s] != -2:
                    continue
                seg = out[s]
                if seg[0] != node:
                    seg = seg[::-1].copy()
                out[s] = seg
                parent[s] = via
                end = int(seg[-1])
                if end not in visited_nodes:
                    visited_nodes.add(end)
                    queue.append((end, s))
    parent[parent == -2] = -1
    return out, parent


def points_of_nodes(order: np.ndarray, start: np.ndarray, nodes: np.ndarray,
                    owners: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The points mapped to each of ``nodes`` (m,), joined in that order: (owner, point) flat
    arrays, the owner of a point being ``owners[i]`` (default ``i``) for ``nodes[i]``.
    ``order`` sorts the points by node (a stable argsort of the vertex map) and
    ``start`` (K + 1,) is each node's first position in it."""
    nodes = np.asarray(nodes, dtype=np.int64)
    owners = np.arange(len(nodes)) if owners is None else owners
    lo, size = start[nodes], start[nodes + 1] - start[nodes]
    idx = np.repeat(lo - (np.cumsum(size) - size), size) + np.arange(int(size.sum()))
    return np.repeat(owners, size), order[idx]


#: The fewest queries of one segment worth querying its k-d tree in threads (on every core): r88's
#: segments of ~3k points each 34 → 22 ms per call; the filigree's hundreds of short segments
#: were slower with threads.
_QUERIES_PER_THREAD = 1024


def segment_coordinates(nodes: np.ndarray, segments: list[np.ndarray], vertex_node: np.ndarray,
                        points: np.ndarray, spacing: float | None = None):
    """Each point's segment and normalised arc-length position ``t ∈ [0, 1]`` along it.

    A point is projected on the whole polyline of every segment through its node and keeps the
    nearest (for a node shared by several segments, the nearest of them). On a tube, the points
    with equal ``t`` form a cross-section, whatever the node assignment was.

    Parameters
    ----------
    nodes : (K, 3), segments : list of (m,) int, vertex_node : (N,) int, points : (N, 3)
    spacing : float, optional
        Sampling step of the polylines (default: 1/8 of the shortest non-zero edge, at least
        1/2000 of the segment's length).

    Returns
    -------
    segment : (N,) int64, t : (N,) float64
    """
    from scipy.spatial import cKDTree

    n = len(points)
    k = len(nodes)
    best_seg = np.full(n, -1, dtype=np.int64)
    best_t = np.zeros(n)
    best_d = np.full(n, np.inf)
    order = np.argsort(vertex_node, kind="stable")
    vstart = np.searchsorted(vertex_node[order], np.arange(k + 1))
    for s, seg in enumerate(segments):
        # The points of the segment's nodes.
        _, vs = points_of_nodes(order, vstart, np.unique(seg))
        if len(vs) == 0:
            continue
        pts = nodes[seg]
        if len(seg) == 1:
            d = np.linalg.norm(points[vs] - pts[0], axis=1)
            t = np.zeros(len(vs))
        else:
            step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            total = float(step.sum())
            if total <= 0:
                d = np.linalg.norm(points[vs] - pts[0], axis=1)
                t = np.zeros(len(vs))
            else:
                h = spacing or max(step[step > 0].min() / 8.0, total / 2000.0)
                # (The shortest edge's step / h is 8 exactly; rounding must not make it 9.)
                per = np.maximum(np.ceil(step / h - 1e-9).astype(int), 1)
                e = np.repeat(np.arange(len(per)), per)
                first = np.cumsum(per) - per
                u = np.append((np.arange(len(e)) - first[e]) / per[e], 1.0)
                e = np.append(e, len(step) - 1)
                samples = pts[e] + u[:, None] * (pts[e + 1] - pts[e])
                arc = np.concatenate([[0.0], np.cumsum(step)])
                sarc = arc[e] + u * step[e]
                d, idx = cKDTree(samples).query(
                    points[vs], workers=-1 if len(vs) >= _QUERIES_PER_THREAD else 1)
                t = sarc[idx] / total
        take = d < best_d[vs]
        best_d[vs[take]] = d[take]
        best_seg[vs[take]] = s
        best_t[vs[take]] = t[take]
    return best_seg, np.clip(best_t, 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A curve skeleton of a mesh, in the input's units.

    Attributes
    ----------
    nodes : (K, 3) float64
    edges : (E, 2) int64
        Unique undirected edges, ``i < j``.
    vertex_node : (N,) int64
        The node of every input vertex.
    radii : (K,) float64
        Mean distance from each node to the input vertices mapped to it.
    segments : tuple of (m_s,) int64
        Maximal chains of nodes between ends and junctions, ordered away from ``root``; a closed
        loop repeats its first node at the end.
    segment_parent : (S,) int64
        The segment each one hangs from (-1 at the root).
    root : int
        Root node (the most central junction by default).
    vertex_segment : (N,) int64
    vertex_t : (N,) float64
        Position of each input vertex along its segment, by arc length, in [0, 1].
    faces : (T, 3) int64
        Sheet triangles over ``nodes`` (empty for a pure curve skeleton).
    params : dict
        The parameters that produced it.
    timings : dict
        Seconds per stage.
    diagnostics : dict
        Contraction iterations, stop reason, CG iterations, collapse rounds, ...
    """

    nodes: np.ndarray
    edges: np.ndarray
    vertex_node: np.ndarray
    radii: np.ndarray
    segments: tuple = ()
    segment_parent: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    root: int = -1
    vertex_segment: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    vertex_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))
    params: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)

    # --- graph figures -------------------------------------------------------------------------
    @property
    def degree(self) -> np.ndarray:
        """(K,) int64 node degrees."""
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes))

    @property
    def leaves(self) -> np.ndarray:
        """Indices of degree-1 nodes."""
        return np.flatnonzero(self.degree == 1)

    @property
    def junctions(self) -> np.ndarray:
        """Indices of nodes of degree ≥ 3."""
        return np.flatnonzero(self.degree >= 3)

    @property
    def cycle_rank(self) -> int:
        """The number of independent loops: E − V + C for a curve skeleton; with sheet
        triangles, the loops that no triangle fills (the first Betti number of the complex, see
        :func:`jaxskel.sheet.first_betti`)."""
        if len(self.faces):
            from .sheet import first_betti

            return first_betti(len(self.nodes), self.edges, self.faces)
        from .quality import cycle_rank

        return cycle_rank(len(self.nodes), self.edges)

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def from_graph(cls, nodes, edges, vertex_node, points, *, coordinates: bool = True,
                   **kw) -> Skeleton:
        """Build segments, root, hierarchy, radii and vertex coordinates from a node graph.

        Parameters
        ----------
        nodes : (K, 3), edges : (E, 2), vertex_node : (N,)
        points : (N, 3)
            The input vertices (for radii and positions along segments).
        coordinates : bool
            Compute ``vertex_segment`` and ``vertex_t`` (the costly part: a projection of every
            point on its segments). ``False`` leaves them empty, for the intermediate graphs of
            the clean-up stages, which rebuild the skeleton again; :meth:`with_vertex_map`
            fills them in.
        """
        nodes = np.asarray(nodes, dtype=np.float64)
        edges = unique_edges(edges)
        vertex_node = np.asarray(vertex_node, dtype=np.int64)
        k = len(nodes)
        d = np.linalg.norm(points - nodes[vertex_node], axis=1)
        cnt = np.bincount(vertex_node, minlength=k)
        radii = np.bincount(vertex_node, weights=d, minlength=k) / np.maximum(cnt, 1)
        if (cnt == 0).any() and len(edges):
            # Nodes without vertices take the mean radius of their neighbours.
            nb_sum = np.bincount(edges.ravel(), weights=np.repeat(radii, 1)[edges[:, ::-1]].ravel(),
                                 minlength=k)
            nb_cnt = np.bincount(edges.ravel(), weights=(cnt[edges[:, ::-1]] > 0).ravel(),
                                 minlength=k)
            radii = np.where(cnt > 0, radii, nb_sum / np.maximum(nb_cnt, 1))
        segments = trace_segments(k, edges)
        root = kw.pop("root", None)
        root = choose_root(nodes, edges) if root is None else int(root)
        segments, parent = orient_segments(segments, root, k)
        if coordinates:
            vseg, vt = segment_coordinates(nodes, segments, vertex_node, points)
        else:
            vseg, vt = np.zeros(0, np.int64), np.zeros(0)
        return cls(nodes=nodes, edges=edges, vertex_node=vertex_node, radii=radii,
                   segments=tuple(segments), segment_parent=parent, root=root,
                   vertex_segment=vseg, vertex_t=vt, **kw)

    def with_vertex_map(self, vertex_node, points) -> Skeleton:
        """A copy over the points ``points`` (N, 3), mapped to nodes by ``vertex_node`` (N,),
        with their segments and positions along them; nodes, edges, segments and radii stay."""
        vertex_node = np.asarray(vertex_node, dtype=np.int64)
        vseg, vt = segment_coordinates(self.nodes, list(self.segments), vertex_node,
                                       np.asarray(points, dtype=np.float64))
        return replace(self, vertex_node=vertex_node, vertex_segment=vseg, vertex_t=vt)

    # --- input / output --------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dictionary (coordinates in the input's units)."""
        return {
            "format": "jaxskel.skeleton/1",
            "nodes": self.nodes.tolist(),
            "edges": self.edges.tolist(),
            "vertex_node": self.vertex_node.tolist(),
            "radii": self.radii.tolist(),
            "segments": [s.tolist() for s in self.segments],
            "segment_parent": self.segment_parent.tolist(),
            "root": int(self.root),
            "vertex_segment": self.vertex_segment.tolist(),
            "vertex_t": self.vertex_t.tolist(),
            "faces": self.faces.tolist(),
            "params": self.params,
            "timings": self.timings,
            "diagnostics": self.diagnostics,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        try:
            return cls(
                nodes=np.asarray(d["nodes"], dtype=np.float64).reshape(-1, 3),
                edges=np.asarray(d["edges"], dtype=np.int64).reshape(-1, 2),
                vertex_node=np.asarray(d["vertex_node"], dtype=np.int64),
                radii=np.asarray(d["radii"], dtype=np.float64),
                segments=tuple(np.asarray(s, dtype=np.int64) for s in d.get("segments", [])),
                segment_parent=np.asarray(d.get("segment_parent", []), dtype=np.int64),
                root=int(d.get("root", -1)),
                vertex_segment=np.asarray(d.get("vertex_segment", []), dtype=np.int64),
                vertex_t=np.asarray(d.get("vertex_t", []), dtype=np.float64),
                faces=np.asarray(d.get("faces", []), dtype=np.int64).reshape(-1, 3),
                params=d.get("params", {}), timings=d.get("timings", {}),
                diagnostics=d.get("diagnostics", {}),
            )
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(
                f"jaxskel.Skeleton.load: not a jaxskel skeleton JSON ({exc}).") from exc

    def save(self, path) -> Path:
        """Save by extension: ``.json`` (everything) or ``.obj`` (``v``/``l`` polyline, plus ``f``
        for sheet triangles), which Blender and MeshLab open."""
        path = Path(path)
        if path.suffix.lower() == ".json":
            path.write_text(json.dumps(self.to_dict(), allow_nan=False))
        elif path.suffix.lower() == ".obj":
            lines = ["# jaxskel curve skeleton"]
            lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in self.nodes]
            lines += [f"l {a + 1} {b + 1}" for a, b in self.edges]
            lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in self.faces]
            path.write_text("\n".join(lines) + "\n")
        else:
            raise InputError(f"Skeleton.save({str(path)!r}): use a .json or .obj path.")
        return path

    @classmethod
    def load(cls, path) -> Skeleton:
        """Read a skeleton saved as JSON."""
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"jaxskel.Skeleton.load({str(path)!r}): {exc}") from exc

    def in_frame(self, frame) -> Skeleton:
        """The skeleton moved from a model's own frame into the input's, by the
        :class:`jaxskel.meshgraph.Frame` of :func:`jaxskel.meshgraph.canonical`: nodes through
        ``frame.back``, radii ``× frame.scale``."""
        return replace(self, nodes=frame.back(self.nodes), radii=self.radii * frame.scale)

    def with_(self, **kw) -> Skeleton:
        """A copy with some fields replaced."""
        return replace(self, **kw)
