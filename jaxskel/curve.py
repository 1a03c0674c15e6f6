"""HOST clean-up of a curve-skeleton graph: merging near-duplicate nodes, pruning twigs, and the
low-sampled segment skeleton (seed §3.1).

Skeleton graphs are small (hundreds to a few thousand nodes), so plain Python over nodes is fine
here; nothing in this module loops over mesh vertices.
"""

from __future__ import annotations

import numpy as np

from . import constants as C
from .skeleton import Skeleton, trace_segments, unique_edges


class _Graph:
    """Mutable node graph with union-find relabelling of mesh vertices."""

    def __init__(self, nodes, edges, vertex_node, radii):
        self.nodes = np.asarray(nodes, dtype=np.float64).copy()
        self.radii = np.asarray(radii, dtype=np.float64).copy()
        self.vertex_node = np.asarray(vertex_node, dtype=np.int64).copy()
        self.alive = np.ones(len(self.nodes), bool)
        self.adj: list[set[int]] = [set() for _ in range(len(self.nodes))]
        for a, b in unique_edges(edges).tolist():
            self.adj[a].add(b)
            self.adj[b].add(a)
        self.into = np.arange(len(self.nodes))

    def merge(self, keep: int, gone: int, weight_keep: float, weight_gone: float) -> None:
        wsum = weight_keep + weight_gone
        if wsum > 0:
            a, b = weight_keep / wsum, weight_gone / wsum
            self.nodes[keep] = a * self.nodes[keep] + b * self.nodes[gone]
            self.radii[keep] = a * self.radii[keep] + b * self.radii[gone]
        for nb in self.adj[gone]:
            self.adj[nb].discard(gone)
            if nb != keep:
                self.adj[nb].add(keep)
                self.adj[keep].add(nb)
        self.adj[keep].discard(gone)
        self.adj[gone] = set()
        self.alive[gone] = False
        self.into[gone] = keep

    def remove(self, node: int, into: int) -> None:
        for nb in self.adj[node]:
            self.adj[nb].discard(node)
        self.adj[node] = set()
        self.alive[node] = False
        self.into[node] = into

    def result(self):
        # Resolve merge chains, then compact.
        into = self.into.copy()
        for _ in range(64):
            nxt = into[into]
            if np.array_equal(nxt, into):
                break
            into = nxt
        alive = np.flatnonzero(self.alive)
        new = np.full(len(self.nodes), -1, dtype=np.int64)
        new[alive] = np.arange(len(alive))
        edges = [(new[a], new[b]) for a in alive for b in self.adj[a] if a < b]
        edges = unique_edges(np.array(edges, dtype=np.int64).reshape(-1, 2))
        return self.nodes[alive], edges, new[into[self.vertex_node]], self.radii[alive]


def merge_close(nodes, edges, vertex_node, radii, relative: float = C.MERGE_RELATIVE):
    """Merge the two ends of every edge shorter than ``relative`` × the smaller end radius,
    unless they share a neighbour (merging those would close a triangle and lose a loop).

    Returns ``(nodes, edges, vertex_node, radii)``.
    """
    g = _Graph(nodes, edges, vertex_node, radii)
    count = np.bincount(g.vertex_node, minlength=len(g.nodes)).astype(np.float64)
    e = unique_edges(edges)
    if len(e) == 0:
        return g.result()
    length = np.linalg.norm(g.nodes[e[:, 0]] - g.nodes[e[:, 1]], axis=1)
    score = length / np.maximum(np.minimum(g.radii[e[:, 0]], g.radii[e[:, 1]]), 1e-300)
    for idx in np.argsort(score, kind="stable"):
        if score[idx] >= relative:
            break
        a, b = (int(v) for v in e[idx])
        while not g.alive[a]:
            a = int(g.into[a])
        while not g.alive[b]:
            b = int(g.into[b])
        if a == b or b not in g.adj[a]:
            continue
        d = np.linalg.norm(g.nodes[a] - g.nodes[b])
        if d >= relative * min(g.radii[a], g.radii[b]) or g.adj[a] & g.adj[b]:
            continue
        keep, gone = (a, b) if count[a] >= count[b] else (b, a)
        g.merge(keep, gone, count[keep], count[gone])
        count[keep] += count[gone]
    return g.result()


