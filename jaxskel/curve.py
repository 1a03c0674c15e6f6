"""HOST clean-up of a curve-skeleton graph: merging near-duplicate nodes, pruning twigs, and the
low-sampled segment skeleton (seed §3.1).

Skeleton graphs are small (hundreds to a few thousand nodes), so plain Python over nodes is fine
here; nothing in this module loops over mesh vertices.

The intermediate stages (:func:`recentre`, :func:`densify`, :func:`centre_in_sections`,
:func:`contain`) return skeletons without ``vertex_segment`` and ``vertex_t``, which cost a
projection of every vertex and would be rebuilt by the next stage; the pipeline adds them once
at the end (:meth:`jaxskel.skeleton.Skeleton.with_vertex_map`). :func:`segment_skeleton`,
a final stage, keeps them.
"""

from __future__ import annotations

import numpy as np

from . import constants as C
from .io import unique_rows
from .skeleton import Skeleton, points_of_nodes, trace_segments, unique_edges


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
        return self.nodes[alive], unique_edges(new[self.edges()]), new[into[self.vertex_node]], \
            self.radii[alive]

    def edges(self) -> np.ndarray:
        """(E, 2) int64 current edges ``(a, b)``, ``a < b``, in the original node indices."""
        return np.array([(a, b) for a in np.flatnonzero(self.alive) for b in self.adj[a] if a < b],
                        dtype=np.int64).reshape(-1, 2)


def merge_close(nodes, edges, vertex_node, radii, relative: float = C.MERGE_RELATIVE,
                limit=None, keep_limbs: bool = False, half_edge: bool = False):
    """Merge the two ends of every edge shorter than both ends' limits, unless they share a
    neighbour (merging those would close a triangle and lose a loop).

    Parameters
    ----------
    nodes : (K, 3), edges : (E, 2), vertex_node : (N,), radii : (K,)
    relative : float
        Default limit of a node: ``relative`` × its radius.
    limit : (K,) float, optional
        Per-node merge distance in the nodes' units instead (the SDF grouping distance of seed
        eq. 8). A merged node takes the vertex-count-weighted mean of its parts' limits, as it
        does of their positions and radii.
    keep_limbs : bool
        Never merge a leaf into a junction: limbs shorter than the limit survive as one edge
        (pruning, not merging, decides which short branches are bumps).
    half_edge : bool
        Merge as a half-edge collapse, as the seed's grouping does: the node with more vertices
        keeps its position and radius (a mean of two centred nodes on a bent tube is not
        centred), instead of the vertex-weighted mean.

    Returns ``(nodes, edges, vertex_node, radii)``.
    """
    g = _Graph(nodes, edges, vertex_node, radii)
    lim = relative * g.radii if limit is None else np.asarray(limit, dtype=np.float64).copy()
    count = np.bincount(g.vertex_node, minlength=len(g.nodes)).astype(np.float64)
    e = unique_edges(edges)
    if len(e) == 0:
        return g.result()
    length = np.linalg.norm(g.nodes[e[:, 0]] - g.nodes[e[:, 1]], axis=1)
    score = length / np.maximum(np.minimum(lim[e[:, 0]], lim[e[:, 1]]), 1e-300)
    for idx in np.argsort(score, kind="stable"):
        if score[idx] >= 1.0:
            break
        a, b = (int(v) for v in e[idx])
        while not g.alive[a]:
            a = int(g.into[a])
        while not g.alive[b]:
            b = int(g.into[b])
        if a == b or b not in g.adj[a]:
            continue
        d = np.linalg.norm(g.nodes[a] - g.nodes[b])
        if d >= min(lim[a], lim[b]) or g.adj[a] & g.adj[b]:
            continue
        degrees = sorted((len(g.adj[a]), len(g.adj[b])))
        if keep_limbs and degrees[0] == 1 and degrees[1] >= 3:
            continue
        keep, gone = (a, b) if count[a] >= count[b] else (b, a)
        total = count[keep] + count[gone]
        if total > 0:
            lim[keep] = (count[keep] * lim[keep] + count[gone] * lim[gone]) / total
        if half_edge:
            g.merge(keep, gone, 1.0, 0.0)
        else:
            g.merge(keep, gone, count[keep], count[gone])
        count[keep] = total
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


def _two_core(k: int, edges: np.ndarray) -> np.ndarray:
    """(E,) bool: the edges of the 2-core of a graph of ``k`` nodes (what is left once leaves
    are stripped, repeatedly); only these can lie on cycles."""
    core = np.bincount(edges.ravel(), minlength=k)
    on = np.ones(len(edges), bool)
    while True:
        leaf = core == 1
        drop = on & (leaf[edges[:, 0]] | leaf[edges[:, 1]])
        if not drop.any():
            return on
        on &= ~drop
        core = np.bincount(edges[on].ravel(), minlength=k)


