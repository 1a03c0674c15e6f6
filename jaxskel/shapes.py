"""Closed test meshes with a known curve-skeleton topology.

Every figure is the zero level set of a signed distance function (negative inside) built from
tubes, tori and ellipsoids joined by smooth unions, polygonised by marching tetrahedra on a
regular grid. The result is a watertight, consistently oriented 2-manifold, a single connected
component, whose skeleton has a known number of leaves (``Figure.limbs``) and independent cycles
(``Figure.genus``). The medial axes of the tubular parts are returned as polylines for scoring.

Two further figures, `c_shape` and `s_shape` (thick C- and S-curves extruded along z), have a
non-convex cross-section and a medial *sheet* rather than curves; they return that sheet as a
triangle mesh (``Figure.sheet``) and are not part of the curve-skeleton set `figures`.

Everything here is plain numpy and deterministic: the same call returns the same arrays.

Here "sdf" means *signed distance function*; the shape diameter function lives in
``jaxskel.sdf``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "Figure",
    "c_shape",
    "capsule_sdf",
    "cross",
    "cylinder",
    "demo_figure",
    "double_torus",
    "ellipsoid_sdf",
    "figures",
    "grid_layout",
    "hand",
    "handle_figure",
    "holed_plate",
    "implicit_mesh",
    "pretzel",
    "quadruped",
    "s_shape",
    "smooth_union",
    "sphere_sdf",
    "star",
    "thin_limbs",
    "torus",
    "torus_sdf",
    "tree",
    "y_shape",
]

SDF = Callable[[np.ndarray], np.ndarray]

# --- tolerances ------------------------------------------------------------------------------
# Grid values that are exactly zero are replaced by this (in units of the grid spacing), so that
# no grid node lies on the surface; marching tetrahedra is then free of degenerate cases.
ZERO_NUDGE = 1e-9
# Edge crossings are kept at least this fraction of the edge length away from both grid nodes.
# Without it a node whose value is nearly zero collapses all the crossings around it onto one
# point (zero-area faces that trimesh's vertex merging would then weld into non-manifold fans).
# The shift is at most 2% of an edge, far below the interpolation error of the surface itself.
CROSSING_MARGIN = 0.02
# Step of the central differences used for sdf gradients, in units of the grid spacing.
GRADIENT_STEP = 1e-3
# Axis polylines are sampled at most this far apart (figure units, figures are ~2 units wide).
AXIS_SPACING = 0.025


# --- signed distance functions ---------------------------------------------------------------


def sphere_sdf(points: np.ndarray, center: Sequence[float], radius: float) -> np.ndarray:
    """Signed distance to a sphere.

    Parameters
    ----------
    points : (m, 3) float
        Query points.
    center : (3,) float
        Centre of the sphere.
    radius : float
        Radius, same units as ``points``.

    Returns
    -------
    (m,) float64
        Signed distance, negative inside.

    Examples
    --------
    >>> sphere_sdf(np.array([[0.0, 0.0, 2.0]]), (0, 0, 0), 1.0)
    array([1.])
    """
    p = np.asarray(points, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    return np.linalg.norm(p, axis=-1) - radius


def capsule_sdf(
    points: np.ndarray,
    a: Sequence[float],
    b: Sequence[float],
    r0: float,
    r1: float | None = None,
) -> np.ndarray:
    """Signed distance to a capsule, optionally tapered (a "round cone").

    The solid is the convex hull of the ball of radius ``r0`` at ``a`` and the ball of radius
    ``r1`` at ``b``; its medial axis is the segment ``a``-``b`` and the distance from the axis
    point ``a + t (b - a)`` to the lateral surface is ``r0 + t (r1 - r0)``. The formula is the
    exact round-cone distance of Quilez ("distance functions", sdRoundCone).

    Parameters
    ----------
    points : (m, 3) float
        Query points.
    a, b : (3,) float
        End points of the axis segment.
    r0 : float
        Radius at ``a``.
    r1 : float, optional
        Radius at ``b``; defaults to ``r0`` (a plain capsule). ``|r1 - r0|`` must be smaller than
        ``|b - a|``.

    Returns
    -------
    (m,) float64
        Signed distance, negative inside.

    Examples
    --------
    >>> capsule_sdf(np.array([[0.5, 1.0, 0.0]]), (0, 0, 0), (1, 0, 0), 0.25)
    array([0.75])
    """
    r1 = r0 if r1 is None else r1
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    ba = np.asarray(b, dtype=np.float64) - a
    l2 = float(ba @ ba)
    rr = float(r0 - r1)
    a2 = l2 - rr * rr
    if a2 <= 0.0:
        raise InputError(
            f"capsule_sdf: the radius change |r1 - r0| = {abs(rr):g} must be smaller than the "
            f"axis length {np.sqrt(l2):g}; lengthen the segment or reduce the taper."
        )
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=-1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    cap_b = np.sign(z) * a2 * z2 > k
    cap_a = np.sign(y) * a2 * y2 < k
    side = (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - r0
    return np.where(
        cap_b,
        np.sqrt(x2 + z2) / l2 - r1,
        np.where(cap_a, np.sqrt(x2 + y2) / l2 - r0, side),
    )


def torus_sdf(
    points: np.ndarray,
    center: Sequence[float],
    major: float,
    minor: float,
    normal: Sequence[float] = (0.0, 0.0, 1.0),
) -> np.ndarray:
    """Signed distance to a torus.

    Parameters
    ----------
    points : (m, 3) float
        Query points.
    center : (3,) float
        Centre of the torus.
    major : float
        Radius of the core circle.
    minor : float
        Radius of the tube, smaller than ``major``.
    normal : (3,) float, optional
        Axis of symmetry (normal of the core circle's plane); normalised here.

    Returns
    -------
    (m,) float64
        Signed distance, negative inside.

    Examples
    --------
    >>> torus_sdf(np.array([[1.0, 0.0, 0.0]]), (0, 0, 0), 1.0, 0.25)
    array([-0.25])
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    p = np.asarray(points, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    height = p @ n
    radial = np.linalg.norm(p - height[:, None] * n, axis=-1)
    return np.hypot(radial - major, height) - minor


def ellipsoid_sdf(
    points: np.ndarray, center: Sequence[float], radii: Sequence[float]
) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid.

    Uses the first-order bound ``k0 (k0 - 1) / k1`` with ``k0 = |p / r|``, ``k1 = |p / r^2|``
    (Quilez, "ellipsoid SDF"): exact zero set and sign, distance accurate near the surface.

    Parameters
    ----------
    points : (m, 3) float
        Query points.
    center : (3,) float
        Centre.
    radii : (3,) float
        Semi-axes along x, y, z.

    Returns
    -------
    (m,) float64
        Approximate signed distance, negative inside.

    Examples
    --------
    >>> ellipsoid_sdf(np.array([[2.0, 0.0, 0.0]]), (0, 0, 0), (1.0, 0.5, 0.5))
    array([1.])
    """
    r = np.asarray(radii, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64) - np.asarray(center, dtype=np.float64)
    k0 = np.linalg.norm(p / r, axis=-1)
    k1 = np.linalg.norm(p / (r * r), axis=-1)
    # At the centre k1 = 0; the value there is -min(r) up to the bound's slack.
    safe = k1 > 1e-300
    return np.where(safe, k0 * (k0 - 1.0) / np.where(safe, k1, 1.0), -float(r.min()))


def smooth_union(d1: np.ndarray, d2: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two signed distances.

    ``min(d1, d2) - h^2 k / 4`` with ``h = max(k - |d1 - d2|, 0) / k`` (Quilez, "smooth minimum",
    quadratic polynomial). The result never exceeds ``min(d1, d2)``, so the union contains both
    solids; it differs from the hard union only where the two surfaces are closer than ``k``.

    Parameters
    ----------
    d1, d2 : (m,) float
        Signed distances of the two solids at the same points.
    k : float
        Blend radius, same units as the distances; ``k = 0`` is the hard union.

    Returns
    -------
    (m,) float64
        Signed distance of the blended union (a lower bound of the exact distance).

    Examples
    --------
    >>> smooth_union(np.array([0.1]), np.array([0.1]), 0.2)
    array([0.05])
    """
    d1 = np.asarray(d1, dtype=np.float64)
    d2 = np.asarray(d2, dtype=np.float64)
    if k <= 0.0:
        return np.minimum(d1, d2)
    h = np.maximum(k - np.abs(d1 - d2), 0.0) / k
    return np.minimum(d1, d2) - h * h * k * 0.25


# --- marching tetrahedra ---------------------------------------------------------------------

# Cube corner c sits at offset (c & 1, c >> 1 & 1, c >> 2 & 1).
_CORNERS = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)


def _cube_tets() -> np.ndarray:
    """Freudenthal (Kuhn) split of the unit cube into 6 tets around the diagonal 0-7.

    Tet ``(0, e_a, e_a + e_b, 7)`` for each permutation ``(a, b, c)`` of the axes. The split of
    every cube face is the same in both cubes sharing it, so the tets form a conforming complex
    over the whole grid. Vertices are ordered so that every tet has positive signed volume.

    Returns
    -------
    (6, 4) int64
        Cube corner codes of each tet's vertices.
    """
    tets = []
    for a, b, _ in itertools.permutations(range(3)):
        v = [0, 1 << a, (1 << a) | (1 << b), 7]
        if np.linalg.det(_CORNERS[v[1:]] - _CORNERS[v[0]]) < 0:
            v[2], v[3] = v[3], v[2]
        tets.append(v)
    return np.array(tets, dtype=np.int64)


def _is_odd(perm: Sequence[int]) -> bool:
    inversions = sum(perm[i] > perm[j] for i in range(len(perm)) for j in range(i + 1, len(perm)))
    return inversions % 2 == 1


def _case_table() -> list[list[list[tuple[int, int]]]]:
    """Polygons cut from a positively oriented tet, per inside/outside case.

    Bit ``i`` of the case index is set when tet vertex ``i`` is inside. Each polygon is a list of
    tet edges ``(i, j)``, ordered so that its normal points from inside to outside: for a positive
    tet ``(a, b, c, d)``, the triangle on edges ``ab, ac, ad`` has the orientation of face
    ``bcd``, whose normal points away from ``a``; the quad between inside ``{a, b}`` and outside
    ``{c, d}`` is ``ac, ad, bd, bc``.

    Returns
    -------
    list of 16 lists of polygons
        Triangles have 3 edges, quads 4.
    """
    table: list[list[list[tuple[int, int]]]] = []
    for case in range(16):
        inside = [i for i in range(4) if case >> i & 1]
        outside = [i for i in range(4) if not case >> i & 1]
        if len(inside) in (1, 3):
            lone = inside[0] if len(inside) == 1 else outside[0]
            p, q, r = [i for i in range(4) if i != lone]
            if _is_odd((lone, p, q, r)):
                q, r = r, q
            tri = [(lone, p), (lone, q), (lone, r)]
            if len(inside) == 3:  # the lone vertex is outside: face towards it
                tri = [tri[0], tri[2], tri[1]]
            table.append([tri])
        elif len(inside) == 2:
            a, b = inside
            c, d = outside
            if _is_odd((a, b, c, d)):
                c, d = d, c
            table.append([[(a, c), (a, d), (b, d), (b, c)]])
        else:
            table.append([])
    return table


_TETS = _cube_tets()
_CASES = _case_table()


def grid_layout(lo: np.ndarray, hi: np.ndarray, resolution: int):
    """The node grid :func:`implicit_mesh` samples for a box and resolution.

    Cubic cells, ``resolution`` of them along the box's longest side, the other sides rounded
    up to whole cells with the box centred.

    Returns
    -------
    origin : (3,) float64
        The first node.
    spacing : float
        The cells' side.
    shape : tuple of 3 int
        Nodes along each axis.
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    extent = hi - lo
    h = float(extent.max()) / resolution
    cells = np.maximum(np.ceil(extent / h - 1e-9).astype(np.int64), 1)
    origin = 0.5 * (lo + hi) - 0.5 * cells * h
    return origin, h, tuple(int(c) + 1 for c in cells)


def implicit_mesh(
    sdf: SDF,
    lo: Sequence[float],
    hi: Sequence[float],
    resolution: int,
    relax_steps: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the zero level set of a signed distance function by marching tetrahedra.

    Marching tetrahedra after Doi & Koide (1991), on the Freudenthal split of the grid.
    The box ``[lo, hi]`` is covered by cubic cells, ``resolution`` of them along its longest
    side (the other sides are rounded up to whole cells, keeping the box centred). Each cell is
    split into 6 tetrahedra around its main diagonal, the same way in every cell, and the sdf is
    interpolated linearly inside each tetrahedron; the zero set of that piecewise-linear function
    is a closed 2-manifold whenever no grid value is exactly zero and the grid boundary is
    outside. Vertices are made once per crossed grid edge, so the surface is welded.

    Parameters
    ----------
    sdf : callable
        ``sdf(points (m, 3) float64) -> (m,) float``, negative inside, vectorised.
    lo, hi : (3,) float
        Opposite corners of the sampling box. The sdf must be positive on its boundary.
    resolution : int
        Number of cells along the longest side of the box (>= 2).
    relax_steps : int, optional
        Steps of tangential umbrella smoothing, each followed by a projection back onto the zero
        set (Newton steps along the sdf gradient). Leaves the connectivity untouched and improves
        the shape of the triangles, which marching tetrahedra makes thin near grid nodes. 0 (the
        default) returns the plain marching-tetrahedra surface.

    Returns
    -------
    vertices : (n, 3) float64
        Surface points, same units as ``lo``/``hi``.
    faces : (F, 3) int64
        Triangles, counter-clockwise seen from outside (positive signed volume).

    Raises
    ------
    InputError
        If the box or resolution is invalid, the sdf is not finite or not negative anywhere on
        the grid, or the sdf is negative on the boundary of the box (which would cut the surface
        open).

    Examples
    --------
    >>> v, f = implicit_mesh(lambda p: sphere_sdf(p, (0, 0, 0), 1.0), (-1.2,) * 3, (1.2,) * 3, 12)
    >>> v.shape[1], f.shape[1], bool(np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=0.05))
    (3, 3, True)
    """
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
        raise InputError(
            f"implicit_mesh: lo and hi must be 3-vectors with hi > lo, got lo={lo}, hi={hi}."
        )
    if int(resolution) != resolution or resolution < 2:
        raise InputError(f"implicit_mesh: resolution must be an integer >= 2, got {resolution}.")
    if int(relax_steps) != relax_steps or relax_steps < 0:
        raise InputError(
            f"implicit_mesh: relax_steps must be a non-negative integer, got {relax_steps}."
        )
    origin, h, shape = grid_layout(lo, hi, int(resolution))
    cells = np.array(shape, dtype=np.int64) - 1
    strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)

    axes = [origin[d] + h * np.arange(shape[d]) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.array(sdf(grid), dtype=np.float64).reshape(shape)  # a copy: nudged below
    if not np.all(np.isfinite(values)):
        raise InputError("implicit_mesh: the sdf returned NaN or inf on the grid; fix the sdf.")
    values[values == 0.0] = ZERO_NUDGE * h
    inside = values < 0.0
    if not inside.any():
        raise InputError(
            "implicit_mesh: the sdf is positive at every grid node, so there is no surface; "
            "check the sign convention (negative inside) or raise the resolution."
        )
    boundary = np.zeros(shape, dtype=bool)
    boundary[[0, -1], :, :] = True
    boundary[:, [0, -1], :] = True
    boundary[:, :, [0, -1]] = True
    if (inside & boundary).any():
        raise InputError(
            "implicit_mesh: the sdf is negative on the boundary of the box [lo, hi], which would "
            "cut the surface open; enlarge the box so that it contains the whole shape."
        )

    # Cells with a sign change, as the linear index of their lowest corner.
    nx, ny, nz = cells
    corner_inside = np.stack(
        [inside[dx : dx + nx, dy : dy + ny, dz : dz + nz] for dx, dy, dz in _CORNERS]
    )
    count = corner_inside.sum(axis=0)
    active = np.nonzero(((count > 0) & (count < 8)).reshape(-1))[0]
    ci, cj, ck = np.unravel_index(active, (nx, ny, nz))
    base = ci * strides[0] + cj * strides[1] + ck
    corner_offset = _CORNERS @ strides  # (8,) linear offset of each cube corner
    inside_flat = inside.reshape(-1)

    # A tet edge joins corner codes p and q with p a subset of q (tet vertices lie on a monotone
    # path 0 -> 7). Its global id is (node of the lower end) * 7 + (direction code q ^ p) - 1,
    # unique over the grid, so crossings shared by neighbouring tets and cells coincide.
    tris: list[np.ndarray] = []
    quads: list[np.ndarray] = []
    for tet in _TETS:
        case = np.zeros(len(base), dtype=np.int64)
        for i, corner in enumerate(tet):
            case |= inside_flat[base + corner_offset[corner]].astype(np.int64) << i
        for c in range(1, 15):
            cell_base = base[case == c]
            if len(cell_base) == 0:
                continue
            for polygon in _CASES[c]:
                ids = [
                    (cell_base + corner_offset[tet[i] & tet[j]]) * 7 + ((tet[i] ^ tet[j]) - 1)
                    for i, j in polygon
                ]
                (tris if len(polygon) == 3 else quads).append(np.stack(ids, axis=1))
    edge_ids = np.concatenate([t.reshape(-1) for t in tris + quads])
    unique, inverse = np.unique(edge_ids, return_inverse=True)
    inverse = inverse.reshape(-1)

    node = unique // 7
    direction = _CORNERS[unique % 7 + 1]  # (n, 3) offset from the lower end to the upper end
    node2 = node + direction @ strides
    flat = values.reshape(-1)
    f1, f2 = flat[node], flat[node2]
    t = np.clip(f1 / (f1 - f2), CROSSING_MARGIN, 1.0 - CROSSING_MARGIN)
    start = origin + h * np.stack(np.unravel_index(node, shape), axis=1)
    vertices = start + (t * h)[:, None] * direction

    n_tri = sum(len(t) for t in tris)
    faces_tri = inverse[: 3 * n_tri].reshape(-1, 3)
    quad = inverse[3 * n_tri :].reshape(-1, 4)
    # Split each quad along its shorter diagonal; both splits keep the cyclic orientation.
    d02 = np.sum((vertices[quad[:, 0]] - vertices[quad[:, 2]]) ** 2, axis=1)
    d13 = np.sum((vertices[quad[:, 1]] - vertices[quad[:, 3]]) ** 2, axis=1)
    use02 = (d02 <= d13)[:, None]
    first = np.where(use02, quad[:, [0, 1, 2]], quad[:, [0, 1, 3]])
    second = np.where(use02, quad[:, [0, 2, 3]], quad[:, [1, 2, 3]])
    faces = np.concatenate([faces_tri, first, second]).astype(np.int64)

    if relax_steps:
        vertices = _relax(vertices, faces, sdf, h, int(relax_steps))
    return vertices, faces


def _value_and_gradient(sdf: SDF, points: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Value (m,) and forward-difference gradient (m, 3) of ``sdf`` at ``points`` (m, 3)."""
    m = len(points)
    probes = (points[None, :, :] + step * np.eye(3)[:, None, :]).reshape(-1, 3)
    values = np.asarray(sdf(np.concatenate([points, probes])), dtype=np.float64)
    value = values[:m]
    gradient = (values[m:].reshape(3, m) - value).T / step
    return value, gradient


def _newton(points: np.ndarray, value: np.ndarray, gradient: np.ndarray,
            limit: float) -> np.ndarray:
    """One Newton step of ``points`` (m, 3) towards the zero set along ``gradient`` (m, 3),
    at most ``limit`` long.

    The limit matters on the sharp crease of an unblended union, where the forward-difference
    gradient of ``min(d1, d2)`` straddles the kink and can be much shorter than 1: uncapped,
    the step threw vertices of the crossed cylinders half a model away (spikes 0.85 long on a
    shape of radius 0.2).
    """
    g2 = np.maximum(np.sum(gradient * gradient, axis=1), 1e-12)
    return points - _capped((value / g2)[:, None] * gradient, limit)


def _capped(move: np.ndarray, limit: float) -> np.ndarray:
    """Moves (m, 3) shortened to at most ``limit`` each, directions kept."""
    length = np.linalg.norm(move, axis=1)
    return move * (np.minimum(length, limit) / np.maximum(length, 1e-300))[:, None]


def _relax(vertices: np.ndarray, faces: np.ndarray, sdf: SDF, h: float, steps: int) -> np.ndarray:
    """Tangential umbrella smoothing with reprojection onto the zero set.

    Each step first pulls every vertex back onto the surface (a Newton step along the sdf
    gradient), then moves it half way to the mean of its neighbours within the tangent plane.
    Moves, the Newton steps included, are limited to half a grid cell, so a vertex cannot jump
    across a thin gap onto another part of the shape. Two final Newton steps put the vertices
    back on the surface.
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = len(vertices)
    degree = np.bincount(edges[:, 0], minlength=n).astype(np.float64)
    step = GRADIENT_STEP * h
    points = vertices.copy()
    for _ in range(steps):
        value, gradient = _value_and_gradient(sdf, points, step)
        points = _newton(points, value, gradient, 0.5 * h)
        mean = (
            np.stack(
                [
                    np.bincount(edges[:, 0], weights=points[edges[:, 1], d], minlength=n)
                    for d in range(3)
                ],
                axis=1,
            )
            / degree[:, None]
        )
        normal = gradient / np.maximum(np.linalg.norm(gradient, axis=1), 1e-12)[:, None]
        move = 0.5 * (mean - points)
        move -= np.sum(move * normal, axis=1)[:, None] * normal
        points = points + _capped(move, 0.5 * h)
    for _ in range(2):
        points = _newton(points, *_value_and_gradient(sdf, points, step), 0.5 * h)
    return points


# --- figures ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Figure:
    """A closed test mesh with known skeleton topology and medial axes.

    Attributes
    ----------
    name : str
        Short identifier, e.g. ``"quadruped"``.
    vertices : (n, 3) float64
        Vertex positions (figure units: the figures fit a box about 2 units wide).
    faces : (F, 3) int64
        Triangles, oriented outward; the mesh is watertight, manifold and connected.
    limbs : int
        Expected number of skeleton leaves (degree-1 nodes).
    genus : int
        Expected cycle rank of the skeleton graph (= genus of the surface).
    axes : tuple of (m_i, 3) float64
        Polylines of the true medial axes of the tubular parts (limbs, tori, tubular bodies),
        sampled at most ``AXIS_SPACING`` apart. Closed loops repeat their first point at the
        end. Non-tubular bodies (a palm, a round central body) have no axis of their own.
    axis_radii : tuple of (m_i,) float64
        Tube radius at each point of the matching axis polyline.
    sheet : tuple of ((s, 3) float64, (T, 3) int64, (s,) float64) or None
        For figures whose medial structure is a surface rather than curves (`c_shape`,
        `s_shape`): the medial sheet as a triangle mesh (vertices, faces; orientation
        meaningless) and the inscribed-ball radius at each of its vertices. ``None`` (the
        default) for the curve-skeleton figures.

    The arrays are read-only copies; copy them again before modifying.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    limbs: int
    genus: int
    axes: tuple[np.ndarray, ...]
    axis_radii: tuple[np.ndarray, ...]
    sheet: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        # Private read-only copies: the figure cannot change under its users' feet.
        def frozen(array: np.ndarray, dtype: type) -> np.ndarray:
            array = np.array(array, dtype=dtype)
            array.flags.writeable = False
            return array

        object.__setattr__(self, "vertices", frozen(self.vertices, np.float64))
        object.__setattr__(self, "faces", frozen(self.faces, np.int64))
        object.__setattr__(self, "axes", tuple(frozen(a, np.float64) for a in self.axes))
        object.__setattr__(
            self, "axis_radii", tuple(frozen(r, np.float64) for r in self.axis_radii)
        )
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise InputError(f"Figure: vertices must be (n, 3), got {self.vertices.shape}.")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise InputError(f"Figure: faces must be (F, 3), got {self.faces.shape}.")
        if len(self.axes) != len(self.axis_radii) or any(
            len(a) != len(r) for a, r in zip(self.axes, self.axis_radii, strict=True)
        ):
            raise InputError(
                "Figure: axes and axis_radii must pair up, with one radius per axis point."
            )
        if self.sheet is not None:
            sheet_vertices, sheet_faces, sheet_radii = self.sheet
            sheet = (
                frozen(sheet_vertices, np.float64),
                frozen(sheet_faces, np.int64),
                frozen(sheet_radii, np.float64),
            )
            object.__setattr__(self, "sheet", sheet)
            if (
                sheet[0].ndim != 2
                or sheet[0].shape[1] != 3
                or sheet[1].ndim != 2
                or sheet[1].shape[1] != 3
                or sheet[2].shape != (len(sheet[0]),)
            ):
                raise InputError(
                    "Figure: sheet must be (vertices (s, 3), faces (T, 3), radii (s,)), got "
                    f"shapes {sheet[0].shape}, {sheet[1].shape}, {sheet[2].shape}."
                )

    def scan(self, points: int, noise: float = 0.0, seed: int = 0) -> np.ndarray:
        """A synthetic scan: ``(points, 3)`` samples, uniform over the surface's area (trimesh,
        ``seed``), plus Gaussian noise of standard deviation ``noise`` × the bounding-box
        diagonal (same ``seed``), in figure units."""
        import trimesh  # (imported here: the package's import does not need it)

        mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        pts, _ = trimesh.sample.sample_surface(mesh, int(points), seed=seed)
        rng = np.random.default_rng(seed)
        return pts + rng.normal(scale=noise * np.linalg.norm(mesh.extents), size=pts.shape)


@dataclass(frozen=True)
class _Tube:
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    r0: float
    r1: float

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return capsule_sdf(p, self.a, self.b, self.r0, self.r1)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ends = np.array([self.a, self.b])
        r = max(self.r0, self.r1)
        return ends.min(axis=0) - r, ends.max(axis=0) + r

    def axis(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = np.array(self.a), np.array(self.b)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / AXIS_SPACING)) + 1)
        t = np.linspace(0.0, 1.0, n)
        return a + t[:, None] * (b - a), self.r0 + t * (self.r1 - self.r0)


@dataclass(frozen=True)
class _Ring:
    center: tuple[float, float, float]
    major: float
    minor: float
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return torus_sdf(p, self.center, self.major, self.minor, self.normal)

    def _frame(self) -> np.ndarray:
        n = np.array(self.normal) / np.linalg.norm(self.normal)
        helper = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = np.cross(n, helper)
        u /= np.linalg.norm(u)
        return np.stack([u, np.cross(n, u), n])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self._frame()[2]
        half = self.major * np.sqrt(np.clip(1.0 - n * n, 0.0, 1.0)) + self.minor
        c = np.array(self.center)
        return c - half, c + half

    def axis(self) -> tuple[np.ndarray, np.ndarray]:
        u, v, _ = self._frame()
        n = max(8, int(np.ceil(2.0 * np.pi * self.major / AXIS_SPACING)))
        theta = np.linspace(0.0, 2.0 * np.pi, n + 1)
        theta[-1] = 0.0  # close the loop exactly
        points = np.array(self.center) + self.major * (
            np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v
        )
        return points, np.full(n + 1, self.minor)


@dataclass(frozen=True)
class _Blob:
    center: tuple[float, float, float]
    radii: tuple[float, float, float]

    def sdf(self, p: np.ndarray) -> np.ndarray:
        if len(set(self.radii)) == 1:
            return sphere_sdf(p, self.center, self.radii[0])
        return ellipsoid_sdf(p, self.center, self.radii)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        c, r = np.array(self.center), np.array(self.radii)
        return c - r, c + r

    def axis(self) -> None:
        return None


def _prolate_axis(center: Sequence[float], a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Medial axis of a spheroid with semi-axes (a, b, b), a > b, along x.

    The segment ``|x| <= a - b^2 / a``; the inscribed ball at ``x`` has radius
    ``b sqrt(1 - x^2 / (a^2 - b^2))``.
    """
    end = a - b * b / a
    n = max(2, int(np.ceil(2.0 * end / AXIS_SPACING)) + 1)
    x = np.linspace(-end, end, n)
    radius = b * np.sqrt(np.clip(1.0 - x * x / (a * a - b * b), 0.0, 1.0))
    points = np.array(center) + x[:, None] * np.array([1.0, 0.0, 0.0])
    return points, radius


def _build(
    name: str,
    parts: Sequence[_Tube | _Ring | _Blob],
    blend: float,
    resolution: int,
    limbs: int,
    genus: int,
    relax_steps: int,
    extra_axes: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> Figure:
    """Smooth-union ``parts`` with blend radius ``blend``, mesh it and bundle the axes."""

    def sdf(p: np.ndarray) -> np.ndarray:
        d = parts[0].sdf(p)
        for part in parts[1:]:
            d = smooth_union(d, part.sdf(p), blend)
        return d

    lows, highs = zip(*(part.bounds() for part in parts), strict=True)
    lo, hi = np.min(lows, axis=0), np.max(highs, axis=0)
    # The blend only adds material where surfaces are closer than `blend`, by at most blend / 4;
    # the margin also keeps at least two empty cells around the shape.
    margin = blend + 2.5 * float((hi - lo).max()) / resolution
    vertices, faces = implicit_mesh(sdf, lo - margin, hi + margin, resolution, relax_steps)
    axes = [part.axis() for part in parts]
    axes = [axis for axis in axes if axis is not None] + list(extra_axes)
    return Figure(
        name=name,
        vertices=vertices,
        faces=faces,
        limbs=limbs,
        genus=genus,
        axes=tuple(points for points, _ in axes),
        axis_radii=tuple(radii for _, radii in axes),
    )


def _check_resolution(call: str, resolution: int) -> None:
    if int(resolution) != resolution or resolution < 8:
        raise InputError(f"{call}: resolution must be an integer >= 8, got {resolution}.")


# Relaxation steps used by the figure builders: enough to even out the thin triangles of
# marching tetrahedra (see implicit_mesh), few enough to keep every build fast.
FIGURE_RELAX_STEPS = 4


def cylinder(
    radius: float = 0.2,
    length: float = 2.0,
    resolution: int = 46,
    relax_steps: int = FIGURE_RELAX_STEPS,
) -> Figure:
    """A capsule (cylinder with hemispherical caps) along x, centred at the origin.

    Parameters
    ----------
    radius : float, optional
        Tube radius.
    length : float, optional
        Overall length, caps included; must exceed ``4 * radius``.
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=2``, ``genus=0``; the axis is the segment between the cap centres.

    Examples
    --------
    >>> fig = cylinder()
    >>> fig.limbs, fig.genus
    (2, 0)
    """
    _check_resolution("cylinder", resolution)
    if not 0.0 < 4.0 * radius < length:
        raise InputError(
            f"cylinder: need 0 < 4 * radius < length, got radius={radius}, length={length}."
        )
    half = 0.5 * length - radius
    tube = _Tube((-half, 0.0, 0.0), (half, 0.0, 0.0), radius, radius)
    return _build("cylinder", [tube], 0.0, resolution, 2, 0, relax_steps)


def torus(
    major: float = 1.0,
    minor: float = 0.3,
    resolution: int = 30,
    relax_steps: int = FIGURE_RELAX_STEPS,
) -> Figure:
    """A ring torus in the xy-plane, centred at the origin.

    Parameters
    ----------
    major : float, optional
        Radius of the core circle.
    minor : float, optional
        Tube radius, at most ``major / 2`` so that the hole stays open.
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0``, ``genus=1``; the axis is the core circle.

    Examples
    --------
    >>> torus().genus
    1
    """
    _check_resolution("torus", resolution)
    if not 0.0 < 2.0 * minor <= major:
        raise InputError(f"torus: need 0 < 2 * minor <= major, got major={major}, minor={minor}.")
    ring = _Ring((0.0, 0.0, 0.0), major, minor)
    return _build("torus", [ring], 0.0, resolution, 0, 1, relax_steps)


def _ring_chain(name: str, count: int, resolution: int, relax_steps: int) -> Figure:
    """``count`` tori in a row along x, each overlapping the next by one tube radius."""
    major, minor = {2: (0.42, 0.17), 3: (0.28, 0.12)}[count]
    # Core circles are `minor` apart: the tubes overlap (genus adds up) but the circles do not
    # touch, so no extra hole opens between neighbouring rings.
    pitch = 2.0 * major + minor
    rings = [_Ring(((i - 0.5 * (count - 1)) * pitch, 0.0, 0.0), major, minor) for i in range(count)]
    return _build(name, rings, 0.5 * minor, resolution, 0, count, relax_steps)


def double_torus(resolution: int = 44, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """Two tori side by side along x, smoothly joined: a genus-2 surface.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0``, ``genus=2``; the axes are the two core circles.

    Examples
    --------
    >>> double_torus().genus
    2
    """
    _check_resolution("double_torus", resolution)
    return _ring_chain("double_torus", 2, resolution, relax_steps)


def pretzel(resolution: int = 50, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """Three tori in a row along x, smoothly joined: a genus-3 surface.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0``, ``genus=3``; the axes are the three core circles.

    Examples
    --------
    >>> pretzel().genus
    3
    """
    _check_resolution("pretzel", resolution)
    return _ring_chain("pretzel", 3, resolution, relax_steps)


def _fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread over the sphere (golden-angle spiral), (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def star(n_limbs: int = 5, resolution: int = 40, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A round body with ``n_limbs`` tapered limbs radiating in 3-D (golden-angle spiral).

    Parameters
    ----------
    n_limbs : int, optional
        Number of limbs, 2 to 8 (more would crowd the body).
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=n_limbs``, ``genus=0``; one axis per limb, from the body centre to the tip.

    Examples
    --------
    >>> star(4).limbs
    4
    """
    _check_resolution("star", resolution)
    if int(n_limbs) != n_limbs or not 2 <= n_limbs <= 8:
        raise InputError(f"star: n_limbs must be an integer from 2 to 8, got {n_limbs}.")
    body = _Blob((0.0, 0.0, 0.0), (0.32, 0.32, 0.32))
    limbs = [
        _Tube((0.0, 0.0, 0.0), tuple(0.85 * d), 0.12, 0.09)
        for d in _fibonacci_directions(int(n_limbs))
    ]
    return _build(f"star{n_limbs}", [body, *limbs], 0.05, resolution, int(n_limbs), 0, relax_steps)


def y_shape(resolution: int = 46, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A Y: a stem splitting into two arms, slightly out of plane.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=3``, ``genus=0``.

    Examples
    --------
    >>> y_shape().limbs
    3
    """
    _check_resolution("y_shape", resolution)
    fork = (0.0, -0.05, 0.0)
    parts = [
        _Tube((0.0, -0.9, 0.0), fork, 0.14, 0.14),
        _Tube(fork, (-0.6, 0.75, 0.12), 0.13, 0.11),
        _Tube(fork, (0.62, 0.72, -0.1), 0.13, 0.11),
    ]
    return _build("y_shape", parts, 0.06, resolution, 3, 0, relax_steps)


def crossed_cylinders(resolution: int = 31, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """Two equal capsules (radius 0.2, length 2) crossing at right angles at their middles.

    The seed's Table 1 model ("crossed cylinders", 3,660 vertices there); the default resolution
    gives 3,518 vertices. The union is sharp (no blend): its X-junction is where Laplacian
    contraction tends to split one branching point into two.

    Returns
    -------
    Figure
        ``limbs=4``, ``genus=0``; the two cylinder axes.

    Examples
    --------
    >>> crossed_cylinders().limbs
    4
    """
    _check_resolution("crossed_cylinders", resolution)
    parts = [_Tube((-0.8, 0.0, 0.0), (0.8, 0.0, 0.0), 0.2, 0.2),
             _Tube((0.0, -0.8, 0.0), (0.0, 0.8, 0.0), 0.2, 0.2)]
    return _build("crossed_cylinders", parts, 0.0, resolution, 4, 0, relax_steps)


def cross(resolution: int = 46, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A plus sign of four arms of unequal length meeting at the origin.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=4``, ``genus=0``; one axis per arm, from the centre outward.

    Examples
    --------
    >>> cross().limbs
    4
    """
    _check_resolution("cross", resolution)
    centre = (0.0, 0.0, 0.0)
    parts = [
        _Tube(centre, (0.95, 0.0, 0.0), 0.14, 0.12),
        _Tube(centre, (-0.8, 0.0, 0.1), 0.14, 0.12),
        _Tube(centre, (0.0, 0.9, -0.1), 0.14, 0.12),
        _Tube(centre, (0.05, -0.7, 0.0), 0.14, 0.12),
    ]
    return _build("cross", parts, 0.07, resolution, 4, 0, relax_steps)


def hand(resolution: int = 50, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A flat palm with four fanned fingers of different lengths, a thumb and a wrist stub.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=6`` (five finger tips and the wrist end), ``genus=0``. Axes cover the fingers
        and the wrist; the palm is a flat ellipsoid with no curve axis of its own.

    Examples
    --------
    >>> hand().limbs
    6
    """
    _check_resolution("hand", resolution)
    palm = _Blob((0.0, 0.0, 0.0), (0.44, 0.42, 0.13))
    fingers = []
    for x, length, angle in [
        (-0.3, 0.5, 18.0),
        (-0.1, 0.64, 6.0),
        (0.1, 0.6, -6.0),
        (0.3, 0.46, -18.0),
    ]:
        theta = np.radians(angle)
        root = (x, 0.26, 0.0)
        tip = (x - length * np.sin(theta), 0.26 + length * np.cos(theta), 0.0)
        fingers.append(_Tube(root, tip, 0.075, 0.065))
    thumb = _Tube((-0.25, -0.12, 0.0), (-0.85, 0.2, 0.12), 0.09, 0.075)
    wrist = _Tube((0.0, -0.25, 0.0), (0.0, -0.95, 0.0), 0.12, 0.12)
    return _build("hand", [palm, *fingers, thumb, wrist], 0.04, resolution, 6, 0, relax_steps)


def quadruped(resolution: int = 44, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A four-legged animal: a tubular body, four legs, neck and head, and a tail.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=6`` (four feet, head, tail tip), ``genus=0``.

    Examples
    --------
    >>> quadruped().limbs
    6
    """
    _check_resolution("quadruped", resolution)
    parts = [
        _Tube((-0.5, 0.1, 0.0), (0.45, 0.1, 0.0), 0.22, 0.2),  # body
        _Tube((0.45, 0.0, 0.0), (0.74, 0.45, 0.0), 0.11, 0.1),  # neck
        _Tube((0.72, 0.5, 0.0), (1.0, 0.42, 0.0), 0.13, 0.1),  # head
        _Tube((-0.55, 0.15, 0.0), (-0.98, 0.45, 0.0), 0.075, 0.06),  # tail
    ]
    for x in (-0.4, 0.35):
        for z in (-0.16, 0.16):
            parts.append(_Tube((x, 0.0, z), (x + 0.04, -0.75, 1.25 * z), 0.095, 0.075))
    return _build("quadruped", parts, 0.05, resolution, 6, 0, relax_steps)


def tree(resolution: int = 48, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A trunk that forks twice: one root end and four branch tips.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=5``, ``genus=0``.

    Examples
    --------
    >>> tree().limbs
    5
    """
    _check_resolution("tree", resolution)
    fork = (0.0, -0.2, 0.0)
    left, right = (-0.42, 0.28, 0.1), (0.4, 0.24, -0.1)
    parts = [
        _Tube((0.0, -1.0, 0.0), fork, 0.13, 0.12),
        _Tube(fork, left, 0.11, 0.095),
        _Tube(fork, right, 0.11, 0.095),
        _Tube(left, (-0.78, 0.85, 0.22), 0.09, 0.07),
        _Tube(left, (-0.2, 0.92, -0.12), 0.09, 0.07),
        _Tube(right, (0.22, 0.9, 0.2), 0.09, 0.07),
        _Tube(right, (0.82, 0.75, -0.22), 0.09, 0.07),
    ]
    return _build("tree", parts, 0.05, resolution, 5, 0, relax_steps)


def handle_figure(resolution: int = 46, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A torus with two limbs sticking out of its tube: one loop and two leaves.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=2``, ``genus=1``; axes are the core circle and the two limbs.

    Examples
    --------
    >>> fig = handle_figure()
    >>> fig.limbs, fig.genus
    (2, 1)
    """
    _check_resolution("handle_figure", resolution)
    major = 0.45
    parts = [
        _Ring((0.0, 0.0, 0.0), major, 0.15),
        _Tube((major, 0.0, 0.0), (1.05, 0.1, 0.0), 0.1, 0.085),
        _Tube((-major, 0.0, 0.0), (-0.95, -0.05, 0.4), 0.1, 0.085),
    ]
    return _build("handle_figure", parts, 0.05, resolution, 2, 1, relax_steps)


def thin_limbs(resolution: int = 46, relax_steps: int = FIGURE_RELAX_STEPS) -> Figure:
    """A thick prolate body with four thin limbs (radius ~1/5 of the body's) at its two ends.

    Parameters
    ----------
    resolution : int, optional
        Grid cells along the longest side.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=4``, ``genus=0``; axes are the body's medial segment and the four limbs.

    Examples
    --------
    >>> thin_limbs().limbs
    4
    """
    _check_resolution("thin_limbs", resolution)
    a, b = 0.55, 0.35
    end = a - b * b / a  # the limbs start at the ends of the body's medial segment
    parts: list[_Tube | _Blob] = [_Blob((0.0, 0.0, 0.0), (a, b, b))]
    for sx in (-1.0, 1.0):
        for sy, sz in ((1.0, 0.2), (-1.0, -0.2)):
            d = np.array([sx * 0.72, sy * 0.66, sx * sz])
            d /= np.linalg.norm(d)
            root = np.array([sx * end, 0.0, 0.0])
            parts.append(_Tube(tuple(root), tuple(root + 0.72 * d), 0.07, 0.07))
    return _build(
        "thin_limbs",
        parts,
        0.035,
        resolution,
        4,
        0,
        relax_steps,
        extra_axes=[_prolate_axis((0.0, 0.0, 0.0), a, b)],
    )


# --- sheet figures ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Arc:
    """A circular arc in the xy-plane: centre, radius, start angle and counter-clockwise sweep.

    Angles in radians; ``sweep`` in (0, 2 pi). A clockwise arc is stored as the counter-clockwise
    arc from its end to its start; ``reverse`` keeps its direction for `points`.
    """

    center: tuple[float, float]
    radius: float
    start: float
    sweep: float
    reverse: bool = False

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Euclidean distance of (m, 2) points to the arc (the curve itself, not a disc)."""
        q = xy - np.asarray(self.center, dtype=np.float64)
        rho = np.linalg.norm(q, axis=1)
        angle = np.mod(np.arctan2(q[:, 1], q[:, 0]) - self.start, 2.0 * np.pi)
        ends = self.points(np.array([0.0, 1.0]))
        to_end = np.min(np.linalg.norm(xy[:, None, :] - ends[None], axis=-1), axis=1)
        return np.where(angle <= self.sweep, np.abs(rho - self.radius), to_end)

    def points(self, t: np.ndarray) -> np.ndarray:
        """Points (k, 2) at fractions ``t`` (k,) of the arc, in its direction of travel."""
        t = 1.0 - t if self.reverse else t
        theta = self.start + t * self.sweep
        c = np.asarray(self.center, dtype=np.float64)
        return c + self.radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)

    def length(self) -> float:
        return self.radius * self.sweep


# Rounding radius of the rims of the sheet figures' end faces, as a fraction of the wall
# half-thickness: the rims are quarter-round fillets, so the end faces are flat in the middle
# and the surface has no sharp edge (which marching tetrahedra would blunt unevenly).
SHEET_RIM_ROUNDING = 0.5
# The wall must be at least this many grid cells thick: thinner walls (below ~1.8 cells) were
# seen to pinch into several components or fold over.
SHEET_MIN_WALL_CELLS = 2.0


def _sheet_polyline(arcs: Sequence[_Arc]) -> np.ndarray:
    """The arcs, joined end to end, as one (k, 2) polyline sampled <= ``AXIS_SPACING`` apart."""
    pieces = []
    for i, arc in enumerate(arcs):
        n = max(2, int(np.ceil(arc.length() / AXIS_SPACING)) + 1)
        piece = arc.points(np.linspace(0.0, 1.0, n))
        pieces.append(piece if i == 0 else piece[1:])  # the join point once
    return np.concatenate(pieces)


def _extruded_sheet(
    call: str,
    arcs: Sequence[_Arc],
    half_thickness: float,
    length: float,
    resolution: int,
    relax_steps: int,
) -> Figure:
    """Mesh the thick curve ``arcs`` (joined end to end) extruded over ``|z| <= length / 2``.

    The solid is the set of points within ``half_thickness`` of the curve in the xy-plane and
    with ``|z| <= length / 2``, its end rims rounded with radius
    ``SHEET_RIM_ROUNDING * half_thickness`` (Quilez's rounded extrusion, an exact sdf).
    """
    t, h = float(half_thickness), 0.5 * float(length)
    r = SHEET_RIM_ROUNDING * t

    def sdf(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        curve = np.min([arc.distance(p[:, :2]) for arc in arcs], axis=0)
        wx = curve - (t - r)
        wz = np.abs(p[:, 2]) - (h - r)
        outside = np.hypot(np.maximum(wx, 0.0), np.maximum(wz, 0.0))
        return outside + np.minimum(np.maximum(wx, wz), 0.0) - r

    line = _sheet_polyline(arcs)
    # Bounding box of the arcs from dense samples (within 1e-5 of exact; the margin covers it).
    dense = np.concatenate([arc.points(np.linspace(0.0, 1.0, 721)) for arc in arcs])
    lo = np.append(dense.min(axis=0) - t, -h)
    hi = np.append(dense.max(axis=0) + t, h)
    spacing = float((hi - lo).max()) / resolution
    if 2.0 * t < SHEET_MIN_WALL_CELLS * spacing:
        raise InputError(
            f"{call}: the wall (2 * half_thickness = {2.0 * t:g}) must be at least "
            f"{SHEET_MIN_WALL_CELLS:g} grid cells ({spacing:g} each) thick; raise the resolution "
            f"to at least {int(np.ceil(SHEET_MIN_WALL_CELLS * (hi - lo).max() / (2.0 * t)))}."
        )
    margin = 2.5 * spacing
    vertices, faces = implicit_mesh(sdf, lo - margin, hi + margin, resolution, relax_steps)

    # Medial sheet: the curve swept over |z| <= h - t, where the inscribed ball (radius t)
    # touches both walls. Nearer the ends the medial surface forks towards the rounded rims.
    k = len(line)
    nz = max(2, int(np.ceil(2.0 * (h - t) / AXIS_SPACING)) + 1)
    z = np.linspace(-(h - t), h - t, nz)
    sheet_vertices = np.concatenate([np.column_stack([line, np.full(k, zi)]) for zi in z])
    i, j = np.meshgrid(np.arange(nz - 1), np.arange(k - 1), indexing="ij")
    a = (i * k + j).reshape(-1)
    quads = np.stack([a, a + 1, a + k + 1, a + k], axis=1)
    sheet_faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int64)

    axis = np.column_stack([line, np.zeros(k)])
    return Figure(
        name=call,
        vertices=vertices,
        faces=faces,
        limbs=0,
        genus=0,
        axes=(axis,),
        axis_radii=(np.full(k, t),),
        sheet=(sheet_vertices, sheet_faces, np.full(len(sheet_vertices), t)),
    )


def _check_sheet_sizes(call: str, half_thickness: float, length: float, radius: float) -> None:
    if not 0.0 < 2.0 * half_thickness < radius:
        raise InputError(
            f"{call}: need 0 < 2 * half_thickness < radius, got half_thickness={half_thickness}, "
            f"radius={radius}."
        )
    if not length > 4.0 * half_thickness:
        raise InputError(
            f"{call}: need length > 4 * half_thickness, got length={length}, "
            f"half_thickness={half_thickness}."
        )


def _curl_gap(radius: float, sweep: float) -> float:
    """Distance between the tips of an arc sweeping ``sweep`` > 180 degrees (else ``inf``)."""
    if sweep <= 180.0:
        return float("inf")
    return float(2.0 * radius * np.sin(np.radians(360.0 - sweep) / 2.0))


def _check_sheet_gap(call: str, gap: float, half_thickness: float) -> None:
    if not gap > 4.0 * half_thickness:
        raise InputError(
            f"{call}: a tip comes within {gap:g} of another part of the medial curve, which "
            f"must exceed twice the wall (4 * half_thickness = {4.0 * half_thickness:g}) to keep "
            "the walls apart; reduce sweep or half_thickness."
        )


def c_shape(
    radius: float = 0.6,
    sweep: float = 270.0,
    half_thickness: float = 0.12,
    length: float = 1.6,
    resolution: int = 22,
    relax_steps: int = FIGURE_RELAX_STEPS,
) -> Figure:
    """A C: a thick circular arc in the xy-plane extruded along z, centred at the origin.

    The cross-section (any plane ``z = const`` away from the ends) is the set of points within
    ``half_thickness`` of the arc of radius ``radius`` about the z-axis that sweeps ``sweep``
    degrees symmetrically about the -x direction, so the C opens towards +x. It is not convex:
    a curve skeleton through the centroids of the cross-sections would run outside the solid
    (in the C's hollow), and the proper medial structure is a sheet, the arc swept along z.
    The end faces ``z = +-length / 2`` are flat with rims rounded to ``half_thickness / 2``.
    Genus 0, one component.

    Parameters
    ----------
    radius : float, optional
        Radius of the medial arc, figure units.
    sweep : float, optional
        Angle the arc sweeps, degrees, in (0, 360). Above 180 degrees the C curls back and the
        gap between its tips must stay wider than the wall:
        ``2 * radius * sin((360 - sweep) / 2) > 4 * half_thickness``.
    half_thickness : float, optional
        Half the wall thickness (the inscribed-ball radius on the sheet), less than
        ``radius / 2``.
    length : float, optional
        Extent along z, end faces included; more than ``4 * half_thickness``.
    resolution : int, optional
        Grid cells along the longest side (the length along z by default); the wall must be at
        least ``SHEET_MIN_WALL_CELLS`` (2) cells thick.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0`` (a sheet has no leaves), ``genus=0``. ``axes`` holds one polyline, the
        medial arc at mid-height ``z = 0``, with ``axis_radii = half_thickness`` throughout;
        ``sheet`` holds the medial sheet: the arc swept over
        ``|z| <= length / 2 - half_thickness``, radius ``half_thickness`` at every vertex.

    Raises
    ------
    InputError
        If the sizes are out of range or the resolution too coarse for the wall.

    Examples
    --------
    >>> fig = c_shape()
    >>> fig.limbs, fig.genus, fig.sheet is not None
    (0, 0, True)
    """
    _check_resolution("c_shape", resolution)
    _check_sheet_sizes("c_shape", half_thickness, length, radius)
    if not 0.0 < sweep < 360.0:
        raise InputError(f"c_shape: sweep must lie in (0, 360) degrees, got {sweep}.")
    _check_sheet_gap("c_shape", _curl_gap(radius, sweep), half_thickness)
    s = np.radians(sweep)
    arc = _Arc((0.0, 0.0), float(radius), np.pi - 0.5 * s, float(s))
    return _extruded_sheet("c_shape", [arc], half_thickness, length, resolution, relax_steps)


def s_shape(
    radius: float = 0.6,
    sweep: float = 270.0,
    half_thickness: float = 0.12,
    length: float = 1.6,
    resolution: int = 28,
    relax_steps: int = FIGURE_RELAX_STEPS,
) -> Figure:
    """An S: two thick arcs of opposite turn, joined end to end, extruded along z.

    The medial curve in the xy-plane is an arc of radius ``radius`` about ``(0, radius)``,
    travelled counter-clockwise over ``sweep`` degrees into the origin, followed by the arc
    about ``(0, -radius)`` travelled clockwise over ``sweep`` degrees out of it; the two share
    the tangent +x at the origin, so the curve is smooth. With the default 270 degrees the upper
    arc starts at ``(radius, radius)`` and the lower one ends at ``(-radius, -radius)``: an S
    about ``4 * radius`` tall. The solid is the set of points within ``half_thickness`` of that
    curve with ``|z| <= length / 2``, end rims rounded to ``half_thickness / 2``. The
    cross-section is not convex and the medial structure is a sheet (the curve swept along z).
    Genus 0, one component.

    Parameters
    ----------
    radius : float, optional
        Radius of both medial arcs, figure units.
    sweep : float, optional
        Angle each arc sweeps, degrees, from 90 to 300. Each tip must stay more than
        ``4 * half_thickness`` away from the other arc and (above 180 degrees) from the rest of
        its own arc, as for `c_shape`.
    half_thickness : float, optional
        Half the wall thickness, less than ``radius / 2``.
    length : float, optional
        Extent along z, end faces included; more than ``4 * half_thickness``.
    resolution : int, optional
        Grid cells along the longest side (the height of the S by default); the wall must be at
        least ``SHEET_MIN_WALL_CELLS`` (2) cells thick.
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0``, ``genus=0``. ``axes`` holds one polyline, the whole medial S-curve at
        mid-height ``z = 0`` (from the upper tip through the origin to the lower tip), with
        ``axis_radii = half_thickness``; ``sheet`` is that curve swept over
        ``|z| <= length / 2 - half_thickness``.

    Raises
    ------
    InputError
        If the sizes are out of range or the resolution too coarse for the wall.

    Examples
    --------
    >>> fig = s_shape()
    >>> fig.limbs, fig.genus, len(fig.axes)
    (0, 0, 1)
    """
    _check_resolution("s_shape", resolution)
    _check_sheet_sizes("s_shape", half_thickness, length, radius)
    if not 90.0 <= sweep <= 300.0:
        raise InputError(f"s_shape: sweep must lie in [90, 300] degrees, got {sweep}.")
    s = np.radians(sweep)
    r = float(radius)
    upper = _Arc((0.0, r), r, 1.5 * np.pi - s, float(s))
    lower = _Arc((0.0, -r), r, 0.5 * np.pi - s, float(s), reverse=True)
    # Each tip must stay clear of the other arc, and of its own arc as the C's tips.
    gap = min(
        float(lower.distance(upper.points(np.array([0.0])))[0]),
        float(upper.distance(lower.points(np.array([1.0])))[0]),
        _curl_gap(r, sweep),
    )
    _check_sheet_gap("s_shape", gap, half_thickness)
    return _extruded_sheet(
        "s_shape", [upper, lower], half_thickness, length, resolution, relax_steps
    )


def holed_plate(
    holes: int = 3, resolution: int = 40, relax_steps: int = FIGURE_RELAX_STEPS
) -> Figure:
    """A thick rounded plate pierced by a row of round holes: genus ``holes``, no limbs.

    The plate spans ``|x| <= 1``, ``|y| <= 0.48``, ``|z| <= 0.2`` with edges rounded to 0.15;
    the holes, radius 0.15, run along z through the centres of ``holes`` equal cells of the
    x-extent, and their rims are rounded with a smooth subtraction. A plate contracts to a
    shrunken sheet rather than to curves, and the holes' loops must survive the surgery: the
    skeleton's cycle rank is ``holes`` (the genus).

    Parameters
    ----------
    holes : int, optional
        Number of holes, 1 to 5.
    resolution : int, optional
        Grid cells along the longest side (x).
    relax_steps : int, optional
        See `implicit_mesh`.

    Returns
    -------
    Figure
        ``limbs=0``, ``genus=holes``; no tubular axes (``axes=()``) and no sheet.

    Examples
    --------
    >>> holed_plate(2, resolution=30).genus
    2
    """
    _check_resolution("holed_plate", resolution)
    if int(holes) != holes or not 1 <= holes <= 5:
        raise InputError(f"holed_plate: holes must be an integer from 1 to 5, got {holes}.")
    half = np.array([1.0, 0.48, 0.2])
    rounding, radius = 0.15, 0.15
    cell = 2.0 * half[0] / holes
    centres = -half[0] + cell * (np.arange(holes) + 0.5)

    def sdf(p: np.ndarray) -> np.ndarray:
        q = np.abs(p) - (half - rounding)
        box = (np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
               - rounding)
        bore = np.min([np.hypot(p[:, 0] - c, p[:, 1]) - radius for c in centres], axis=0)
        return -smooth_union(-box, bore, 0.04)

    margin = 2.5 * 2.0 * half[0] / resolution
    vertices, faces = implicit_mesh(sdf, -half - margin, half + margin, resolution, relax_steps)
    return Figure(name=f"holed_plate{holes}", vertices=vertices, faces=faces, limbs=0,
                  genus=int(holes), axes=(), axis_radii=())


def figures() -> list[Figure]:
    """The standard set of test figures: loops, and trees of tubes.

    Returns
    -------
    list of Figure
        Cylinder, torus, double torus, pretzel, and nine branching figures (stars with 3 and 5
        limbs, Y, cross, hand, quadruped, tree, torus with handles, thin limbs).

    Examples
    --------
    >>> sorted(f.genus for f in figures())[-3:]
    [1, 2, 3]
    """
    return [
        cylinder(),
        torus(),
        double_torus(),
        pretzel(),
        star(3),
        star(5),
        y_shape(),
        cross(),
        hand(),
        quadruped(),
        tree(),
        handle_figure(),
        thin_limbs(),
    ]


def demo_figure() -> Figure:
    """The example mesh of ``jaxskel demo``: the quadruped (about 5k vertices).

    Returns
    -------
    Figure

    Examples
    --------
    >>> demo_figure().name
    'quadruped'
    """
    return quadruped()
