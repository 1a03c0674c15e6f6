"""Skinning weights from geodesic distances (seed §3.1.2, eq. 3–4), and a smoother variant.

A *handle* is what a vertex is bound to: a bone (a segment between two joints) or a control point
(a bone of zero length). The seed's geodesic distance from vertex i to control point C_k is

    gd(i, k) = D[i, j] + ‖C_k − v_j‖,   j the mesh vertex nearest to C_k        (eq. 3)

with D the shortest-path distance on the mesh graph. Here a handle enters the graph through a set
of vertices instead of the single nearest one: the vertices that are nearest to it among all
handles and see it along a segment inside the model (for a control point, this set starts with
the nearest vertex). For each handle one Dijkstra runs from a virtual source joined to its entry
vertices j by edges of length ‖h_k − v_j‖ (the distance to the handle), so gd is eq. 3 minimised
over the entry set: a long bone is entered all along its length rather than at one point, and a
vertex on a neighbouring limb, which does not see the handle, still reaches it around the surface.

Weights (eq. 4): over the ``influences`` handles of smallest gd, w_ik ∝ gd(i, k)^−p, normalised
to sum to one (partition of unity), vectorised in JAX. The seed has p = 1; the default here is
``WEIGHT_POWER`` = 4 (measured below; ``power=1`` gives the seed's weights). The smooth variant
diffuses the dense weights by implicit heat steps ``(M + t L) W′ = M W`` with the cotangent
Laplacian L and lumped mass M of the mesh, then keeps the largest ``influences`` per vertex and
renormalises.

HOST: the graph and Dijkstra are scipy (``scipy.sparse.csgraph``), one call for all handles; the
weight kernel is jitted.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import splu

from .contraction import size_bucket
from .errors import InputError

__all__ = ["WEIGHT_POWER", "geodesic_distances", "inverse_distance_weights",
           "point_segment_distance", "segment_distances", "smooth_weights", "surface_visibility"]

#: Lower bound of gd, relative to the mesh's median edge length: a vertex on a handle gets a
#: large but finite inverse distance.
GD_FLOOR_RELATIVE = 1e-3
#: Exponent of the inverse distance in eq. 4. The seed's weights are 1/gd (power 1); on the CraGL
#: rigs (benchmarks/rig_quality.py, their skeletons and bone transforms) power 1 gives a mean
#: pose error of 6.2–7.6% of the diagonal on the cylinder and 3.0–7.3% on the cube, power 4
#: 0.6–0.9% and 0.2–0.6% (power 8: 1.1–1.9%, 0.3–1.0%). 1/gd spreads a vertex over all its
#: influences almost evenly wherever the bones are not much closer than its distance to them.
WEIGHT_POWER = 4.0
#: Heat-diffusion time of the smooth variant, in units of (median edge length)² × this many
#: steps: t = SMOOTH_STEPS · h², so the weights spread over about √SMOOTH_STEPS edges.
SMOOTH_STEPS = 16.0


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m, H) distances from points (m, 3) to segments ``a``→``b`` (H, 3) each."""
    ab = b - a
    ll = np.einsum("hd,hd->h", ab, ab)
    t = np.einsum("mhd,hd->mh", points[:, None, :] - a[None], ab) / np.where(ll > 0, ll, 1.0)
    t = np.clip(np.where(ll > 0, t, 0.0), 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2)


