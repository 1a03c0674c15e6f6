"""A skinning rig from a curve skeleton (seed §3.1.2): joints, a rooted bone hierarchy, geodesic
skin weights, deformation, and files a technical artist can open.

Joints are the nodes of the low-sampled segment skeleton (ends, junctions, bends); the root is
the skeleton's most central junction unless one is given, and the hierarchy is a breadth-first
tree from it, with joints numbered in that order (``parents[j] < j``; a loop of the skeleton is
cut where the search meets itself), and every branch leaving a junction gets a joint of its own
there (:func:`split_branches`), so that limbs bend independently. Bone b runs from
``joints[parents[b]]`` to ``joints[b]`` and moves with its start joint, the glTF convention; a
vertex's weight on a joint is its weight on the bones that joint drives. Weights are eq. 3–4 of
the seed over the bones (:mod:`jaxskel.weights`); ``influences=1`` is the rigid binding.

HOST code, except the weight kernel and the deformation (:mod:`jaxskel.skinning`), which are
jitted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import InputError
from .skeleton import Skeleton
from .weights import (
    GD_FLOOR_RELATIVE,
    WEIGHT_POWER,
    geodesic_distances,
    inverse_distance_weights,
    segment_distances,
    smooth_weights,
    surface_visibility,
)

#: Bones longer than this fraction of the bounding-box diagonal are split (Rig joints): the
#: segment skeleton has joints only at ends, junctions and bends, and a straight limb would be one
#: bone. A quarter gives the CraGL cylinder (four bones along its length) four bones too.
MAX_BONE = 0.25

__all__ = ["MAX_BONE", "Rig", "bone_weights", "hierarchy", "read_dmat", "read_tgf", "rig",
           "skin_weights", "split_branches", "subdivide_bones"]


def hierarchy(nodes: np.ndarray, edges: np.ndarray, root: int) -> tuple[np.ndarray, np.ndarray]:
    """Breadth-first tree over a node graph.

    Parameters
    ----------
    nodes : (K, 3), edges : (E, 2), root : int
        Other components are searched from their lowest-index node, after the root's.

    Returns
    -------
    order : (K,) int64
        Node of each joint, in BFS order (``order[0] == root``).
    parents : (K,) int64
        Parent joint of each joint (indices into ``order``), -1 for each component's root;
        ``parents[j] < j``.
    """
    k = len(nodes)
    adj: list[list[int]] = [[] for _ in range(k)]
    for a, b in np.asarray(edges, dtype=np.int64).tolist():
        adj[a].append(b)
        adj[b].append(a)
    for row in adj:
        row.sort()
    joint_of = np.full(k, -1, dtype=np.int64)
    order: list[int] = []
    parents: list[int] = []
    for start in [root] + list(range(k)):
        if start < 0 or joint_of[start] >= 0:
            continue
        joint_of[start] = len(order)
        order.append(start)
        parents.append(-1)
        queue = deque([start])
        while queue:
            u = queue.popleft()
            for w in adj[u]:
                if joint_of[w] < 0:
                    joint_of[w] = len(order)
                    order.append(w)
                    parents.append(int(joint_of[u]))
                    queue.append(w)
    return np.asarray(order, dtype=np.int64), np.asarray(parents, dtype=np.int64)


def subdivide_bones(nodes: np.ndarray, edges: np.ndarray, max_length: float):
    """Split every edge longer than ``max_length`` into equal parts.

    Returns ``nodes (K', 3)``, ``edges (E', 2)`` and ``source (K',)``: the original node of each
    node, -1 for the new ones (which are appended).
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    out_nodes, out_edges = [nodes], []
    k = len(nodes)
    for a, b in np.asarray(edges, dtype=np.int64).tolist():
        parts = int(np.ceil(np.linalg.norm(nodes[b] - nodes[a]) / max_length))
        if parts <= 1:
            out_edges.append((a, b))
            continue
        u = np.arange(1, parts)[:, None] / parts
        out_nodes.append(nodes[a] + u * (nodes[b] - nodes[a]))
        ids = [a, *range(k, k + parts - 1), b]
        k += parts - 1
        out_edges += list(zip(ids[:-1], ids[1:], strict=True))
    source = np.r_[np.arange(len(nodes)), np.full(k - len(nodes), -1)]
    return np.concatenate(out_nodes), np.asarray(out_edges, np.int64).reshape(-1, 2), source


def split_branches(joints: np.ndarray, parents: np.ndarray, node: np.ndarray):
    """Give each branch of a joint with several children its own joint at the same place.

    A bone moves with its start joint, so the bones leaving one junction would all turn
    together; with one co-located joint per branch (a child of the junction joint), each limb
    bends on its own, and turning the junction joint still turns them all.

    Returns ``joints (J', 3)``, ``parents (J',)`` (``parents[j] < j``) and ``node (J',)``, the
    skeleton node of each joint (a branch joint has its junction's).
    """
    j_count = len(joints)
    children = [[] for _ in range(j_count)]
    for c, p in enumerate(parents.tolist()):
        if p >= 0:
            children[p].append(c)
    pos, par, nod = list(joints), list(parents), list(node)
    for j in range(j_count):
        if len(children[j]) < 2:
            continue
        for c in children[j]:
            par.append(j)
            pos.append(joints[j])
            nod.append(node[j])
            par[c] = len(par) - 1
    par = np.asarray(par, dtype=np.int64)
    # Renumber breadth-first so that parents precede their children.
    kids = [[] for _ in range(len(par))]
    for c, p in enumerate(par.tolist()):
        if p >= 0:
            kids[p].append(c)
    order = []
    queue = deque(np.flatnonzero(par < 0).tolist())
    while queue:
        u = queue.popleft()
        order.append(u)
        queue.extend(kids[u])
    order = np.asarray(order, dtype=np.int64)
    new = np.empty(len(par), dtype=np.int64)
    new[order] = np.arange(len(order))
    parents_new = np.where(par[order] >= 0, new[np.maximum(par[order], 0)], -1)
    return np.asarray(pos)[order], parents_new, np.asarray(nod, dtype=np.int64)[order]


def bone_weights(vertices, edges, heads, tails, influences: int = 4, *, faces=None,
                 visible=None, smooth: bool = False, power: float = WEIGHT_POWER
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Skin weights of ``vertices`` over bones ``heads[b] → tails[b]`` (eq. 3–4).

    Parameters
    ----------
    vertices : (n, 3), edges : (E, 2)
        The graph the geodesics run on.
    heads, tails : (B, 3)
    influences : int
        Bones per vertex (at most).
    faces : (F, 3), optional
        Needed by ``smooth``.
    visible : callable, optional
        See :func:`jaxskel.weights.geodesic_distances` (for closed meshes,
        :func:`jaxskel.weights.surface_visibility`).
    smooth : bool
        Heat-diffuse the weights over the surface (:func:`jaxskel.weights.smooth_weights`).
    power : float
        ``w ∝ gd^−power`` (the seed's eq. 4 is power 1; see ``weights.WEIGHT_POWER``).

    Returns
    -------
    bone_index (n, I) int64, weight (n, I) float64 : non-negative, rows sum to one.
    """
    v = np.asarray(vertices, dtype=np.float64)
    heads = np.asarray(heads, dtype=np.float64).reshape(-1, 3)
    tails = np.asarray(tails, dtype=np.float64).reshape(-1, 3)
    if len(heads) == 0:
        raise InputError("bone_weights: the rig has no bones; a skeleton needs at least one node.")
    near = segment_distances(v, heads, tails)
    gd = geodesic_distances(v, edges, heads, tails, visible=visible, euclidean=near)
    e = np.asarray(edges, dtype=np.int64)
    h = float(np.median(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1))) if len(e) else 1.0
    nearest = np.argmin(near, axis=1)
    idx, w = inverse_distance_weights(gd, influences, GD_FLOOR_RELATIVE * h, fallback=nearest,
                                      power=power)
    if smooth:
        if faces is None or len(faces) == 0:
            raise InputError("bone_weights(smooth=True) needs the faces to diffuse over.")
        idx, w = smooth_weights(v, faces, idx, w, len(heads), influences)
    return idx, w


def _merge_to_joints(bone_index, weight, driver, n_joints, influences):
    """Sum bone weights per driving joint; keep the largest ``influences`` per vertex."""
    n = len(bone_index)
    m = sp.coo_matrix((weight.ravel(), (np.repeat(np.arange(n), bone_index.shape[1]),
                                        driver[bone_index.ravel()])), shape=(n, n_joints)).tocsr()
    m.sum_duplicates()
    dense_k = min(influences, n_joints)
    idx = np.zeros((n, dense_k), dtype=np.int64)
    w = np.zeros((n, dense_k))
    counts = np.diff(m.indptr)
    rows = np.repeat(np.arange(n), counts)
    # Rank within each row by decreasing weight.
    order = np.lexsort((-m.data, rows))
    rank = np.arange(len(order)) - np.repeat(m.indptr[:-1], counts)
    keep = rank < dense_k
    r, c, d = rows[order][keep], m.indices[order][keep], m.data[order][keep]
    idx[r, rank[keep]] = c
    w[r, rank[keep]] = d
    total = w.sum(axis=1, keepdims=True)
    return idx, np.where(total > 0, w / np.where(total > 0, total, 1.0), 0.0)


@dataclass(frozen=True, eq=False)
class Rig:
    """A skinned mesh: joints in a hierarchy and per-vertex weights, in the input's units.

    Attributes
    ----------
    vertices : (N, 3) float64
        The bound mesh, as given.
    faces : (F, 3) int64
    joints : (J, 3) float64
        Joint positions in the bind pose.
    parents : (J,) int64
        Parent joint, -1 at the root (and at the root of any other component); ``parents[j] < j``.
    joint_index : (N, I) int64
    weight : (N, I) float64
        The I largest weights of each vertex, by decreasing weight, summing to one.
    joint_node : (J,) int64
        The skeleton node of each joint (-1 when the joints were given).
    """

    vertices: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    parents: np.ndarray
    joint_index: np.ndarray
    weight: np.ndarray
    joint_node: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def weights(self) -> sp.csr_matrix:
        """(N, J) sparse weights."""
        n, i = self.joint_index.shape
        return sp.csr_matrix((self.weight.ravel(), (np.repeat(np.arange(n), i),
                                                    self.joint_index.ravel())),
                             shape=(n, len(self.joints)))

    @property
    def dominant(self) -> np.ndarray:
        """(N,) joint of largest weight per vertex (the bone colour of the preview)."""
        return self.joint_index[:, 0]

    def deform(self, rotations, root_translation=None, method: str = "lbs"):
        """Posed vertices (N, 3) for local joint rotations ``(J, 4)`` quaternions (x, y, z, w)
        or ``(J, 3, 3)`` matrices; ``jax.vmap`` over a leading batch axis works
        (see :func:`jaxskel.skinning.deform`)."""
        from .skinning import deform

        return deform(self.vertices, self.joint_index, self.weight, self.joints, self.parents,
                      rotations, root_translation=root_translation, method=method)

    # --- files -----------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Save by extension: ``.glb`` (skinned glTF 2.0), ``.npz`` (all arrays), ``.dmat``
        (libigl weights, N × J, with the skeleton as ``.tgf`` beside it) or ``.tgf``."""
        path = Path(path)
        ext = path.suffix.lower()
        if ext == ".glb":
            from .gltf import write_glb

            if len(self.faces) == 0:
                raise InputError(f"Rig.save({str(path)!r}): this rig binds a point cloud, which "
                                 "has no triangles for a skinned glTF mesh; save it as .npz or "
                                 ".dmat, or rig a mesh of the scan.")
            return write_glb(path, self.vertices, self.faces, self.joints, self.parents,
                             self.joint_index, self.weight)
        if ext == ".npz":
            with open(path, "wb") as fh:
                np.savez_compressed(fh, vertices=self.vertices, faces=self.faces,
                                    joints=self.joints, parents=self.parents,
                                    joint_index=self.joint_index, weight=self.weight,
                                    joint_node=self.joint_node)
            return path
        if ext == ".dmat":
            dense = self.weights.toarray()
            lines = [f"{dense.shape[1]} {dense.shape[0]}"]
            lines += [f"{x:.17g}" for x in dense.T.ravel()]  # column-major
            path.write_text("\n".join(lines) + "\n")
            self.save(path.with_suffix(".tgf"))
            return path
        if ext == ".tgf":
            lines = [f"{j + 1} {x:.17g} {y:.17g} {z:.17g}" for j, (x, y, z) in
                     enumerate(self.joints)]
            lines.append("#")
            lines += [f"{p + 1} {j + 1}" for j, p in enumerate(self.parents) if p >= 0]
            lines.append("#")
            path.write_text("\n".join(lines) + "\n")
            return path
        raise InputError(f"Rig.save({str(path)!r}): use a .glb, .npz, .dmat or .tgf path.")

    @classmethod
    def load(cls, path) -> Rig:
        """Read a rig saved as ``.npz`` or ``.glb``."""
        path = Path(path)
        if path.suffix.lower() == ".glb":
            from .gltf import read_glb

            d = read_glb(path)
            return cls(d["vertices"], d["faces"], d["joints"], d["parents"], d["joint_index"],
                       d["weight"], np.full(len(d["joints"]), -1, np.int64))
        try:
            with np.load(path) as d:
                return cls(**{k: d[k] for k in d.files})
        except (OSError, ValueError, TypeError) as exc:
            raise InputError(f"jaxskel.Rig.load({str(path)!r}): {exc}") from exc


def read_tgf(path) -> tuple[np.ndarray, np.ndarray]:
    """A libigl ``.tgf`` skeleton: joint positions (J, 3) and bones (B, 2) (0-based)."""
    text = Path(path).read_text().split("#")
    joints = np.array([[float(x) for x in ln.split()[1:4]] for ln in text[0].splitlines()
                       if ln.strip()])
    bones = np.array([[int(x) - 1 for x in ln.split()[:2]] for ln in text[1].splitlines()
                      if ln.strip()], dtype=np.int64).reshape(-1, 2)
    return joints, bones


def read_dmat(path) -> np.ndarray:
    """A libigl ``.dmat`` matrix (ascii or binary), as (rows, cols) float64."""
    raw = Path(path).read_bytes()
    head, _, rest = raw.partition(b"\n")
    cols, rows = (int(x) for x in head.split())
    if cols == 0 and rows == 0:  # binary: a second header line, then doubles
        head, _, rest = rest.partition(b"\n")
        cols, rows = (int(x) for x in head.split())
        data = np.frombuffer(rest[: 8 * rows * cols], dtype="<f8")
    else:
        data = np.array(rest.split(), dtype=np.float64)
    if data.size != rows * cols:
        raise InputError(f"read_dmat({str(path)!r}): header says {rows}×{cols}, found "
                         f"{data.size} values.")
    return data.reshape(cols, rows).T.copy()


def rig(source, skeleton: Skeleton | None = None, influences: int = 4, *, root=None,
        smooth: bool = False, power: float = WEIGHT_POWER, max_bone: float = MAX_BONE,
        max_vertices: int | None = None, params=None, quiet: bool = True) -> Rig:
    """Bind a mesh (or point cloud) to its skeleton.

    Parameters
    ----------
    source : anything :func:`jaxskel.load` reads
    skeleton : Skeleton, optional
        Default: ``jaxskel.skeletonize(source, params)``.
    influences : int
        Joints per vertex (glTF viewers take 4 per set; 1 is the rigid binding).
    root : (3,) array, optional
        A position: the joint nearest to it becomes the root. Default: the skeleton's root.
    smooth : bool
        Heat-diffused weights instead of plain inverse geodesic distance.
    power : float
        Exponent of the inverse geodesic distance (the seed's eq. 4: 1).
    max_bone : float
        Bones longer than this fraction of the bounding-box diagonal are split, so that a
        straight limb still has joints to bend at.
    max_vertices : int, optional
        Compute the geodesics on a decimated copy with at most this many vertices (the seed's
        down-sampling); every input vertex still gets weights, those of its graph vertex.

    Returns
    -------
    Rig

    Examples
    --------
    >>> import jaxskel
    >>> r = jaxskel.rig(jaxskel.shapes.y_shape())
    >>> bool(abs(r.weights.sum(axis=1) - 1).max() < 1e-6)
    True
    """
    from .curve import segment_skeleton
    from .meshgraph import MeshGraph, load
    from .pipeline import skeletonize

    if isinstance(source, MeshGraph):
        raise InputError("jaxskel.rig binds the mesh as given: pass the mesh (a path, a "
                         "trimesh, (vertices, faces) or points), not a MeshGraph.")
    from .constants import SKELETON_MAX_VERTICES
    from .io import read

    # Read the input once: the rig binds it as given, and the graph and skeleton come from it.
    kind, vertices, extra = read(source, "jaxskel.rig")
    if kind == "mesh":
        given, faces = (vertices, extra), np.asarray(extra, dtype=np.int64).reshape(-1, 3)
    else:
        given = vertices if extra is None else np.hstack([vertices, extra])
        faces = np.zeros((0, 3), np.int64)
    graph = load(given, max_vertices=max_vertices)
    if skeleton is not None:
        skel = skeleton
    else:
        # The skeleton is extracted on the same graph unless skeletonize would decimate it.
        small = graph.n <= SKELETON_MAX_VERTICES
        skel = skeletonize(graph if small else given, params, quiet=quiet)
    if len(skel.vertex_node) != len(graph.input_vertices):
        raise InputError(f"jaxskel.rig: the skeleton maps {len(skel.vertex_node)} vertices but "
                         f"the mesh has {len(graph.input_vertices)}; pass the skeleton of this "
                         "mesh.")
    closed = bool(graph.report.get("closed"))
    tree = graph.face_tree() if closed else None
    seg = segment_skeleton(skel, graph.input_vertices, inside=tree.inside if tree else None)
    start = seg.root if root is None else int(np.argmin(np.linalg.norm(
        seg.nodes - np.asarray(root, dtype=np.float64).reshape(1, 3), axis=1)))
    nodes, edges, source_node = subdivide_bones(seg.nodes, seg.edges, max_bone * graph.diagonal)
    order, parents = hierarchy(nodes, edges, max(start, 0))
    joints, parents, order = split_branches(nodes[order], parents, source_node[order])
    child = np.flatnonzero(parents >= 0)
    lonely = np.setdiff1d(np.flatnonzero(parents < 0), parents[child])
    # Bones from each parent to its child, driven by the parent; a joint with neither parent
    # nor child is a control point driving itself.
    heads = np.concatenate([joints[parents[child]], joints[lonely]])
    tails = np.concatenate([joints[child], joints[lonely]])
    driver = np.concatenate([parents[child], lonely])
    visible = (surface_visibility(tree, graph.vertices, graph.inward_normals())
               if tree is not None else None)
    bi, bw = bone_weights(graph.vertices, graph.edges(), heads, tails, influences,
                          faces=graph.faces, visible=visible, smooth=smooth, power=power)
    idx, w = _merge_to_joints(bi, bw, driver, len(joints), influences)
    idx, w = idx[graph.vertex_of_input], w[graph.vertex_of_input]
    return Rig(np.asarray(graph.input_vertices, dtype=np.float64), faces, joints, parents, idx,
               w, order)


def skin_weights(mesh, skeleton: Skeleton | None = None, influences: int = 4, *,
                 smooth: bool = False) -> sp.csr_matrix:
    """The (N, J) sparse skin weights of :func:`rig` alone."""
    return rig(mesh, skeleton, influences, smooth=smooth).weights
