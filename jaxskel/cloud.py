"""HOST point-cloud neighbourhoods (seed §3.2.1, Cao et al. 2010): kNN, oriented normals, local
Delaunay one-rings, and the global triangulation D.

A point cloud becomes a :class:`~jaxskel.meshgraph.MeshGraph` whose slots come from local
triangulations instead of faces, so that the contraction kernels run on it unchanged:

1. the ``k`` nearest neighbours of every point (cKDTree), ``k = 0.02·n`` clamped to [8, 12];
2. normals, from the input or from PCA of the neighbourhood, oriented consistently by
   propagation along a minimum spanning tree (Hoppe et al. 1992), outwards;
3. only neighbours whose normal deviates less than 90° from the neighbourhood's mean normal
   (this drops the far side of thin parts and of nearby branches);
4. the neighbours projected onto the PCA tangent plane and triangulated by a 2D Delaunay
   triangulation, of which the one-ring of the centre point is kept;
5. the global triangulation D, the union of the one-ring triangles (seed eq. 5). Its faces
   give the slots and their cotangent weights (seed eq. 1), exactly as a mesh's faces do, and
   the connectivity surgery simplifies it into the skeleton.

The Delaunay step is brute force and vectorised: with ``k ≤ 12`` neighbours each point has at
most 66 candidate triangles (centre, a, b), and a candidate belongs to the triangulation when no
other neighbour lies inside its circumcircle. No loop runs over points.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from . import constants as C
from .bvh import perpendicular_basis
from .errors import InputError
from .io import check_finite, unique_rows, unique_values
from .threads import over_rows

__all__ = ["cloud_graph", "default_k", "estimate_normals", "local_rings", "mesh_cloud",
           "subsample", "surface_variation"]

#: Points per block of the vectorised Delaunay test: 8192 points × 66 candidates × 12 points of
#: float64 is about 50 MB per temporary (per thread).
BLOCK = 8192
#: The fewest points worth a thread of their own in :func:`local_rings`.
RING_ROWS_PER_WORKER = 1024


def default_k(n: int) -> int:
    """The seed's neighbourhood size: ``0.02·n`` clamped to [8, 12]."""
    return int(np.clip(round(0.02 * n), C.CLOUD_K_MIN, C.CLOUD_K_MAX))


def surface_variation(points: np.ndarray, k: int) -> float:
    """Median surface variation ``λ₀/(λ₀+λ₁+λ₂)`` of the k-neighbourhoods (Pauly et al. 2002).

    0 on a plane, 1/3 for an isotropic blob. Clean samples of smooth figures measure below
    0.007 with k = 12; noise of 0.5% of the diagonal, 0.06-0.10; of 1%, 0.12-0.15.
    """
    x = np.asarray(points, dtype=np.float64)
    return _variation(x, cKDTree(x).query(x, k=k + 1)[1])


def _variation(x: np.ndarray, idx: np.ndarray) -> float:
    """:func:`surface_variation` over given neighbourhoods ``idx`` (n, k+1), centre included."""
    nbr = x[idx]
    d = nbr - nbr.mean(axis=1, keepdims=True)
    ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", d, d))
    return float(np.median(ev[:, 0] / np.maximum(ev.sum(axis=1), 1e-300)))


def _pca_normals(centres: np.ndarray, nbr: np.ndarray, mask: np.ndarray | None = None):
    """(m, 3) unit normals: smallest-eigenvalue axis of each neighbourhood (centre included).

    ``centres`` (m, 3), ``nbr`` (m, k, 3) their neighbours, ``mask`` (m, k) which count.
    """
    w = np.ones(nbr.shape[:2]) if mask is None else mask.astype(np.float64)
    w = np.concatenate([np.ones((len(centres), 1)), w], axis=1)
    pts = np.concatenate([centres[:, None, :], nbr], axis=1)
    mean = np.einsum("nk,nkd->nd", w, pts) / w.sum(axis=1, keepdims=True)
    d = (pts - mean[:, None, :]) * np.sqrt(w)[:, :, None]
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", d, d))
    return vec[:, :, 0]