def segment_distances(points: np.ndarray, heads: np.ndarray, tails: np.ndarray,
                      block: int = 1 << 22) -> np.ndarray:
    """:func:`point_segment_distance` in blocks of at most ``block`` pairs."""
    out = np.empty((len(points), len(heads)))
    step = max(1, block // max(len(heads), 1))
    for s in range(0, len(points), step):
        out[s:s + step] = point_segment_distance(points[s:s + step], heads, tails)
    return out


def _edge_graph(vertices: np.ndarray, edges: np.ndarray) -> sp.csr_matrix:
    n = len(vertices)
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    return sp.coo_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()


def geodesic_distances(vertices: np.ndarray, edges: np.ndarray, heads: np.ndarray,
                       tails: np.ndarray, visible=None, block: int = 1 << 22,
                       euclidean: np.ndarray | None = None) -> np.ndarray:
    """Geodesic distance from every vertex to every handle (eq. 3 over entry sets).

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh (or cloud) vertex positions.
    edges : (E, 2) int
        Undirected graph edges (a mesh's edges, or a cloud's global triangulation D).
    heads, tails : (H, 3) float
        Handle segments; ``heads == tails`` for control points.
    visible : callable, optional
        ``visible(vertex_ids (m,), ends (m, 3)) -> (m,) bool``, whether the segment from each
        vertex to a point stays inside the model (for closed meshes, see
        :func:`surface_visibility`); without it every vertex sees every handle.
    block : int
        Most (vertex, handle) distances computed at once.
    euclidean : (n, H) float, optional
        The straight distances from the vertices to the handles, if already known.

    Returns
    -------
    (n, H) float64
        Finite wherever the vertex's component holds an entry vertex of the handle; ``inf``
        where no path reaches it.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n, h = len(v), len(heads)
    # Euclidean distance to every handle, nearest handle per vertex (in blocks).
    near = euclidean if euclidean is not None else segment_distances(v, heads, tails, block)
    own = np.argmin(near, axis=1)
    entry = np.zeros((n, h), bool)
    entry[np.arange(n), own] = True
    if visible is not None:
        ab = tails - heads
        ll = np.einsum("hd,hd->h", ab, ab)
        t = np.einsum("nd,nd->n", v - heads[own], ab[own]) / np.where(ll[own] > 0, ll[own], 1.0)
        t = np.clip(np.where(ll[own] > 0, t, 0.0), 0.0, 1.0)
        sees = visible(np.arange(n), heads[own] + t[:, None] * ab[own])
        entry[np.arange(n), own] = sees
    # Every handle enters at least through its nearest vertex (eq. 3's j).
    nearest = np.argmin(near, axis=0)
    entry[nearest, np.arange(h)] = True
    vi, hi = np.nonzero(entry)
    g = _edge_graph(v, np.asarray(edges, dtype=np.int64)).tocoo()
    rows = np.concatenate([g.row, g.col, n + hi])
    cols = np.concatenate([g.col, g.row, vi])
    vals = np.concatenate([g.data, g.data, near[vi, hi] + 1e-300])
    big = sp.coo_matrix((vals, (rows, cols)), shape=(n + h, n + h)).tocsr()
    dist = dijkstra(big, directed=True, indices=n + np.arange(h))
    return dist[:, :n].T.copy()


def surface_visibility(tree, vertices: np.ndarray, inward: np.ndarray):
    """A ``visible`` test for :func:`geodesic_distances` on a closed mesh.

    The segment from surface vertex i to a point p is visible when it crosses no face (one
    batched ray walk) and leaves the vertex inwards (``(p − v_i) · n_i > 0`` with ``n_i`` the
    inward vertex normal). Departs from :func:`jaxskel.quality.segments_inside`, which asks a
    winding number at the midpoint instead: that is exact at creases but costs ten times more,
    and a weight's entry set does not need to be exact at a crease.
    """
    def visible(ids: np.ndarray, ends: np.ndarray) -> np.ndarray:
        s = vertices[ids]
        d = ends - s
        length = np.linalg.norm(d, axis=1)
        nudge = 1e-6 * tree.diagonal
        ok = np.einsum("md,md->m", d, inward[ids]) > 0
        far = np.flatnonzero(ok & (length > 2 * nudge))
        if len(far):
            unit = d[far] / length[far, None]
            hit, _ = tree.first_hit(s[far] + nudge * unit, unit, length[far] - 2 * nudge)
            ok[far[np.isfinite(hit)]] = False
        return ok

    return visible


@functools.partial(jax.jit, static_argnums=2)
def _idw(gd: jax.Array, floor: float, k: int, power: float):
    neg, idx = jax.lax.top_k(-gd, k)
    d = jnp.maximum(-neg, floor)
    # Relative to the nearest handle, so that a large power cannot underflow.
    w = jnp.where(jnp.isfinite(d), (d[:, :1] / d) ** power, 0.0)
    total = jnp.sum(w, axis=1, keepdims=True)
    # A vertex that reaches no handle at all (a separate component) takes its nearest one.
    w = jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0),
                  jnp.zeros_like(w).at[:, 0].set(1.0))
    return idx, w


def inverse_distance_weights(gd: np.ndarray, influences: int, floor: float,
                             fallback: np.ndarray | None = None, power: float = WEIGHT_POWER
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 4 over the ``influences`` smallest distances of each row of ``gd`` (n, H):
    ``w ∝ gd^−power`` (the seed: power 1).

    Returns ``joint_index (n, I)`` int64 and ``weight (n, I)`` float64, I = min(influences, H),
    rows non-negative and summing to one, sorted by decreasing weight. Rows whose distances are
    all infinite take weight 1 on ``fallback[i]`` (default: column 0).
    """
    if influences < 1:
        raise InputError(f"skin weights need influences >= 1, got {influences}.")
    k = min(int(influences), gd.shape[1])
    n = len(gd)
    # Rows padded to a size bucket, so that meshes of similar sizes share one compilation.
    padded = np.full((size_bucket(n), gd.shape[1]), np.inf)
    padded[:n] = gd
    idx, w = _idw(jnp.asarray(padded), float(floor), k, float(power))
    idx, w = np.asarray(idx, dtype=np.int64)[:n], np.asarray(w, dtype=np.float64)[:n]
    lost = ~np.isfinite(gd).any(axis=1)
    if lost.any() and fallback is not None:
        idx[lost, 0] = fallback[lost]
    return idx, w


def _cotangent_laplacian(v: np.ndarray, f: np.ndarray):
    """Cotangent Laplacian L (n, n), positive semi-definite, and lumped mass (n,)."""
    n = len(v)
    rows, cols, vals = [], [], []
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                axis=1)
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        a, b = v[f[:, j]] - v[f[:, i]], v[f[:, k]] - v[f[:, i]]
        cot = np.einsum("md,md->m", a, b) / np.maximum(np.linalg.norm(np.cross(a, b), axis=1),
                                                        1e-300)
        cot = np.clip(cot, 0.0, 1e3)  # obtuse angles would make L indefinite
        rows += [f[:, j], f[:, k]]
        cols += [f[:, k], f[:, j]]
        vals += [0.5 * cot, 0.5 * cot]
    w = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n)).tocsr()
    lap = sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w
    mass = np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    return lap, np.maximum(mass, 1e-300)


