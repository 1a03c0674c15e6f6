"""HOST shape diameter function (Shapira, Shamir and Cohen-Or 2008; seed §3.3).

The SDF of a surface point is the local diameter of the volume behind it: rays are cast into the
model in a cone around the inward normal, and a robust weighted mean of their lengths to the
opposite wall is taken. The seed uses it as an offset, ``C = v − SDF/2 · n`` (eq. 7): a point
halfway through the model, which the contraction's centring term pulls towards.

All rays of all vertices go through one batched walk of :class:`jaxskel.bvh.FaceTree`; there is
no Python loop over vertices or rays. Meshes and point clouds take the same path: a cloud's rays
are cast against its global triangulation D, with an outward normal per face taken from the
point normals (:func:`_outward_facing`).
"""

from __future__ import annotations

import numpy as np

from . import constants as C
from .bvh import perpendicular_basis
from .errors import InputError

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


# Passes of the search past faces at a ray's own vertex (_past_own_faces); rays still on one
# after the last are dropped. Measured on clouds of 5k surface samples (150k rays), rays on such
# a face before each pass: cylinder 174 → 0, star 286 → 7 → 0, quadruped 490 → 37 → 1 → 0.
_OWN_PASSES = 3


def _outward_facing(graph) -> np.ndarray:
    """(F,) ±1 per face of ``graph.faces``: the sign that turns its normal ``e1 × e2`` outwards.

    A closed mesh's faces all share :attr:`~jaxskel.meshgraph.MeshGraph.orientation`. A point
    cloud's faces (the global triangulation D, a union of local Delaunay rings) need not agree
    with each other and enclose no volume, so each is turned to agree with the sum of its three
    corners' outward point normals instead.
    """
    f = graph.faces
    if graph.normals is None:
        return np.full(len(f), graph.orientation)
    v = graph.vertices
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return np.where(np.einsum("fd,fd->f", fn, graph.normals[f].sum(axis=1)) < 0, -1.0, 1.0)


def _past_own_faces(tree, faces, source, origin, d, t, face, facing, nudge):
    """Search on past hits on faces at the ray's own vertex.

    Parameters
    ----------
    tree : FaceTree
    faces : (F, 3) int
    source : (m,) int
        Vertex each ray starts from.
    origin, d : (m, 3)
        Ray origins and unit directions.
    t, face : (m,), (m,)
        First hits of :meth:`~jaxskel.bvh.FaceTree.first_hit` (inf and -1 where none).
    facing : (F,) ±1
    nudge : float
        Step past a skipped hit, in the input's units.

    Returns
    -------
    t, face : (m,), (m,)
        The first hits on faces that do not contain the ray's vertex.

    Notes
    -----
    On a cloud's D the normal at a point is not the normal of the faces around it, so a ray
    leaving at up to 60° from the inward normal can cross a face of its own point's ring right
    at the start, facing along the ray. Measured on clouds of 5k surface samples (cylinder,
    star, quadruped): 0.1-0.3% of rays, at a distance proportional to the nudge (below 2e-3
    of the point spacing with the nudge of 1e-9 of the diagonal); a nudge of 1e-3 of the
    diagonal still leaves 17-45% of them, and moves every origin off the surface. Enlarging
    the nudge is therefore no cure; instead such a hit is passed, however far, since a ray
    cannot meet the wall it starts from as the opposite wall. On the closed meshes and on the
    clouds of mesh vertices tried it does not occur (quadruped vertices: 1 ray in 160k).
    """
    t, face = t.copy(), face.copy()
    for attempt in range(_OWN_PASSES + 1):
        hit = np.flatnonzero(face >= 0)
        own = hit[(faces[face[hit]] == source[hit, None]).any(axis=1)]
        if len(own) == 0:
            break
        if attempt == _OWN_PASSES:
            t[own], face[own] = np.inf, -1
            break
        step = t[own] + nudge
        t_on, f_on = tree.first_hit(origin[own] + step[:, None] * d[own], d[own],
                                    np.full(len(own), np.inf), facing=facing)
        t[own], face[own] = step + t_on, f_on
    return t, face