def _orient(x: np.ndarray, normals: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Flip normals to agree along a minimum spanning tree of the kNN graph, outwards.

    The tree weight of a neighbour pair is ``1 − |n_i·n_j|`` (Hoppe et al.): orientation spreads
    first along flat parts. In each connected component the root is the point furthest from the
    component's centroid, whose normal is made to point away from it (outwards at an extreme
    point; a choice that turns with the points, where the furthest along +x did not: on a noisy
    quadruped a rotation moved the root, and the tree's path from there flipped every normal).
    The sign of every point is the product of the relative flips on its tree path to the root,
    by pointer jumping.
    """
    n, k = idx.shape
    rows = np.repeat(np.arange(n), k)
    cols = idx.ravel()
    dots = np.abs(np.einsum("nd,nkd->nk", normals, normals[idx])).ravel()
    weight = 1.0 - dots + 1e-6  # strictly positive: zero weights would vanish from the graph
    graph = sp.coo_matrix((weight, (rows, cols)), shape=(n, n)).tocsr()
    graph = graph.maximum(graph.T)
    tree = minimum_spanning_tree(graph)
    tree = tree.maximum(tree.T)
    ncomp, label = connected_components(tree, directed=False)
    count = np.bincount(label, minlength=ncomp)[:, None]
    centroid = np.stack([np.bincount(label, x[:, d], ncomp) for d in range(3)], 1) / count
    out = x - centroid[label]
    reach = np.einsum("nd,nd->n", out, out)
    order = np.lexsort((np.arange(n), -reach, label))  # per component, furthest first
    first = np.concatenate([[True], label[order][1:] != label[order][:-1]])
    roots = order[first]
    # One breadth-first search from an extra vertex n joined to every component's root.
    hub = sp.coo_matrix((np.ones(ncomp), (np.full(ncomp, n), roots)), shape=(n + 1, n + 1))
    tree = sp.bmat([[tree, None], [None, sp.csr_matrix((1, 1))]]) + hub
    _, pred = breadth_first_order(tree, n, directed=False, return_predecessors=True)
    parent = pred[:n].copy()
    parent[roots] = roots
    # Sign of each point relative to its parent; roots absolute, away from their centroid.
    sign = np.sign(np.einsum("nd,nd->n", normals, normals[parent]))
    sign[sign == 0] = 1.0
    sign[roots] = np.where(np.einsum("nd,nd->n", normals[roots], out[roots]) < 0, -1.0, 1.0)
    # Pointer jumping: while a point's ancestor is not final, take over its sign (relative
    # to the ancestor's own ancestor) and jump; once the ancestor is final, so is the point.
    final = parent == np.arange(n)
    anc = parent
    while not final.all():
        sign = np.where(final, sign, sign * sign[anc])
        now = final | final[anc]
        anc = np.where(now, np.arange(n), anc[anc])
        final = now
    return normals * sign[:, None]


def estimate_normals(points: np.ndarray, k: int | None = None) -> np.ndarray:
    """Oriented unit normals of a point cloud from PCA of its k-neighbourhoods.

    Parameters
    ----------
    points : (n, 3) float
    k : int, optional
        Neighbours per point (default :func:`default_k`).

    Returns
    -------
    (n, 3) float64
        Consistently oriented along a minimum spanning tree, outwards at the extreme points.

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> pts = trimesh.creation.icosphere(3).vertices
    >>> bool(np.all(np.einsum("nd,nd->n", estimate_normals(pts), pts) > 0.9))
    True
    """
    x = np.asarray(points, dtype=np.float64)
    k = default_k(len(x)) if k is None else int(k)
    _, idx = cKDTree(x).query(x, k=k + 1)
    idx = idx[:, 1:]
    return _orient(x, _pca_normals(x, x[idx]), idx)


def subsample(points: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` points spread evenly over a cloud, by voxel grid.

    The voxel size is bisected (on a log scale) until the occupied voxels number at most
    ``max_points``; each voxel keeps the point nearest its points' centroid, and every point
    maps to its nearest kept point. Neither the order, the units nor the placement of the
    points matter: the grid lies along the cloud's principal axes with a cell centred on its
    centroid, so that it turns with the points and a flipped axis maps cells onto cells (an
    axis-aligned grid cornered at the bounding box gave a turned 100k-point quadruped 102
    nodes against 100).

    Parameters
    ----------
    points : (n, 3) float
    max_points : int

    Returns
    -------
    kept : (m,) int64
        Indices of the kept points, ``m ≤ max_points``, increasing.
    nearest : (n,) int64
        For every point, the position in ``kept`` of its nearest kept point.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.random.default_rng(0).random((5000, 3))
    >>> kept, nearest = subsample(pts, 1000)
    >>> len(kept) <= 1000, nearest.shape
    (True, (5000,))
    """
    from .meshgraph import principal_axes

    x = np.asarray(points, dtype=np.float64)
    y = (x - x.mean(axis=0)) @ principal_axes(x)
    extent = float((y.max(axis=0) - y.min(axis=0)).max())

    def voxels(size):
        cell = np.floor(y / size + 0.5).astype(np.int64)
        cell -= cell.min(axis=0)
        dims = cell.max(axis=0) + 1  # at most 4·n^(1/3) per axis: the key fits in int64
        key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        return np.unique(key, return_inverse=True)[1].ravel()

    small, large = extent / len(x) ** (1 / 3) / 4.0, extent  # too many cells / one cell
    label = voxels(large)
    for _ in range(30):
        mid = np.sqrt(small * large)
        trial = voxels(mid)
        if trial.max() + 1 <= max_points:
            large, label = mid, trial
        else:
            small = mid
        if large / small < 1.02:
            break
    m = label.max() + 1
    count = np.bincount(label, minlength=m).astype(np.float64)
    centroid = np.stack([np.bincount(label, x[:, d], m) for d in range(3)], axis=1) / count[:, None]
    d2 = np.sum((x - centroid[label]) ** 2, axis=1)
    # Per voxel, the point nearest its centroid. The two points of a two-point voxel are equally
    # near, to rounding, so the distances are compared to 1e-6 of a cell and ties go to the
    # point furthest from the cloud's centroid (a key that turns with the points; rounding
    # picked 470 of 9,854 points differently when a 100k-point quadruped turned).
    near = np.round(d2 / large**2 * 1e6)
    out = np.einsum("nd,nd->n", y, y)
    order = np.lexsort((np.arange(len(x)), -out, near, label))
    first = np.concatenate([[True], label[order][1:] != label[order][:-1]])
    kept = np.sort(order[first])
    nearest = cKDTree(x[kept]).query(x)[1]
    return kept, nearest.astype(np.int64)


def project_to_planes(x: np.ndarray, idx: np.ndarray, steps: int) -> np.ndarray:
    """Smooth a noisy cloud: each point moves onto the plane fitted to its neighbourhood.

    Each step fits, for every point, the plane through the Gaussian-weighted mean of itself
    and its neighbours, with the weighted PCA normal (weights ``exp(−d²/h²)``, h² the median
    squared distance to the last neighbour), and projects the point onto it: one step of the
    moving-least-squares projection of point-set surfaces (Alexa et al. 2003) with a plane
    for the polynomial. The neighbours stay those of the noisy points.

    On the generated figures with noise of 1% of the diagonal (three draws of 13, 5,000
    points, with the closing of :mod:`jaxskel.reconstruct` in both runs), two steps took the
    scans with inside fraction ≥ 0.99 from 33 to 36 of 39 and the median centredness from 0.045
    to 0.040; topology was right on 35 and 34 of them.

    Parameters
    ----------
    x : (n, 3) float
    idx : (n, k) int
        Each point's neighbours.
    steps : int

    Returns
    -------
    (n, 3) float64
    """
    for _ in range(steps):
        nb = np.concatenate([x[:, None], x[idx]], axis=1)
        d2 = np.sum((nb - x[:, None]) ** 2, axis=2)
        w = np.exp(-d2 / max(float(np.median(d2[:, -1])), 1e-300))
        mean = np.einsum("nk,nkd->nd", w, nb) / w.sum(axis=1)[:, None]
        d = (nb - mean[:, None]) * np.sqrt(w)[:, :, None]
        _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", d, d))
        normal = vec[:, :, 0]
        x = x - np.einsum("nd,nd->n", x - mean, normal)[:, None] * normal
    return x


def local_rings(uv: np.ndarray, mask: np.ndarray):
    """One-ring of the origin in the 2D Delaunay triangulation of each point's neighbours.

    Parameters
    ----------
    uv : (n, K, 2) float
        Neighbours in the tangent plane, relative to their centre point (the origin).
    mask : (n, K) bool
        Which neighbours take part.

    Returns
    -------
    order : (n, K) int
        Neighbour columns of each ring in counter-clockwise order; the first ``size[i]`` count.
    size : (n,) int
        Ring size (0 when the neighbourhood is degenerate, e.g. collinear).
    closed : (n, K) bool
        ``closed[i, s]``: the triangle (centre, order[i, s], order[i, s+1 mod size]) belongs to
        the triangulation (False across the gap of a centre on the local boundary).

    Notes
    -----
    A candidate triangle (origin, a, b) is Delaunay when no other neighbour lies strictly inside
    its circumcircle (a relative tolerance of 1e-9 lets co-circular points, as on a regular
    grid, count as outside). The ring members are the neighbours of accepted triangles, sorted
    by angle; consecutive members less than π apart form the ring's triangles. The rows run in
    blocks of ``BLOCK``, in one thread per core (:func:`jaxskel.threads.over_rows`; 5k noisy
    hand points on 2 cores: loading 0.44 → 0.35 s).
    """
    n, K, _ = uv.shape
    order = np.zeros((n, K), dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    closed = np.zeros((n, K), dtype=bool)
    ia, ib = np.triu_indices(K, 1)

    def rings(first, last):
        for lo in range(first, last, BLOCK):
            _block_rings(uv, mask, ia, ib, lo, min(last, lo + BLOCK), order, size, closed)

    over_rows(rings, n, RING_ROWS_PER_WORKER)
    return order, size, closed


def _block_rings(uv, mask, ia, ib, lo, hi, order, size, closed):
    """:func:`local_rings` of the rows ``lo:hi``, written into ``order``, ``size``, ``closed``."""
    K = uv.shape[1]
    p, m = uv[lo:hi], mask[lo:hi]
    a, b = p[:, ia], p[:, ib]
    aa, bb = np.einsum("npd,npd->np", a, a), np.einsum("npd,npd->np", b, b)
    det = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    ok = m[:, ia] & m[:, ib] & (np.abs(det) > 1e-9 * np.sqrt(aa * bb))
    safe = np.where(ok, det, 1.0)
    ox = 0.5 * (b[..., 1] * aa - a[..., 1] * bb) / safe
    oy = 0.5 * (a[..., 0] * bb - b[..., 0] * aa) / safe
    r2 = ox * ox + oy * oy
    pp = np.einsum("nkd,nkd->nk", p, p)
    # |q - o|² < |o|²  ⟺  |q|² − 2 q·o < 0, for the circle through the origin.
    power = pp[:, None, :] - 2.0 * (p[:, None, :, 0] * ox[..., None]
                                    + p[:, None, :, 1] * oy[..., None])
    inside = (power < -1e-9 * r2[..., None]) & m[:, None, :]
    cand = np.arange(len(ia))
    inside[:, cand, ia] = False
    inside[:, cand, ib] = False
    accepted = ok & ~inside.any(axis=2)
    member = np.zeros((hi - lo, K), dtype=bool)
    rows, cols = np.nonzero(accepted)
    member[rows, ia[cols]] = True
    member[rows, ib[cols]] = True
    theta = np.where(member, np.arctan2(p[..., 1], p[..., 0]), np.inf)
    o = np.argsort(theta, axis=1, kind="stable")
    s = member.sum(axis=1)
    t = np.take_along_axis(theta, o, axis=1)
    slot = np.arange(K)[None, :]
    nxt = np.where(slot + 1 < s[:, None], slot + 1, 0)
    t_next = np.take_along_axis(t, nxt, axis=1)
    t, t_next = np.where(np.isfinite(t), t, 0.0), np.where(np.isfinite(t_next), t_next, 0.0)
    gap = np.where(slot + 1 < s[:, None], t_next - t, t_next + 2.0 * np.pi - t)
    order[lo:hi], size[lo:hi] = o, s
    closed[lo:hi] = (slot < s[:, None]) & (s[:, None] >= 2) & (gap < np.pi - 1e-9) & (gap > 0)


def canonical_order(x: np.ndarray) -> np.ndarray:
    """(n,) the rows of ``x`` (n, 3) by their distance from its centroid (ties by index).

    The cloud's graph takes its vertices in this order rather than the input's. Everything
    downstream that follows the order (the multigrid's aggregation, float32 sums, CG stopped
    at a tolerance) then sees the same numbers for every order of the same points, and the
    key, a distance, does not change with units or rigid motion.
    """
    return np.argsort(np.linalg.norm(x - x.mean(axis=0), axis=1), kind="stable")


def cloud_graph(points, normals=None, *, k: int | None = None, max_points: int | None = None,
                input_points=None, vertex_of_input=None, report: dict | None = None):
    """Fixed neighbourhoods of a point cloud, as a :class:`~jaxskel.meshgraph.MeshGraph`.

    Parameters
    ----------
    points : (n, 3) float
        The cloud, in any units and order.
    normals : (n, 3) float, optional
        Oriented normals (any length); estimated by PCA when absent.
    k : int, optional
        Neighbours per point, at least 4. By default the seed's ``0.02·n`` clamped to [8, 12],
        and ``CLOUD_K_NOISY`` (16) on noisy clouds, whose :func:`surface_variation` exceeds
        ``CLOUD_NOISY_VARIATION``. (Departs from the seed: on the generated figures with noise
        of 1% of the diagonal, 16 neighbours get cycle rank and leaves right on 12 of 13
        clouds, 12 on 9; on clean clouds 12 stay better for the inside fraction.)
    max_points : int, optional
        Contract an even subsample (:func:`subsample`) of larger clouds; every point still maps
        to a node, through its nearest kept point.
    input_points, vertex_of_input : optional
        What ``input_vertices`` and ``vertex_of_input`` of the graph should be when ``points``
        are derived from another input (the vertices of a mesh, with samples added); by default
        the points themselves, duplicates sharing one graph vertex.
    report : dict, optional
        Entries to add to the graph's report.

    Returns
    -------
    MeshGraph
        ``faces`` is the global triangulation D; ``report["cloud"]`` is True and
        ``report["closed"]`` False.

    Raises
    ------
    InputError
        Wrong shape, NaN or inf, fewer than ``k + 1`` distinct points, or all points on one
        line.

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> g = cloud_graph(trimesh.creation.icosphere(3).vertices)
    >>> g.n, int(g.ring_mask.sum(axis=1).min()) >= 5
    (642, True)
    """
    from .meshgraph import MeshGraph, _weld, centre_and_scale, neighbourhoods

    x_in = np.asarray(points, dtype=np.float64)
    if x_in.ndim != 2 or x_in.shape[1] != 3:
        raise InputError(f"jaxskel.load: a point cloud must have shape (N, 3), got {x_in.shape}.")
    check_finite(x_in, "point", "jaxskel.load")
    if len(x_in) == 0:
        raise InputError("jaxskel.load: the point cloud is empty.")
    diag = float(np.linalg.norm(x_in.max(axis=0) - x_in.min(axis=0)))
    if not diag > 0:
        raise InputError("jaxskel.load: all points coincide; there is no shape to skeletonize.")
    rep = _weld(x_in, C.WELD_RELATIVE * diag)
    keep = np.flatnonzero(rep == np.arange(len(x_in)))
    index = np.full(len(x_in), -1, dtype=np.int64)
    index[keep] = np.arange(len(keep))
    of_point = index[rep]
    x = x_in[keep]
    n = len(x)
    subsampled = None
    if max_points is not None and n > max_points:
        sel, near = subsample(x, int(max_points))
        of_point, keep, x, subsampled, n = near[of_point], keep[sel], x[sel], n, len(sel)
    variation, dist = None, None
    if k is None:
        k = default_k(n)
        if n > C.CLOUD_K_NOISY:
            # One query serves both the noise test and the neighbourhoods.
            dist, idx = cKDTree(x).query(x, k=C.CLOUD_K_NOISY + 1)
            variation = _variation(x, idx[:, : k + 1])
            if variation > C.CLOUD_NOISY_VARIATION:
                k = C.CLOUD_K_NOISY
            dist, idx = dist[:, : k + 1], idx[:, : k + 1]
    k = int(k)
    if k < 4:
        raise InputError(f"jaxskel.load: k must be at least 4 neighbours, got {k}.")
    if n < k + 1:
        raise InputError(
            f"jaxskel.load: the cloud has {n} distinct points, fewer than k + 1 = {k + 1}; a "
            "local triangulation needs more. Pass more points or a smaller k."
        )
    if dist is None:
        dist, idx = cKDTree(x).query(x, k=k + 1)
    # Outliers: points much further from their neighbours than their neighbours are from
    # theirs (a local outlier factor). They take no part in the neighbourhoods and follow the
    # node of their nearest inlier.
    spread = dist[:, 1:].mean(axis=1)
    outlier = spread > C.CLOUD_OUTLIER_FACTOR * np.median(spread[idx[:, 1:]], axis=1)
    if (~outlier).sum() < k + 1:
        outlier[:] = False
    outlier_input = outlier[of_point]
    if outlier.any():
        inlier = np.flatnonzero(~outlier)
        remap = np.arange(n)
        remap[outlier] = inlier[cKDTree(x[inlier]).query(x[outlier])[1]]
        index = np.full(n, -1, dtype=np.int64)
        index[inlier] = np.arange(len(inlier))
        of_point = index[remap][of_point]
        keep, x, n = keep[inlier], x[inlier], len(inlier)
        idx = cKDTree(x).query(x, k=k + 1)[1]
    # From here on the points are in a canonical order (welding, subsampling and the outlier
    # test do not depend on the order).
    order = canonical_order(x)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    x, keep, idx, of_point = x[order], keep[order], rank[idx[order]], rank[of_point]
    idx = idx[:, 1:]
    smoothed = 0
    if variation is not None and variation > C.CLOUD_NOISY_VARIATION:
        # Departure from the seed, which contracts the noisy points as they are.
        smoothed = C.CLOUD_SMOOTHING_STEPS
        x = project_to_planes(x, idx, smoothed)
        idx = cKDTree(x).query(x, k=k + 1)[1][:, 1:]
    center, scale = centre_and_scale(x)
    pos = (x - center) / scale  # the neighbours do not depend on the frame
    sv = np.linalg.svd(pos - pos.mean(axis=0), compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise InputError(
            "jaxskel.load: all points lie on one line; a curve skeleton of a line is the line "
            "itself, and there is no surface to triangulate."
        )
    pca = None
    if normals is None:
        pca = _pca_normals(pos, pos[idx])
        nrm = _orient(pos, pca, idx)
        report_normals = "pca"
    else:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != x_in.shape or not np.isfinite(nrm).all():
            raise InputError(
                f"jaxskel.load: normals must be finite with the shape of the points {x_in.shape}, "
                f"got {nrm.shape}."
            )
        nrm = nrm[keep]
        length = np.linalg.norm(nrm, axis=1)
        if np.any(length == 0):
            raise InputError("jaxskel.load: some normals are zero; pass unit normals or none.")
        # Given normals keep their directions but are oriented like PCA's: scanners and other
        # tools often ship unoriented normals, and consistent ones come through unchanged.
        nrm = _orient(pos, nrm / length[:, None], idx)
        report_normals = "input"
    # Seed: keep the neighbours whose normal is within 90° of the neighbourhood's mean normal.
    mean = nrm + nrm[idx].sum(axis=1)
    mean /= np.maximum(np.linalg.norm(mean, axis=1), 1e-300)[:, None]
    mask = np.einsum("nkd,nd->nk", nrm[idx], mean) > 0.0
    # Tangent plane: PCA of the kept neighbourhood (recomputed only where the filter dropped
    # a neighbour), turned to agree with the oriented normal.
    if pca is None:
        plane = _pca_normals(pos, pos[idx], mask)
    else:
        plane = pca.copy()
        cut = ~mask.all(axis=1)
        plane[cut] = _pca_normals(pos[cut], pos[idx[cut]], mask[cut])
    plane *= np.where(np.einsum("nd,nd->n", plane, nrm) < 0, -1.0, 1.0)[:, None]
    u, w = perpendicular_basis(plane)
    rel = pos[idx] - pos[:, None, :]
    uv = np.stack([np.einsum("nkd,nd->nk", rel, u), np.einsum("nkd,nd->nk", rel, w)], axis=2)
    order, size, closed = local_rings(uv, mask)

    # Global triangulation D: the union of the rings' triangles (seed eq. 5).
    K = idx.shape[1]
    slot = np.arange(K)[None, :]
    ring_cols = np.take_along_axis(idx, order, axis=1)
    nxt = np.where(slot + 1 < size[:, None], slot + 1, 0)
    centre = np.repeat(np.arange(n)[:, None], K, axis=1)
    tri = np.stack([centre, ring_cols, np.take_along_axis(ring_cols, nxt, axis=1)], axis=2)[closed]
    faces = unique_rows(np.sort(tri, axis=1)) if len(tri) else np.zeros((0, 3), np.int64)
    if len(faces):  # orient D along the normals, as a mesh's faces would be
        fn = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
        flip = np.einsum("fd,fd->f", fn, nrm[faces].sum(axis=1)) < 0
        faces[flip] = faces[flip][:, [0, 2, 1]]
    # Points in no triangle (a collinear or otherwise degenerate neighbourhood) keep their
    # normal-filtered kNN edges, with the constant weight of an equilateral fan, so that they
    # still follow their neighbours.
    lonely = np.ones(n, dtype=bool)
    lonely[faces.ravel()] = False
    rows = np.repeat(np.flatnonzero(lonely), K)
    cols = idx[lonely].ravel()
    ok = mask[lonely].ravel()
    extra = unique_rows(np.sort(np.stack([rows[ok], cols[ok]], axis=1), axis=1))
    # Departs from the seed: the weights come from D, not from each point's own ring. The
    # rings of neighbouring points disagree a little, so per-ring weights give a non-symmetric
    # L, and CG on its normal equations needs 4× the iterations (measured: 84-106 against
    # 17-24 per solve on a 5k-point capsule). On D the operator is a mesh's: symmetric.
    # Every triangle of D at an edge counts (a noisy scan's D has up to 7 at 1% of its edges):
    # keeping the first four in face order made the weights, and the skeleton, follow the
    # order of the points.
    ring, ring_mask, ring_bias, corner = neighbourhoods(
        n, faces, extra.reshape(-1, 2), C.BRIDGE_WEIGHT, max_opposites=None)

    info = {
        "cloud": True, "closed": False,
        "input_vertices": len(x_in) if input_points is None else len(input_points), "points": n,
        "welded": int(len(x_in) - len(unique_values(rep))), "outliers": int(outlier.sum()),
        "k": k, "normals": report_normals, "smoothing_steps": smoothed,
        "surface_variation": None if variation is None else float(variation),
        "degenerate_neighbourhoods": int(lonely.sum()), "triangles": int(len(faces)),
        "components": int(connected_components(
            sp.coo_matrix((np.ones(ring_mask.sum()), (np.nonzero(ring_mask)[0],
                                                      ring[ring_mask])), shape=(n, n)),
            directed=False)[0]),
        "bridges": 0,
    }
    if subsampled is not None:
        info["subsampled_from"] = subsampled
    info.update(report or {})
    return MeshGraph(
        positions=pos,
        faces=faces.astype(np.int64),
        ring=ring,
        ring_mask=ring_mask,
        ring_bias=ring_bias,
        corner=corner,
        center=center,
        scale=scale,
        input_vertices=x_in if input_points is None else np.asarray(input_points, np.float64),
        vertex_of_input=of_point if vertex_of_input is None else of_point[vertex_of_input],
        outliers=outlier_input if vertex_of_input is None else outlier_input[vertex_of_input],
        bridges=np.zeros((0, 2), np.int64),
        report=info,
        normals=nrm,
    )


def mesh_cloud(vertices, faces, *, k: int | None = None, max_points: int | None = None,
               report: dict | None = None):
    """The point path for a mesh that is not a closed manifold (seed goal 1).

    Its vertices, plus surface samples on the faces that are large against the vertex spacing
    (CAD meshes, soups with long slivers), go through :func:`cloud_graph`; the samples only
    help the neighbourhoods, and ``vertex_of_input`` covers the mesh's vertices.

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
    k : int, optional
        Neighbours per point.
    max_points : int, optional
        See :func:`cloud_graph`.
    report : dict, optional
        Entries to add to the graph's report.

    Returns
    -------
    MeshGraph
        ``report["samples"]`` is the number of points added.

    Notes
    -----
    The spacing ``h`` is the median edge length, or less where that would leave fewer than
    ``CLOUD_MIN_POINTS`` points on the surface. A face of area ``a`` gets
    ``round(a·2/(√3 h²) − ½)`` samples (the density of a triangle lattice of spacing ``h``,
    less its share of the vertices), at most ``max(4·N, CLOUD_MIN_POINTS)`` in all. Samples
    are drawn with a fixed seed, so the same mesh gives the same skeleton.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    samples = np.zeros((0, 3))
    edge = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).ravel()
    edge = edge[edge > 0]
    if len(f) and len(edge) and np.any(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])):
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
        # The edge spacing, or finer where a mesh has too few vertices to triangulate locally.
        h = min(float(np.median(edge)),
                float(np.sqrt(2.0 * area.sum() / (np.sqrt(3.0) * C.CLOUD_MIN_POINTS))))
        count = np.maximum(np.round(area * 2.0 / (np.sqrt(3.0) * h * h) - 0.5), 0).astype(np.int64)
        total = int(count.sum())
        cap = max(4 * len(v), C.CLOUD_MIN_POINTS)
        if total > cap:
            count = np.floor(count * (cap / total)).astype(np.int64)
        face = np.repeat(np.arange(len(f)), count)
        rng = np.random.default_rng(0)
        r1, r2 = rng.random(len(face)), rng.random(len(face))
        s = np.sqrt(r1)
        samples = ((1 - s)[:, None] * a[face] + (s * (1 - r2))[:, None] * b[face]
                   + (s * r2)[:, None] * c[face])
    info = {"samples": len(samples), "input_faces": len(f), **(report or {})}
    return cloud_graph(np.concatenate([v, samples]), k=k, max_points=max_points, input_points=v,
                       vertex_of_input=np.arange(len(v)), report=info)