def prune_twigs(nodes, edges, vertex_node, radii, relative: float = C.TWIG_RELATIVE):
    """Remove leaf branches that are bumps rather than limbs.

    A leaf branch runs from a degree-1 node to the first junction. It is a bump when it reaches
    less than ``relative`` × its own radius beyond the junction's radius:
    ``length − r_junction < relative · r_branch``. Its vertices go to the junction. Repeats until
    nothing changes; branches of a junction-free path are never pruned.

    Returns ``(nodes, edges, vertex_node, radii)``.
    """
    g = _Graph(nodes, edges, vertex_node, radii)
    changed = True
    while changed:
        changed = False
        leaves = [i for i in range(len(g.nodes)) if g.alive[i] and len(g.adj[i]) == 1]
        candidates = []
        for leaf in leaves:
            path = [leaf]
            prev, cur = leaf, next(iter(g.adj[leaf]))
            length = float(np.linalg.norm(g.nodes[cur] - g.nodes[leaf]))
            while len(g.adj[cur]) == 2:
                path.append(cur)
                nxt = next(v for v in g.adj[cur] if v != prev)
                length += float(np.linalg.norm(g.nodes[nxt] - g.nodes[cur]))
                prev, cur = cur, nxt
            if len(g.adj[cur]) < 3:
                continue  # a path: no junction to hang from
            r_branch = float(np.median(g.radii[path]))
            reach = length - g.radii[cur]
            if reach < relative * r_branch:
                candidates.append((reach / max(r_branch, 1e-300), path, cur))
        # Prune the shortest twig at each junction first; re-evaluate after each round.
        done_junctions: set[int] = set()
        for _, path, junction in sorted(candidates, key=lambda c: c[0]):
            if junction in done_junctions or len(g.adj[junction]) < 3:
                continue
            for node in path:
                g.remove(node, junction)
            done_junctions.add(junction)
            changed = True
    return g.result()


