"""HOST the whole extraction: load → contract → connectivity surgery → embedding refinement →
merge and prune → Skeleton (seed §3.1), with timings per stage and progress on stderr.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import jax
import numpy as np
from scipy.spatial import cKDTree

from . import constants as C
from .contraction import REASONS, ContractionParams, contract
from .curve import (
    centre_in_sections,
    contain,
    densify,
    merge_close,
    prune_twigs,
    recentre,
    segment_skeleton,
)
from .meshgraph import MeshGraph, load
from .simplify import collapse, refine_embedding
from .skeleton import Skeleton


@dataclass
class Progress:
    """Writes one line per stage to stderr unless ``quiet``."""

    quiet: bool = False
    stream: object = None

    def __call__(self, message: str) -> None:
        if not self.quiet:
            print(f"[jaxskel] {message}", file=self.stream or sys.stderr, flush=True)  # noqa: T201


def _plain(value):
    """A report value as JSON-ready Python (bools, ints, floats, strings, dicts)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return str(value)


def skeleton_from_contraction(graph: MeshGraph, contracted: np.ndarray) -> tuple[Skeleton, dict]:
    """Connectivity surgery on a contracted graph, then refinement, merging and pruning.

    Parameters
    ----------
    graph : MeshGraph
    contracted : (n, 3) float
        Contracted positions in the graph's normalised frame.

    Returns
    -------
    skeleton : Skeleton
        In the input's units, over the input's vertices.
    info : dict
        Collapse rounds and node counts before and after clean-up.
    """
    contracted = np.asarray(contracted, dtype=np.float64)
    col = collapse(contracted, graph.faces)
    nodes = refine_embedding(col.node_of_vertex, col.nodes, contracted, graph.positions)
    nodes_in = graph.to_input_units(nodes)
    vertex_node = col.node_of_vertex[graph.vertex_of_input]
    points = graph.input_vertices
    outliers = graph.outliers if graph.outliers is not None and graph.outliers.any() else None
    if outliers is not None:  # a cloud's outliers do not shape the skeleton
        vertex_node, points = vertex_node[~outliers], points[~outliers]
    base = Skeleton.from_graph(nodes_in, col.edges, vertex_node, points)
    info = {"collapse_rounds": int(col.rounds), "nodes_collapsed": len(col.nodes)}
    nodes_in, edges, vertex_node, radii = merge_close(base.nodes, base.edges, base.vertex_node,
                                                      base.radii)
    nodes_in, edges, vertex_node, radii = prune_twigs(nodes_in, edges, vertex_node, radii)
    skel = Skeleton.from_graph(nodes_in, edges, vertex_node, points)
    skel = densify(skel, points)
    # Surface area per input vertex (a third of its faces'), so slab centroids are those of the
    # surface rather than of the sampling.
    v, f = graph.positions, graph.faces
    face_area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]),
                                     axis=1)
    area = np.bincount(f.ravel(), weights=np.repeat(face_area / 3.0, 3), minlength=graph.n)
    of_point = graph.vertex_of_input if outliers is None else graph.vertex_of_input[~outliers]
    centred = recentre(skel, points, weights=area[of_point], smoothing=0.5)
    if graph.report.get("closed"):
        tree = graph.face_tree()
        # Keep a centred node only where it stays inside the model.
        ok = tree.inside(centred.nodes)
        moved = ok | ~tree.inside(skel.nodes)
        nodes = np.where(moved[:, None], centred.nodes, skel.nodes)
        centred = Skeleton.from_graph(nodes, skel.edges, skel.vertex_node, points, root=skel.root)
        info["recentred_nodes"] = int(moved.sum())
        centred, info["section_centred_nodes"] = centre_in_sections(centred, tree, points)
        centred, contained = contain(centred, points, graph.vertices, graph.inward_normals(), tree,
                                     C.CONTAIN_SPACING * graph.diagonal)
        info.update(contained)
    info["nodes"] = len(nodes_in)
    if outliers is not None:
        # Each outlier takes the node of its nearest inlier.
        full = np.empty(len(outliers), dtype=centred.vertex_node.dtype)
        full[~outliers] = centred.vertex_node
        full[outliers] = centred.vertex_node[cKDTree(points).query(
            graph.input_vertices[outliers])[1]]
        centred = centred.with_(vertex_node=full)
    return centred, info


