"""HOST completion of a curve skeleton: branches into the parts of the surface it left uncovered.

Laplacian contraction shortens a limb along its length while it thins it: a stubby leg (about
as long as it is wide), an ear or a tail that joins a thick body shrinks into the body before
the body has contracted, and the surgery has no branch left to give it. The surface of such a
limb then lies farther from the skeleton than the limb is thick, which is what the
reference notes' *uncovered* figure measures (:func:`jaxskel.quality.uncovered`). This stage
finds those parts and grows a branch into each one that a branch can cover.

A part is a connected set of mesh vertices whose distance to the skeleton exceeds their inward
thickness (the distance to the first face hit along the inward normal). One whose farthest
vertex lies less than ``LIMB_REACH`` times its median thickness from the skeleton is the end
of a body (a thick plate's rounded end) rather than a limb, and is left. A limb's branch runs from
the skeleton node nearest its tip (the inward midpoints, half their thickness inside, of the
part's vertices farthest from the skeleton) to the tip, straight where that chord stays
inside the model and otherwise along the shortest clear path through the inward midpoints
(:func:`jaxskel.curve.inside_paths`). The branch is kept only when it covers at least
``LIMB_COVER`` of the part's area and the model's section across the branch's outer part is
round, at most ``LIMB_ASPECT`` times as wide as it is thick: a limb is a tube covered by its
axis; a flat part (a palm's rim, a thin ear, the fins of a grooved handle), which no curve
covers, is wide and thin there, and gets no branch.

Departure from Au et al. and the seed, which take the skeleton from the contraction alone.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import constants as C
from .bvh import perpendicular_basis
from .curve import clear_segments, inside_paths
from .meshgraph import vertex_areas
from .quality import inward_thickness, skeleton_distance
from .skeleton import Skeleton

__all__ = ["grow_limbs", "uncovered_parts"]


def uncovered_parts(vertices: np.ndarray, faces: np.ndarray, gap: np.ndarray,
                    thickness: np.ndarray, min_share: float = C.LIMB_MIN_AREA
                    ) -> list[np.ndarray]:
    """The connected parts of the surface that lie farther from the skeleton than they are thick.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (F, 3) int
        A closed triangle mesh.
    gap : (n,) float
        Each vertex's distance to the skeleton.
    thickness : (n,) float
        Each vertex's inward thickness (inf where unknown: never uncovered).
    min_share : float
        Parts with less than this share of the surface area are left out.

    Returns
    -------
    list of (m,) int arrays
        The vertex indices of each part, largest area first (ties: smallest index first).
    """
    out = gap > thickness
    if not out.any():
        return []
    f = faces
    pairs = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    pairs = pairs[out[pairs[:, 0]] & out[pairs[:, 1]]]
    n = len(vertices)
    adj = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    area = vertex_areas(vertices, faces)
    total = max(float(area.sum()), 1e-300)
    idx = np.flatnonzero(out)
    order = np.argsort(label[idx], kind="stable")
    idx = idx[order]
    cuts = np.flatnonzero(np.diff(label[idx])) + 1
    parts = [p for p in np.split(idx, cuts) if area[p].sum() >= min_share * total]
    parts.sort(key=lambda p: (-float(area[p].sum()), int(p.min())))
    return parts


def grow_limbs(skel: Skeleton, points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
               inward: np.ndarray, tree, *, min_share: float = C.LIMB_MIN_AREA,
               cover: float = C.LIMB_COVER, most: int = C.LIMB_MOST
               ) -> tuple[Skeleton, dict]:
    """Grow a branch into each part of a closed surface that the skeleton leaves uncovered.

    Parameters
    ----------
    skel : Skeleton
        A curve skeleton inside the model, in the model's units.
    points : (N, 3)
        The input vertices of ``skel.vertex_node``.
    vertices, faces, inward : (n, 3), (F, 3), (n, 3)
        The closed mesh bounding the model and its unit inward vertex normals.
    tree : :class:`jaxskel.bvh.FaceTree` over that mesh.
    min_share : float
        Smallest part, as a share of the surface area, that gets a branch.
    cover : float
        A branch is kept when it leaves at most ``1 − cover`` of its part's area uncovered (and
        the section around it is round, see the module's notes).
    most : int
        At most this many branches (the largest parts first).

    Returns
    -------
    skeleton : Skeleton
        Without vertex coordinates (``coordinates=False``); an input vertex nearer to a node of
        a grown branch than to its own node is mapped to that node.
    info : dict
        ``uncovered_parts`` (parts found), ``grown_limbs`` (branches kept).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    info = {"uncovered_parts": 0, "grown_limbs": 0}
    if len(skel.nodes) == 0 or len(f) == 0:
        return skel, info
    diagonal = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    spacing = C.LIMB_SPACING * diagonal
    thick = inward_thickness(v, f, tree, inward)
    gap = skeleton_distance(skel.nodes, skel.edges, v, spacing)
    parts = uncovered_parts(v, f, gap, thick, min_share)
    info["uncovered_parts"] = len(parts)
    if not parts:
        return skel, info
    area = vertex_areas(v, f)
    mid = v + inward * (0.5 * np.where(np.isfinite(thick), thick, 0.0))[:, None]
    nodes, edges = skel.nodes.copy(), skel.edges.copy()
    radii = skel.radii.copy()
    branches = []
    kd = None
    todo = np.concatenate(parts[:most])
    for part in parts[:most]:
        finite = thick[part][np.isfinite(thick[part])]
        if len(finite) == 0 or gap[part].max() < C.LIMB_REACH * float(np.median(finite)):
            continue  # the end of a body, not a limb reaching out of it
        # The tip: the inward midpoints of the part's farthest vertices (within TIP_SPREAD of
        # the largest distance), weighted by area and by how far beyond that bound they lie, so
        # that a symmetric limb's tip does not depend on which of its tied vertices comes
        # first, nor move with the rounding of a vertex near the bound.
        w = area[part] * np.maximum(gap[part] - (1.0 - C.LIMB_TIP_SPREAD) * gap[part].max(), 0)
        w = w + 1e-300 * (gap[part] == gap[part].max())
        end = (mid[part] * w[:, None]).sum(axis=0) / w.sum()
        # The anchor: the nearest node from which the chord to the tip stays inside; else the
        # nearest node, with the chord routed through the inward midpoints.
        near = np.argsort(np.linalg.norm(nodes - end, axis=1), kind="stable")[:8]
        clear = clear_segments(tree, nodes[near], np.repeat(end[None], len(near), axis=0))
        if clear.any():
            anchor, path = int(near[np.argmax(clear)]), np.zeros((0, 3))
        else:
            kd = cKDTree(v) if kd is None else kd
            anchor = int(near[0])
            routed = inside_paths(np.concatenate([nodes, end[None]]),
                                  np.array([[anchor, len(nodes)]]), v, inward, tree, kd)[0]
            if routed is None:
                continue
            path = routed
        line = np.concatenate([nodes[anchor][None], path, end[None]])
        # One node per local radius (half the part's median thickness) along the branch.
        step = max(0.5 * float(np.median(finite)), spacing)
        line = _resample(line, step)
        # Only the uncovered vertices can change their verdict: the rest keep their distance.
        new_gap = gap.copy()
        new_gap[todo] = np.minimum(gap[todo], skeleton_distance(line, _chain(len(line)), v[todo],
                                                              spacing))
        covered = float(area[part][new_gap[part] <= thick[part]].sum())
        aspect = _section_aspect(tree, line)
        if covered < cover * float(area[part].sum()) or aspect > C.LIMB_ASPECT:
            continue
        ids = np.concatenate([[anchor], len(nodes) + np.arange(len(line) - 1)])
        nodes = np.concatenate([nodes, line[1:]])
        radii = np.concatenate([radii, np.full(len(line) - 1, step)])
        edges = np.concatenate([edges, np.stack([ids[:-1], ids[1:]], axis=1)])
        gap = new_gap
        branches.append((part, ids[1:]))
    info["grown_limbs"] = len(branches)
    if not branches:
        return skel, info
    # An input vertex goes to the nearest node of a new branch where that is nearer than its
    # own node (a limb's vertices, and those of the body around its root).
    vertex_node = skel.vertex_node.copy()
    grown = np.concatenate([ids for _, ids in branches])
    d_new, j = cKDTree(nodes[grown]).query(points)
    closer = d_new < np.linalg.norm(points - nodes[vertex_node], axis=1)
    vertex_node[closer] = grown[j[closer]]
    return Skeleton.from_graph(nodes, edges, vertex_node, points, coordinates=False), info


