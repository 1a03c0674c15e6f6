"""A closed surface around a point cloud, for inside tests on noisy scans.

A clean scan's global triangulation D closes around the shape and its winding number is an
inside test (see ``pipeline._solid``). On a noisy scan D is a thick, ragged layer of triangles
and its winding number is not; nor are the normals of a noisy scan reliable enough for an
implicit surface of oriented points (on the noisy hand the MST orientation flips the top of
the little finger). The solid here needs no normals: it is a morphological closing of D on a
voxel grid,

    band     B = {x : d(x, D) ≤ r}
    outside  E = the part of the grid outside B that is connected to the grid's boundary
    solid    S = {x : d(x, E) > r + δ},

that is, the complement of E grown back by r + δ. Growing E back by the band's width alone
puts the surface at the outermost points; δ, the median depth of the points below that
surface, puts it in the middle of a noisy scan's spread (at least one grid cell, so that an
open sheet, a slab of depth r, has no inside). A gap narrower than 2r (between two noisy
fingers near their roots) fills. The zero set of ``r + δ − d(x, E)``, interpolated
trilinearly, is polygonised by marching tetrahedra (:func:`jaxskel.shapes.implicit_mesh`).
Departure from the seed, which has no inside test for clouds: the containment and centring
of closed meshes then run on noisy scans too, and the surface's genus bounds the loops.

The surface is only used where it fits the cloud (:func:`cloud_surface` returns None
otherwise): parts thinner than the grid or sampled more sparsely than r (a tree's twigs)
leak or vanish, and then their points lie far from the surface.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from . import constants as C
from .errors import InputError
from .quality import euler_genus
from .shapes import grid_layout, implicit_mesh


def closing_depth(points: np.ndarray, radius: float, lo: np.ndarray, hi: np.ndarray,
                  resolution: int):
    """``d(x, E)`` of the closing above, on the grid of ``(lo, hi, resolution)``.

    Parameters
    ----------
    points : (n, 3) float
    radius : float
        The band's width r, in the points' units.
    lo, hi : (3,) float
        The box; it must hold the points at least ``radius`` plus two cells inside.
    resolution : int
        Cells along the box's longest side.

    Returns
    -------
    callable
        ``depth(q (m, 3)) -> (m,)`` float64, the distance to the outside E in the points'
        units, trilinear in the grid's values (0 on E).
    """
    # (Imported here: the mesh path never needs it, and it is 45 ms of every start.)
    from scipy import ndimage

    origin, h, shape = grid_layout(lo, hi, resolution)
    cell = np.clip(np.rint((points - origin) / h).astype(np.int64), 0, np.array(shape) - 1)
    occupied = np.zeros(shape, dtype=bool)
    occupied[tuple(cell.T)] = True
    band = ndimage.distance_transform_edt(~occupied) * h <= radius
    label, _ = ndimage.label(~band)
    rim = np.unique(np.concatenate([label[[0, -1]].ravel(), label[:, [0, -1]].ravel(),
                                    label[:, :, [0, -1]].ravel()]))
    depth = ndimage.distance_transform_edt(~np.isin(label, rim[rim > 0])) * h

    def field(q: np.ndarray) -> np.ndarray:
        at = ((np.asarray(q, np.float64) - origin) / h).T
        return ndimage.map_coordinates(depth, at, order=1, mode="nearest")

    return field


def _triangle_samples(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F · 15, 3) points on a barycentric grid of step 1/4 over every triangle: samples at
    most a quarter of an edge apart, so that the band has no holes where D has none."""
    a, b = np.meshgrid(np.arange(5), np.arange(5), indexing="ij")
    keep = a + b <= 4
    bary = np.stack([a[keep], b[keep], 4 - a[keep] - b[keep]], axis=1) / 4.0
    return np.einsum("sk,fkd->fsd", bary, vertices[faces]).reshape(-1, 3)


class Surface(NamedTuple):
    """A closed triangle surface: ``vertices (m, 3)``, outward ``faces (F, 3)``, and the genus
    of the solid it bounds, counting only handles thicker than a grid cell."""

    vertices: np.ndarray
    faces: np.ndarray
    genus: int


