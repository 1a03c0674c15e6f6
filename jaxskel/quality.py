"""Skeleton quality figures: topology, inside fraction, centredness, reliability, axis error.

HOST code (numpy/scipy). The definitions follow the project's reference notes ("How skeleton
quality is measured"):

- cycle rank ``E - V + C`` of the skeleton graph, which must equal the genus of a closed mesh;
- leaves (degree 1) and junctions (degree >= 3);
- inside fraction: share of points sampled along the skeleton edges that lie inside the mesh;
- centredness asymmetry ``|d+ - d-| / (d+ + d-)`` of opposite rays cast perpendicular to the
  skeleton at each sample (0 is perfectly centred);
- reliability (seed §3.3.1): share of surface-point-to-node segments that stay inside the mesh;
- uncovered: area share of the surface farther from the skeleton than its own inward thickness
  (a limb without a branch shows here);
- for figures with known axes: distance to the true axis over the local radius, and coverage.

Geometric queries (generalised winding number, first ray hit) run against the bounding-volume
hierarchy of :mod:`jaxskel.bvh`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .bvh import _MAX_PAIRS, _WINDING_BETA, FaceTree, _diagonal, perpendicular_basis
from .errors import InputError
from .io import unique_rows, unique_values

__all__ = [
    "axis_coverage",
    "axis_error",
    "centredness",
    "cycle_rank",
    "euler_genus",
    "fold_count",
    "genus",
    "inside",
    "inside_fraction",
    "inward_thickness",
    "is_closed_manifold",
    "junction_count",
    "leaf_count",
    "median_centredness",
    "ray_mesh_distance",
    "segments_inside",
    "reliability",
    "skeleton_distance",
    "sample_edges",
    "summarize",
    "uncovered",
    "winding_number",
]

# Reliability: segment ends are pulled inwards by this fraction of the mesh diagonal so that the
# face the segment starts on (and a target lying on the surface) does not count as a crossing.
_SEGMENT_NUDGE_RELATIVE = 1e-6
# axis_coverage cuts the true axes into pieces no longer than this fraction of the local radius;
# the coverage is then exact to within one piece per uncovered stretch.
_COVERAGE_PIECE_RELATIVE = 0.05
# Default sample spacing along skeleton edges: 1% of the bounding-box diagonal.
_SPACING_RELATIVE = 0.01
# Guard for divisions by lengths and areas.
_TINY = 1e-300


# --- input checks ----------------------------------------------------------------------------
def _points(name: str, call: str, array) -> np.ndarray:
    out = np.asarray(array, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 3:
        raise InputError(
            f"`{call}({name}=...)` must be an (n, 3) array of coordinates, got shape "
            f"{out.shape}. Pass one point per row."
        )
    if not np.all(np.isfinite(out)):
        raise InputError(f"`{call}({name}=...)` contains inf or NaN; remove or repair them first.")
    return out


def _index_pairs(name: str, call: str, array, n: int) -> np.ndarray:
    out = np.asarray(array)
    if out.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    if out.ndim != 2 or out.shape[1] != 2 or not np.issubdtype(out.dtype, np.integer):
        raise InputError(
            f"`{call}({name}=...)` must be an (E, 2) integer array of node indices, got "
            f"shape {out.shape} and dtype {out.dtype}."
        )
    out = out.astype(np.int64)
    if out.min() < 0 or out.max() >= n:
        raise InputError(
            f"`{call}({name}=...)` refers to node {int(out.max())} or {int(out.min())} but there "
            f"are only {n} nodes. Indices must lie in [0, {n})."
        )
    return out


def _faces(call: str, faces, n_vertices: int | None = None) -> np.ndarray:
    out = np.asarray(faces)
    if out.ndim != 2 or out.shape[1] != 3 or not np.issubdtype(out.dtype, np.integer):
        raise InputError(
            f"`{call}(faces=...)` must be an (F, 3) integer array of triangles, got shape "
            f"{out.shape} and dtype {out.dtype}. Triangulate polygon meshes first."
        )
    out = out.astype(np.int64)
    if len(out) and out.min() < 0:
        raise InputError(f"`{call}(faces=...)` contains negative vertex indices.")
    if n_vertices is not None and len(out) and out.max() >= n_vertices:
        raise InputError(
            f"`{call}(faces=...)` refers to vertex {int(out.max())} but there are only "
            f"{n_vertices} vertices."
        )
    return out


def _mesh(call: str, vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    v = _points("vertices", call, vertices)
    f = _faces(call, faces, len(v))
    if len(f) == 0:
        raise InputError(f"`{call}` needs a mesh with at least one face.")
    return v, f


# --- skeleton graph topology -----------------------------------------------------------------
def _simple_edges(n_nodes: int, edges, call: str) -> np.ndarray:
    """Undirected edges without duplicates and self-loops, each as (min, max)."""
    e = _index_pairs("edges", call, edges, n_nodes)
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0) if len(e) else e


def _degrees(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    return np.bincount(edges.ravel(), minlength=n_nodes)


def cycle_rank(n_nodes: int, edges) -> int:
    """Number of independent cycles ``E - V + C`` of a graph.

    Duplicate edges (in either direction) count once and self-loops are ignored, so the figure is
    that of the simple graph. Isolated nodes are their own components and add nothing.

    Parameters
    ----------
    n_nodes : int
        Number of nodes ``V``.
    edges : (E, 2) int
        Node index pairs.

    Returns
    -------
    int
        The cycle rank (first Betti number); for the skeleton of a closed mesh it should equal
        the mesh's genus.

    Examples
    --------
    >>> cycle_rank(3, [[0, 1], [1, 2], [2, 0]])
    1
    """
    n_nodes = int(n_nodes)
    e = _simple_edges(n_nodes, edges, "cycle_rank")
    if n_nodes == 0:
        return 0
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_nodes, n_nodes)).tocsr()
    n_comp, _ = connected_components(adj, directed=False)
    return int(len(e) - n_nodes + n_comp)


def leaf_count(n_nodes: int, edges) -> int:
    """Number of nodes of degree 1 (after removing duplicate edges and self-loops).

    Parameters
    ----------
    n_nodes : int
        Number of nodes.
    edges : (E, 2) int
        Node index pairs.

    Returns
    -------
    int

    Examples
    --------
    >>> leaf_count(4, [[0, 1], [0, 2], [0, 3]])
    3
    """
    e = _simple_edges(int(n_nodes), edges, "leaf_count")
    return int(np.count_nonzero(_degrees(int(n_nodes), e) == 1))


def junction_count(n_nodes: int, edges) -> int:
    """Number of nodes of degree 3 or more (after removing duplicate edges and self-loops).

    Parameters
    ----------
    n_nodes : int
        Number of nodes.
    edges : (E, 2) int
        Node index pairs.

    Returns
    -------
    int

    Examples
    --------
    >>> junction_count(4, [[0, 1], [0, 2], [0, 3]])
    1
    """
    e = _simple_edges(int(n_nodes), edges, "junction_count")
    return int(np.count_nonzero(_degrees(int(n_nodes), e) >= 3))


def fold_count(nodes, edges) -> int:
    """Number of folds: nodes of degree 2 where the chain turns back, by more than a right angle.

    At a node ``x`` with neighbours ``a`` and ``b`` the chain ``a → x → b`` folds when the
    angle between ``a − x`` and ``b − x`` is acute. A curve skeleton's chains bend with their
    limbs but do not zigzag; a fold is a node pulled off its chain (typically into the section
    of a neighbouring part, where a limb joins a body). The centredness, which measures each
    edge against its own perpendicular section, does not see folds.

    Parameters
    ----------
    nodes : (K, 3) float
        Skeleton node positions.
    edges : (E, 2) int
        Skeleton edges (duplicates and self-loops are ignored).

    Returns
    -------
    int

    Examples
    --------
    >>> fold_count([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1], [1, 2]])
    0
    >>> fold_count([[0, 0, 0], [1, 0, 0], [0.2, 0.5, 0]], [[0, 1], [1, 2]])
    1
    """
    x = _points("nodes", "fold_count", nodes)
    e = _simple_edges(len(x), edges, "fold_count")
    mid = np.flatnonzero(_degrees(len(x), e) == 2)
    if len(mid) == 0:
        return 0
    half = np.concatenate([e, e[:, ::-1]])
    half = half[np.argsort(half[:, 0], kind="stable")]
    first = np.searchsorted(half[:, 0], mid)
    a, b = half[first, 1], half[first + 1, 1]
    return int(np.count_nonzero(np.einsum("kd,kd->k", x[a] - x[mid], x[b] - x[mid]) > 0.0))


# --- mesh topology ---------------------------------------------------------------------------
def is_closed_manifold(faces) -> bool:
    """Whether a triangle mesh is closed, consistently oriented and 2-manifold.

    Checks that no face repeats a vertex, that every directed edge occurs exactly once and its
    reverse occurs too (so every edge has exactly two faces, oriented consistently), and that
    the faces around every used vertex form a single fan (no two cones touching at a vertex).

    Parameters
    ----------
    faces : (F, 3) int
        Vertex indices of the triangles.

    Returns
    -------
    bool

    Examples
    --------
    >>> import trimesh
    >>> is_closed_manifold(trimesh.creation.icosphere(subdivisions=1).faces)
    True
    """
    f = _faces("is_closed_manifold", faces)
    if len(f) == 0:
        return False
    if np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return False
    n_v = int(f.max()) + 1
    # Directed half-edges a -> b, one per face corner; corner k of face i starts half-edge k.
    a = f.ravel()
    b = np.roll(f, -1, axis=1).ravel()
    key = a * n_v + b
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    if np.any(sorted_key[1:] == sorted_key[:-1]):
        return False
    twin_key = b * n_v + a
    pos = np.searchsorted(sorted_key, twin_key)
    pos = np.minimum(pos, len(sorted_key) - 1)
    if not np.all(sorted_key[pos] == twin_key):
        return False
    twin = order[pos]
    # Corner graph: the corner at a in face i (half-edge a -> b) and the corner at a in the twin's
    # face (half-edge b -> a starts at b; a is its next corner) share the edge ab. The corners
    # around a vertex form one fan iff they are one component of this graph.
    n_corner = 3 * len(f)
    twin_face, twin_slot = np.divmod(twin, 3)
    corner_of_a_in_twin = twin_face * 3 + (twin_slot + 1) % 3
    adj = sp.coo_matrix(
        (np.ones(n_corner), (np.arange(n_corner), corner_of_a_in_twin)),
        shape=(n_corner, n_corner),
    ).tocsr()
    n_comp, _ = connected_components(adj, directed=False)
    return bool(n_comp == len(unique_values(f)))


def genus(faces, n_vertices: int | None = None) -> int:
    """Total genus of a closed, oriented 2-manifold triangle mesh.

    Per connected component ``χ = V - E + F``; summed over the ``C`` components the genus is
    ``g = (2C - χ) / 2``. Vertices that no face uses are ignored.

    Parameters
    ----------
    faces : (F, 3) int
        Vertex indices of the triangles.
    n_vertices : int, optional
        Number of vertices of the mesh, used only to check the indices.

    Returns
    -------
    int
        Sum of the genera of the components (a sphere is 0, a torus 1).

    Raises
    ------
    InputError
        If the mesh is not closed, consistently oriented and manifold (see
        :func:`is_closed_manifold`): the Euler formula does not give a genus then.

    Examples
    --------
    >>> import trimesh
    >>> genus(trimesh.creation.icosphere(subdivisions=2).faces)
    0
    """
    f = _faces("genus", faces, n_vertices)
    if not is_closed_manifold(f):
        raise InputError(
            "`genus(faces=...)` needs a closed, consistently oriented 2-manifold mesh; this one "
            "has boundary, non-manifold or inconsistently oriented edges. Repair it first (for "
            "example with trimesh's `fill_holes` and `fix_normals`)."
        )
    return euler_genus(f)


def euler_genus(f: np.ndarray) -> int:
    """``(2C - χ) / 2`` of triangles ``f`` (F, 3) already known to be a closed oriented
    manifold (unchecked, unlike :func:`genus`): χ and the C components over the used vertices."""
    used, local = np.unique(f, return_inverse=True)
    local = local.reshape(f.shape)
    n_used = len(used)
    e = np.sort(np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]]), axis=1)
    e = unique_rows(e)
    adj = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_used, n_used)).tocsr()
    n_comp, _ = connected_components(adj, directed=False)
    chi = n_used - len(e) + len(f)
    return int((2 * n_comp - chi) // 2)


# --- sampling the skeleton -------------------------------------------------------------------
def sample_edges(nodes, edges, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along every skeleton edge, evenly spaced, none at the end nodes.

    An edge of length ``l`` gets ``n = max(1, ceil(l / spacing))`` samples at parameters
    ``(i + 1/2) / n``: always its midpoint when ``n`` is odd and never its end points, so every
    edge, however short, is represented by an interior sample.

    Parameters
    ----------
    nodes : (K, 3) float
        Node positions, in the mesh's units.
    edges : (E, 2) int
        Node index pairs (duplicates are sampled twice; self-loops give one sample at the node).
    spacing : float
        Largest distance between consecutive samples, in the mesh's units (> 0).

    Returns
    -------
    points : (m, 3) float
        Sample positions.
    edge_index : (m,) int
        Row of ``edges`` each sample lies on.
    tangents : (m, 3) float
        Unit direction of that edge, from ``edges[:, 0]`` to ``edges[:, 1]``; zero for
        zero-length edges.

    Examples
    --------
    >>> p, i, t = sample_edges([[0, 0, 0], [1, 0, 0]], [[0, 1]], 0.5)
    >>> p[:, 0].tolist()
    [0.25, 0.75]
    """
    x = _points("nodes", "sample_edges", nodes)
    e = _index_pairs("edges", "sample_edges", edges, len(x))
    if not (np.isfinite(spacing) and spacing > 0):
        raise InputError(f"`sample_edges(spacing={spacing})` must be a positive length.")
    a = x[e[:, 0]]
    d = x[e[:, 1]] - a
    length = np.linalg.norm(d, axis=1)
    n = np.maximum(1, np.ceil(length / spacing)).astype(np.int64)
    edge_index = np.repeat(np.arange(len(e)), n)
    start = np.cumsum(n) - n
    i = np.arange(int(n.sum())) - np.repeat(start, n)
    t = (i + 0.5) / n[edge_index]
    points = a[edge_index] + t[:, None] * d[edge_index]
    unit = d / np.maximum(length, _TINY)[:, None]
    unit[length == 0] = 0.0
    return points, edge_index, unit[edge_index]


