"""HOST the whole extraction: load → contract → connectivity surgery → embedding refinement →
merge and prune → Skeleton (seed §3.1), with timings per stage and progress on stderr.
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import jax
import numpy as np
from scipy.spatial import cKDTree

from . import constants as C
from .bvh import FaceTree
from .contraction import REASONS, ContractionParams, contract
from .curve import (
    centre_in_sections,
    collapse_small_loops,
    contain,
    cut_redundant_loops,
    densify,
    merge_close,
    prune_twigs,
    recentre,
    segment_skeleton,
    unfold,
)
from .limbs import grow_limbs
from .meshgraph import MeshGraph, canonical, from_read, load, vertex_areas, vertex_normals
from .quality import euler_genus
from .reconstruct import cloud_surface
from .sdf import graph_sdf
from .sheet import absorbed_nodes, sheet_complex, sheet_nodes, sheet_vertices
from .simplify import collapse, refine_embedding
from .skeleton import Skeleton
from .visibility import visible_nodes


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


def _compact(nodes, edges, vertex_node, used):
    """Keep the nodes marked ``used`` (K,), and the edges between them; returns
    (nodes, edges, vertex_node, used)."""
    new = np.cumsum(used) - 1
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    e = e[used[e].all(axis=1)]
    return nodes[used], new[e], new[vertex_node], used


def _sheet_split(graph: MeshGraph, contracted: np.ndarray):
    """Interior sheet vertices (n,) and sheet faces (F,) of a contracted graph."""
    f = graph.faces
    on_sheet = sheet_vertices(contracted, -graph.inward_normals(), f)
    sheet_face = on_sheet[f].all(axis=1)
    in_curve = np.zeros(graph.n, bool)
    in_curve[f[~sheet_face].ravel()] = True
    interior = on_sheet & ~in_curve
    if not interior.any() or sheet_face.all():
        interior[:], sheet_face[:] = False, False
    return interior, sheet_face


def _mean_edge(graph: MeshGraph) -> float:
    """Mean edge length of the graph's triangles, in the normalised frame."""
    v, f = graph.positions, graph.faces
    return float(np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2).mean())


class Solid(NamedTuple):
    """A closed surface bounding the model, in the input's units: its face tree, vertices (n, 3),
    unit inward vertex normals (n, 3), the genus the skeleton's loops are trimmed to (None: not
    trimmed) and its triangles (F, 3)."""

    tree: FaceTree
    vertices: np.ndarray
    inward: np.ndarray
    genus: int | None
    faces: np.ndarray


def _solid(graph: MeshGraph, info: dict) -> Solid | None:
    """The solid the centring and containment trust (:class:`Solid`), or None (what was learnt
    on the way goes into ``info``); the genus, that of the closed surface of
    :func:`jaxskel.reconstruct.cloud_surface`, only for a noisy (smoothed) cloud, whose
    skeleton's loops the containment then trims to it.

    A closed mesh bounds its solid. A cloud's global triangulation D is oriented by the cloud's
    normals, so its winding number has an inside too, but only where D closes around the
    shape: the test is trusted when, for at least ``CLOUD_SOLID_AGREEMENT`` of the points, half
    a mean edge inwards along the normal is inside and half an edge outwards is outside
    (clean scans of the generated figures: 1.000; 1% noise: 0.68-0.86 as scanned, 0.83-1.00
    once smoothed by :func:`jaxskel.cloud.project_to_planes`; the laser-scanned tree branch
    0.64). Where it is not, the solid is the closed surface of
    :func:`jaxskel.reconstruct.cloud_surface`, when that fits the cloud. Departure from the
    seed, which has no containment step.
    """
    if graph.report.get("closed"):
        # A closed surface knows its genus exactly: a loop beyond it is the surgery's (a coarse
        # graph of a body that did not contract, libigl's 3holes: 4 loops for 3 holes).
        return Solid(graph.face_tree(), graph.vertices, graph.inward_normals(),
                     euler_genus(graph.faces), graph.faces)
    if not graph.report.get("cloud") or len(graph.faces) == 0:
        return None
    tree = graph.face_tree()
    step = 0.5 * _mean_edge(graph) * graph.scale
    v, inward = graph.vertices, graph.inward_normals()
    agree = float(np.mean(tree.inside(v + step * inward) & ~tree.inside(v - step * inward)))
    info["cloud_solid_agreement"] = agree
    trusted = agree >= C.CLOUD_SOLID_AGREEMENT
    if trusted and not graph.report.get("smoothing_steps"):
        return Solid(tree, v, inward, None, graph.faces)
    # A noisy scan's D can pass the test and still bridge a gap with a loop that the shape
    # does not have (a quadruped's legs joined: 1 of 39 noisy scans): its closing's genus
    # bounds the loops there too.
    surface = cloud_surface(graph.positions @ graph.axes, graph.faces)
    genus = None if surface is None else surface.genus
    if genus is not None:
        info["cloud_surface_genus"] = genus
    if trusted:
        return Solid(tree, v, inward, genus, graph.faces)
    info["cloud_surface"] = surface is not None
    if surface is None:
        return None
    sv, sf = graph.to_input_units(surface.vertices @ graph.axes.T), surface.faces
    return Solid(FaceTree(sv, sf), sv, -vertex_normals(sv, sf), genus, sf)


