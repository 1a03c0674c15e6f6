"""HOST a reliable vertex → node map: every surface vertex sees its node (seed §3.3.1).

A skeleton is *reliable* (Cornea et al. 2007) when every surface point is visible from the
skeleton: the straight segment from the point to its skeleton location stays inside the model.
Skeleton texture mapping projects each vertex onto its node along that segment, so a vertex
whose segment leaves the model gets a wrong texel. The contraction's map does not guarantee it:
a vertex of a concave crease, or of a part whose nodes were grouped, may be mapped to a node
behind a wall. :func:`visible_nodes` keeps every visible assignment and moves each other vertex
to the nearest node it sees.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import constants as C
from .quality import segments_inside

__all__ = ["visible_nodes"]


def visible_nodes(tree, points: np.ndarray, nodes: np.ndarray, vertex_node: np.ndarray,
                  candidates: int = C.VISIBLE_CANDIDATES) -> tuple[np.ndarray, dict]:
    """Re-map the vertices that do not see their node to the nearest node they see.

    Parameters
    ----------
    tree : bvh.FaceTree
        Of the closed mesh.
    points : (N, 3) float
        Surface vertices, in the units of ``nodes``.
    nodes : (K, 3) float
    vertex_node : (N,) int
    candidates : int
        Nearest nodes tried per hidden vertex, nearest first.

    Returns
    -------
    vertex_node : (N,) int64
        A vertex keeps its node when it sees it, else takes the nearest of its ``candidates``
        nearest nodes that it sees, else keeps its node.
    info : dict
        ``reliability_before`` and ``reliability`` (fractions of vertices that see their node)
        and ``remapped`` (how many vertices changed node).
    """
    vertex_node = np.asarray(vertex_node, dtype=np.int64).copy()
    seen = segments_inside(tree, points, nodes[vertex_node])
    before = float(np.mean(seen)) if len(seen) else 1.0
    hidden = np.flatnonzero(~seen)
    k = min(candidates, len(nodes))
    if len(hidden) and k:
        _, near = cKDTree(nodes).query(points[hidden], k)
        near = near.reshape(len(hidden), k)
        ok = segments_inside(tree, np.repeat(points[hidden], k, axis=0),
                             nodes[near.ravel()]).reshape(len(hidden), k)
        found = ok.any(axis=1)
        vertex_node[hidden[found]] = near[found, np.argmax(ok[found], axis=1)]
        seen[hidden[found]] = True
    info = {"reliability_before": before, "reliability": float(np.mean(seen)) if len(seen)
            else 1.0, "remapped": int(len(hidden) and found.sum())}
    return vertex_node, info
