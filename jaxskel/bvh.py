"""HOST bounding-volume hierarchy over the faces of a triangle mesh: generalised winding numbers
and first ray hits, for many queries at once.

Built once per mesh with vectorised median splits and walked top-down in batches: each batch is
one vectorised test of many (query, node) pairs of one level, so there is no Python loop per
query or per face, and no batch holds more than ``_MAX_PAIRS`` pairs. Used by the quality
figures, by the pipeline's containment step and by anything else that asks "is this point
inside?" or "where does this ray leave the shape?".

Ray walks (:meth:`FaceTree.first_hit`) use a finer hierarchy over the same face order, test
all children of a node at once from one gather of their boxes laid out side by side, and split
the rays over the CPU's cores in threads (NumPy releases the GIL in its loops and gathers).
"""

from __future__ import annotations

import numpy as np

from .threads import over_rows

__all__ = ["FaceTree", "perpendicular_basis"]

# Faces per leaf and children per internal node of the hierarchy. Eight keeps the per-level
# fan-out small while the tree stays shallow (a 200k-face mesh has five levels).
_LEAF_SIZE = 8
_BRANCH = 8
# Most (query, node) or (query, face) pairs materialised at once: a few tens of MB of
# temporaries whatever the number of queries, small enough to stay in cache.
_MAX_PAIRS = 1 << 17
# The hierarchy of first_hit: faces per leaf, children per node, most (ray, node) pairs per
# batch. An SDF ray meets about three nodes per level whatever the fan-out, so each level costs
# about 3 × fan-out tests. Measured on the 753k SDF rays of a 25k-vertex quadruped, facing mode,
# one thread, CPU seconds (leaf/fan-out): 4/4 3.1, 2/4 3.1, 8/4 3.5, 4/2 3.6, 2/2 3.5, 4/8 3.7,
# 8/8 4.1; with 2**15 or 2**17 pairs per batch 3.2 and 3.1.
_RAY_LEAF = 4
_RAY_BRANCH = 4
_RAY_PAIRS = 1 << 16
_RAY_BRANCH_BITS = _RAY_BRANCH.bit_length() - 1   # both sizes must be powers of two
# Möller–Trumbore: a ray is parallel to a triangle when |det| is below this fraction of
# |e1|·|e2| (the determinant is an area times the cosine of the ray's angle to the plane).
_PARALLEL_RELATIVE = 1e-12
# Barycentric slack, so that a ray through an edge shared by two triangles hits at least one.
_BARYCENTRIC_SLACK = 1e-9
# Boxes are inflated by this fraction of the mesh diagonal so flat (axis-aligned) faces and
# rays grazing a box face are not lost to rounding.
_BOX_INFLATE_RELATIVE = 1e-9
# Far-field criterion of the fast winding number (Barill et al. 2018, §3.2, their default): a
# node is replaced by its first-order expansion when the query is farther than beta times the
# node radius. On a sphere, a torus and fertility.off the error in w stays below 0.04, far from
# the 0.5 threshold of `inside`.
_WINDING_BETA = 2.0
# Slack of the normal-cone test of first_hit's facing mode, in cosine: a node at the edge of
# its cone is walked.
_CONE_MARGIN = 1e-9
# The fewest rays worth a thread of their own in first_hit (threads.over_rows: one per core,
# each holding ~10 MB of batch temporaries). Measured on 637k SDF rays of a 21k-vertex mesh
# with both cores of a 2-core machine free: 1.65× over one thread.
_RAYS_PER_WORKER = 4096
# The same for winding-number queries (inside tests).
_QUERIES_PER_WORKER = 256
# Guard for divisions by lengths and areas.
_TINY = 1e-300