class GraphWork(NamedTuple):
    """The skeleton stage's work on the graph alone, before any contracted position is known
    (:func:`graph_work`): the solid of :func:`_solid` with its diagnostics, and the original
    positions and face tree of the solid-aware surgery (None for a surface without handles)."""

    solid: tuple | None
    solid_info: dict
    surgery: tuple | None


def graph_work(graph: MeshGraph) -> GraphWork:
    """Host: the part of :func:`skeleton_from_contraction` that reads the graph only (face
    trees, inward normals, a cloud's solid and closing). :func:`jaxskel.skeletonize` builds it
    in a second thread while the contraction runs."""
    info: dict = {}
    solid = _solid(graph, info)
    surgery = (_surgery_solid(graph) if graph.report.get("closed") and _has_handles(graph)
               else None)
    return GraphWork(solid, info, surgery)


def _has_handles(graph: MeshGraph) -> bool:
    """Whether a closed graph's surface has genus above 0."""
    return euler_genus(graph.faces) > 0


def _surgery_solid(graph: MeshGraph) -> tuple[np.ndarray, FaceTree]:
    """The original positions and the face tree the solid-aware surgery asks, both in the
    model's principal frame, so that a model and its rigid motion get the same tree and the same
    far-field approximations of the winding number."""
    v = graph.positions @ graph.axes
    return v, FaceTree(v, graph.faces)


def _spreads(contracted: np.ndarray, node_of: np.ndarray, k: int) -> np.ndarray:
    """(k, 3) RMS spread of each node's contracted vertices along the principal directions of
    their covariance, largest first, in the units of ``contracted``. A node of a contracted
    tube covers a stretch of curve, so its vertices spread along it (the first) however well
    the tube contracted; a part that contracted into a sheet spreads in two directions, one
    that did not contract at all in three."""
    count = np.maximum(np.bincount(node_of, minlength=k), 1).astype(np.float64)
    mean = np.stack([np.bincount(node_of, weights=contracted[:, a], minlength=k)
                     for a in range(3)], axis=1) / count[:, None]
    d = contracted - mean[node_of]
    cov = np.stack([np.bincount(node_of, weights=d[:, a] * d[:, b], minlength=k)
                    for a in range(3) for b in range(3)], axis=1).reshape(k, 3, 3)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(cov / count[:, None, None])[:, ::-1], 0.0))


def _cross_spread(contracted: np.ndarray, node_of: np.ndarray, k: int) -> np.ndarray:
    """(k,) RMS spread of each node's contracted vertices *across* the curve (the middle of
    :func:`_spreads`)."""
    return _spreads(contracted, node_of, k)[:, 1]


