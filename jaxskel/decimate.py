"""HOST resolution cap: quadric decimation of large meshes before contraction, with the map back.

A curve skeleton does not need a million vertices: its nodes are a few hundred, and the
contraction's cost grows with the vertex count. Meshes above a cap are decimated by quadric
edge collapse (Garland and Heckbert 1997, through the ``fast-simplification`` package, the
optional extra ``jaxskel[large]``) and every input vertex keeps the decimated vertex it was
collapsed into, so ``vertex_node`` still covers the input. CGAL's mean-curvature-flow skeleton
does the same in spirit: it remeshes to a target edge length before the flow.

A decimation that changes the topology (Euler characteristic, closedness) is refused and retried
gentler; if that fails too the mesh is used as it is.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import ContractionWarning
from .io import unique_rows, unique_values

__all__ = ["decimate"]

#: Retries when a decimation breaks the topology (quadric collapse now and then leaves a
#: non-manifold edge): the target vertex count is multiplied by these factors in turn.
RETRY_FACTORS = (1.0, 1.2, 1.5, 2.0)


def _edge_counts(faces: np.ndarray) -> np.ndarray:
    e = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1).astype(np.int64)
    _, count = np.unique(e[:, 0] * (int(e.max()) + 1) + e[:, 1], return_counts=True)
    return count


def _topology(n: int, faces: np.ndarray) -> tuple[int, bool]:
    """Euler characteristic and closedness (every edge in two faces) of a mesh."""
    count = _edge_counts(faces)
    return n - len(count) + len(faces), bool(np.all(count == 2))


def _drop_fins(v2: np.ndarray, f2: np.ndarray, mapping: np.ndarray):
    """Remove every face that occurs more than once (as a vertex set) and the vertices left
    without a face.

    Quadric collapse now and then folds a thin spot into a *fin*: two copies of one triangle
    glued along their edges, whose edges then have four faces and whose tip vertex (valence 2)
    bounds nothing. Dropping both copies gives back a closed manifold of the same genus
    (the subdivided camel decimated to 10k vertices: one fin, Euler characteristic 3 → 2, where
    the retries before went up to 15k vertices). Input vertices that had collapsed into a
    dropped vertex go to the nearest vertex that stays.
    """
    _, inverse, count = unique_rows(np.sort(f2, axis=1), return_inverse=True,
                                    return_counts=True)
    single = count[inverse] == 1
    if single.all():
        return v2, f2, mapping
    f2 = f2[single]
    used = np.zeros(len(v2), bool)
    used[f2.reshape(-1)] = True
    if not used.any():
        return v2, f2, mapping
    new_index = np.cumsum(used) - 1
    if not used.all():
        from scipy.spatial import cKDTree

        lost = np.flatnonzero(~used)
        new_index[lost] = new_index[np.flatnonzero(used)[
            cKDTree(v2[used]).query(v2[lost])[1]]]
    return v2[used], new_index[f2], np.where(mapping >= 0, new_index[mapping], -1)


def decimate(vertices: np.ndarray, faces: np.ndarray, max_vertices: int
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Decimate a mesh to about ``max_vertices`` vertices, keeping its topology.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (F, 3) int64
        Every vertex referenced.
    max_vertices : int

    Returns
    -------
    (vertices (m, 3), faces (G, 3), mapping (n,)) or None
        ``mapping[i]`` is the decimated vertex that input vertex ``i`` was collapsed into.
        None when the package is missing or no decimation kept the topology (a
        ``ContractionWarning`` says which).
    """
    try:
        import fast_simplification
    except ImportError:
        warnings.warn(
            f"jaxskel: the mesh has {len(vertices)} vertices; install the optional extra "
            "`jaxskel[large]` (fast-simplification) to contract a decimated copy of it, which "
            "is much faster. Contracting at full resolution.", ContractionWarning, stacklevel=3)
        return None
    chi, closed = _topology(len(vertices), faces)
    for factor in RETRY_FACTORS:
        target = factor * max_vertices
        if target >= len(vertices):
            return None
        # On a closed triangle mesh F ≈ 2V; aim the face count at twice the vertex target.
        # A mesh just above the cap can have fewer faces than that (10,002 vertices on 19,994
        # faces after cleaning): it is already as small as the target, so it is kept whole.
        count = int(2 * target)
        if count >= len(faces):
            return None
        try:
            v2, f2, collapses = fast_simplification.simplify(
                vertices, faces.astype(np.int32), target_count=count, return_collapses=True)
        except ValueError:  # the simplifier refuses its target: try the next one
            continue
        _, _, mapping = fast_simplification.replay_simplification(
            vertices, faces.astype(np.int32), collapses)
        v2, f2, mapping = _drop_fins(np.asarray(v2, dtype=np.float64),
                                     np.asarray(f2, dtype=np.int64),
                                     np.asarray(mapping, dtype=np.int64))
        ok = (len(f2) > 0 and mapping.min() >= 0 and mapping.max() < len(v2)
              and len(unique_values(f2)) == len(v2))
        if ok:
            chi2, closed2 = _topology(len(v2), f2)
            ok = chi2 == chi and (closed2 or not closed)
        if ok:
            # Positions of the decimated vertices: the optimal quadric points. Degenerate
            # triangles are removed later by the graph's own cleaning.
            return v2, f2, mapping
    warnings.warn(
        f"jaxskel: no decimation of the {len(vertices)}-vertex mesh reached its target and kept "
        "its topology; contracting at full resolution.", ContractionWarning, stacklevel=3)
    return None