# --- geometric queries -----------------------------------------------------------------------
def winding_number(vertices, faces, points, beta: float = _WINDING_BETA) -> np.ndarray:
    """Generalised winding number of a triangle mesh at query points.

    ``w(p) = Σ_f Ω_f(p) / 4π`` with each triangle's signed solid angle from the van Oosterom &
    Strackee formula. For a closed, outward-oriented mesh ``w`` is 1 inside and 0 outside; for
    open or messy meshes it degrades gracefully (Jacobson et al. 2013). Groups of faces farther
    than ``beta`` times their radius are summed through a first-order multipole expansion
    (Barill et al. 2018), which is accurate to a few hundredths; ``beta=np.inf`` gives the exact
    sum over all faces.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles, counter-clockwise seen from outside.
    points : (m, 3) float
        Query points.
    beta : float, optional
        Far-field criterion (>= 1); larger is more accurate and slower.

    Returns
    -------
    (m,) float
        Winding numbers. Finite also for points on the surface, where the value jumps between
        the inside and outside values (0.5 on a face, a fraction on an edge or corner).

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=2)
    >>> w = winding_number(s.vertices, s.faces, [[0, 0, 0], [2, 0, 0]])
    >>> bool(np.abs(w - [1.0, 0.0]).max() < 0.05)
    True
    """
    v, f = _mesh("winding_number", vertices, faces)
    p = _points("points", "winding_number", points)
    if not beta >= 1.0:
        raise InputError(f"`winding_number(beta={beta})` must be at least 1 (np.inf is exact).")
    if len(p) == 0:
        return np.zeros(0)
    return FaceTree(v, f).winding(p, float(beta))