def uncontracted(graph: MeshGraph, contracted: np.ndarray, skel: Skeleton) -> dict:
    """Which parts of the surface the contraction did not bring down to a curve, and how.

    A node's vertices, in contracted space, spread across the curve (the second and third
    spreads of :func:`_spreads`) by less than ``UNCONTRACTED_SPREAD`` of the node's radius on a
    part that contracted; a part that flattened into a sheet (a wide body, a plate) spreads
    in two directions, one that stayed a blob in three.

    Parameters
    ----------
    graph : MeshGraph
    contracted : (n, 3)
        Contracted graph positions, in the normalised frame.
    skel : Skeleton
        The skeleton over the graph's input vertices, in the input's units.

    Returns
    -------
    dict
        ``share`` (area share of the surface on nodes that did not contract), ``sheet`` and
        ``blob`` (the parts of it that flattened into a sheet, and that stayed solid), and
        ``nodes`` (their indices, ascending).
    """
    k = len(skel.nodes)
    out = {"share": 0.0, "sheet": 0.0, "blob": 0.0, "nodes": []}
    if k == 0 or len(skel.vertex_node) != len(graph.vertex_of_input):
        return out
    node_of = np.full(graph.n, -1, dtype=np.int64)
    node_of[graph.vertex_of_input] = skel.vertex_node
    has = node_of >= 0
    spread = _spreads(contracted[has], node_of[has], k) * graph.scale
    limit = C.UNCONTRACTED_SPREAD * np.maximum(skel.radii, 1e-300)
    sheet = (spread[:, 1] > limit) & (spread[:, 2] <= limit)
    blob = spread[:, 2] > limit
    area = vertex_areas(graph.positions, graph.faces)
    if area.sum() <= 0:
        area = np.ones(graph.n)
    node_area = np.bincount(node_of[has], weights=area[has], minlength=k) / area[has].sum()
    out.update(share=float(node_area[sheet | blob].sum()), sheet=float(node_area[sheet].sum()),
               blob=float(node_area[blob].sum()),
               nodes=[int(i) for i in np.flatnonzero(sheet | blob)])
    return out