def smooth_weights(vertices: np.ndarray, faces: np.ndarray, joint_index: np.ndarray,
                   weight: np.ndarray, n_handles: int, influences: int,
                   steps: float = SMOOTH_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Heat-diffused weights: ``(M + t L) W′ = M W``, then the top ``influences`` per row.

    Parameters
    ----------
    vertices (n, 3), faces (F, 3) : the mesh (for clouds, the global triangulation D).
    joint_index, weight : (n, I) sparse weights, as from :func:`inverse_distance_weights`.
    n_handles : int
        H, the number of handles.
    steps : float
        Diffusion time in units of the squared median edge length.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = len(v)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    h = float(np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1))) if len(e) else 1.0
    lap, mass = _cotangent_laplacian(v, f)
    dense = np.zeros((n, n_handles))
    np.add.at(dense, (np.repeat(np.arange(n), joint_index.shape[1]), joint_index.ravel()),
              weight.ravel())
    system = (sp.diags(mass) + steps * h * h * lap).tocsc()
    solved = splu(system).solve(mass[:, None] * dense)
    solved = np.clip(solved, 0.0, None)
    k = min(influences, n_handles)
    idx = np.argsort(-solved, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(solved, idx, axis=1)
    total = w.sum(axis=1, keepdims=True)
    w = np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)
    w[total[:, 0] <= 0, 0] = 1.0
    return idx.astype(np.int64), w