def inside(vertices, faces, points) -> np.ndarray:
    """Whether points lie inside a mesh: generalised winding number above 1/2.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles, counter-clockwise seen from outside.
    points : (m, 3) float
        Query points.

    Returns
    -------
    (m,) bool

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=2)
    >>> inside(s.vertices, s.faces, [[0, 0, 0.5], [0, 0, 1.5]]).tolist()
    [True, False]
    """
    # |w|: a mesh whose faces all face inwards (some files are stored that way) is still closed.
    return np.abs(winding_number(vertices, faces, points)) > 0.5


def ray_mesh_distance(vertices, faces, origins, directions, t_max=None) -> np.ndarray:
    """Distance from each origin to the first face hit along its direction.

    Exact Möller–Trumbore intersection against every face whose box the ray crosses (both face
    orientations count). A ray through an edge shared by two faces hits one of them.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles.
    origins : (m, 3) float
        Ray origins.
    directions : (m, 3) float
        Ray directions, any non-zero length (normalised here).
    t_max : float or (m,) float, optional
        Only hits at distance <= t_max count (default: no limit).

    Returns
    -------
    (m,) float
        Euclidean distance to the first hit at a positive distance; ``inf`` where the ray misses.

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=3)
    >>> d = ray_mesh_distance(s.vertices, s.faces, [[0, 0, 0]], [[1, 0, 0]])
    >>> bool(abs(d[0] - 1.0) < 0.01)
    True
    """
    v, f = _mesh("ray_mesh_distance", vertices, faces)
    o = _points("origins", "ray_mesh_distance", origins)
    d = _points("directions", "ray_mesh_distance", directions)
    if o.shape != d.shape:
        raise InputError(
            f"`ray_mesh_distance` needs one direction per origin; got {len(o)} origins and "
            f"{len(d)} directions."
        )
    return _ray_distance(FaceTree(v, f), o, d, t_max, "ray_mesh_distance")