def _curve_skeleton(graph: MeshGraph, contracted, col, excluded, interior, sdf, ggt, gmt, info,
                    work: GraphWork):
    """Refinement, grouping, merging, pruning, centring and containment of the surgery's graph,
    over the input vertices that are not ``excluded``, in the solid of ``work``; nodes made only
    of ``interior`` sheet vertices (graph vertices) are dropped. (Nodes of a point path's surface
    samples have no input vertex and stay.) The result has no vertex coordinates along its
    segments yet: :func:`skeleton_from_contraction` computes them once, over every input
    vertex."""
    nodes = refine_embedding(col.node_of_vertex, col.nodes, contracted, graph.positions)
    nodes_in = graph.to_input_units(nodes)
    vertex_node = col.node_of_vertex[graph.vertex_of_input][~excluded]
    points = graph.input_vertices[~excluded]
    used = np.bincount(col.node_of_vertex[~interior], minlength=len(col.nodes)) > 0
    nodes_in, edges, vertex_node, kept = _compact(nodes_in, col.edges, vertex_node, used)
    base = Skeleton.from_graph(nodes_in, edges, vertex_node, points, coordinates=False)
    limit = None
    if sdf is not None:
        # Seed eq. 8, as half-edge collapses between adjacent nodes. Departures: the seed adds
        # the condition to its surgery's collapses; here the surgery runs unchanged and the
        # grouping merges adjacent nodes of its result, never across a triangle of nodes (a
        # loop) and never a leaf into a junction (a limb). And only nodes that did not contract
        # group: those whose vertices still spread, in contracted space, across the curve over
        # more than GROUP_SPREAD · SDF/2. The seed's aim is that "contracted parts remain
        # unchanged"; grouping every node within ggt · diag coarsens well-contracted skeletons
        # and took the torus's median centredness from 0.006 to 0.017, and so did counting the
        # spread along the curve, which every node of a contracted tube has.
        k = len(base.nodes)
        per_vertex = np.asarray(sdf, dtype=np.float64)[graph.vertex_of_input][~excluded]
        cnt = np.bincount(base.vertex_node, minlength=k)
        node_sdf = np.bincount(base.vertex_node, weights=per_vertex, minlength=k) / \
            np.maximum(cnt, 1)
        node_sdf[cnt == 0] = np.median(per_vertex)
        spread = _cross_spread(contracted, col.node_of_vertex, len(col.nodes))[kept]
        loose = spread * graph.scale > C.GROUP_SPREAD * node_sdf / 2.0
        limit = np.maximum(np.where(loose, ggt * graph.diagonal + gmt * node_sdf / 2.0, 0.0),
                           C.MERGE_RELATIVE * base.radii)
        info["loose_nodes"] = int(loose.sum())
    nodes_in, edges, vertex_node, radii = merge_close(base.nodes, base.edges, base.vertex_node,
                                                      base.radii, limit=limit,
                                                      keep_limbs=limit is not None,
                                                      half_edge=limit is not None)
    if sdf is not None:
        info["grouped_nodes"] = len(base.nodes) - len(nodes_in)
    nodes_in, edges, vertex_node, radii = prune_twigs(nodes_in, edges, vertex_node, radii)
    info["nodes"] = len(nodes_in)
    skel = Skeleton.from_graph(nodes_in, edges, vertex_node, points, coordinates=False)
    skel = densify(skel, points)
    # Surface area per input vertex (a third of its faces'), so slab centroids are those of the
    # surface rather than of the sampling.
    area = vertex_areas(graph.positions, graph.faces)
    centred = recentre(skel, points, weights=area[graph.vertex_of_input[~excluded]],
                       smoothing=0.5)
    solid = work.solid
    info.update(work.solid_info)
    if solid is not None:
        tree, solid_vertices, solid_inward, loops, solid_faces = solid
        # Keep a centred node only where it stays inside the model.
        ok = tree.inside(centred.nodes)
        moved = ok | ~tree.inside(skel.nodes)
        nodes = np.where(moved[:, None], centred.nodes, skel.nodes)
        centred = Skeleton.from_graph(nodes, skel.edges, skel.vertex_node, points, root=skel.root,
                                      coordinates=False)
        info["recentred_nodes"] = int(moved.sum())
        centred, grown = grow_limbs(centred, points, solid_vertices, solid_faces, solid_inward,
                                    tree)
        info.update(grown)
        centred, info["section_centred_nodes"] = centre_in_sections(centred, tree, points,
                                                                     axes=graph.axes)
        # A loop too small to go round a hole goes whatever the genus, so on a cloud without a
        # closing's genus (a clean scan) too: the surgery of a clean torus's third draw left
        # two chains side by side between junctions 0.46 apart, of radii 0.25 and 0.29.
        small = 0 if loops is None and graph.report.get("cloud") else loops
        if small is not None and centred.cycle_rank > small:
            before = centred.cycle_rank
            n, e, vn, _ = collapse_small_loops(centred.nodes, centred.edges, centred.vertex_node,
                                               centred.radii, small)
            centred = Skeleton.from_graph(n, e, vn, points, coordinates=False)
            info["collapsed_loops"] = before - centred.cycle_rank
        centred, contained = contain(centred, points, solid_vertices, solid_inward, tree,
                                     C.CONTAIN_SPACING * graph.diagonal, loops=loops)
        info.update(contained)
        if loops is not None and centred.cycle_rank > loops and (
                graph.report.get("smoothing_steps") or graph.report.get("closed")):
            # Loops beyond the solid's genus that stay inside it (side by side branches of a
            # noisy palm's sheet): the most redundant chains go. On closed meshes, whose genus
            # is exact, and on noisy scans; not on clean ones: the closing of a clean sampling
            # can fill real holes narrower than its band (featuretype.STL, genus 9: the
            # closing's genus 3, and this cut took its skeleton from 11 loops to 3).
            (n, e, vn, _), info["cut_chains"] = cut_redundant_loops(
                centred.nodes, centred.edges, centred.vertex_node, centred.radii, loops)
            centred = Skeleton.from_graph(n, e, vn, points, coordinates=False)
    centred, info["unfolded_nodes"] = unfold(centred, points,
                                             solid[0] if solid is not None else None)
    return centred