def _section_aspect(tree, line: np.ndarray, pairs: int = 4) -> float:
    """How much wider than thick the model is across the outer part of the polyline ``line``
    (from its anchor to its tip): at the points 0.6, 0.75 and 0.9 of the way along it,
    ``pairs`` pairs of opposite rays perpendicular to its chord give the section's widths; the
    median, over the three points, of the largest width over the smallest (inf where a ray
    escapes). A tube's section is round (1 to 2 for an oval); a plate's or a fin's is wide and
    thin. The median, because the first point can still lie in the body the limb joins, whose
    section across the limb is wide, and the last, near a plate's corner, in a section that
    the corner narrows."""
    seg = np.diff(line, axis=0)
    length = np.linalg.norm(seg, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(length)])
    if arc[-1] <= 0:
        return np.inf
    angle = np.pi * np.arange(pairs) / pairs
    ratios = []
    for u in (0.6, 0.75, 0.9):
        s = u * arc[-1]
        i = min(int(np.searchsorted(arc, s, side="right")) - 1, len(seg) - 1)
        x = line[i] + (s - arc[i]) / max(length[i], 1e-300) * seg[i]
        t = (line[-1] - line[0]) / arc[-1]
        t = t / max(float(np.linalg.norm(t)), 1e-300)
        a, b = perpendicular_basis(t[None])
        dirs = np.cos(angle)[:, None] * a + np.sin(angle)[:, None] * b
        both = np.concatenate([dirs, -dirs])
        d = tree.first_hit(np.repeat(x[None], len(both), axis=0), both,
                           np.full(len(both), np.inf))[0]
        width = d[:pairs] + d[pairs:]
        ratios.append(float(width.max() / max(width.min(), 1e-300)) if np.isfinite(width).all()
                      else np.inf)
    return float(np.median(ratios))


def _chain(k: int) -> np.ndarray:
    """(k − 1, 2) edges of a path over k nodes."""
    return np.stack([np.arange(k - 1), np.arange(1, k)], axis=1)


def _resample(line: np.ndarray, step: float) -> np.ndarray:
    """The polyline ``line`` (h, 3) with points at most ``step`` apart: its own points, and
    evenly spaced ones inserted into its longer pieces."""
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:], strict=True):
        parts = int(min(max(np.ceil(np.linalg.norm(b - a) / step), 1), 64))
        u = np.arange(1, parts + 1)[:, None] / parts
        out.append(a + u * (b - a))
    return np.concatenate(out)