def graph_sdf(graph, rays: int = C.SDF_RAYS, opening_degrees: float = C.SDF_OPENING_DEGREES
              ) -> np.ndarray:
    """SDF at the vertices of a :class:`~jaxskel.meshgraph.MeshGraph`, in the input's units.

    Parameters
    ----------
    graph : MeshGraph
        A closed mesh or a point cloud (``report["cloud"]``, faces = its triangulation D). The
        rays need an opposite wall: rays that escape (an open mesh, a hole of D) are ignored,
        and a vertex none of whose rays hits gets the median SDF of the rest.
    rays, opening_degrees : int, float
        Rays per vertex and the cone's full opening angle (published defaults: 30, 120°).

    Returns
    -------
    (n,) float64
        Per graph vertex, finite and positive.

    Notes
    -----
    A ray ends at the first face that faces along it (its outward normal has a positive
    component along the ray): the opposite wall seen from inside. As in Shapira et al., the ray
    passes through wrongly facing faces, which on a closed mesh it meets only if the mesh
    intersects itself; the walk skips them cheaply (:meth:`~jaxskel.bvh.FaceTree.first_hit`
    with ``facing``). On a point cloud's D, whose faces are not consistently oriented, each
    face's outward normal comes from its corners' point normals; rays that slip through a hole
    of D and meet nothing are ignored, and those that go on to another part of the model are
    rare and removed as outliers below (measured on 5k surface samples of the cylinder,
    quadruped and star: 3-5% of rays escape, and the median ratio of the cloud's SDF to the
    mesh's moves by at most 1e-4 whether the others are dropped or followed). Departing from
    Shapira et al., whose input is a mesh, hits on faces at the ray's own vertex are skipped
    (:func:`_past_own_faces`): on D they are the wall the ray starts from.

    Each vertex's distances are weighted by the inverse of the ray's angle to the axis (the
    axis ray as if at half the first ring's angle); values more than one (weighted) standard
    deviation from the weighted median are dropped, and the weighted mean of the rest is the
    SDF. The statistics are weighted so that they describe the same distribution as the mean.
    """
    tree = graph.face_tree()
    v = graph.vertices
    n_in = graph.inward_normals()
    dirs, angles = cone_directions(rays, opening_degrees)
    # (n, 3, 3), axis = n; the cone's rays turn with the model (its principal axes).
    frames = np.stack([*perpendicular_basis(n_in, graph.axes), n_in], axis=2)
    world = np.einsum("nij,rj->nri", frames, dirs)          # (n, rays, 3)
    m = len(v)
    nudge = 1e-9 * tree.diagonal
    source = np.repeat(np.arange(m), rays)
    origin = v[source] + nudge * n_in[source]
    d = world.reshape(-1, 3)
    facing = _outward_facing(graph)
    t, face = tree.first_hit(origin, d, np.full(len(origin), np.inf), facing=facing)
    t, _ = _past_own_faces(tree, graph.faces, source, origin, d, t, face, facing, nudge)
    dist = np.where(np.isfinite(t), t, np.nan).reshape(m, rays)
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
    source : path, trimesh.Trimesh, (vertices, faces), MeshGraph, anything with ``vertices``
        and ``faces``, or a point cloud ((N, 3) points, (N, 6) with normals, a points file), as
        for :func:`jaxskel.load`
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
        raise InputError(f"shape_diameter(rays={rays}) needs at least one ray per vertex; pass "
                         f"rays >= 1 (the published default is {C.SDF_RAYS}).")
    if not 0 < opening_degrees < 180:
        raise InputError(f"shape_diameter(opening_degrees={opening_degrees}) must lie in (0, 180); "
                         f"the published cone is {C.SDF_OPENING_DEGREES}°.")
    graph = source if isinstance(source, MeshGraph) else load(source)
    return graph_sdf(graph, rays, opening_degrees)[graph.vertex_of_input]