def collapse_small_loops(nodes, edges, vertex_node, radii, loops: int):
    """Merge into one node each loop too small to go round a hole, while the graph has more
    than ``loops`` independent cycles.

    A loop around a hole in a tube of radius r is at least 2πr long; a shorter one (its
    length below 2π × its nodes' mean radius) is a knot of nodes inside one junction, as
    the surgery of a noisy cloud leaves where branches meet. Shortest loops first: for every
    edge, the shortest cycle through it (Dijkstra without the edge). Departure from the seed,
    whose surgery keeps every loop of its triangulation.

    Parameters
    ----------
    nodes : (K, 3), edges : (E, 2), vertex_node : (N,), radii : (K,)
        The skeleton graph; radii in the nodes' units.
    loops : int
        The genus of the solid: loops beyond it are candidates.

    Returns ``(nodes, edges, vertex_node, radii)``; a merged node takes the vertex-count-weighted
    mean of its parts.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    from .quality import cycle_rank

    g = _Graph(nodes, edges, vertex_node, radii)
    count = np.bincount(g.vertex_node, minlength=len(g.nodes)).astype(np.float64)
    k = len(g.nodes)
    while True:
        e = g.edges()
        # (Merged nodes stay as isolated rows: each is its own component and adds nothing.)
        if len(e) == 0 or cycle_rank(k, e) <= loops:
            break
        length = np.linalg.norm(g.nodes[e[:, 0]] - g.nodes[e[:, 1]], axis=1)
        length = np.maximum(length, 1e-12 * max(float(length.max()), 1e-300))  # kept in CSR
        adj = coo_matrix((np.concatenate([length, length]),
                          (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
                         shape=(k, k)).tocsr()
        on = _two_core(k, e)
        best = None
        for i in np.flatnonzero(on):
            a, b = (int(v) for v in e[i])
            without = adj.copy()
            without[a, b] = without[b, a] = 0
            without.eliminate_zeros()
            dist, pred = dijkstra(without, indices=a, return_predecessors=True)
            if not np.isfinite(dist[b]):
                continue  # a bridge, on no cycle
            cycle, v = [b], b
            while v != a:
                v = int(pred[v])
                cycle.append(v)
            perimeter = dist[b] + length[i]
            if perimeter < 2 * np.pi * float(np.mean(g.radii[cycle])) and (
                    best is None or perimeter < best[0]):
                best = (perimeter, cycle)
        if best is None:
            break
        keep = max(best[1], key=lambda v: count[v])
        for v in best[1]:
            if v != keep:
                g.merge(keep, v, count[keep], count[v])
                count[keep] += count[v]
    return g.result()


def _core_chains(k: int, edges: np.ndarray) -> tuple[list[list[int]], list[list[int]]]:
    """The chains of the 2-core of a graph of ``k`` nodes: the segments of the whole graph
    (:func:`~jaxskel.skeleton.trace_segments`: paths between nodes of degree other than 2, so
    that a chain ends wherever any branch meets it) whose edges lie on the core; and its rings,
    cycles with no such node (their nodes, in order, the first not repeated)."""
    on = _two_core(k, edges)
    core = {(int(a), int(b)) for a, b in edges[on]}
    degree = np.bincount(edges.ravel(), minlength=k)
    chains, rings = [], []
    for seg in trace_segments(k, edges):
        if len(seg) < 2 or (min(seg[0], seg[1]), max(seg[0], seg[1])) not in core:
            continue  # (a chain is on the core whole or not at all)
        if seg[0] == seg[-1] and degree[seg[0]] == 2:
            rings.append(seg[:-1].tolist())
        else:
            chains.append(seg.tolist())
    return chains, rings


def _redundancy(nodes: np.ndarray, chain: list[int], tree, alive: np.ndarray) -> float:
    """Mean distance from a chain's interior nodes (or its one edge's midpoint) to the nearest
    node not on it; ``tree`` is a KD-tree over ``nodes[alive]``."""
    q = nodes[chain[1:-1]] if len(chain) > 2 else nodes[chain].mean(axis=0)[None]
    dist, idx = tree.query(q, k=min(len(chain) + 1, len(alive)))
    dist, idx = dist.reshape(len(q), -1), idx.reshape(len(q), -1)
    off = ~np.isin(alive[idx], chain)
    near = np.where(off.any(axis=1), dist[np.arange(len(q)), off.argmax(axis=1)], np.inf)
    return float(np.mean(near))


def cut_redundant_loops(nodes, edges, vertex_node, radii, loops: int):
    """Remove chains of loops that run alongside the rest of the skeleton, most redundant
    first, while the graph has more than ``loops`` independent cycles.

    A skeleton has no more independent cycles than its solid has handles (a curve skeleton is
    homotopy equivalent to its shape), so a loop beyond the solid's genus that stays inside it
    is an artefact: two branches that the surgery of a noisy scan's sheet (a palm) left side
    by side, or a rung between the two strands of a limb it folded. Each round takes the chains
    of the 2-core (:func:`_core_chains`: paths between nodes where a branch meets it) and
    removes the one whose nodes lie nearest, on average, to nodes of the rest of the graph:
    its interior nodes go, their vertices to the nearer end along the chain; a chain of one
    edge loses the edge (its midpoint measured), and a ring with no branch opens at its edge
    nearest the rest. A loop hanging from one node is a limb that the surgery folded into two
    strands (a finger of the noisy hand of the third draw): the longer strand up to the fold,
    the node farthest from the junction, stays and becomes the limb, and the other strand's
    vertices go to its nearest nodes. Removing the chain nearest the solid's surface instead
    took that hand the finger.
    Departure from the seed, whose surgery keeps every loop of its triangulation.

    Parameters
    ----------
    nodes : (K, 3), edges : (E, 2), vertex_node : (N,), radii : (K,)
        The skeleton graph.
    loops : int
        The genus of the solid.

    Returns ``(nodes, edges, vertex_node, radii), cut``, ``cut`` the number of chains removed.
    """
    from scipy.spatial import cKDTree

    from .quality import cycle_rank

    g = _Graph(nodes, edges, vertex_node, radii)
    k = len(g.nodes)
    cut = 0
    while True:
        e = g.edges()
        if len(e) == 0 or cycle_rank(k, e) <= loops:
            break
        alive = np.flatnonzero(g.alive)
        tree = cKDTree(g.nodes[alive])
        chains, rings = _core_chains(k, e)

        def redundancy(chain: list[int], tree=tree, alive=alive) -> float:
            return _redundancy(g.nodes, chain, tree, alive)

        for ring in rings:  # opened at its edge nearest the rest
            pairs = [[ring[i], ring[(i + 1) % len(ring)]] for i in range(len(ring))]
            chains.append(min(pairs, key=lambda c: (redundancy(c), min(c))))
        best = min(chains, key=lambda c: (redundancy(c), min(c)))
        inner = best[1:-1]
        if len(inner) == 0:
            g.adj[best[0]].discard(best[1])
            g.adj[best[1]].discard(best[0])
        elif best[0] == best[-1] and len(inner) >= 2:
            # A loop hanging from one node: a limb folded into two strands. The longer strand
            # up to the fold (the node farthest from the junction) stays, and the other's
            # vertices go to its nearest nodes.
            fold = int(np.argmax(np.linalg.norm(g.nodes[inner] - g.nodes[best[0]], axis=1)))
            sides = [inner[:fold + 1], inner[fold:][::-1]]
            arc = [float(np.linalg.norm(np.diff(g.nodes[[best[0], *side]], axis=0),
                                        axis=1).sum()) for side in sides]
            keep, drop = (sides[0], sides[1]) if arc[0] >= arc[1] else (sides[1], sides[0])
            near = cKDTree(g.nodes[keep]).query(g.nodes[drop[:-1]])[1] if len(drop) > 1 else []
            for v, j in zip(drop[:-1], near, strict=True):
                g.remove(v, keep[int(j)])
        else:
            half = (len(inner) + 1) // 2
            for i, v in enumerate(inner):
                g.remove(v, best[0] if i < half else best[-1])
        cut += 1
    return g.result(), cut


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


def _weighted_mean(entry: np.ndarray, weight: np.ndarray, off: np.ndarray, n: int):
    """Per entry ``e < n``, the ``weight``-weighted mean of the rows of ``off`` (m, 3) whose
    ``entry`` is ``e`` (0 where the weights sum to 0), and the weight sums (n,)."""
    total = np.bincount(entry, weights=weight, minlength=n)
    num = np.stack([np.bincount(entry, weights=weight * off[:, d], minlength=n)
                    for d in range(3)], axis=1)
    ok = total > 0
    return np.where(ok[:, None], num / np.where(ok, total, 1.0)[:, None], 0.0), total


def recentre(skel: Skeleton, points: np.ndarray, iterations: int = 3,
             window: int = 2, weights: np.ndarray | None = None,
             smoothing: float = 0.0) -> Skeleton:
    """Centre interior segment nodes in their cross-sections.

    For an interior node ``j`` of a segment, the tangent is the chord between its neighbours and
    the cross-section is the slab of input vertices, mapped to the nodes ``j − window … j +
    window``, around the plane through the node perpendicular to the tangent: full weight within
    a quarter of a node spacing, falling to 0 at three quarters. The node moves, within that
    plane, to the slab's weighted centroid. A leaf moves sideways
    to the centroid of its own vertices; junctions stay. Nodes of segments shorter than three
    nodes stay, and so does a node with fewer than six vertices in its slab.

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
    # Every interior node of a segment (prev, node, next) with the nodes of its window, and
    # every leaf that ends a segment with the node next to it; fixed over the iterations.
    none = np.zeros(0, np.int64)
    prev, mid, nxt, win_owner, win_node = ([none] for _ in range(5))
    leaf, toward = [], []
    base = 0  # entries so far
    for seg in skel.segments:
        seg = np.asarray(seg, dtype=np.int64)
        m = len(seg)
        if m < 3:
            continue
        j = np.arange(1, m - 1)
        prev.append(seg[j - 1])
        mid.append(seg[j])
        nxt.append(seg[j + 1])
        at = j[:, None] + np.arange(-window, window + 1)
        inside = (at >= 0) & (at < m)
        win_owner.append(np.broadcast_to((base + j - 1)[:, None], at.shape)[inside])
        win_node.append(seg[at[inside]])
        base += m - 2
        for end, near in ((0, 1), (m - 1, m - 2)):
            if deg[seg[end]] == 1:
                leaf.append(seg[end])
                toward.append(seg[near])
    prev, mid, nxt = np.concatenate(prev), np.concatenate(mid), np.concatenate(nxt)
    slab_entry, slab_point = points_of_nodes(order, start, np.concatenate(win_node),
                                             np.concatenate(win_owner))
    leaf, toward = np.asarray(leaf, np.int64), np.asarray(toward, np.int64)
    own_entry, own_point = points_of_nodes(order, start, leaf)
    slab_size = np.bincount(slab_entry, minlength=len(mid))
    own_size = np.bincount(own_entry, minlength=len(leaf))
    slab_xyz, slab_w = points[slab_point], w_all[slab_point]
    for _ in range(iterations):
        new = nodes.copy()
        a, c, b = nodes[prev], nodes[mid], nodes[nxt]
        t = b - a
        tn = np.linalg.norm(t, axis=1)
        t = t / np.where(tn > 0, tn, 1.0)[:, None]
        half = 0.25 * (np.linalg.norm(c - a, axis=1) + np.linalg.norm(b - c, axis=1))
        # Distance of each pool point from its node's plane: p·t − c·t.
        along = np.einsum("ij,ij->i", slab_xyz, t[slab_entry]) - np.einsum("ij,ij->i", c, t)[
            slab_entry]
        # A soft slab: full weight within half/2 of the plane, falling linearly to 0 at
        # 3·half/2. With a hard edge at half, a vertex crossing it moved the centroid by a
        # jump, and rounding-level differences (another vertex order) grew to 1% of the
        # diagonal over the iterations.
        with np.errstate(divide="ignore", invalid="ignore"):
            soft = 1.5 - np.abs(along) / half[slab_entry]
        hit = np.flatnonzero(soft > 0)  # (0/0 on a zero spacing: no weight)
        entry = slab_entry[hit]
        count = np.bincount(entry, minlength=len(mid))
        shift, total = _weighted_mean(entry, slab_w[hit] * np.minimum(soft[hit], 1.0),
                                      slab_xyz[hit] - c[entry], len(mid))
        move = (tn > 0) & (slab_size >= 6) & (count >= 6) & (total > 0)
        shift = shift - np.einsum("ij,ij->i", shift, t)[:, None] * t
        new[mid[move]] = (c + shift)[move]
        # A leaf moves sideways onto the centroid of its own vertices (the cap of a limb).
        t = nodes[leaf] - nodes[toward]
        tn = np.linalg.norm(t, axis=1)
        t = t / np.where(tn > 0, tn, 1.0)[:, None]
        shift, total = _weighted_mean(own_entry, w_all[own_point],
                                      points[own_point] - nodes[leaf][own_entry], len(leaf))
        move = (tn > 0) & (own_size >= 6) & (total > 0)
        shift = shift - np.einsum("ij,ij->i", shift, t)[:, None] * t
        new[leaf[move]] = (nodes[leaf] + shift)[move]
        nodes = new
        if smoothing > 0:
            # Taubin smoothing along each chain (ends and junctions fixed): a shrinking step λ and
            # an inflating step μ = −(λ + 0.03), so that loops and bends do not shrink.
            for step in (smoothing, -(smoothing + 0.03)):
                for seg in skel.segments:
                    if len(seg) >= 3:
                        mid_pt = 0.5 * (nodes[seg[:-2]] + nodes[seg[2:]])
                        nodes[seg[1:-1]] = (1 - step) * nodes[seg[1:-1]] + step * mid_pt
    return Skeleton.from_graph(nodes, skel.edges, skel.vertex_node, points, root=skel.root,
                               coordinates=False, params=skel.params, timings=skel.timings,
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
        # A node without vertices (radius 0, none of its neighbours has any either) does not
        # set the spacing: with it, the edge was cut into the cap's 64 pieces, a pile of nodes
        # that the section centring then moved apart one by one.
        ends = [r for r in (skel.radii[a], skel.radii[b]) if r > 0]
        if not ends:
            edges.append((a, b))
            continue
        r = min(ends)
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
    return _regrid(skel, np.concatenate(nodes), np.array(edges, dtype=np.int64), points)


def _regrid(skel: Skeleton, all_nodes: np.ndarray, edges: np.ndarray, points: np.ndarray,
            root: int | None = None) -> Skeleton:
    """The skeleton on nodes ``all_nodes`` (``skel.nodes`` first, then nodes inserted into its
    edges), each input vertex moved to the node nearest, by arc length, to its projection on its
    segment: the segments are the same as before, only finer."""
    root = skel.root if root is None else root
    tmp = Skeleton.from_graph(all_nodes, edges, skel.vertex_node, points, root=root)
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
        # vertex_t lies on the polyline's sample grid, which puts samples exactly half-way
        # between nodes: such ties go to the earlier node whatever the rounding (without this,
        # a rigid motion of the input reassigned 2% of the vertices).
        gap = np.abs(pos[:, None] - arc[None, :]) + 1e-7 * arc[-1] * np.arange(len(seg))
        vertex_node[vs] = seg[gap.argmin(axis=1)]
    return Skeleton.from_graph(all_nodes, edges, vertex_node, points, root=root,
                               coordinates=False)


def inward_midpoints(query: np.ndarray, vertices: np.ndarray, normals: np.ndarray, tree,
                     kdtree, k: int = C.CONTAIN_CANDIDATES) -> tuple[np.ndarray, np.ndarray]:
    """Candidate points inside a closed mesh near each query: midpoints of inward chords.

    For each of the ``k`` mesh vertices nearest to a query, a ray leaves the vertex along its
    inward normal; the midpoint of the chord to the first face it hits lies inside the model,
    halfway through it (a point of an inscribed segment, near the medial surface). Candidates
    are sorted by distance to the query; the winding number confirms which lie inside.

    Parameters
    ----------
    query : (m, 3)
    vertices, normals : (n, 3)
        Mesh vertices and unit *inward* vertex normals.
    tree : :class:`jaxskel.bvh.FaceTree`
    kdtree : scipy.spatial.cKDTree over ``vertices``

    Returns
    -------
    candidates : (m, k, 3)
        Nearest first.
    ok : (m, k) bool
        Whether each candidate is inside.
    """
    m = len(query)
    k = min(k, len(vertices))
    if m == 0:
        return np.zeros((0, k, 3)), np.zeros((0, k), dtype=bool)
    _, nearest = kdtree.query(query, k=k)
    nearest = nearest.reshape(m, k).ravel()
    start = vertices[nearest]
    direction = normals[nearest]
    # Start a hair inside so that the faces at the vertex itself are not the first hit.
    nudge = 1e-9 * tree.diagonal
    t, _ = tree.first_hit(start + nudge * direction, direction, np.full(len(start), np.inf))
    hit = np.isfinite(t)
    mid = start + (0.5 * np.where(hit, t, 0.0) + nudge)[:, None] * direction
    ok = hit.copy()
    ok[hit] = tree.inside(mid[hit])
    gap = np.linalg.norm(mid - np.repeat(query, k, axis=0), axis=1).reshape(m, k)
    order = np.argsort(np.where(ok.reshape(m, k), gap, np.inf), axis=1, kind="stable")
    rows = np.arange(m)[:, None]
    return mid.reshape(m, k, 3)[rows, order], ok.reshape(m, k)[rows, order]


def _best_inside(query, ends, vertices, normals, tree, kd, samples: int = 8) -> np.ndarray:
    """For each query (m, 3) with its edge's two end nodes ``ends`` (m, 2, 3): the inward-chord
    candidate whose two half-edges to the ends stay inside the most (ties: the nearest); the
    query itself where no candidate is inside."""
    cand, ok = inward_midpoints(query, vertices, normals, tree, kd)
    m, k = ok.shape
    if m == 0:
        return query.copy()
    u = (np.arange(samples) + 0.5) / samples
    # (m, k, 2·samples, 3): points along both half-edges of every candidate.
    pts = np.concatenate([end[:, None, None] + u[None, None, :, None]
                          * (cand[:, :, None] - end[:, None, None])
                          for end in (ends[:, 0], ends[:, 1])], axis=2)
    score = tree.inside(pts.reshape(-1, 3)).reshape(m, k, -1).mean(axis=2)
    score = np.where(ok, score, -1.0)
    best = np.argmax(score - 1e-3 * np.arange(k)[None, :], axis=1)
    found = ok[np.arange(m), best]
    return np.where(found[:, None], cand[np.arange(m), best], query)


def clear_segments(tree, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(m,) bool: whether each segment from ``starts`` to ``ends`` (m, 3) meets no face of
    ``tree`` (a segment of zero length meets none). Exact, unlike sampling: a segment from a
    point inside that meets no face stays inside, however thin the wall it passes."""
    d = np.asarray(ends, np.float64) - np.asarray(starts, np.float64)
    length = np.linalg.norm(d, axis=1)
    clear = length == 0
    go = ~clear
    if go.any():
        t, _ = tree.first_hit(starts[go], d[go] / length[go, None], length[go])
        clear[go] = ~np.isfinite(t)
    return clear


def _thinned(index: np.ndarray, points: np.ndarray, centre: np.ndarray, cell: float
             ) -> np.ndarray:
    """The entries of ``index`` (m,) whose ``points`` (m, 3) are each nearest to the centre of
    their cell, one per occupied cell of a grid of spacing ``cell`` with a corner at
    ``centre``; sorted."""
    grid = np.floor((points - centre) / cell)
    _, group = unique_rows(grid.astype(np.int64), return_inverse=True)
    off = np.linalg.norm(points - (centre + (grid + 0.5) * cell), axis=1)
    order = np.lexsort((off, group))
    first = np.r_[True, group[order][1:] != group[order][:-1]]
    return np.sort(index[order[first]])


def inside_paths(nodes: np.ndarray, edges: np.ndarray, vertices: np.ndarray,
                 normals: np.ndarray, tree, kdtree, reach: float = C.ROUTE_REACH,
                 neighbours: int = C.ROUTE_NEIGHBOURS, points_per_edge: int = C.ROUTE_POINTS
                 ) -> list[np.ndarray | None]:
    """For each edge (a, b) between nodes inside a closed mesh: the shortest path from a to b
    that meets no face, through the inward-chord midpoints of the mesh vertices near the edge.

    The graph of the path search has the two ends and the chord midpoints (near the medial
    surface, see :func:`inward_midpoints`) of the mesh vertices within ``reach`` × the edge's
    length of its middle (where more than ``points_per_edge`` lie there, one per cell of a grid
    of spacing ``2 · reach · length / √points_per_edge``, :func:`_thinned`), those midpoints
    that lie within that distance too; each point joins its ``neighbours`` nearest when the
    segment between them is clear (:func:`clear_segments`).
    The shortest path is then pulled taut: from each kept point it jumps to the farthest later
    point in clear view.

    Parameters
    ----------
    nodes : (K, 3)
    edges : (m, 2) int
        The edges to route.
    vertices, normals : (n, 3)
        Mesh vertices and unit inward normals, in the nodes' units.
    tree : :class:`jaxskel.bvh.FaceTree` over that mesh
    kdtree : scipy.spatial.cKDTree over ``vertices``

    Returns
    -------
    list of (h, 3) arrays or None
        Per edge, the h >= 0 points the path passes between a and b; None where no clear path
        lies within reach (or an end is outside).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    a, b = nodes[edges[:, 0]], nodes[edges[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    middle = 0.5 * (a + b)
    near = [np.asarray(x, dtype=np.int64)
            for x in kdtree.query_ball_point(middle, reach * length)]
    for e, members in enumerate(near):
        if len(members) > points_per_edge:
            near[e] = _thinned(members, vertices[members], middle[e],
                               2.0 * reach * length[e] / np.sqrt(points_per_edge))
    used = np.unique(np.concatenate(near + [np.zeros(0, np.int64)]))
    cand, ok = inward_midpoints(vertices[used], vertices[used], normals[used], tree,
                                cKDTree(vertices[used]), k=1) if len(used) else (None, None)
    # The chord midpoint of each used vertex, where it lies inside (slot -1: none).
    slot = np.full(len(vertices), -1, dtype=np.int64)
    if len(used):
        slot[used[ok[:, 0]]] = np.arange(int(ok[:, 0].sum()))
    points = cand[:, 0][ok[:, 0]] if len(used) else np.zeros((0, 3))
    ends_inside = tree.inside(np.concatenate([a, b])).reshape(2, -1).all(axis=0)
    paths: list[np.ndarray | None] = [None] * len(edges)
    # Each edge's graph: its ends and the midpoints of its own vertices that lie within its
    # reach, each point joined to its nearest neighbours where the segment between them is
    # clear (so an edge gets the path it gets alone). The segments of all edges are tested in
    # one batch (each ray's test is its own, so batching changes nothing).
    todo = np.flatnonzero(ends_inside)
    local_pts, pairs = [], []
    for e in todo:
        local = slot[near[e]]
        local = local[local >= 0]
        local = local[np.linalg.norm(points[local] - middle[e], axis=1) <= reach * length[e]]
        pts = np.concatenate([a[e:e + 1], b[e:e + 1], points[np.sort(local)]])
        k = min(neighbours, len(pts) - 1)
        dist, nb = cKDTree(pts).query(pts, k=k + 1)
        local_pts.append(pts)
        pairs.append((np.repeat(np.arange(len(pts)), k), nb[:, 1:].ravel(), dist[:, 1:].ravel()))
    clear = _clear_batches(tree, [(pts[i], pts[j]) for pts, (i, j, _) in
                                  zip(local_pts, pairs, strict=True)])
    walks = {}
    for e, pts, (i, j, dist), ok in zip(todo, local_pts, pairs, clear, strict=True):
        graph = coo_matrix((dist[ok], (i[ok], j[ok])), shape=(len(pts), len(pts)))
        d, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
        if not np.isfinite(d[1]):
            continue
        path = [1]
        while path[-1] != 0:
            path.append(int(pred[path[-1]]))
        walks[e] = (pts, np.array(path[::-1]))
    # Pull each path taut: from each kept point, jump to the farthest later point in clear
    # view. One batch of sight lines per step, over all paths still walking.
    at = {e: 0 for e in walks}
    taut: dict = {e: [] for e in walks}
    while at:
        order = list(at)
        later = {e: np.arange(len(walks[e][1]) - 1, at[e], -1) for e in order}
        seen = _clear_batches(tree, [
            (np.repeat(walks[e][0][walks[e][1][at[e]]][None], len(later[e]), axis=0),
             walks[e][0][walks[e][1][later[e]]]) for e in order])
        for e, view in zip(order, seen, strict=True):
            at[e] = int(later[e][np.argmax(view)])
            taut[e].append(walks[e][1][at[e]])
            if at[e] >= len(walks[e][1]) - 1:
                del at[e]
    for e, (pts, _) in walks.items():
        paths[e] = pts[np.array(taut[e][:-1], dtype=np.int64)]
    return paths


def _clear_batches(tree, batches: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
    """:func:`clear_segments` of several (starts, ends) pairs in one call, split back."""
    if not batches:
        return []
    sizes = [len(s) for s, _ in batches]
    clear = clear_segments(tree, np.concatenate([s for s, _ in batches]),
                           np.concatenate([t for _, t in batches]))
    return np.split(clear, np.cumsum(sizes)[:-1])


def _cut_extra_loops(n: int, edges: np.ndarray, candidates: np.ndarray, loops: int) -> np.ndarray:
    """(c,) bool over ``candidates`` (edge indices, tried in the order given): which
    to cut so that the graph of ``n`` nodes keeps at most ``loops`` independent cycles. An edge
    is cut only where its ends stay connected without it (it lies on a cycle)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    live = np.ones(len(edges), bool)
    cut = np.zeros(len(candidates), bool)

    def components(mask):
        e = edges[mask]
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        return connected_components(g, directed=False)

    rank = len(edges) - n + components(live)[0]
    for i, e in enumerate(candidates):
        if rank <= loops:
            break
        live[e] = False
        _, label = components(live)
        if label[edges[e, 0]] == label[edges[e, 1]]:
            cut[i] = True
            rank -= 1
        else:
            live[e] = True
    return cut


def _cut_outside_loops(nodes, edges, tree, spacing: float, loops: int):
    """``(edges, cut)``: ``edges`` without those that leave the solid and lie on cycles, most
    outside samples first, while the graph has more than ``loops`` independent cycles."""
    from .quality import sample_edges

    samples, edge_index, _ = sample_edges(nodes, edges, spacing)
    outside = np.bincount(edge_index[~tree.inside(samples)], minlength=len(edges))
    outside[~clear_segments(tree, nodes[edges[:, 0]], nodes[edges[:, 1]])] += 1
    leaving = np.flatnonzero(outside > 0)
    if len(leaving) == 0:
        return edges, 0
    leaving = leaving[np.argsort(-outside[leaving], kind="stable")]
    cut = _cut_extra_loops(len(nodes), edges, leaving, loops)
    keep = np.ones(len(edges), bool)
    keep[leaving[cut]] = False
    return edges[keep], int(cut.sum())


def contain(skel: Skeleton, points: np.ndarray, vertices: np.ndarray, normals: np.ndarray,
            tree, spacing: float, rounds: int = C.CONTAIN_ROUNDS,
            loops: int | None = None) -> tuple[Skeleton, dict]:
    """Bring a skeleton of a closed mesh inside it: nodes, then edges.

    A node outside the model moves to the nearest inward-chord midpoint
    (:func:`inward_midpoints`). An edge whose samples, ``spacing`` apart, leave the model is
    split at its middle outside sample, and the new node moves to the inward-chord midpoint near
    it from which both halves of the edge stay inside the most; this repeats
    for up to ``rounds`` rounds, so a chord that cuts a concave corner (where a limb meets the
    body, or a bent thin limb) bends around it. An edge that still meets a face, exactly
    (:func:`clear_segments`; a chord across a hole or through a wall thinner than the sample
    spacing), is replaced by the shortest clear path through the chord midpoints near it
    (:func:`inside_paths`). Vertices are then re-mapped along the finer segments.

    Seed §3.1 asks that the segments of the skeleton stay inside the model; Au et al. leave the
    nodes where the contraction put them, which for a body that contracted into a sheet can be
    on the surface (the sheet's rim).

    Parameters
    ----------
    skel : Skeleton
    points : (N, 3)
        The input vertices (for the vertex mapping).
    vertices, normals : (n, 3)
        Closed mesh vertices and unit inward vertex normals, in the skeleton's units.
    tree : :class:`jaxskel.bvh.FaceTree` over that mesh
    spacing : float
        Sample spacing along edges (a length in the skeleton's units).
    loops : int, optional
        The solid's genus, where the skeleton's loops were not made to follow it (a cloud's
        surgery does not know its solid): first, while the skeleton has more independent
        cycles, an edge that leaves the solid and lies on a cycle is cut (the most outside
        samples first). A loop that leaves the solid and that the solid does not have is a
        bridge across a gap (two noisy fingers joined at their tips). Leaf branches that the
        cuts leave are then pruned where they are twigs (:func:`prune_twigs`).

    Returns
    -------
    skeleton : Skeleton
    info : dict
        ``moved_nodes``, ``cut_edges`` (see ``loops``), ``split_edges``, ``crossing_edges``
        (edges that met a face after the split rounds) and ``routed_edges`` (of those, the ones
        replaced by a clear path) counts.
    """
    from scipy.spatial import cKDTree

    from .quality import sample_edges

    kd = cKDTree(vertices)
    nodes = skel.nodes.copy()
    out = ~tree.inside(nodes)
    cand, ok = inward_midpoints(nodes[out], vertices, normals, tree, kd)
    nodes[out] = np.where(ok[:, :1], cand[:, 0], nodes[out])
    edges = skel.edges.copy()
    n_cut = 0
    if loops is not None and len(edges):
        edges, n_cut = _cut_outside_loops(nodes, edges, tree, spacing, loops)
    k0 = len(nodes)
    split = 0
    # Edges whose samples all lie inside: nodes never move in these rounds, so they stay so and
    # only the halves of split edges are sampled again.
    clear = np.zeros(len(edges), bool)
    for _ in range(rounds):
        todo = np.flatnonzero(~clear)
        if len(todo) == 0:
            break
        samples, local, _ = sample_edges(nodes, edges[todo], spacing)
        bad = ~tree.inside(samples)
        clear[todo] = True
        clear[todo[local[bad]]] = False
        if not bad.any():
            break
        edge_index = todo[local]
        # The middle outside sample of each edge that leaves the model.
        e_bad = edge_index[bad]
        first = np.searchsorted(e_bad, np.unique(e_bad))
        count = np.diff(np.append(first, len(e_bad)))
        pick = np.flatnonzero(bad)[first + count // 2]
        which = edge_index[pick]
        new = _best_inside(samples[pick], nodes[edges[which]], vertices, normals, tree, kd)
        ids = len(nodes) + np.arange(len(which))
        nodes = np.concatenate([nodes, new])
        keep = np.ones(len(edges), bool)
        keep[which] = False
        edges = np.concatenate([edges[keep], np.stack([edges[which, 0], ids], 1),
                                np.stack([ids, edges[which, 1]], 1)])
        clear = np.concatenate([clear[keep], np.zeros(2 * len(which), bool)])
        split += len(which)
    # Edges that still meet a face (a chord across a hole, or through a thin wall that the
    # samples stepped over) take the shortest clear path through the chord midpoints near them.
    crossing = np.flatnonzero(~clear_segments(tree, nodes[edges[:, 0]], nodes[edges[:, 1]]))
    paths = inside_paths(nodes, edges[crossing], vertices, normals, tree, kd)
    routed = [(e, path) for e, path in zip(crossing.tolist(), paths, strict=True)
              if path is not None]
    if routed:
        keep = np.ones(len(edges), bool)
        added, more = [], []
        count = len(nodes)
        for e, path in routed:
            keep[e] = False
            ids = [edges[e, 0], *range(count, count + len(path)), edges[e, 1]]
            count += len(path)
            added.append(path)
            more += list(zip(ids[:-1], ids[1:], strict=True))
        nodes = np.concatenate([nodes, *added])
        edges = np.concatenate([edges[keep], np.array(more, dtype=np.int64).reshape(-1, 2)])
    info = {"moved_nodes": int(out.sum()), "split_edges": split, "routed_edges": len(routed),
            "crossing_edges": len(crossing), "cut_edges": n_cut}
    if not out.any() and len(nodes) == k0 and not n_cut:
        return skel, info
    base = Skeleton.from_graph(nodes[:k0], skel.edges, skel.vertex_node, points, root=skel.root,
                               coordinates=False)
    out = _regrid(base, nodes, edges, points)
    if n_cut:
        # A cut inside a bridge leaves two stubs, each a short leaf branch: the twig test
        # removes them (a cut at the tips of two joined fingers leaves two limbs, which stay).
        # On the noisy quadruped of seed 2 the cut alone gave 8 leaves of 6.
        # A stub is a piece of a bridge, not a limb that contracted short, so it goes by the
        # stricter rule of CUT_STUB_RELATIVE.
        n, e, vn, _ = prune_twigs(out.nodes, out.edges, out.vertex_node, out.radii,
                                  relative=C.CUT_STUB_RELATIVE)
        out = Skeleton.from_graph(n, e, vn, points, coordinates=False)
    return out, info


def unfold(skel: Skeleton, points: np.ndarray, tree=None,
           rounds: int = C.UNFOLD_ROUNDS) -> tuple[Skeleton, int]:
    """Take out the chain nodes at which the chain turns back on itself (folds).

    A fold is a degree-2 node whose two neighbours lie on the same side of it, the chain
    turning by more than a right angle (:func:`jaxskel.quality.fold_count`): a node left off
    its chain by the surgery, where a thin limb joins a thick body, or one that the centring
    and containment stages moved sideways by more than its edges are long. Such a node goes
    (its vertices to the nearer neighbour) and its neighbours are joined, where the chord
    between them meets no face of ``tree``. Where it does (a chain bent round a corner of the
    model), the node moves towards the chord's middle just far enough that the chain turns by
    less than a right angle, where both its edges stay clear. The sharpest folds first, no two
    neighbours in one round, for up to ``rounds`` rounds. A fold whose neighbours are already
    joined is a loop of three nodes and stays, as does one that can neither go nor move.

    Departure: Au et al. and the seed do not smooth chains after the embedding refinement;
    their chains are coarse (one node per surgery cluster). Here densification and the
    section centring give chains a node per radius or so, on which a sideways error of half a
    radius is a fold.

    Parameters
    ----------
    skel : Skeleton
    points : (N, 3)
        The input vertices (the vertex mapping moves with the removed nodes).
    tree : :class:`jaxskel.bvh.FaceTree`, optional
        The closed mesh, in the skeleton's units; without it every chord counts as clear.
    rounds : int

    Returns
    -------
    skeleton : Skeleton
        Without vertex coordinates (``coordinates=False``).
    changed : int
        Number of nodes taken out or moved.
    """
    g = _Graph(skel.nodes, skel.edges, skel.vertex_node, skel.radii)
    removed = moved = 0
    for _ in range(rounds):
        folds = []
        for i in np.flatnonzero(g.alive):
            if len(g.adj[i]) != 2:
                continue
            a, b = sorted(g.adj[i])
            if b in g.adj[a]:
                continue  # a triangle: joining a and b would open its loop
            u, w = g.nodes[a] - g.nodes[i], g.nodes[b] - g.nodes[i]
            dot = float(u @ w)
            if dot > 0.0:
                folds.append((-dot / max(float(np.linalg.norm(u) * np.linalg.norm(w)), 1e-300),
                              int(i), a, b))
        if not folds:
            break
        folds.sort()
        ends = np.array([[a, b] for _, _, a, b in folds], dtype=np.int64)
        clear = (np.ones(len(folds), bool) if tree is None else
                 clear_segments(tree, g.nodes[ends[:, 0]], g.nodes[ends[:, 1]]))
        moves = _unfolding_moves(g.nodes, ends, np.array([i for _, i, _, _ in folds]), tree,
                                 ~clear)
        blocked: set[int] = set()
        done = 0
        for k, ((_, i, a, b), ok) in enumerate(zip(folds, clear.tolist(), strict=True)):
            if blocked & {i, a, b}:
                continue
            if ok:
                near = a if np.linalg.norm(g.nodes[i] - g.nodes[a]) <= \
                    np.linalg.norm(g.nodes[i] - g.nodes[b]) else b
                g.remove(i, near)
                g.adj[a].add(b)
                g.adj[b].add(a)
                removed += 1
            elif np.isfinite(moves[k]).all():
                g.nodes[i] = moves[k]
                moved += 1
            else:
                continue
            blocked |= {i, a, b}
            done += 1
        if not done:
            break
    if not removed and not moved:
        return skel, 0
    n, e, vn, _ = g.result()
    return Skeleton.from_graph(n, e, vn, points, coordinates=False), removed + moved


def _unfolding_moves(nodes: np.ndarray, ends: np.ndarray, at: np.ndarray, tree,
                     todo: np.ndarray) -> np.ndarray:
    """(m, 3) for each fold ``at[k]`` between ``ends[k]`` marked in ``todo``: the position
    nearest to it on its way to the midpoint of its neighbours at which the chain turns by
    less than a right angle (just inside the ball on their chord) and both its edges meet no
    face of ``tree``, tried at a tenth, a half and all of the rest of the way; NaN where none
    is clear (and everywhere not in ``todo``, or without a tree)."""
    out = np.full((len(at), 3), np.nan)
    if tree is None or not todo.any():
        return out
    k = np.flatnonzero(todo)
    a, b, x = nodes[ends[k, 0]], nodes[ends[k, 1]], nodes[at[k]]
    m = 0.5 * (a + b)
    half = 0.5 * np.linalg.norm(b - a, axis=1)
    off = np.linalg.norm(x - m, axis=1)
    # On x + λ (m − x) the turn is a right angle at |x − m| (1 − λ) = |a − b| / 2.
    lam0 = 1.0 - 0.95 * half / np.maximum(off, 1e-300)
    for frac in (0.0, 0.5, 1.0):
        left = np.flatnonzero(~np.isfinite(out[k, 0]))
        if len(left) == 0:
            break
        lam = lam0[left] + frac * (1.0 - lam0[left])
        y = x[left] + lam[:, None] * (m[left] - x[left])
        ok = clear_segments(tree, a[left], y) & clear_segments(tree, y, b[left])
        out[k[left[ok]]] = y[ok]
    return out


def _folded(nodes: np.ndarray, half: np.ndarray, first: np.ndarray, at: np.ndarray
            ) -> np.ndarray:
    """Whether the chain folds at each degree-2 node of ``at``: its two neighbours (rows
    ``first[at]`` and ``first[at] + 1`` of the sorted half-edges ``half``) lie on the same side
    of it, the angle between them acute (:func:`jaxskel.quality.fold_count`)."""
    a, b = half[first[at], 1], half[first[at] + 1, 1]
    return np.einsum("kd,kd->k", nodes[a] - nodes[at], nodes[b] - nodes[at]) > 0.0


def _without_new_folds(nodes, half, first, deg, mid, target, accept) -> np.ndarray:
    """``accept`` (over ``mid``) less the moves to ``target`` that fold the chain at a
    degree-2 node (the moved node or a neighbour) that did not fold before: a node pushed
    sideways by more than about half its edges' length turns the chain back on itself. A
    rejected move can unblock others, and another can block one, so this repeats until no
    accepted move folds a chain (each round only rejects, so it ends)."""
    accept = accept.copy()
    chain = np.flatnonzero(deg == 2)
    before = np.zeros(len(nodes), bool)
    before[chain] = _folded(nodes, half, first, chain)
    slot = np.full(len(nodes), -1)
    slot[mid] = np.arange(len(mid))
    while accept.any():
        trial = nodes.copy()
        trial[mid[accept]] = target[accept]
        new = np.zeros(len(nodes), bool)
        new[chain] = _folded(trial, half, first, chain) & ~before[chain]
        if not new.any():
            break
        bad = np.flatnonzero(new)
        # The folded node and its neighbours: any of them that moved is to blame.
        blame = np.concatenate([bad, half[first[bad], 1], half[first[bad] + 1, 1]])
        blame = slot[blame[slot[blame] >= 0]]
        if not accept[blame].any():
            break
        accept[blame] = False
    return accept


def centre_in_sections(skel: Skeleton, tree, points: np.ndarray, n_pairs: int = 4,
                       iterations: int = C.SECTION_ITERATIONS,
                       axes: np.ndarray | None = None) -> tuple[Skeleton, int]:
    """Centre chain nodes between the walls of their perpendicular cross-section.

    At an interior node of a segment, away from junctions, ``n_pairs`` pairs of opposite rays
    are cast in the plane perpendicular to the local tangent (the chord between its neighbours).
    With hit distances ``d±_k`` along ``±u_k`` the node is off-centre by ``(d+_k − d−_k)/2``
    along each ``u_k``; the shift that fits these in least squares, ``(2/n) Σ_k
    (d+_k − d−_k)/2 · u_k`` for evenly spaced ``u_k``, moves it, capped at half its radius per
    iteration and kept only where it makes the section more symmetric (the mean asymmetry
    ``|d+ − d−| / (d+ + d−)`` over the pairs drops) and the node stays inside; a rejected move is
    retried at half the step. A limb's tip (its leaf and the nodes within their radius of it)
    takes the tangent of the chain behind it (a leaf's own chord to its neighbour, where the
    chain is too short). Junctions and nodes
    closer to a junction than their radius do not move: there the cross-section is not a
    tube's. Nor, at each iteration, do nodes closer to a junction than ``SECTION_JUNCTION``
    (1.5) times their section's mean half-width: a limb's last nodes inside the body it joins,
    whose perpendicular plane cuts the body, not the limb (their radius is the limb's, from
    their vertices, and the section's half-width 1.3-2.8 times it on the demo quadruped).
    Centred in the body's section they moved towards its middle, by up to 1.4 times the
    section's half-width, and folded the limb's chain back on itself (legs 1.4-1.9 times their
    chord long).

    This is the centring that the SDF term of the seed (§3.3, eq. 7) and the medial velocity of
    mean-curvature-flow skeletons perform during the flow; here it is done once on the
    skeleton, whose nodes are few, so blobby parts that contracted lopsidedly end centred.

    Parameters
    ----------
    skel : Skeleton
    tree : :class:`jaxskel.bvh.FaceTree` of the closed mesh, in the skeleton's units
    points : (N, 3)
        The input vertices (the vertex mapping is unchanged).
    axes : (3, 3), optional
        The model's principal axes (:attr:`MeshGraph.axes`), from which the ray pairs' frames
        are chosen so that they turn with the model (default: the coordinate axes).

    Returns
    -------
    skeleton : Skeleton
    moved : int
        Number of nodes that moved.
    """
    from scipy.spatial import cKDTree

    from .bvh import perpendicular_basis

    nodes = skel.nodes.copy()
    deg = skel.degree
    e = skel.edges
    if len(e) == 0:
        return skel, 0
    # The two neighbours of each degree-2 node; a leaf uses itself and its one neighbour.
    half = np.concatenate([e, e[:, ::-1]])
    half = half[np.argsort(half[:, 0], kind="stable")]
    first = np.searchsorted(half[:, 0], np.arange(len(nodes)))
    mid = np.flatnonzero((deg == 1) | (deg == 2))
    prev_ = half[first[mid], 1]
    next_ = np.where(deg[mid] == 2, half[np.minimum(first[mid] + 1, len(half) - 1), 1], mid)
    # A limb's tip (its leaf, and the chain nodes closer to the leaf than their own radius)
    # takes the tangent of the chain behind it, the chord from the node after the tip (the
    # anchor) to the one behind that, where that chain is straight (two chords within
    # TIP_STRAIGHT_COS). Departure from each node's own chord: within a radius of the end the
    # chord depends on where the tip is, so a tip off the axis tilts its sections across the
    # cap, whose symmetric points lie further off, and the tip walks away from the axis
    # (capsule ends 0.31-0.81 r off it, as rounding-level changes of the contraction moved the
    # surgery's leaf; 0.001-0.003 r with the chain's tangent). Where the limb bends near its
    # end (the bumps of libigl's bumpy, chords 20-35 degrees apart), the tip is not the limb's
    # continuation, and the leaf takes the chord two nodes back (its neighbour's, where the
    # chain is shorter).
    pos = np.full(len(nodes), -1)
    pos[mid] = np.arange(len(mid))
    for seg in skel.segments:
        for chain in (seg, seg[::-1]):
            if deg[chain[0]] != 1:
                continue
            j = 1
            while j < len(chain) and deg[chain[j]] == 2 and \
                    np.linalg.norm(nodes[chain[j]] - nodes[chain[0]]) < skel.radii[chain[j]]:
                j += 1
            if j + 2 < len(chain):
                u1 = nodes[chain[j]] - nodes[chain[j + 1]]
                u2 = nodes[chain[j + 1]] - nodes[chain[j + 2]]
                if u1 @ u2 > C.TIP_STRAIGHT_COS * np.linalg.norm(u1) * np.linalg.norm(u2):
                    prev_[pos[chain[:j]]] = chain[j + 1]
                    next_[pos[chain[:j]]] = chain[j]
                    continue
            if len(chain) >= 3 and deg[chain[1]] == 2:
                prev_[pos[chain[0]]] = chain[2]  # the leaf's chord two nodes back
    junctions = np.flatnonzero(deg >= 3)
    gap = np.full(len(mid), np.inf)
    if len(junctions):
        gap, _ = cKDTree(skel.nodes[junctions]).query(skel.nodes[mid])
        far = gap > skel.radii[mid]
        mid, prev_, next_, gap = mid[far], prev_[far], next_[far], gap[far]
    moved = np.zeros(len(nodes), bool)
    angle = np.pi * np.arange(n_pairs) / n_pairs

    def cast(x, dirs):
        """The asymmetry (m,) of the ray pairs ±dirs from x (inf where a ray misses), the
        least-squares centring shift (m, 3) and the section's mean half-width (m,)."""
        both = np.concatenate([dirs, -dirs], axis=1).reshape(-1, 3)
        origin = np.repeat(x, 2 * n_pairs, axis=0)
        d = tree.first_hit(origin, both, np.full(len(origin), np.inf))[0]
        d = d.reshape(len(x), 2, n_pairs)
        hit = np.isfinite(d).all(axis=(1, 2))
        dd = np.where(hit[:, None, None], d, 1.0)
        ratio = np.abs(dd[:, 0] - dd[:, 1]) / (dd[:, 0] + dd[:, 1])
        asym = np.where(hit, ratio.mean(axis=1), np.inf)
        shift = (2.0 / n_pairs) * np.einsum("mk,mkd->md", 0.5 * (dd[:, 0] - dd[:, 1]), dirs)
        return asym, np.where(hit[:, None], shift, 0.0), 0.5 * (dd[:, 0] + dd[:, 1]).mean(axis=1)

    step = np.ones(len(mid))
    for _ in range(iterations):
        if len(mid) == 0:
            break
        t = nodes[next_] - nodes[prev_]
        tn = np.linalg.norm(t, axis=1)
        t = t / np.where(tn > 0, tn, 1.0)[:, None]
        u, w = perpendicular_basis(t, axes)
        dirs = np.cos(angle)[None, :, None] * u[:, None] + np.sin(angle)[None, :, None] * w[:, None]
        asym, shift, width = cast(nodes[mid], dirs)
        cap = 0.5 * skel.radii[mid]
        size = np.linalg.norm(shift, axis=1)
        shift *= (step * np.minimum(1.0, cap / np.maximum(size, 1e-300)))[:, None]
        target = nodes[mid] + shift
        # Keep a move only where it makes the section more symmetric (a non-convex section can
        # send the fit the wrong way) and stays inside; otherwise try half the step next time.
        after = cast(target, dirs)[0]
        accept = (tn > 0) & np.isfinite(asym) & (after < asym) & tree.inside(target) & \
            (gap > C.SECTION_JUNCTION * width)
        accept = _without_new_folds(nodes, half, first, deg, mid, target, accept)
        nodes[mid[accept]] = target[accept]
        moved[mid[accept]] = True
        step = np.where(accept, step, 0.5 * step)
    if not moved.any():
        return skel, 0
    out = Skeleton.from_graph(nodes, skel.edges, skel.vertex_node, points, root=skel.root,
                              coordinates=False)
    return out, int(moved.sum())


__all__ = ["centre_in_sections", "clear_segments", "collapse_small_loops", "contain",
           "cut_redundant_loops", "densify", "inside_paths", "inward_midpoints", "merge_close",
           "prune_twigs", "recentre", "segment_skeleton", "trace_segments", "unfold"]