def _douglas_peucker(points: np.ndarray, tol: np.ndarray, keep_extra) -> np.ndarray:
    """Indices kept by Douglas–Peucker with per-point tolerance, plus any point for which
    ``keep_extra(i, j)`` says the chord i→j is not acceptable."""
    keep = np.zeros(len(points), bool)
    keep[[0, -1]] = True
    stack = [(0, len(points) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        ab = b - a
        L2 = float(ab @ ab)
        p = points[i + 1:j]
        u = np.clip(((p - a) @ ab) / L2, 0, 1) if L2 > 0 else np.zeros(len(p))
        d = np.linalg.norm(p - (a + u[:, None] * ab), axis=1)
        far = int(np.argmax(d / tol[i + 1:j]))
        if d[far] > tol[i + 1 + far] or not keep_extra(i, j):
            m = i + 1 + far
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


def segment_skeleton(skel: Skeleton, points: np.ndarray, inside=None,
                     tolerance: float = 0.5) -> Skeleton:
    """Low-sampled segment skeleton: nodes at ends, junctions and bends.

    Each segment's polyline is simplified by Douglas–Peucker with tolerance ``tolerance`` × the
    local radius; a chord is also split when ``inside`` reports that part of it leaves the model
    (seed §3.1: "checking for intersection of skeleton segments with surface of the model").

    Parameters
    ----------
    skel : Skeleton
    points : (N, 3)
        The input vertices.
    inside : callable, optional
        ``inside(points (m, 3)) -> (m,) bool``; without it only the bend tolerance applies.
    tolerance : float
        Relative to the node radii.
    """
    k = len(skel.nodes)
    kept = np.zeros(k, bool)
    # For every old node, the kept node it maps to (by arc length along its segment).
    remap = np.arange(k)
    new_edges = []
    for seg in skel.segments:
        if len(seg) == 1:
            kept[seg[0]] = True
            continue
        pts = skel.nodes[seg]
        tol = tolerance * np.maximum(skel.radii[seg], 1e-12)

        def chord_ok(i, j, pts=pts):
            if inside is None:
                return True
            s = np.linspace(0, 1, 9)[1:-1]
            return bool(np.all(inside(pts[i] + s[:, None] * (pts[j] - pts[i]))))

        idx = _douglas_peucker(pts, tol, chord_ok)
        kept[seg[idx]] = True
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        # Nearest kept node along the segment, by arc length (ends stay where they are).
        nearest = idx[np.argmin(np.abs(arc[:, None] - arc[idx][None, :]), axis=1)]
        inner = seg[1:-1]
        remap[inner] = seg[nearest[1:-1]]
        new_edges += [(seg[a], seg[b]) for a, b in zip(idx[:-1], idx[1:], strict=True)]
    kept_idx = np.flatnonzero(kept)
    new_id = np.full(k, -1, dtype=np.int64)
    new_id[kept_idx] = np.arange(len(kept_idx))
    edges = unique_edges(new_id[np.array(new_edges, dtype=np.int64).reshape(-1, 2)])
    vertex_node = new_id[remap[skel.vertex_node]]
    root = int(new_id[skel.root]) if skel.root >= 0 and new_id[skel.root] >= 0 else None
    out = Skeleton.from_graph(skel.nodes[kept_idx], edges, vertex_node, points, root=root,
                              params=skel.params, timings=skel.timings,
                              diagnostics={**skel.diagnostics, "segment_skeleton": True})
    return out


__all__ = ["merge_close", "prune_twigs", "segment_skeleton", "trace_segments"]


def recentre(skel: Skeleton, points: np.ndarray, iterations: int = 3,
             window: int = 2, weights: np.ndarray | None = None,
             smoothing: float = 0.0) -> Skeleton:
    """Centre interior segment nodes in their cross-sections.

    For an interior node ``j`` of a segment, the tangent is the chord between its neighbours and
    the cross-section is the slab of input vertices, mapped to the nodes ``j − window … j +
    window``, that lie within half a node spacing of the plane through the node perpendicular to
    the tangent. The node moves, within that plane, to the slab's centroid. A leaf moves sideways
    to the centroid of its own vertices; junctions stay.

    Notes
    -----
    Departs from Au et al. §4.2, whose refinement moves a node by the mean displacement of the
    vertices collapsed into it. On a tube those vertices are often a lopsided part of a ring, and
    the skeleton zigzags around the axis; a perpendicular slab is a whole ring, and its centroid
    lies on the axis. ``weights`` (N,), e.g. vertex areas, make the centroid that of the surface
    rather than of the vertices, so that uneven sampling does not pull it sideways.
    """
    w_all = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=np.float64)
    nodes = skel.nodes.copy()
    k = len(nodes)
    deg = skel.degree
    order = np.argsort(skel.vertex_node, kind="stable")
    start = np.searchsorted(skel.vertex_node[order], np.arange(k + 1))
    for _ in range(iterations):
        new = nodes.copy()
        for seg in skel.segments:
            m = len(seg)
            if m < 3:
                continue
            for j in range(1, m - 1):
                a, c, b = nodes[seg[j - 1]], nodes[seg[j]], nodes[seg[j + 1]]
                t = b - a
                tn = float(np.linalg.norm(t))
                if tn <= 0:
                    continue
                t = t / tn
                lo, hi = max(0, j - window), min(m, j + window + 1)
                pool = np.concatenate([order[start[v]:start[v + 1]] for v in seg[lo:hi]])
                if len(pool) < 6:
                    continue
                half = 0.25 * (np.linalg.norm(c - a) + np.linalg.norm(b - c))
                off = points[pool] - c
                along = off @ t
                sel = np.abs(along) <= half
                if sel.sum() < 6:
                    continue
                ws = w_all[pool][sel]
                if not ws.sum() > 0:
                    continue
                shift = (ws[:, None] * off[sel]).sum(axis=0) / ws.sum()
                new[seg[j]] = c + shift - (shift @ t) * t
            # A leaf moves sideways onto the centroid of its own vertices (the cap of a limb).
            for end, nxt in ((0, 1), (m - 1, m - 2)):
                leaf = seg[end]
                if deg[leaf] != 1:
                    continue
                t = nodes[leaf] - nodes[seg[nxt]]
                tn = float(np.linalg.norm(t))
                own = order[start[leaf]:start[leaf + 1]]
                ws = w_all[own]
                if tn <= 0 or len(own) < 6 or not ws.sum() > 0:
                    continue
                t = t / tn
                shift = (ws[:, None] * (points[own] - nodes[leaf])).sum(axis=0) / ws.sum()
                new[leaf] = nodes[leaf] + shift - (shift @ t) * t
        nodes = new
        if smoothing > 0:
            # Taubin smoothing along each chain (ends and junctions fixed): a shrinking step λ and
            # an inflating step μ = −(λ + 0.03), so that loops and bends do not shrink.
            for step in (smoothing, -(smoothing + 0.03)):
                for seg in skel.segments:
                    if len(seg) >= 3:
                        mid = 0.5 * (nodes[seg[:-2]] + nodes[seg[2:]])
                        nodes[seg[1:-1]] = (1 - step) * nodes[seg[1:-1]] + step * mid
    return Skeleton.from_graph(nodes, skel.edges, skel.vertex_node, points, root=skel.root,
                               params=skel.params, timings=skel.timings,
                               diagnostics=skel.diagnostics)


def densify(skel: Skeleton, points: np.ndarray, relative: float = 1.0) -> Skeleton:
    """Split every edge longer than ``relative`` × the smaller radius of its ends, then give each
    input vertex the node nearest (by arc length) to its projection on its segment.

    Connectivity surgery leaves few nodes where the contraction was coarse; a long chord cuts
    corners of a bent limb. Short edges let :func:`recentre` follow the shape.
    """
    nodes = [skel.nodes]
    edges = []
    radii = [skel.radii]
    k = len(skel.nodes)
    for a, b in skel.edges.tolist():
        r = max(min(skel.radii[a], skel.radii[b]), 1e-12)
        length = float(np.linalg.norm(skel.nodes[b] - skel.nodes[a]))
        parts = int(min(np.ceil(length / (relative * r)), 64))
        if parts <= 1:
            edges.append((a, b))
            continue
        u = np.arange(1, parts)[:, None] / parts
        nodes.append(skel.nodes[a] + u * (skel.nodes[b] - skel.nodes[a]))
        radii.append(skel.radii[a] + u[:, 0] * (skel.radii[b] - skel.radii[a]))
        ids = [a] + list(range(k, k + parts - 1)) + [b]
        k += parts - 1
        edges += list(zip(ids[:-1], ids[1:], strict=True))
    if k == len(skel.nodes):
        return skel
    all_nodes = np.concatenate(nodes)
    e = np.array(edges, dtype=np.int64)
    # Same segments as before, now finer: a vertex's new node is the nearest along its segment.
    tmp = Skeleton.from_graph(all_nodes, e, skel.vertex_node, points, root=skel.root)
    vertex_node = skel.vertex_node.copy()
    order = np.argsort(tmp.vertex_segment, kind="stable")
    starts = np.searchsorted(tmp.vertex_segment[order], np.arange(len(tmp.segments) + 1))
    for s, seg in enumerate(tmp.segments):
        vs = order[starts[s]:starts[s + 1]]
        if len(vs) == 0 or len(seg) < 2:
            continue
        pts = all_nodes[seg]
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        pos = tmp.vertex_t[vs] * arc[-1]
        vertex_node[vs] = seg[np.abs(pos[:, None] - arc[None, :]).argmin(axis=1)]
    return Skeleton.from_graph(all_nodes, e, vertex_node, points, root=skel.root)