def perpendicular_basis(t: np.ndarray, axes: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``u, w`` (rows) spanning the plane perpendicular to each unit vector of
    ``t`` (m, 3), with ``(u, w, t)`` right-handed: the frame for rays cast around a direction.

    ``u`` is chosen from the coordinate axis least aligned with ``t``; with ``axes`` (3, 3), a
    rotation whose columns are a model's principal axes (:attr:`MeshGraph.axes`), from those
    axes instead, so that the rays turn with the model under a rigid motion."""
    if axes is not None:
        u, w = perpendicular_basis(np.asarray(t) @ axes)
        return u @ axes.T, w @ axes.T
    helper = np.zeros_like(t)
    helper[np.arange(len(t)), np.argmin(np.abs(t), axis=1)] = 1.0
    u = np.cross(t, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1), _TINY)[:, None]
    return u, np.cross(t, u)


def _diagonal(vertices: np.ndarray) -> float:
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def _median_split_order(centroid: np.ndarray, leaf: int) -> np.ndarray:
    """Order of points such that aligned ranges of ``leaf * 2**r`` points are compact.

    Top-down median splits, all nodes of a level at once: the range ``[j*S, (j+1)*S)`` of the
    current order is sorted along the longest side of its points' box and cut in the middle,
    for ``S`` halving from the first power-of-two multiple of ``leaf`` not below ``n`` to
    ``2 * leaf``. Every aligned range is then one node of a balanced median-split tree.
    """
    n = len(centroid)
    order = np.arange(n)
    span = leaf
    while span < n:
        span *= 2
    position = np.arange(n)
    while span > leaf:
        node = position // span
        starts = np.arange(0, n, span)
        pts = centroid[order]
        extent = np.maximum.reduceat(pts, starts, axis=0) - np.minimum.reduceat(pts, starts, axis=0)
        axis = np.argmax(extent, axis=1)
        low = np.minimum.reduceat(pts, starts, axis=0)[node, axis[node]]
        width = np.maximum(extent[node, axis[node]], _TINY)
        # Node index plus the position in [0, 1) along the node's axis: one float sort sorts
        # every node at once (node < 2**31 leaves 20 bits for the position).
        key = node + 0.5 * (pts[position, axis[node]] - low) / width
        order = order[np.argsort(key)]
        span //= 2
    return order


def _cross(a, b):
    """Cross product of (3, n) arrays (rows x, y, z); avoids np.cross's reshuffling."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class FaceTree:
    """Implicit bounding-volume hierarchy over the faces of a triangle mesh.

    Faces are ordered by top-down median splits of their centroids. A node of level ``k`` covers
    ``_LEAF_SIZE * _BRANCH**k`` consecutive faces of that order, so level 0 holds the leaves and
    the children of node ``j`` of level ``k`` are nodes ``j * _BRANCH + (0 .. _BRANCH - 1)`` of
    level ``k - 1``. Each node stores its box, its area-weighted centroid, the largest distance
    from that centroid to a corner of its faces, and the two terms of its far-field expansion
    for the winding number: the sum of area-weighted normals and their first moment about the
    centroid. Arrays are stored per coordinate, shape (3, n), so that every query
    step is a few contiguous gathers and element-wise operations.

    :meth:`first_hit` walks a second, finer hierarchy over the same order (``_RAY_LEAF`` faces
    per leaf, ``_RAY_BRANCH`` children per node), holding only boxes and, in its facing mode,
    normal cones; it is built on the first ray query.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.diagonal = _diagonal(vertices)
        tri = vertices[faces]
        centroid = tri.mean(axis=1)
        # Split down to first_hit's leaves: every node of either hierarchy is then an aligned
        # range of this order, and each range of _LEAF_SIZE holds the faces it would hold if
        # the splits stopped there.
        order = _median_split_order(centroid, min(_LEAF_SIZE, _RAY_LEAF))
        tri = tri[order]
        centroid = centroid[order]
        n_faces = len(faces)
        self.order = order
        # Per-face arrays in tree order, (3, F) each.
        self.a = np.ascontiguousarray(tri[:, 0].T)
        self.b = np.ascontiguousarray(tri[:, 1].T)
        self.c = np.ascontiguousarray(tri[:, 2].T)
        self.e1 = self.b - self.a
        self.e2 = self.c - self.a
        area_normal = 0.5 * np.stack(_cross(self.e1, self.e2))
        area = np.sqrt(_dot(area_normal, area_normal))
        # Unit normals of e1 × e2 (zero on degenerate faces), for first_hit's facing mode.
        self.unit_normal = area_normal / np.maximum(area, _TINY)
        self._ray_blocks = {}

        inflate = _BOX_INFLATE_RELATIVE * max(self.diagonal, _TINY)
        corner_lo = np.minimum(np.minimum(self.a, self.b), self.c)
        corner_hi = np.maximum(np.maximum(self.a, self.b), self.c)
        self.levels = []
        span = _LEAF_SIZE
        while True:
            starts = np.arange(0, n_faces, span)
            count = np.diff(np.append(starts, n_faces))
            lo = np.minimum.reduceat(corner_lo, starts, axis=1) - inflate
            hi = np.maximum.reduceat(corner_hi, starts, axis=1) + inflate
            normal = np.add.reduceat(area_normal, starts, axis=1)
            total = np.add.reduceat(area, starts)
            weighted = np.add.reduceat(centroid.T * area, starts, axis=1)
            plain = np.add.reduceat(centroid.T, starts, axis=1) / count
            centre = np.where(total > 0, weighted / np.maximum(total, _TINY), plain)
            node = np.arange(n_faces) // span
            reach = np.zeros(n_faces)
            for corner in (self.a, self.b, self.c):
                gap = corner - centre[:, node]
                np.maximum(reach, _dot(gap, gap), out=reach)
            radius = np.sqrt(np.maximum.reduceat(reach, starts))
            # First moment P = Σ_f a_f δ_fᵀ (a_f area normal, δ_f centroid offset from the node
            # centre), kept as its symmetric part: rows xx, yy, zz, xy+yx, xz+zx, yz+zy.
            delta = centroid.T - centre[:, node]
            moment = np.stack(
                [
                    area_normal[0] * delta[0],
                    area_normal[1] * delta[1],
                    area_normal[2] * delta[2],
                    area_normal[0] * delta[1] + area_normal[1] * delta[0],
                    area_normal[0] * delta[2] + area_normal[2] * delta[0],
                    area_normal[1] * delta[2] + area_normal[2] * delta[1],
                ]
            )
            moment = np.add.reduceat(moment, starts, axis=1)
            self.levels.append((lo, hi, normal, centre, radius, moment))
            if len(starts) <= _BRANCH:
                break
            span *= _BRANCH

    def traverse(self, n_queries: int, keep_node, visit_faces) -> None:
        """Walk all (query, node) pairs top-down, depth first, in bounded batches.

        ``keep_node(level, q, node) -> bool mask`` decides which pairs descend (it may record
        results for the others); ``visit_faces(q, face)`` receives the surviving pairs of
        queries and faces (tree order) of the leaves.
        """
        top = len(self.levels) - 1
        n_top = self.levels[top][0].shape[1]
        n_faces = self.a.shape[1]
        per_batch = max(1, _MAX_PAIRS // n_top)
        stack = []
        for s in range(0, n_queries, per_batch):
            q = np.arange(s, min(n_queries, s + per_batch))
            stack.append((top, np.repeat(q, n_top), np.tile(np.arange(n_top), len(q))))
        while stack:
            level, q, node = stack.pop()
            keep = keep_node(level, q, node)
            q, node = q[keep], node[keep]
            if len(q) == 0:
                continue
            if level == 0:
                child, n_child = node[:, None] * _LEAF_SIZE + np.arange(_LEAF_SIZE), n_faces
            else:
                child = node[:, None] * _BRANCH + np.arange(_BRANCH)
                n_child = self.levels[level - 1][0].shape[1]
            valid = child < n_child
            q_c = np.broadcast_to(q[:, None], child.shape)[valid]
            c_c = child[valid]
            for s in range(0, len(q_c), _MAX_PAIRS):
                batch = (q_c[s : s + _MAX_PAIRS], c_c[s : s + _MAX_PAIRS])
                if level == 0:
                    visit_faces(*batch)
                else:
                    stack.append((level - 1, *batch))

    # -- queries --------------------------------------------------------------------------
    def inside(self, points: np.ndarray, level: float = 0.5) -> np.ndarray:
        """(m,) bool: |winding number| above ``level`` at (m, 3) points (either face
        orientation). The winding number of a closed surface is 0 outside, 1 inside and 1/2 on
        the surface itself, so a ``level`` below 1/2 counts points on the surface as inside."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        return np.abs(self.winding(np.asarray(points, dtype=np.float64), _WINDING_BETA)) > level

    def crosses(self, triangles: np.ndarray) -> np.ndarray:
        """(m,) bool: whether the surface meets each of (m, 3, 3) triangles, that is whether an
        edge of a face crosses the triangle or a side of the triangle crosses a face (the two
        ways two triangles intersect). Touching counts, within the barycentric slack; a
        degenerate triangle meets nothing."""
        tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
        out = np.zeros(len(tri), dtype=bool)
        if len(tri) == 0 or self.a.shape[1] == 0:
            return out
        qa, qb, qc = (np.ascontiguousarray(tri[:, k].T) for k in range(3))
        lo = np.minimum(np.minimum(qa, qb), qc)
        hi = np.maximum(np.maximum(qa, qb), qc)
        q1, q2 = qb - qa, qc - qa
        normal = np.stack(_cross(q1, q2))
        offset = _dot(normal, qa)

        def keep_node(level, q, node):
            # Boxes that overlap the triangle's box and meet its plane (separating axes).
            node_lo, node_hi = self.levels[level][:2]
            keep = ~out[q]
            for k in range(3):
                keep &= (node_lo[k][node] <= hi[k][q]) & (lo[k][q] <= node_hi[k][node])
            q, node = q[keep], node[keep]
            centre = [0.5 * (node_lo[k][node] + node_hi[k][node]) for k in range(3)]
            reach = sum(np.abs(normal[k][q]) * (0.5 * (node_hi[k][node] - node_lo[k][node]))
                        for k in range(3))
            gap = np.abs(sum(normal[k][q] * centre[k] for k in range(3)) - offset[q])
            keep[keep] = gap <= reach
            return keep

        def visit_faces(q, f):
            # Only faces with corners on both sides of the triangle's plane can meet it.
            side = [sum(normal[k][q] * corner[k][f] for k in range(3)) - offset[q]
                    for corner in (self.a, self.b, self.c)]
            both = (np.minimum(np.minimum(side[0], side[1]), side[2]) <= 0) & (
                np.maximum(np.maximum(side[0], side[1]), side[2]) >= 0)
            q, f = q[both], f[both]
            hit = np.zeros(len(q), dtype=bool)
            a = tuple(qa[k][q] for k in range(3))
            e1, e2 = tuple(q1[k][q] for k in range(3)), tuple(q2[k][q] for k in range(3))
            n12 = np.sqrt(_dot(e1, e1) * _dot(e2, e2))
            for s, t in ((self.a, self.b), (self.b, self.c), (self.c, self.a)):
                o = tuple(s[k][f] for k in range(3))
                d = tuple(t[k][f] - o[k] for k in range(3))
                hit |= _on_segment(_moller_trumbore(
                    tuple(o[k] - a[k] for k in range(3)), d, e1, e2,
                    n12 * np.sqrt(_dot(d, d))))
            fa = tuple(self.a[k][f] for k in range(3))
            f1, f2 = tuple(self.e1[k][f] for k in range(3)), tuple(self.e2[k][f] for k in range(3))
            n12 = np.sqrt(_dot(f1, f1) * _dot(f2, f2))
            for s, t in ((qa, qb), (qb, qc), (qc, qa)):
                o = tuple(s[k][q] for k in range(3))
                d = tuple(t[k][q] - o[k] for k in range(3))
                hit |= _on_segment(_moller_trumbore(
                    tuple(o[k] - fa[k] for k in range(3)), d, f1, f2,
                    n12 * np.sqrt(_dot(d, d))))
            out[q[hit]] = True

        self.traverse(len(tri), keep_node, visit_faces)
        return out

    def winding(self, points: np.ndarray, beta: float) -> np.ndarray:
        """Generalised winding number at (m, 3) points, dipole far field beyond beta radii.

        The points are split into one contiguous range per core (at least
        ``_QUERIES_PER_WORKER`` each), walked in threads, as in :meth:`first_hit`."""
        p = np.asarray(points, dtype=np.float64)
        return np.concatenate(over_rows(lambda lo, hi: self._winding(p[lo:hi], beta), len(p),
                                        _QUERIES_PER_WORKER))

    def _winding(self, points: np.ndarray, beta: float) -> np.ndarray:
        p = np.ascontiguousarray(points.T)
        out = np.zeros(p.shape[1])
        beta2 = beta * beta

        def keep_node(level, q, node):
            _, _, normal, centre, radius, moment = self.levels[level]
            r = tuple(centre[k][node] - p[k][q] for k in range(3))
            d2 = _dot(r, r)
            rad = radius[node]
            far = d2 > beta2 * rad * rad
            if np.any(far):
                # Far field (Barill et al. 2018, expansion to first order): with R = c - p,
                # Ω ≈ N·R/|R|³ + P : J(R), J = I/|R|³ - 3 R Rᵀ/|R|⁵ the gradient of R/|R|³.
                nf = node[far]
                rf = tuple(x[far] for x in r)
                df = d2[far]
                inv3 = 1.0 / np.maximum(df * np.sqrt(df), _TINY)
                mo = moment[:, nf]
                rpr = (
                    mo[0] * rf[0] * rf[0]
                    + mo[1] * rf[1] * rf[1]
                    + mo[2] * rf[2] * rf[2]
                    + mo[3] * rf[0] * rf[1]
                    + mo[4] * rf[0] * rf[2]
                    + mo[5] * rf[1] * rf[2]
                )
                dipole = sum(normal[k][nf] * rf[k] for k in range(3))
                omega = (dipole + mo[0] + mo[1] + mo[2] - 3.0 * rpr / df) * inv3
                out[:] += np.bincount(q[far], weights=omega, minlength=len(out))
            return ~far

        def visit_faces(q, f):
            pq = tuple(p[k][q] for k in range(3))
            a = tuple(self.a[k][f] - pq[k] for k in range(3))
            b = tuple(self.b[k][f] - pq[k] for k in range(3))
            c = tuple(self.c[k][f] - pq[k] for k in range(3))
            out[:] += np.bincount(q, weights=_solid_angle(a, b, c), minlength=len(out))

        self.traverse(len(out), keep_node, visit_faces)
        return out / (4.0 * np.pi)

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, t_max: np.ndarray,
        facing: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """First hit ``t`` in (0, t_max] of rays ``o + t·d`` (unit d) and its face, else inf, -1.

        Parameters
        ----------
        origins, directions : (m, 3)
        t_max : (m,)
        facing : (F,) ±1 per face (input order), optional
            Count only the faces whose normal ``facing · (e1 × e2)`` has a positive component
            along the ray (for outward ``facing``: where a ray from inside leaves the model);
            the rays pass through the others. The walk then also skips every node whose faces
            all point away from the ray, from a cone around their normals.

        Returns
        -------
        t : (m,) float64
            Distance along the ray in the coordinates' units (d is unit); inf where no face
            counts.
        face : (m,) int64
            Index of the face hit (input order), -1 where none.

        Notes
        -----
        The rays are split into one contiguous range per core, walked in threads
        (:func:`jaxskel.threads.over_rows`).
        """
        o = np.ascontiguousarray(np.asarray(origins, dtype=np.float64).T)
        d = np.ascontiguousarray(np.asarray(directions, dtype=np.float64).T)
        best = np.array(t_max, dtype=np.float64, copy=True)
        face = np.full(len(best), -1, dtype=np.int64)
        if len(best) == 0 or self.a.shape[1] == 0:
            return np.full(len(best), np.inf), face
        inv = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
        length = np.sqrt(_dot(d, d))
        nodes, faces = self._blocks(facing)
        front = facing is not None

        def walk(lo, hi):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                _walk_rays(nodes, faces, front, o, d, inv, length, best, face, lo, hi)

        over_rows(walk, len(best), _RAYS_PER_WORKER)
        hit = face >= 0
        best[~hit] = np.inf
        face[hit] = self.order[face[hit]]
        return best, face

    def _blocks(self, facing):
        """The data of :meth:`first_hit`'s walk, one column per parent node: the rows of its
        children, so that one gather along axis 1 fetches all children of many nodes.

        Nodes of level ``k`` cover ``_RAY_LEAF * _RAY_BRANCH**k`` consecutive faces. Per level
        ``(rows · _RAY_BRANCH, parents)``: the box's low and high corners (6 rows), and in the
        facing mode the axis of a cone around the faces' unit normals (3) and the least
        ``axis · d`` at which some face can face along ``d`` (1). Per leaf ``(10 · _RAY_LEAF,
        leaves)``: corner ``a``, ``e1``, ``e2`` (swapped on faces with ``facing < 0``, so that
        facing along the ray is ``det < 0`` for all) and ``|e1|·|e2|``. Padding is NaN, which
        fails every test.
        """
        if facing is not None:
            facing = np.asarray(facing, dtype=np.float64)
        cached = self._ray_blocks.get(None if facing is None else "facing")
        if cached is not None and (facing is None or np.array_equal(cached[0], facing)):
            return cached[1]
        n_faces = self.a.shape[1]
        e1, e2 = self.e1, self.e2
        if facing is not None:
            flip = facing[self.order] < 0
            normal = np.where(flip, -self.unit_normal, self.unit_normal)
            e1, e2 = np.where(flip, e2, e1), np.where(flip, e1, e2)
        inflate = _BOX_INFLATE_RELATIVE * max(self.diagonal, _TINY)
        corner_lo = np.minimum(np.minimum(self.a, self.b), self.c)
        corner_hi = np.maximum(np.maximum(self.a, self.b), self.c)
        nodes = []
        span = _RAY_LEAF
        while True:
            starts = np.arange(0, n_faces, span)
            rows = [np.minimum.reduceat(corner_lo, starts, axis=1) - inflate,
                    np.maximum.reduceat(corner_hi, starts, axis=1) + inflate]
            if facing is not None:
                axis = np.add.reduceat(normal, starts, axis=1)
                axis /= np.maximum(np.sqrt(_dot(axis, axis)), _TINY)
                node = np.arange(n_faces) // span
                cos = np.minimum.reduceat(_dot(axis[:, node], normal), starts)
                # Every normal lies within arccos(cos) of the axis, so a ray more than 90° beyond
                # that from the axis meets them all from behind. Cones of 90° or more keep all.
                limit = np.where(cos > 0.0, -np.sqrt(np.maximum(1.0 - cos * cos, 0.0)), -2.0)
                rows += [axis, (limit - _CONE_MARGIN)[None]]
            nodes.append(_by_parent(np.concatenate(rows), _RAY_BRANCH))
            if len(starts) <= _RAY_BRANCH:
                break
            span *= _RAY_BRANCH
        scale = np.sqrt(_dot(e1, e1) * _dot(e2, e2))
        faces = _by_parent(np.concatenate([self.a, e1, e2, scale[None]]), _RAY_LEAF)
        # One set per mode is kept: an SDF casts its later passes with the same facing.
        self._ray_blocks[None if facing is None else "facing"] = (
            None if facing is None else facing.copy(), (nodes, faces))
        return nodes, faces


def _walk_rays(nodes, faces, front, o, d, inv, length, best, face, start, stop):
    """first_hit for rays ``start:stop``: depth first over batches of (ray, node) pairs, each
    batch testing all children of its nodes; updates ``best`` and ``face`` in place. Arrays of a
    batch are (children, pairs), so that every loop runs along the pairs."""
    top = len(nodes) - 1
    per = max(1, _RAY_PAIRS // _RAY_BRANCH)
    per_leaf = max(1, _RAY_PAIRS // _RAY_LEAF)
    stack = [(top, np.arange(s, min(stop, s + per))) for s in range(start, stop, per)][::-1]
    stack = [(level, q, np.zeros(len(q), np.int64)) for level, q in stack]
    while stack:
        level, q, parent = stack.pop()
        # mode="wrap" only skips the bounds check: the indices are always in range.
        box = np.take(nodes[level], parent, axis=1, mode="wrap")
        box = box.reshape(-1, _RAY_BRANCH, len(q))          # (rows, children, pairs)
        # Slab test; `best` already holds t_max or a closer hit (the walk is depth first,
        # so earlier leaves have tightened it for many rays).
        for k in range(3):
            ok, ik = o[k][q], inv[k][q]
            t1 = np.subtract(box[k], ok)
            t1 *= ik
            t2 = np.subtract(box[3 + k], ok)
            t2 *= ik
            enter = np.minimum(t1, t2)
            leave = np.maximum(t1, t2, out=t1)
            if k == 0:
                near = np.maximum(enter, 0.0, out=enter)
                far = np.minimum(leave, best[q], out=leave)
            else:
                np.maximum(near, enter, out=near)
                np.minimum(far, leave, out=far)
        keep = near <= far
        if front:
            keep &= _dot(tuple(box[6:9]), tuple(d[k][q] for k in range(3))) >= box[9]
        # Surviving (pair, child) in pair order, so that each batch keeps its rays sorted.
        at = np.flatnonzero(keep.T.ravel())
        if len(at) == 0:
            continue
        pair = at >> _RAY_BRANCH_BITS
        q, child = q[pair], parent[pair] * _RAY_BRANCH + (at & (_RAY_BRANCH - 1))
        if level > 0:
            stack.extend((level - 1, q[s : s + per], child[s : s + per])
                         for s in range(0, len(q), per)[::-1])
            continue
        for s in range(0, len(q), per_leaf):
            _hit_leaves(faces, front, o, d, length, best, face, q[s : s + per_leaf],
                        child[s : s + per_leaf])


def _hit_leaves(faces, front, o, d, length, best, face, q, leaf):
    """Test rays ``q`` (non-decreasing) against every face of their ``leaf``; keep each ray's
    closest hit in ``best`` and ``face``."""
    fb = np.take(faces, leaf, axis=1, mode="wrap").reshape(10, _RAY_LEAF, len(q))
    dq = tuple(d[k][q] for k in range(3))
    tvec = tuple(o[k][q] - fb[k] for k in range(3))
    t = _moller_trumbore(tvec, dq, tuple(fb[3:6]), tuple(fb[6:9]), fb[9] * length[q], front)
    t = np.where((t > 0.0) & (t <= best[q]), t, np.inf)
    j = np.argmin(t, axis=0)
    t = t[j, np.arange(len(q))]
    hit = np.flatnonzero(t < np.inf)
    if len(hit) == 0:
        return
    # Closest hit per ray within this batch (its rays come in runs), then against earlier
    # batches.
    qh, th = q[hit], t[hit]
    start = np.flatnonzero(np.r_[True, qh[1:] != qh[:-1]])
    low = np.minimum.reduceat(th, start)
    run = np.repeat(np.arange(len(start)), np.diff(np.r_[start, len(qh)]))
    at = np.flatnonzero(th == low[run])
    at = at[np.r_[True, run[at][1:] != run[at][:-1]]]
    qh, th, fh = qh[at], th[at], leaf[hit[at]] * _RAY_LEAF + j[hit[at]]
    closer = th < best[qh]
    best[qh[closer]] = th[closer]
    face[qh[closer]] = fh[closer]


def _by_parent(x: np.ndarray, group: int) -> np.ndarray:
    """(rows, n) per-node values as ``(rows · group, ceil(n / group))``: column ``j`` holds the
    rows of nodes ``j·group .. j·group + group - 1`` (the children of parent ``j``), NaN-padded."""
    rows, n = x.shape
    parents = -(-n // group)
    out = np.full((rows, parents * group), np.nan)
    out[:, :n] = x
    return np.ascontiguousarray(out.reshape(rows, parents, group).transpose(0, 2, 1)).reshape(
        rows * group, parents)


def _solid_angle(a, b, c) -> np.ndarray:
    """Signed solid angle of triangles with corners ``a, b, c`` relative to the query point.

    Van Oosterom & Strackee (1983): ``tan(Ω/2) = a·(b×c) / (|a||b||c| + (a·b)|c| + (b·c)|a|
    + (c·a)|b|)``. ``arctan2`` is finite everywhere, including on the triangle itself (0/0
    gives 0 or ±π), so no guard is needed. Inputs are (3, n) per-coordinate tuples.
    """
    la = np.sqrt(_dot(a, a))
    lb = np.sqrt(_dot(b, b))
    lc = np.sqrt(_dot(c, c))
    det = _dot(a, _cross(b, c))
    den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return 2.0 * np.arctan2(det, den)


def _on_segment(t: np.ndarray) -> np.ndarray:
    """Whether Möller–Trumbore parameters (NaN for a miss) lie on the segment ``t ∈ [0, 1]``."""
    with np.errstate(invalid="ignore"):
        return (t >= 0.0) & (t <= 1.0)


def _moller_trumbore(tvec, d, e1, e2, scale, front: bool = False) -> np.ndarray:
    """Ray parameter of the hits of rays ``o + t·d`` with triangles, NaN where they miss.

    ``tvec = o - v0``; inputs are per-coordinate tuples of arrays that broadcast together;
    ``scale = |e1|·|e2|·|d|`` (Möller & Trumbore 1997). With ``front``, only triangles met
    with ``det < 0`` (``d`` against ``e1 × e2``) count.
    """
    pvec = _cross(d, e2)
    det = _dot(e1, pvec)
    ok = (-det if front else np.abs(det)) > _PARALLEL_RELATIVE * scale
    inv_det = 1.0 / np.where(ok, det, 1.0)
    u = _dot(tvec, pvec) * inv_det
    qvec = _cross(tvec, e1)
    v = _dot(d, qvec) * inv_det
    t = _dot(e2, qvec) * inv_det
    s = _BARYCENTRIC_SLACK
    ok &= (u >= -s) & (v >= -s) & (u + v <= 1.0 + s)
    return np.where(ok, t, np.nan)