def _ray_distance(tree: FaceTree, o, d, t_max, call: str) -> np.ndarray:
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm == 0):
        raise InputError(f"`{call}(directions=...)` contains zero vectors; every ray needs one.")
    t_max = np.broadcast_to(np.inf if t_max is None else np.asarray(t_max, float), (len(o),))
    if len(o) == 0:
        return np.zeros(0)
    return tree.first_hit(o, d / norm[:, None], np.ascontiguousarray(t_max, dtype=float))[0]


# --- skeleton quality ------------------------------------------------------------------------
def _skeleton_samples(call, v, nodes, edges, spacing):
    x = _points("nodes", call, nodes)
    e = _index_pairs("edges", call, edges, len(x))
    if len(x) == 0:
        raise InputError(f"`{call}(nodes=...)` is empty; there is no skeleton to score.")
    if spacing is None:
        spacing = _SPACING_RELATIVE * max(_diagonal(v), _TINY)
    if len(e) == 0:
        return x, np.full(len(x), -1), np.zeros_like(x), x, e
    points, edge_index, tangents = sample_edges(x, e, spacing)
    return points, edge_index, tangents, x, e


def inside_fraction(vertices, faces, nodes, edges, spacing: float | None = None) -> float:
    """Fraction of points sampled along the skeleton edges that lie inside the mesh.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh, counter-clockwise seen from outside.
    nodes : (K, 3) float
        Skeleton node positions.
    edges : (E, 2) int
        Skeleton edges. With no edges the nodes themselves are tested.
    spacing : float, optional
        Sample spacing in the mesh's units (default: 1% of the bounding-box diagonal).

    Returns
    -------
    float
        In [0, 1].

    Examples
    --------
    >>> import trimesh
    >>> c = trimesh.creation.cylinder(radius=1.0, height=4.0)
    >>> inside_fraction(c.vertices, c.faces, [[0, 0, -1.5], [0, 0, 1.5]], [[0, 1]])
    1.0
    """
    v, f = _mesh("inside_fraction", vertices, faces)
    points = _skeleton_samples("inside_fraction", v, nodes, edges, spacing)[0]
    return float(np.mean(np.abs(FaceTree(v, f).winding(points, _WINDING_BETA)) > 0.5))