def cloud_surface(vertices: np.ndarray, faces: np.ndarray, *, band: float = C.SURFACE_BAND,
                  max_cells: int = C.SURFACE_MAX_CELLS):
    """A closed triangle surface around a cloud and its triangulation D, or None where it does
    not fit them.

    Parameters
    ----------
    vertices : (n, 3) float
        The cloud, in a frame that moves with it (its principal frame) so that the grid does
        too; any unit.
    faces : (F, 3) int
        Its global triangulation D. The band is the closing's band around D's triangles, which
        cover the surface without the gaps between samples that a band around the points alone
        would have to bridge.
    band : float
        The band's width r, in median edge lengths of D (at least 1.5 grid cells, so that the
        band has no holes between cells).
    max_cells : int
        Cap on the grid cells along the longest side; the cells are r/2 wide below it.

    Returns
    -------
    Surface or None
        Outward-facing triangles in the points' frame and units, and the genus (see the
        comment at its count); None when there is no closed surface, when more than
        ``1 − SURFACE_FIT`` of the surface's vertices lie farther than ``SURFACE_FIT_BANDS`` · r
        from the points, or of the points from its vertices, or when the points' depths spread
        (interquartile range) over more than ``SURFACE_MAX_SPREAD`` · r: noise that wide leaves
        lumps in the surface as large as the noise (on the Y with noise of 3% of the diagonal,
        0.73 r, centring on it took the median centredness from 0.078 to 0.108; at 1%,
        0.15-0.25 r, and 2%, 0.48 r, it helps).
    """
    points = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return None
    edge = np.linalg.norm(points[faces] - points[np.roll(faces, 1, axis=1)], axis=2)
    r = band * float(np.median(edge))
    if not np.isfinite(r) or r <= 0:
        return None
    span = float(np.ptp(points, axis=0).max())
    resolution = int(min(max_cells, max(8, np.ceil(span / (0.5 * r)))))
    r = max(r, 1.5 * span / resolution)
    pad = r + 3.0 * span / resolution
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    resolution = int(np.ceil(resolution * (hi - lo).max() / span))
    depth = closing_depth(np.concatenate([points, _triangle_samples(points, faces)]), r, lo, hi,
                          resolution)
    # The closing's surface runs along the outermost points; a noisy scan's points spread
    # about the true surface, so the surface goes in to the median depth of the points, and at
    # least one cell, so that an open sheet (a slab of depth r, to the grid's rounding) has no
    # inside.
    cell = grid_layout(lo, hi, resolution)[1]
    below = depth(points) - r
    spread = float(np.subtract(*np.percentile(below, [75, 25])))
    if spread > C.SURFACE_MAX_SPREAD * r:
        return None  # too ragged to centre on
    level = r + max(float(np.median(below)), cell)
    try:
        v, f = implicit_mesh(lambda q: level - depth(q), lo, hi, resolution)
    except InputError:  # the closing left no solid
        return None
    near_points = cKDTree(points).query(v)[0] <= C.SURFACE_FIT_BANDS * r
    near_surface = cKDTree(v).query(points)[0] <= C.SURFACE_FIT_BANDS * r
    if near_points.mean() < C.SURFACE_FIT or near_surface.mean() < C.SURFACE_FIT:
        return None
    # A handle whose material is thinner than a cell (a tunnel through the webbing that fills
    # the gap between two noisy fingers) is gone from the solid eroded by one cell; erosion can
    # also open new tunnels through thin walls, so the genus is the smaller of the two. On the
    # 39 noisy scans of the generated figures, 4 closings had a handle the figure has not (the
    # hand of two draws, the quadruped and the Y of one each); with this count 1 (the hand of
    # the first draw), and no closing lost a handle the figure has.
    genus = euler_genus(f)
    if genus > 0:
        try:
            genus = min(genus, euler_genus(
                implicit_mesh(lambda q: level + cell - depth(q), lo, hi, resolution)[1]))
        except InputError:
            pass
    return Surface(v, f, genus)


__all__ = ["Surface", "closing_depth", "cloud_surface"]