def skeleton_from_contraction(graph: MeshGraph, contracted: np.ndarray, *, sdf=None,
                              ggt: float = 0.05, gmt: float = 1.25,
                              sheets: bool = False, work: GraphWork | None = None
                              ) -> tuple[Skeleton, dict]:
    """Connectivity surgery on a contracted graph, then refinement, merging and pruning.

    Parameters
    ----------
    graph : MeshGraph
    contracted : (n, 3) float
        Contracted positions in the graph's normalised frame.
    sdf : (n,) float, optional
        Shape diameter per graph vertex (input units). With it, adjacent nodes closer than the
        local grouping distance ``ggt · diag + gmt · SDF/2`` are merged (seed eq. 8), where a
        node's SDF is the mean over its vertices.
    ggt, gmt : float
        Global grouping tolerance (fraction of the bounding-box diagonal) and SDF multiplier.
    sheets : bool
        Keep the parts that contracted into two-sided sheets as triangles
        (:mod:`jaxskel.sheet`): their faces are left out of the surgery, their vertices are
        clustered into sheet nodes, and ``Skeleton.faces`` holds the sheet's triangles.
    work : GraphWork, optional
        :func:`graph_work` of ``graph``, when it was built beforehand.

    Returns
    -------
    skeleton : Skeleton
        In the input's units, over the input's vertices.
    info : dict
        Collapse rounds and node counts before and after clean-up.
    """
    contracted = np.asarray(contracted, dtype=np.float64)
    f = graph.faces
    if sheets:
        interior, sheet_face = _sheet_split(graph, contracted)
    else:
        interior, sheet_face = np.zeros(graph.n, bool), np.zeros(len(f), bool)
    work = graph_work(graph) if work is None else work
    solid = {}
    if work.surgery is not None:
        # A closed mesh bounds a solid: only loops that bound a disc inside it may die. (A
        # solid without handles has no loop to keep, and its surgery is Au et al.'s.)
        original, tree = work.surgery
        solid = dict(original=original, solid=tree)
    col = collapse(contracted, f[~sheet_face], **solid)
    info = {"collapse_rounds": int(col.rounds), "nodes_collapsed": len(col.nodes),
            "collapse_removed": int(col.removed), "collapse_opened": int(col.opened)}
    if interior.any():
        # Curve nodes whose vertices contracted onto the sheet (its rim, where the two sides of
        # the wall meet) join it; left to the surgery, the rim's open strip of faces would
        # collapse into a tangle of loops along the sheet's edge.
        absorbed = absorbed_nodes(contracted, col.node_of_vertex, interior, C.SHEET_CELL)
        interior |= absorbed[col.node_of_vertex]
        sheet_face |= interior[f].any(axis=1)
    outliers = graph.outliers if graph.outliers is not None and graph.outliers.any() else None
    # Input vertices that do not shape the curve skeleton: a cloud's outliers (mapped to their
    # nearest inlier's node at the end), and the vertices of a sheet.
    sheet_input = interior[graph.vertex_of_input]
    excluded = sheet_input if outliers is None else (outliers | sheet_input)
    if excluded.all():
        curve = Skeleton(np.zeros((0, 3)), np.zeros((0, 2), np.int64), np.zeros(0, np.int64),
                         np.zeros(0))
        info["nodes"] = 0
    else:
        curve = _curve_skeleton(graph, contracted, col, excluded, interior, sdf, ggt, gmt, info,
                                work)
    full = np.empty(len(excluded), dtype=np.int64)
    full[~excluded] = curve.vertex_node
    if outliers is not None:
        # Each outlier takes the node of its nearest inlier.
        inl = ~excluded
        full[outliers] = curve.vertex_node[cKDTree(graph.input_vertices[inl]).query(
            graph.input_vertices[outliers])[1]]
    if not interior.any():
        return curve.with_vertex_map(full, graph.input_vertices), info
    # The sheet: its vertices' clusters become nodes after the curve nodes; its faces, mapped
    # onto the nodes, become the skeleton's triangles and join the sheet to the curves.
    sheet_of, sheet_pts = sheet_nodes(contracted, f, interior, C.SHEET_CELL)
    k = len(curve.nodes)
    full[sheet_input] = k + sheet_of[graph.vertex_of_input[sheet_input]]
    node_of_graph = np.empty(graph.n, dtype=np.int64)
    node_of_graph[graph.vertex_of_input] = full
    triangles, sheet_edges = sheet_complex(f, node_of_graph, sheet_face)
    nodes = np.concatenate([curve.nodes, graph.to_input_units(sheet_pts)])
    edges = np.concatenate([curve.edges, sheet_edges])
    skel = Skeleton.from_graph(nodes, edges, full, graph.input_vertices, faces=triangles)
    info.update(sheet_nodes=len(sheet_pts), sheet_triangles=len(triangles),
                sheet_vertices=int(interior.sum()))
    return skel, info