def centredness(
    vertices,
    faces,
    nodes,
    edges,
    n_pairs: int = 4,
    spacing: float | None = None,
    junction_radius: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Asymmetry of the skeleton's position in the mesh cross-section, per edge sample.

    At each sample of :func:`sample_edges`, ``n_pairs`` pairs of opposite rays are cast in the
    plane perpendicular to the edge, at angles ``π k / n_pairs`` (deterministic). For a pair
    with distances ``d+`` and ``d-`` to the first hits the asymmetry is
    ``|d+ - d-| / (d+ + d-)``: 0 on the medial axis of a tube, 1 on its wall. The value of a
    sample is the mean over the pairs where both rays hit.

    A sample is not valid (``valid`` False, ``values`` 0 there) when it lies outside the mesh,
    when no ray pair hits, on a zero-length edge, or when it is closer to a junction node
    (degree >= 3) than ``junction_radius`` times its local radius (the mean half-chord of its
    pairs): near a junction the cross-section is not a tube's and the figure means nothing.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh.
    nodes : (K, 3) float
        Skeleton node positions.
    edges : (E, 2) int
        Skeleton edges.
    n_pairs : int, optional
        Number of opposite ray pairs per sample.
    spacing : float, optional
        Sample spacing in the mesh's units (default: 1% of the bounding-box diagonal).
    junction_radius : float, optional
        Exclusion radius around junctions, in local radii.

    Returns
    -------
    values : (m,) float
        Asymmetry in [0, 1] where valid, 0 elsewhere.
    valid : (m,) bool
        Which samples are scored.

    Examples
    --------
    >>> import trimesh
    >>> c = trimesh.creation.cylinder(radius=1.0, height=4.0, sections=64)
    >>> a, ok = centredness(c.vertices, c.faces, [[0, 0, -1.5], [0, 0, 1.5]], [[0, 1]])
    >>> bool(ok.all() and a.max() < 1e-6)
    True
    """
    v, f = _mesh("centredness", vertices, faces)
    if int(n_pairs) < 1:
        raise InputError(f"`centredness(n_pairs={n_pairs})` must be at least 1.")
    points, _, tangents, x, e = _skeleton_samples("centredness", v, nodes, edges, spacing)
    tree = FaceTree(v, f)
    is_in = np.abs(tree.winding(points, _WINDING_BETA)) > 0.5
    return _centredness(tree, x, e, points, tangents, is_in, int(n_pairs), junction_radius)


def _centredness(tree, x, e, points, tangents, is_in, n_pairs, junction_radius):
    """:func:`centredness` on a built tree and given samples; see there."""
    m = len(points)
    has_tangent = np.linalg.norm(tangents, axis=1) > 0
    todo = np.flatnonzero(is_in & has_tangent)
    values = np.zeros(m)
    valid = np.zeros(m, dtype=bool)
    if len(todo) == 0:
        return values, valid
    u, w = perpendicular_basis(tangents[todo])
    angle = np.pi * np.arange(n_pairs) / n_pairs
    # (s, k, 3) directions for the s samples and k pairs, then both signs.
    dirs = np.cos(angle)[None, :, None] * u[:, None, :] + np.sin(angle)[None, :, None] * w[:, None]
    dirs = np.concatenate([dirs, -dirs], axis=1).reshape(-1, 3)
    origins = np.repeat(points[todo], 2 * n_pairs, axis=0)
    dist = tree.first_hit(origins, dirs, np.full(len(origins), np.inf))[0]
    dist = dist.reshape(len(todo), 2, n_pairs)
    d_plus, d_minus = dist[:, 0], dist[:, 1]
    both = np.isfinite(d_plus) & np.isfinite(d_minus) & (d_plus + d_minus > 0)
    total = np.where(both, d_plus + d_minus, 1.0)
    asym = np.where(both, np.abs(d_plus - d_minus) / total, 0.0)
    n_both = both.sum(axis=1)
    score = asym.sum(axis=1) / np.maximum(n_both, 1)
    radius = np.where(both, 0.5 * total, 0.0).sum(axis=1) / np.maximum(n_both, 1)
    ok = n_both > 0

    simple = _simple_edges(len(x), e, "centredness")
    junctions = np.flatnonzero(_degrees(len(x), simple) >= 3)
    if len(junctions):
        gap, _ = cKDTree(x[junctions]).query(points[todo])
        ok &= gap >= junction_radius * radius
    values[todo] = np.where(ok, score, 0.0)
    valid[todo] = ok
    return values, valid


def median_centredness(
    vertices, faces, nodes, edges, n_pairs: int = 4, spacing: float | None = None
) -> float:
    """Median of :func:`centredness` over the valid samples.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh.
    nodes : (K, 3) float
        Skeleton node positions.
    edges : (E, 2) int
        Skeleton edges.
    n_pairs : int, optional
        Number of opposite ray pairs per sample.
    spacing : float, optional
        Sample spacing in the mesh's units (default: 1% of the bounding-box diagonal).

    Returns
    -------
    float
        In [0, 1]; 1.0 (the worst) when no sample is valid, e.g. a skeleton entirely outside
        the mesh.

    Examples
    --------
    >>> import trimesh
    >>> c = trimesh.creation.cylinder(radius=1.0, height=4.0, sections=64)
    >>> m = median_centredness(c.vertices, c.faces, [[0.5, 0, -1.5], [0.5, 0, 1.5]], [[0, 1]])
    >>> bool(m > 0.1)
    True
    """
    values, valid = centredness(vertices, faces, nodes, edges, n_pairs=n_pairs, spacing=spacing)
    return float(np.median(values[valid])) if np.any(valid) else 1.0


def reliability(vertices, faces, surface_points, targets) -> float:
    """Fraction of straight segments from surface points to their targets inside the mesh.

    Seed §3.3.1: a skeleton is reliable when every surface vertex sees its skeleton node along a
    straight segment that does not leave the shape. Each segment is shortened by a tiny margin
    at both ends (so the face it starts on, and a target on the surface, do not count) and a ray
    is cast along it; a segment that crosses the surface fails. A segment without crossing
    lies entirely inside or entirely outside: it counts as inside when the winding number at
    its midpoint is above 1/2. Segments shorter than the margin count as inside.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh.
    surface_points : (p, 3) float
        Points on the surface, typically the mesh vertices.
    targets : (p, 3) float
        Skeleton position of each surface point (its node).

    Returns
    -------
    float
        In [0, 1].

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=2)
    >>> reliability(s.vertices, s.faces, s.vertices, 0 * s.vertices)
    1.0
    """
    v, f = _mesh("reliability", vertices, faces)
    s = _points("surface_points", "reliability", surface_points)
    t = _points("targets", "reliability", targets)
    if s.shape != t.shape:
        raise InputError(
            f"`reliability` needs one target per surface point; got {len(s)} points and "
            f"{len(t)} targets."
        )
    if len(s) == 0:
        raise InputError("`reliability(surface_points=...)` is empty; there is nothing to test.")
    return float(np.mean(segments_inside(FaceTree(v, f), s, t)))


def segments_inside(tree: FaceTree, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """(m,) bool: whether each straight segment ``starts[i] → ends[i]`` (m, 3) stays inside the
    mesh of ``tree``, by the rule of :func:`reliability` (one batched ray walk, then winding
    numbers at the midpoints of the segments that cross nothing)."""
    s, t = np.asarray(starts, np.float64), np.asarray(ends, np.float64)
    d = t - s
    length = np.linalg.norm(d, axis=1)
    nudge = _SEGMENT_NUDGE_RELATIVE * max(tree.diagonal, _TINY)
    good = np.ones(len(s), dtype=bool)
    idx = np.flatnonzero(length > 2.0 * nudge)
    if len(idx):
        unit = d[idx] / length[idx, None]
        hit, _ = tree.first_hit(s[idx] + nudge * unit, unit, length[idx] - 2.0 * nudge)
        crossed = np.isfinite(hit)
        good[idx[crossed]] = False
        idx, unit = idx[~crossed], unit[~crossed]
    if len(idx):
        # Without a crossing the open segment lies on one side of the surface: its midpoint,
        # far from the surface, tells which. (The normal of the face at the surface point is
        # not a reliable judge: at a vertex a grazing segment can be inside for one incident
        # face and outside for another.)
        good[idx] = np.abs(tree.winding(0.5 * (s[idx] + t[idx]), _WINDING_BETA)) > 0.5
    return good


# --- figures with known axes -----------------------------------------------------------------
def _axis_segments(axes, radii, call: str):
    """Concatenate polylines into segments (a, b, r_a, r_b); a single point is a 0-length one."""
    if len(axes) != len(radii):
        raise InputError(
            f"`{call}` needs one radius array per axis; got {len(axes)} and {len(radii)}."
        )
    a, b, ra, rb = [], [], [], []
    for i, (poly, rad) in enumerate(zip(axes, radii, strict=True)):
        poly = _points(f"axes[{i}]", call, poly)
        rad = np.asarray(rad, dtype=np.float64).reshape(-1)
        if len(rad) != len(poly) or len(poly) == 0 or np.any(~(rad > 0)):
            raise InputError(
                f"`{call}(radii[{i}]=...)` must hold one positive radius per point of axes[{i}] "
                f"({len(poly)} points), got {len(rad)} values."
            )
        if len(poly) == 1:
            poly, rad = np.repeat(poly, 2, axis=0), np.repeat(rad, 2)
        a.append(poly[:-1])
        b.append(poly[1:])
        ra.append(rad[:-1])
        rb.append(rad[1:])
    if not a:
        raise InputError(f"`{call}(axes=...)` is empty; pass at least one polyline.")
    return np.concatenate(a), np.concatenate(b), np.concatenate(ra), np.concatenate(rb)


def axis_error(points, axes, radii) -> np.ndarray:
    """Distance of each point to the nearest true axis, in units of the local radius there.

    Parameters
    ----------
    points : (m, 3) float
        Skeleton samples (e.g. from :func:`sample_edges`).
    axes : list of (k, 3) float
        Polylines of the true medial axes.
    radii : list of (k,) float
        Tube radius at each axis point, interpolated linearly along each segment.

    Returns
    -------
    (m,) float
        ``|p - a(p)| / r(a(p))`` with ``a(p)`` the closest point on any axis.

    Examples
    --------
    >>> axis_error([[0.5, 0.2, 0]], [[[0, 0, 0], [1, 0, 0]]], [[0.4, 0.4]]).round(3).tolist()
    [0.5]
    """
    p = _points("points", "axis_error", points)
    a, b, ra, rb = _axis_segments(axes, radii, "axis_error")
    ab = b - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    out = np.empty(len(p))
    rows = max(1, _MAX_PAIRS // len(a))
    for s in range(0, len(p), rows):
        q = p[s : s + rows]
        t = np.einsum("sij,ij->si", q[:, None, :] - a[None], ab) / np.maximum(ab2, _TINY)
        t = np.clip(t, 0.0, 1.0)
        closest = a[None] + t[..., None] * ab[None]
        dist = np.linalg.norm(q[:, None, :] - closest, axis=-1)
        j = np.argmin(dist, axis=1)
        tj = t[np.arange(len(q)), j]
        out[s : s + rows] = dist[np.arange(len(q)), j] / ((1 - tj) * ra[j] + tj * rb[j])
    return out


def axis_coverage(points, axes, radii, tol: float = 1.0) -> float:
    """Fraction of the true axes' length within ``tol`` local radii of some point.

    The axes are cut into pieces no longer than 5% of the smaller end radius; a piece is covered
    when a point lies within ``tol`` times the radius at its midpoint.

    Parameters
    ----------
    points : (m, 3) float
        Skeleton samples (e.g. from :func:`sample_edges`).
    axes : list of (k, 3) float
        Polylines of the true medial axes.
    radii : list of (k,) float
        Tube radius at each axis point.
    tol : float, optional
        Coverage distance in local radii.

    Returns
    -------
    float
        Covered length over total length, in [0, 1]; for axes of zero total length, the share
        of axis points covered.

    Examples
    --------
    >>> round(axis_coverage([[0.25, 0, 0]], [[[0, 0, 0], [1, 0, 0]]], [[0.25, 0.25]]), 6)
    0.5
    """
    p = _points("points", "axis_coverage", points)
    a, b, ra, rb = _axis_segments(axes, radii, "axis_coverage")
    if len(p) == 0:
        return 0.0
    length = np.linalg.norm(b - a, axis=1)
    piece = _COVERAGE_PIECE_RELATIVE * np.minimum(ra, rb)
    n = np.maximum(1, np.ceil(length / piece)).astype(np.int64)
    seg = np.repeat(np.arange(len(a)), n)
    i = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    t = (i + 0.5) / n[seg]
    mid = a[seg] + t[:, None] * (b - a)[seg]
    r = (1 - t) * ra[seg] + t * rb[seg]
    weight = length[seg] / n[seg]
    gap, _ = cKDTree(p).query(mid)
    covered = gap <= tol * r
    if weight.sum() <= 0:
        return float(np.mean(covered))
    return float(np.sum(weight * covered) / weight.sum())


def inward_thickness(vertices, faces, tree: FaceTree | None = None,
                     inward: np.ndarray | None = None) -> np.ndarray:
    """Distance from each vertex to the first face hit by a ray along its inward normal.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh, either orientation (an inward-facing file is turned).
    tree : FaceTree, optional
        The mesh's face tree, when the caller has it.
    inward : (n, 3) float, optional
        Unit inward vertex normals (default: area-weighted, turned inwards).

    Returns
    -------
    (n,) float
        Thickness in the mesh's units; ``inf`` where the ray leaves through no face (a vertex of
        no face, or a hole) and 0 where the vertex has no normal.

    Notes
    -----
    Only faces that the ray leaves through count (their outward normal along the ray), so the
    ray passes the faces around its own vertex; this is the thickness the reference notes use
    for the uncovered figure.
    """
    from .meshgraph import vertex_normals

    v, f = _mesh("inward_thickness", vertices, faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    side = 1.0 if volume >= 0 else -1.0
    inward = -side * vertex_normals(v, f) if inward is None else np.asarray(inward, float)
    has = np.linalg.norm(inward, axis=1) > 0.5
    t = np.zeros(len(v))
    if np.any(has):
        tree = FaceTree(v, f) if tree is None else tree
        t[has] = tree.first_hit(v[has], inward[has], np.full(int(has.sum()), np.inf),
                                facing=np.full(len(f), side))[0]
    return t


def skeleton_distance(nodes, edges, points, spacing: float) -> np.ndarray:
    """(m,) distance from each of ``points`` (m, 3) to the skeleton's nodes and edges, the edges
    sampled ``spacing`` apart (:func:`sample_edges`): an overestimate by at most half of it."""
    x = _points("nodes", "skeleton_distance", nodes)
    e = _index_pairs("edges", "skeleton_distance", edges, len(x))
    samples = [x] if len(e) == 0 else [x, sample_edges(x, e, spacing)[0]]
    return cKDTree(np.concatenate(samples)).query(np.asarray(points, float))[0]


def uncovered(vertices, faces, nodes, edges, spacing: float | None = None) -> float:
    """Area share of the surface that lies farther from the skeleton than its own thickness.

    A vertex is uncovered when its distance to the nearest point of the skeleton's edges is
    larger than its inward thickness (:func:`inward_thickness`): a limb, ear or tail that has no
    branch is measured from the body's chain, farther than the limb is thick. Each vertex
    weighs a third of the area of its faces. A flat part is uncovered for every curve skeleton,
    so the figure is compared between skeletons of the same mesh.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles of a closed mesh.
    nodes : (K, 3) float
        Skeleton node positions, in the mesh's units.
    edges : (E, 2) int
        Skeleton edges.
    spacing : float, optional
        The distance to the skeleton is taken to points sampled along its edges at this spacing
        (default: 0.25% of the bounding-box diagonal), which overestimates it by at most half the
        spacing.

    Returns
    -------
    float in [0, 1]

    Examples
    --------
    >>> import trimesh
    >>> c = trimesh.creation.capsule(height=4.0, radius=0.5).subdivide_to_size(0.2)
    >>> uncovered(c.vertices, c.faces, [[0, 0, -2], [0, 0, 2]], [[0, 1]])
    0.0
    >>> 0.3 < uncovered(c.vertices, c.faces, [[0, 0, -2], [0, 0, 0]], [[0, 1]]) < 0.4  # half lost
    True
    """
    from .meshgraph import vertex_areas

    v, f = _mesh("uncovered", vertices, faces)
    if len(_points("nodes", "uncovered", nodes)) == 0:
        raise InputError("`uncovered(nodes=...)` is empty; there is no skeleton to score.")
    if spacing is None:
        spacing = 0.25 * _SPACING_RELATIVE * max(_diagonal(v), _TINY)
    gap = skeleton_distance(nodes, edges, v, spacing)
    weight = vertex_areas(v, f)
    if weight.sum() <= 0:
        return 0.0
    return float(np.sum(weight * (gap > inward_thickness(v, f))) / weight.sum())


# --- everything at once ----------------------------------------------------------------------
def summarize(vertices, faces, nodes, edges, spacing: float | None = None) -> dict:
    """All quality figures of a skeleton that need no ground truth.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions.
    faces : (F, 3) int
        Triangles.
    nodes : (K, 3) float
        Skeleton node positions.
    edges : (E, 2) int
        Skeleton edges.
    spacing : float, optional
        Sample spacing in the mesh's units (default: 1% of the bounding-box diagonal).

    Returns
    -------
    dict
        ``n_nodes``, ``n_edges`` (simple graph), ``cycle_rank``, ``leaves``, ``junctions``,
        ``folds`` (:func:`fold_count`), ``uncovered`` (:func:`uncovered`, closed meshes,
        else ``None``), ``inside`` (fraction), ``median_centredness``, and
        ``genus`` when the mesh is closed (see :func:`is_closed_manifold`), else ``None``.

    Examples
    --------
    >>> import trimesh
    >>> c = trimesh.creation.cylinder(radius=1.0, height=4.0)
    >>> s = summarize(c.vertices, c.faces, [[0, 0, -1.5], [0, 0, 1.5]], [[0, 1]])
    >>> s["cycle_rank"], s["leaves"], s["inside"], s["genus"]
    (0, 2, 1.0, 0)
    """
    v, f = _mesh("summarize", vertices, faces)
    points, _, tangents, x, e = _skeleton_samples("summarize", v, nodes, edges, spacing)
    simple = _simple_edges(len(x), e, "summarize")
    tree = FaceTree(v, f)
    is_in = np.abs(tree.winding(points, _WINDING_BETA)) > 0.5
    values, valid = _centredness(tree, x, e, points, tangents, is_in, 4, 1.0)
    closed = is_closed_manifold(f)
    return {
        "n_nodes": len(x),
        "n_edges": len(simple),
        "cycle_rank": cycle_rank(len(x), simple),
        "leaves": leaf_count(len(x), simple),
        "junctions": junction_count(len(x), simple),
        "folds": fold_count(x, simple),
        "uncovered": uncovered(v, f, x, simple) if closed else None,
        "inside": float(np.mean(is_in)),
        "median_centredness": float(np.median(values[valid])) if np.any(valid) else 1.0,
        "genus": euler_genus(f) if closed else None,
    }
