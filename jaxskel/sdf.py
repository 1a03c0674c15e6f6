"""HOST shape diameter function (Shapira, Shamir and Cohen-Or 2008; seed §3.3).

The SDF of a surface point is the local diameter of the volume behind it: rays are cast into the
model in a cone around the inward normal, and a robust weighted mean of their lengths to the
opposite wall is taken. The seed uses it as an offset, ``C = v − SDF/2 · n`` (eq. 7): a point
halfway through the model, which the contraction's centring term pulls towards.

All rays of all vertices go through one batched walk of :class:`jaxskel.bvh.FaceTree`; there is
no Python loop over vertices or rays.
"""

from __future__ import annotations

import numpy as np

from . import constants as C
from .bvh import perpendicular_basis

__all__ = ["cone_directions", "graph_sdf", "shape_diameter"]


def cone_directions(rays: int, opening_degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions in a cone around +z: the axis, then rings evenly spaced in angle.

    ``rings`` (default 5) rings at angles ``half · j / rings`` (``half`` = half the opening),
    each with an equal share of the remaining rays, evenly spread in azimuth and turned by the
    golden angle from ring to ring. Even spacing in *angle* (not in solid angle) is what the
    inverse-angle weights of Shapira et al. assume: together they make the estimate follow the
    rays near the normal, so a sphere of radius R measures close to 2R (every chord is
    2R cos θ).

    Returns
    -------
    directions : (rays, 3)
    angles : (rays,)
        Angle of each direction to the axis, in radians.
    """
    half = np.radians(opening_degrees) / 2.0
    rings = min(C.SDF_RINGS, max(rays - 1, 0))
    theta, phi = [0.0], [0.0]
    if rings:
        per = np.diff(np.linspace(0, rays - 1, rings + 1).round().astype(int))
        for j, count in enumerate(per, start=1):
            theta += [half * j / rings] * int(count)
            phi += list(2 * np.pi * np.arange(count) / count + j * np.pi * (3 - np.sqrt(5)))
    theta, phi = np.asarray(theta), np.asarray(phi)
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    return d, theta


def _weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> np.ndarray:
    """Row-wise weighted quantile of (m, r) values; NaNs carry no weight."""
    w = np.where(np.isnan(x), 0.0, w)
    order = np.argsort(np.where(np.isnan(x), np.inf, x), axis=1)
    xs = np.take_along_axis(x, order, axis=1)
    ws = np.take_along_axis(w, order, axis=1)
    cum = np.cumsum(ws, axis=1)
    total = cum[:, -1:]
    idx = np.argmax(cum >= q * np.where(total > 0, total, 1.0), axis=1)
    return xs[np.arange(len(x)), idx]


def graph_sdf(graph, rays: int = C.SDF_RAYS, opening_degrees: float = C.SDF_OPENING_DEGREES
              ) -> np.ndarray:
    """SDF at the vertices of a :class:`~jaxskel.meshgraph.MeshGraph`, in the input's units.

    Parameters
    ----------
    graph : MeshGraph
        A closed mesh (the rays need an opposite wall; on an open mesh rays that escape are
        ignored, and a vertex none of whose rays hits gets the median SDF of the rest).
    rays, opening_degrees : int, float
        Rays per vertex and the cone's full opening angle (published defaults: 30, 120°).

    Returns
    -------
    (n,) float64
        Per graph vertex, finite and positive.

    Notes
    -----
    A ray counts when the face it first hits faces along the ray (its outward normal has a
    positive component along it): that is the opposite wall seen from inside. Shapira et al.
    search on past a wrongly facing hit; here such a ray is dropped instead, which only matters
    on self-intersecting input. Each vertex's distances are weighted by the inverse of the ray's
    angle to the axis (the axis ray as if at half the first ring's angle); values more than one
    (weighted) standard deviation from the weighted median are dropped, and the weighted mean of
    the rest is the SDF. The statistics are weighted so that they describe the same distribution
    as the mean.
    """
    tree = graph.face_tree()
    v = graph.vertices
    n_in = graph.inward_normals()
    dirs, angles = cone_directions(rays, opening_degrees)
    frames = np.stack([*perpendicular_basis(n_in), n_in], axis=2)   # (n, 3, 3), axis = n
    world = np.einsum("nij,rj->nri", frames, dirs)          # (n, rays, 3)
    m = len(v)
    nudge = 1e-9 * tree.diagonal
    origin = np.repeat(v, rays, axis=0) + nudge * np.repeat(n_in, rays, axis=0)
    d = world.reshape(-1, 3)
    t, face = tree.first_hit(origin, d, np.full(len(origin), np.inf))
    f = graph.faces
    pv = v[f]
    fn = np.cross(pv[:, 1] - pv[:, 0], pv[:, 2] - pv[:, 0])
    # Outward face normals: flipped if the mesh is stored inside out.
    sign = graph.orientation
    hit = np.isfinite(t)
    facing = np.zeros(len(t), bool)
    facing[hit] = sign * np.einsum("ij,ij->i", fn[face[hit]], d[hit]) > 0
    dist = np.where(facing, t, np.nan).reshape(m, rays)
    smallest = angles[angles > 0].min() if np.any(angles > 0) else 1.0
    # The axis ray (angle 0) weighs as if it were at half the first ring's angle.
    weight = np.broadcast_to(1.0 / np.maximum(angles, 0.5 * smallest), dist.shape)
    w = np.where(np.isnan(dist), 0.0, weight)
    wsum = w.sum(axis=1)
    safe = np.where(wsum > 0, wsum, 1.0)
    filled = np.nan_to_num(dist)
    med = _weighted_quantile(dist, weight, 0.5)
    mean = (w * filled).sum(axis=1) / safe
    std = np.sqrt((w * (filled - mean[:, None]) ** 2).sum(axis=1) / safe)
    keep = (w > 0) & (np.abs(filled - med[:, None]) <= std[:, None] + 1e-12 * tree.diagonal)
    wk = np.where(keep, weight, 0.0)
    wsum = wk.sum(axis=1)
    sdf = (wk * filled).sum(axis=1) / np.where(wsum > 0, wsum, 1.0)
    ok = wsum > 0
    fallback = float(np.median(sdf[ok])) if ok.any() else tree.diagonal
    return np.where(ok, sdf, fallback)


def shape_diameter(source, rays: int = C.SDF_RAYS,
                   opening_degrees: float = C.SDF_OPENING_DEGREES) -> np.ndarray:
    """Shape diameter function at every input vertex, in the input's units.

    Parameters
    ----------
    source : path, trimesh.Trimesh, (vertices, faces), MeshGraph, or anything with
        ``vertices`` and ``faces``
    rays : int
        Rays per vertex (default 30).
    opening_degrees : float
        Full opening angle of the cone around the inward normal (default 120°).

    Returns
    -------
    (N,) float64
        One value per input vertex (welded duplicates share theirs).

    Examples
    --------
    >>> import jaxskel
    >>> fig = jaxskel.shapes.cylinder()
    >>> sdf = jaxskel.shape_diameter(fig)
    >>> sdf.shape == (len(fig.vertices),)
    True
    """
    from .meshgraph import MeshGraph, load

    if rays < 1:
        raise ValueError(f"shape_diameter(rays={rays}) needs at least one ray per vertex.")
    if not 0 < opening_degrees < 180:
        raise ValueError(f"shape_diameter(opening_degrees={opening_degrees}) must lie in (0, 180).")
    graph = source if isinstance(source, MeshGraph) else load(source)
    return graph_sdf(graph, rays, opening_degrees)[graph.vertex_of_input]