def _describe(graph: MeshGraph, say: Progress) -> None:
    coarse = (f" (decimated from {graph.report['decimated_from']})"
              if "decimated_from" in graph.report else "")
    if graph.report.get("cloud"):
        say(f"cloud: {graph.n} points (k = {graph.report['k']}, {graph.report['normals']} "
            f"normals), {len(graph.faces)} local Delaunay triangles, "
            f"{graph.report['components']} component(s)")
    else:
        say(f"graph: {graph.n} vertices{coarse}, {len(graph.faces)} faces, "
            f"{graph.report['components']} component(s), {graph.report['bridges']} bridge(s)")


def _shape_diameter(graph: MeshGraph, p: ContractionParams, say: Progress, timings: dict,
                    unit: float = 1.0):
    """The graph's SDF when an extension needs it, else None (reported × ``unit``: the input's
    units for a canonical twin)."""
    if not p.uses_sdf:
        return None
    t = time.perf_counter()
    sdf = graph_sdf(graph)
    timings["sdf"] = time.perf_counter() - t
    say(f"shape diameter: median {float(np.median(sdf)) * unit:.3g}, range "
        f"{float(sdf.min()) * unit:.3g}–{float(sdf.max()) * unit:.3g} ({timings['sdf']:.2f} s)")
    return sdf


def skeletonize(source, params: ContractionParams | None = None, *, segments: bool = False,
                quiet: bool = True, bridge: bool = True,
                max_vertices: int | None = C.SKELETON_MAX_VERTICES, points="auto",
                k: int | None = None, reliable: bool | None = None) -> Skeleton:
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
    reliable : bool, optional
        On closed meshes, re-map every vertex that does not see its node along a segment inside
        the mesh to the nearest node it sees (:func:`jaxskel.visibility.visible_nodes`; seed
        §3.3.1), and report ``diagnostics["reliability_before"]`` and ``["reliability"]``. By
        default on when an SDF extension is on.

    Returns
    -------
    Skeleton
        Coordinates in the input's units; ``vertex_node`` covers every input vertex.

    Notes
    -----
    The work runs on the graph's canonical twin (:func:`jaxskel.meshgraph.canonical`), whose
    coordinates are the same bits for every rigid placement and choice of units, so a moved or
    rescaled input gives the same skeleton, moved or rescaled (except where two principal
    variances of the model are equal, which leaves its frame to the placement).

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
    # Everything from here on runs in the model's own frame, on coordinates that are the same
    # bits for every rigid placement and choice of units; only the result turns back.
    graph, frame = canonical(graph)
    timings["load"] = time.perf_counter() - t0
    _describe(graph, say)
    sdf = _shape_diameter(graph, p, say, timings, frame.scale)

    # Departure from a sequential pipeline, for speed: the graph's own share of the skeleton
    # stage (face trees, normals, a cloud's solid and closing) runs in a second thread while
    # the compiled contraction runs, which on a 2-core CPU leaves about one core idle at 10k
    # vertices.
    with ThreadPoolExecutor(max_workers=1) as pool:
        work = pool.submit(graph_work, graph)
        t = time.perf_counter()
        result = contract(graph, p, sdf=sdf)
        jax.block_until_ready(result.normalised)
        timings["contract"] = time.perf_counter() - t
        return _finish(graph, result, sdf, p, segments, reliable, say, timings, t0,
                       work).in_frame(frame)


