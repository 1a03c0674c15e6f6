"""HOST bounding-volume hierarchy over the faces of a triangle mesh: generalised winding numbers
and first ray hits, for many queries at once.

Built once per mesh with vectorised median splits and walked top-down in batches: each batch is
one vectorised test of many (query, node) pairs of one level, so there is no Python loop per
query or per face, and no batch holds more than ``_MAX_PAIRS`` pairs. Used by the quality
figures, by the pipeline's containment step and by anything else that asks "is this point
inside?" or "where does this ray leave the shape?".
"""

from __future__ import annotations

import numpy as np

__all__ = ["FaceTree", "perpendicular_basis"]

# Faces per leaf and children per internal node of the hierarchy. Eight keeps the per-level
# fan-out small while the tree stays shallow (a 200k-face mesh has five levels).
_LEAF_SIZE = 8
_BRANCH = 8
# Most (query, node) or (query, face) pairs materialised at once: a few tens of MB of
# temporaries whatever the number of queries, small enough to stay in cache.
_MAX_PAIRS = 1 << 17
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
# Guard for divisions by lengths and areas.
_TINY = 1e-300


def perpendicular_basis(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``u, w`` (rows) spanning the plane perpendicular to each unit vector of
    ``t`` (m, 3), with ``(u, w, t)`` right-handed: the frame for rays cast around a direction."""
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
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.diagonal = _diagonal(vertices)
        tri = vertices[faces]
        centroid = tri.mean(axis=1)
        order = _median_split_order(centroid, _LEAF_SIZE)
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
    def inside(self, points: np.ndarray) -> np.ndarray:
        """(m,) bool: |winding number| above 1/2 at (m, 3) points (either face orientation)."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        return np.abs(self.winding(np.asarray(points, dtype=np.float64), _WINDING_BETA)) > 0.5

    def winding(self, points: np.ndarray, beta: float) -> np.ndarray:
        """Generalised winding number at (m, 3) points, dipole far field beyond beta radii."""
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
        self, origins: np.ndarray, directions: np.ndarray, t_max: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """First hit ``t`` in (0, t_max] of rays ``o + t·d`` (unit d) and its face, else inf, -1."""
        o = np.ascontiguousarray(origins.T)
        d = np.ascontiguousarray(directions.T)
        inv = 1.0 / np.where(np.abs(d) < _TINY, _TINY, d)
        best = np.array(t_max, dtype=np.float64, copy=True)
        face = np.full(len(best), -1, dtype=np.int64)

        def keep_node(level, q, node):
            lo, hi = self.levels[level][0], self.levels[level][1]
            # Slab test; `best` already holds t_max or a closer hit (the walk is depth first,
            # so earlier leaves have tightened it for many rays).
            near = np.zeros(len(q))
            far = best[q]
            for k in range(3):
                ok, ik = o[k][q], inv[k][q]
                t1 = (lo[k][node] - ok) * ik
                t2 = (hi[k][node] - ok) * ik
                np.maximum(near, np.minimum(t1, t2), out=near)
                np.minimum(far, np.maximum(t1, t2), out=far)
            return near <= far

        def visit_faces(q, f):
            oq = tuple(o[k][q] for k in range(3))
            dq = tuple(d[k][q] for k in range(3))
            e1 = tuple(self.e1[k][f] for k in range(3))
            e2 = tuple(self.e2[k][f] for k in range(3))
            tvec = tuple(oq[k] - self.a[k][f] for k in range(3))
            t = _moller_trumbore(tvec, dq, e1, e2)
            hit = (t > 0.0) & (t <= best[q])
            if not np.any(hit):
                return
            qh, th, fh = q[hit], t[hit], f[hit]
            # Closest hit per ray within this batch, then against earlier batches.
            order = np.lexsort((th, qh))
            qh, th, fh = qh[order], th[order], fh[order]
            first = np.ones(len(qh), dtype=bool)
            first[1:] = qh[1:] != qh[:-1]
            qh, th, fh = qh[first], th[first], fh[first]
            closer = th < best[qh]
            best[qh[closer]] = th[closer]
            face[qh[closer]] = fh[closer]

        self.traverse(len(best), keep_node, visit_faces)
        hit = face >= 0
        best[~hit] = np.inf
        face[hit] = self.order[face[hit]]
        return best, face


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


def _moller_trumbore(tvec, d, e1, e2) -> np.ndarray:
    """Ray parameter of the hits of rays ``o + t·d`` with triangles, NaN where they miss.

    ``tvec = o - v0``; all inputs are (3, n) per-coordinate tuples (Möller & Trumbore 1997).
    """
    pvec = _cross(d, e2)
    det = _dot(e1, pvec)
    scale = np.sqrt(_dot(e1, e1) * _dot(e2, e2) * _dot(d, d))
    ok = np.abs(det) > _PARALLEL_RELATIVE * scale
    inv_det = 1.0 / np.where(ok, det, 1.0)
    u = _dot(tvec, pvec) * inv_det
    qvec = _cross(tvec, e1)
    v = _dot(d, qvec) * inv_det
    t = _dot(e2, qvec) * inv_det
    s = _BARYCENTRIC_SLACK
    ok &= (u >= -s) & (v >= -s) & (u + v <= 1.0 + s)
    return np.where(ok, t, np.nan)