def skeletonize(source, params: ContractionParams | None = None, *, segments: bool = False,
                quiet: bool = True, bridge: bool = True,
                max_vertices: int | None = C.SKELETON_MAX_VERTICES, points="auto",
                k: int | None = None) -> Skeleton:
    """Extract the curve skeleton of a triangle mesh.

    Parameters
    ----------
    source : path, trimesh.Trimesh, (vertices (N, 3), faces (F, 3)), point cloud or MeshGraph
        Anything :func:`jaxskel.load` reads: meshes, and point clouds (files, arrays).
    params : ContractionParams, optional
    segments : bool
        Return the low-sampled segment skeleton (nodes at ends, junctions and bends only).
    quiet : bool
        No progress lines on stderr.
    bridge : bool
        Join nearly touching components before contracting.
    max_vertices : int or None
        Contract a decimated copy of meshes with more vertices (``jaxskel[large]``); every
        input vertex is still mapped. None contracts at full resolution. Ignored when
        ``source`` is already a MeshGraph.
    points : "auto", True or False
        Mesh or point path (see :func:`jaxskel.load`): by default, closed manifold meshes take
        the mesh path and everything else the point path.
    k : int, optional
        Neighbours per point on the point path.

    Returns
    -------
    Skeleton
        Coordinates in the input's units; ``vertex_node`` covers every input vertex.

    Examples
    --------
    >>> import jaxskel
    >>> skel = jaxskel.skeletonize(jaxskel.shapes.torus())
    >>> skel.cycle_rank
    1
    """
    say = Progress(quiet)
    p = ContractionParams() if params is None else params
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    graph = load(source, bridge=bridge, max_vertices=max_vertices, points=points, k=k)
    timings["load"] = time.perf_counter() - t0
    coarse = (f" (decimated from {graph.report['decimated_from']})"
              if "decimated_from" in graph.report else "")
    if graph.report.get("cloud"):
        say(f"cloud: {graph.n} points (k = {graph.report['k']}, {graph.report['normals']} "
            f"normals), {len(graph.faces)} local Delaunay triangles, "
            f"{graph.report['components']} component(s)")
    else:
        say(f"graph: {graph.n} vertices{coarse}, {len(graph.faces)} faces, "
            f"{graph.report['components']} component(s), {graph.report['bridges']} bridge(s)")

    t = time.perf_counter()
    result = contract(graph, p)
    contracted = np.asarray(jax.block_until_ready(result.normalised))
    timings["contract"] = time.perf_counter() - t
    hist = result.history
    active = np.asarray(hist.active)
    for i in np.flatnonzero(active):
        say(f"contraction {i + 1}: area ratio {float(hist.area_ratio[i]):.3g}, volume ratio "
            f"{float(hist.volume_ratio[i]):.3g}, CG {int(hist.cg_iterations[i])} iterations, "
            f"residual {float(hist.cg_residual[i]):.2g}")
    say(f"contraction stopped: {result.reason_name} after {int(result.iterations)} iterations "
        f"({timings['contract']:.2f} s)")

    t = time.perf_counter()
    skel, info = skeleton_from_contraction(graph, contracted)
    timings["skeleton"] = time.perf_counter() - t
    if segments:
        t = time.perf_counter()
        skel = segment_skeleton(skel, graph.input_vertices,
                                inside=graph.face_tree().inside
                                if graph.report.get("closed") else None)
        timings["segments"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    say(f"skeleton: {len(skel.nodes)} nodes, {len(skel.edges)} edges, {len(skel.leaves)} leaves, "
        f"cycle rank {skel.cycle_rank} ({timings['total']:.2f} s in all)")
    diagnostics = {
        "contraction_iterations": int(result.iterations),
        "contraction_reason": REASONS[int(result.reason)],
        "area_ratio": [float(a) for a in np.asarray(hist.area_ratio)[active]],
        "volume_ratio": [float(a) for a in np.asarray(hist.volume_ratio)[active]],
        "cg_iterations": [int(a) for a in np.asarray(hist.cg_iterations)[active]],
        "cg_residual": [float(a) for a in np.asarray(hist.cg_residual)[active]],
        "graph": _plain(graph.report),
        **info,
    }
    return skel.with_(params=p.to_dict(), timings=timings, diagnostics=diagnostics)