def _finish(graph: MeshGraph, result, sdf, p: ContractionParams, segments: bool, reliable,
            say: Progress, timings: dict, t0: float, work: Future) -> Skeleton:
    """From a finished contraction of ``graph`` to the Skeleton with its diagnostics; ``work``
    is the :func:`graph_work` of ``graph``, started before the contraction (see
    :func:`skeletonize`)."""
    contracted = np.asarray(result.normalised)
    hist = jax.tree_util.tree_map(np.asarray, result.history)
    active = np.asarray(hist.active)
    for i in np.flatnonzero(active):
        say(f"contraction {i + 1}: area ratio {float(hist.area_ratio[i]):.3g}, volume ratio "
            f"{float(hist.volume_ratio[i]):.3g}, CG {int(hist.cg_iterations[i])} iterations, "
            f"residual {float(hist.cg_residual[i]):.2g}")
    say(f"contraction stopped: {result.reason_name} after {int(result.iterations)} iterations "
        f"({timings['contract']:.2f} s)")

    t = time.perf_counter()
    skel, info = skeleton_from_contraction(graph, contracted,
                                           sdf=sdf if p.sdf_grouping else None,
                                           ggt=p.ggt, gmt=p.gmt, sheets=p.centring,
                                           work=work.result())
    timings["skeleton"] = time.perf_counter() - t
    if segments:
        t = time.perf_counter()
        skel = segment_skeleton(skel, graph.input_vertices,
                                inside=graph.face_tree().inside
                                if graph.report.get("closed") else None)
        timings["segments"] = time.perf_counter() - t
    if (p.uses_sdf if reliable is None else reliable) and graph.report.get("closed"):
        t = time.perf_counter()
        vertex_node, seen = visible_nodes(graph.face_tree(), graph.input_vertices, skel.nodes,
                                          skel.vertex_node)
        skel = Skeleton.from_graph(skel.nodes, skel.edges, vertex_node, graph.input_vertices,
                                   faces=skel.faces, root=skel.root)
        info.update(seen)
        timings["reliable"] = time.perf_counter() - t
        say(f"reliability: {seen['reliability_before']:.4f} of the vertices saw their node, "
            f"{seen['reliability']:.4f} after re-mapping {seen['remapped']}")
    if len(skel.faces):
        say(f"sheets: {len(skel.faces)} triangles over {info.get('sheet_nodes', 0)} nodes")
    loose = uncontracted(graph, contracted, skel)
    info["uncontracted"] = loose
    if loose["share"] > 0:
        say(f"not contracted to a curve: {loose['share']:.1%} of the surface ({loose['sheet']:.1%} "
            f"flattened into sheets, {loose['blob']:.1%} still solid), around "
            f"{len(loose['nodes'])} nodes (diagnostics['uncontracted'])")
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


def skeletonize_batch(sources, params: ContractionParams | None = None, *,
                      segments: bool = False, quiet: bool = True, bridge: bool = True,
                      max_vertices: int | None = C.SKELETON_MAX_VERTICES, points="auto",
                      k: int | None = None, reliable: bool | None = None,
                      devices="auto") -> list[Skeleton]:
    """Skeletons of several scans, contracted together by :func:`jaxskel.contract_batch`.

    Scans that are one mesh in several poses (the same faces and vertex count, each a closed
    manifold) share one graph: its neighbourhoods, multigrid hierarchy and, when decimated,
    its decimation (each pose moves the graph through :meth:`MeshGraph.posed`). Any other
    scans (point clouds, meshes with different connectivity) are loaded one by one and padded
    to a common size. Connectivity surgery then runs per scan on the host. As in
    :func:`skeletonize`, every scan runs on its canonical twin, so a scan moved or rescaled
    gives the same skeleton, moved or rescaled, node for node.

    Parameters
    ----------
    sources : sequence
        Anything :func:`jaxskel.load` reads, one per scan.
    params, segments, quiet, bridge, max_vertices, points, k, reliable
        As for :func:`jaxskel.skeletonize`.
    devices : sequence of jax.Device, "all", "auto" or None
        Split the batch over devices (see :func:`jaxskel.contract_batch`; by default over
        every device JAX shows).

    Returns
    -------
    list of Skeleton
        One per scan, in order; ``vertex_node`` covers each scan's input vertices, and
        ``diagnostics["batch"]`` says how the batch was formed.
    """
    from .contraction import batch_devices, contract_scans
    from .errors import InputError
    from .io import read

    say = Progress(quiet)
    p = ContractionParams() if params is None else params
    sources = list(sources)
    if not sources:
        raise InputError("jaxskel.skeletonize_batch: no scans given.")
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    load_kw = dict(bridge=bridge, max_vertices=max_vertices, points=points, k=k)
    items = [s if isinstance(s, MeshGraph) else read(s, "jaxskel.skeletonize_batch")
             for s in sources]
    meshes = [it for it in items if isinstance(it, tuple) and it[0] == "mesh"]
    graph = None
    if len(meshes) == len(items) and all(
            m[1].shape == meshes[0][1].shape and np.array_equal(m[2], meshes[0][2])
            for m in meshes):
        graph = from_read(meshes[0], **load_kw)
        if graph.report.get("cloud"):
            graph = None  # not a closed manifold: the point path has no shared neighbourhoods
    if graph is not None:
        scans = [graph.posed(m[1]) for m in meshes]
        kind = "poses"
    else:
        # Each from what was read of it (a cloud file's own normals come with it).
        scans = [it if isinstance(it, MeshGraph) else from_read(it, **load_kw) for it in items]
        kind = "scans"
    # As in skeletonize, each scan runs in its model's own frame, on its canonical twin (a
    # pose's twin keeps the shared connectivity), so that a moved or rescaled scan gives the
    # same skeleton, moved or rescaled, whatever the other scans of the batch.
    scans, frames = zip(*(canonical(g) for g in scans), strict=True)
    timings["load"] = time.perf_counter() - t0
    say(f"batch of {len(scans)} {kind}" + (" sharing one graph" if kind == "poses" else ""))
    for g in scans[:1] if kind == "poses" else scans:
        _describe(g, say)
    sdfs = [_shape_diameter(g, p, say, timings, f.scale)
            for g, f in zip(scans, frames, strict=True)] if p.uses_sdf else None

    devs = batch_devices(devices, len(scans))
    n_devices = 1 if devs is None else len(devs)
    with ThreadPoolExecutor(max_workers=1) as pool:
        # As in skeletonize: each scan's graph work runs while the batch contracts.
        works = [pool.submit(graph_work, g) for g in scans]
        t = time.perf_counter()
        results = contract_scans(scans, p, shared=kind == "poses", sdf=sdfs, devices=devs)
        if kind == "poses":
            results = [jax.tree_util.tree_map(lambda a, b=b: a[b], results)
                       for b in range(len(scans))]
        jax.block_until_ready([r.normalised for r in results])
        timings["contract"] = time.perf_counter() - t
        say(f"batch contracted in {timings['contract']:.2f} s on {n_devices} device(s)")
        out = []
        for b, (g, r) in enumerate(zip(scans, results, strict=True)):
            own = dict(timings, contract=timings["contract"] / len(scans))
            # Each scan's total: its share of the batch's loading and contraction, plus its own
            # surgery.
            share = (timings["load"] + timings["contract"]) / len(scans)
            skel = _finish(g, r, None if sdfs is None else sdfs[b], p, segments, reliable, say,
                           own, time.perf_counter() - share, works[b]).in_frame(frames[b])
            out.append(skel.with_(diagnostics={**skel.diagnostics, "batch": {
                "kind": kind, "size": len(scans), "index": b, "devices": n_devices,
                "contract_seconds": timings["contract"]}}))
    return out
