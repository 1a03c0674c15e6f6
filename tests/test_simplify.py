"""Tests for jaxskel.simplify: connectivity surgery and embedding refinement (Au et al. 2008 §4).

The contracted meshes are made here, without the contraction code: parametric surfaces (tori,
capped cylinders, tori joined by tubes, a tube with a side branch) whose vertices are moved 97 %
of the way towards their known curve skeleton, plus a little deterministic noise.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from jaxskel.bvh import FaceTree
from jaxskel.errors import InputError
from jaxskel.simplify import Collapse, _Surgery, _unique_faces, collapse, refine_embedding

SHRINK = 0.03  # contracted distance to the skeleton, as a fraction of the original distance
NOISE = 3e-3  # noise, as a fraction of the mean distance to the skeleton


# --- test meshes ---------------------------------------------------------------------------------


def _grid_faces(nu: int, nv: int, closed_u: bool) -> np.ndarray:
    """Triangles of an nu × nv vertex grid, periodic in v (and in u if closed_u); vertex a·nv + b.

    Quad (a, b) is split into faces ``q`` and ``q + nquads`` with ``q = a·nv + b``.
    """
    a, b = np.meshgrid(np.arange(nu if closed_u else nu - 1), np.arange(nv), indexing="ij")
    a, b = a.ravel(), b.ravel()
    i00 = a * nv + b
    i10 = ((a + 1) % nu) * nv + b
    i11 = ((a + 1) % nu) * nv + (b + 1) % nv
    i01 = a * nv + (b + 1) % nv
    return np.concatenate([np.stack([i00, i10, i11], 1), np.stack([i00, i11, i01], 1)])


def _squeeze(orig: np.ndarray, target: np.ndarray, seed: int) -> np.ndarray:
    """Move each vertex 97 % of the way to its skeleton point, plus deterministic noise."""
    rng = np.random.default_rng(seed)
    spread = np.linalg.norm(orig - target, axis=1).mean()
    return target + SHRINK * (orig - target) + NOISE * spread * rng.standard_normal(orig.shape)


def _torus_surface(nu, nv, big=1.0, small=0.3, centre=(0.0, 0.0, 0.0)):
    """Torus in the xy-plane: (original, core point of every vertex, faces)."""
    u, v = np.meshgrid(
        np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij"
    )
    u, v = u.ravel(), v.ravel()
    c = np.asarray(centre)
    ring = big + small * np.cos(v)
    orig = c + np.stack([ring * np.cos(u), ring * np.sin(u), small * np.sin(v)], 1)
    core = c + np.stack([big * np.cos(u), big * np.sin(u), 0 * u], 1)
    return orig, core, _grid_faces(nu, nv, closed_u=True)


def torus(nu=64, nv=16, seed=0, **kw):
    """Contracted torus: (original, contracted, faces)."""
    orig, core, faces = _torus_surface(nu, nv, **kw)
    return orig, _squeeze(orig, core, seed), faces


def cylinder(nz=40, nv=16, height=4.0, radius=0.3, seed=0):
    """Contracted capped cylinder along z from 0 to height: (original, contracted, faces)."""
    z, v = np.meshgrid(np.linspace(0, height, nz), np.arange(nv) * 2 * np.pi / nv, indexing="ij")
    z, v = z.ravel(), v.ravel()
    orig = np.stack([radius * np.cos(v), radius * np.sin(v), z], 1)
    n = orig.shape[0]
    orig = np.vstack([orig, [[0, 0, 0], [0, 0, height]]])
    first, last = np.arange(nv), (nz - 1) * nv + np.arange(nv)
    caps = [
        np.stack([np.full(nv, n), np.roll(first, -1), first], 1),
        np.stack([np.full(nv, n + 1), last, np.roll(last, -1)], 1),
    ]
    faces = np.concatenate([_grid_faces(nz, nv, closed_u=False), *caps])
    axis = orig * [0, 0, 1]
    return orig, _squeeze(orig, axis, seed), faces


def _hole(nu, nv, a0, b0, k):
    """The k × k quads from (a0, b0) of a grid: (their face indices, boundary loop (da, db)).

    Face indices refer to the full output of :func:`_grid_faces` (quad q is faces q, q + nu·nv).
    """
    a, b = np.meshgrid(np.arange(a0, a0 + k) % nu, np.arange(b0, b0 + k) % nv, indexing="ij")
    q = (a * nv + b).ravel()
    side = np.arange(k)
    loop = np.concatenate(
        [
            np.stack([side, 0 * side], 1),
            np.stack([0 * side + k, side], 1),
            np.stack([k - side, 0 * side + k], 1),
            np.stack([0 * side, k - side], 1),
        ]
    )
    return np.concatenate([q, q + nu * nv]), loop


def _drop_unused(orig, target, faces):
    """Remove the vertices no face uses (the inside of the holes)."""
    used = np.zeros(orig.shape[0], dtype=bool)
    used[faces] = True
    index = np.cumsum(used) - 1
    return orig[used], target[used], index[faces]


def _tube(ring_a, ring_b, pos_a, pos_b, first_new, steps):
    """Tube of `steps` segments joining two vertex loops of equal length, by interpolation.

    Returns (new vertex positions, their skeleton points' parameters λ ∈ (0, 1), faces).
    """
    lam = np.arange(1, steps) / steps
    new = (1 - lam[:, None, None]) * pos_a[None] + lam[:, None, None] * pos_b[None]
    count = ring_a.shape[0]
    rings = [ring_a, *(first_new + s * count + np.arange(count) for s in range(steps - 1)), ring_b]
    faces = []
    for r0, r1 in zip(rings[:-1], rings[1:], strict=True):
        faces.append(np.stack([r0, np.roll(r0, -1), np.roll(r1, -1)], 1))
        faces.append(np.stack([r0, np.roll(r1, -1), r1], 1))
    return new.reshape(-1, 3), np.repeat(lam, count), np.concatenate(faces)


def torus_chain(count, nu=48, nv=16, hole=4, gap=0.6, steps=6, seed=0):
    """`count` tori in a row along x, each joined to the next by a tube: genus `count`.

    Returns (original, contracted, faces). The skeleton is `count` circles joined by segments.
    """
    big, small = 1.0, 0.3
    pitch = 2 * (big + small) + gap
    parts, cores, face_sets = [], [], []
    offset = 0
    holes = []
    for t in range(count):
        centre = (t * pitch, 0.0, 0.0)
        orig, core, faces = _torus_surface(nu, nv, big, small, centre)
        grid, removed = {}, []
        h = hole // 2
        if t + 1 < count:  # hole facing +x (u = 0, outer equator v = 0)
            gone, loop = _hole(nu, nv, -h, -h, hole)
            grid["+"] = ((loop[:, 0] - h) % nu) * nv + (loop[:, 1] - h) % nv
            removed.append(gone)
        if t > 0:  # hole facing -x (u = π), mirrored in u so that the loops match
            gone, loop = _hole(nu, nv, nu // 2 - h, -h, hole)
            grid["-"] = ((nu // 2 + h - loop[:, 0]) % nu) * nv + (loop[:, 1] - h) % nv
            removed.append(gone)
        faces = np.delete(faces, np.concatenate(removed), axis=0)
        holes.append({k: v + offset for k, v in grid.items()})
        parts.append(orig)
        cores.append(core)
        face_sets.append(faces + offset)
        offset += orig.shape[0]
    orig, core = np.concatenate(parts), np.concatenate(cores)
    faces = [np.concatenate(face_sets)]
    extra, extra_core = [], []
    for t in range(count - 1):
        ring_a, ring_b = holes[t]["+"], holes[t + 1]["-"]
        new, lam, tube_faces = _tube(ring_a, ring_b, orig[ring_a], orig[ring_b], offset, steps)
        x0, x1 = t * pitch + big, (t + 1) * pitch - big
        extra.append(new)
        extra_core.append(np.stack([x0 + lam * (x1 - x0), 0 * lam, 0 * lam], 1))
        faces.append(tube_faces)
        offset += new.shape[0]
    orig, core, faces = _drop_unused(
        np.concatenate([orig, *extra]), np.concatenate([core, *extra_core]), np.concatenate(faces)
    )
    return orig, _squeeze(orig, core, seed), faces


def tee(nz=48, nv=16, hole=4, length=1.5, steps=12, seed=0):
    """Capped cylinder along z with a capped side branch along +x at mid-height (a 'T').

    Returns (original, contracted, faces, junction point). The skeleton is a tree with 3 leaves.
    """
    height, h = 4.0, hole // 2
    orig, _, faces = cylinder(nz, nv, height=height, seed=seed)
    a0 = nz // 2 - h
    gone, loop = _hole(nz - 1, nv, a0, -h, hole)  # the tube's faces come first, then the caps
    faces = np.delete(faces, gone, axis=0)
    ring = (a0 + loop[:, 0]) * nv + (loop[:, 1] - h) % nv
    n, count = orig.shape[0], ring.size
    far = orig[ring].copy()
    far[:, 0] = orig[ring, 0].max() + length
    far_ring = n + (steps - 1) * count + np.arange(count)
    new, _, tube_faces = _tube(ring, far_ring, orig[ring], far, n, steps)
    tip = n + steps * count
    cap = np.stack([np.full(count, tip), far_ring, np.roll(far_ring, -1)], 1)
    z_mid = orig[ring, 2].mean()
    orig = np.vstack([orig, new, far, [[far[0, 0] + 0.1, 0.0, z_mid]]])
    faces = np.concatenate([faces, tube_faces, cap])
    # Skeleton points: the cylinder's axis for the cylinder, the branch's axis for the branch.
    target = orig * [0, 0, 1]
    branch = np.arange(n, orig.shape[0])
    target[branch] = np.stack(
        [np.clip(orig[branch, 0], 0, None), 0 * branch, np.full(branch.size, z_mid)], 1
    )
    orig, target, faces = _drop_unused(orig, target, faces)
    return orig, _squeeze(orig, target, seed), faces, np.array([0.0, 0.0, z_mid])


def euler_characteristic(n, faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [0, 2]]]), axis=1)
    return n - np.unique(e, axis=0).shape[0] + faces.shape[0]


def graph_summary(c: Collapse):
    k, e = c.nodes.shape[0], c.edges.shape[0]
    adjacency = coo_matrix((np.ones(e), (c.edges[:, 0], c.edges[:, 1])), shape=(k, k))
    components = connected_components(adjacency, directed=False)[0]
    degree = np.bincount(c.edges.ravel(), minlength=k)
    return {
        "nodes": k,
        "edges": e,
        "components": components,
        "cycle_rank": e - k + components,
        "leaves": int((degree == 1).sum()),
        "junctions": int((degree >= 3).sum()),
    }


def check_valid(c: Collapse, contracted: np.ndarray):
    """Structural invariants of every Collapse."""
    n, k = contracted.shape[0], c.nodes.shape[0]
    assert c.node_of_vertex.shape == (n,) and c.node_of_vertex.dtype == np.int64
    assert c.nodes.shape == (k, 3) and c.nodes.dtype == np.float64
    assert c.edges.dtype == np.int64 and c.edges.ndim == 2 and c.edges.shape[1] == 2
    assert c.node_of_vertex.min() >= 0 and c.node_of_vertex.max() < k
    # Every node keeps at least its surviving vertex, and sits where that vertex sits.
    assert np.all(np.bincount(c.node_of_vertex, minlength=k) >= 1)
    survivor = np.full(k, -1)
    hit = np.all(contracted == c.nodes[c.node_of_vertex], axis=1)
    survivor[c.node_of_vertex[hit]] = np.flatnonzero(hit)
    assert np.all(survivor >= 0)
    # Unique, ordered, loop-free edges between existing nodes.
    if c.edges.size:
        assert np.all(c.edges[:, 0] < c.edges[:, 1]) and c.edges.max() < k
        assert np.unique(c.edges, axis=0).shape[0] == c.edges.shape[0]
    assert np.all(np.isfinite(c.nodes))


# --- small analytic cases ------------------------------------------------------------------------


def test_single_triangle_becomes_one_edge():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 0.001, 0]])
    c = collapse(v, np.array([[0, 1, 2]]))
    check_valid(c, v)
    assert c.rounds == 1 and c.nodes.shape[0] == 2 and c.edges.tolist() == [[0, 1]]
    # In a thin triangle the apex is the cheapest to move (F_b = 0.05 against 0.075 for moving an
    # end of the long edge onto it), so the two ends of the long edge survive.
    assert c.node_of_vertex.tolist() == [0, 1, 0] or c.node_of_vertex.tolist() == [0, 1, 1]


def test_no_faces_and_degenerate_faces_are_edges():
    v = np.random.default_rng(1).random((4, 3))
    c = collapse(v, np.array([[0, 1, 1], [2, 3, 3], [2, 2, 2]]))
    assert c.rounds == 0
    assert c.node_of_vertex.tolist() == [0, 1, 2, 3]
    assert c.edges.tolist() == [[0, 1], [2, 3]]
    c = collapse(v, np.zeros((0, 3), dtype=int))
    assert c.rounds == 0 and c.edges.shape == (0, 2) and c.nodes.shape == (4, 3)
    c = collapse(np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    assert c.nodes.shape == (0, 3) and c.node_of_vertex.shape == (0,)


def test_pure_edges_are_kept_and_relabelled():
    # A thin strip of triangles along x plus a dangling edge at its end: a path in the end.
    x = np.linspace(0, 1, 6)
    v = np.concatenate([np.stack([x, 0 * x, 0 * x], 1), np.stack([x, 0 * x + 0.01, 0 * x], 1)])
    v = np.vstack([v, [[2.0, 0, 0]]])
    faces = [[i, i + 1, 6 + i] for i in range(5)] + [[i + 1, 7 + i, 6 + i] for i in range(5)]
    c = collapse(v, np.array(faces + [[5, 12, 12]]))
    check_valid(c, v)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == 0
    assert c.node_of_vertex[12] != c.node_of_vertex[5]
    assert [c.node_of_vertex[5], c.node_of_vertex[12]] in c.edges.tolist()


# --- topology ----------------------------------------------------------------------------------


@pytest.mark.parametrize("nu,nv", [(64, 16), (24, 8), (8, 6), (6, 4), (200, 6), (40, 60)])
def test_torus_keeps_exactly_its_one_loop(nu, nv):
    orig, con, faces = torus(nu, nv)
    c = collapse(con, faces)
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == 1
    # The meridians all died and nothing hangs off the loop: a single cycle.
    assert s["leaves"] == 0 and s["junctions"] == 0
    # Refined nodes lie close to the core circle (radius 1 in the xy-plane, tube radius 0.3).
    # A node that owns only part of a meridian ring is pulled towards that part, so the bound
    # on the worst node is looser.
    nodes = refine_embedding(c.node_of_vertex, c.nodes, con, orig)
    radial = np.hypot(np.hypot(nodes[:, 0], nodes[:, 1]) - 1.0, nodes[:, 2])
    assert np.quantile(radial, 0.9) < 0.05 * 0.3 and radial.max() < 0.5 * 0.3
    # ... and go all the way round.
    angle = np.sort(np.arctan2(nodes[:, 1], nodes[:, 0]))
    assert np.diff(np.concatenate([angle, [angle[0] + 2 * np.pi]])).max() < np.pi / 2


def test_trimesh_torus_keeps_its_loop():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.torus(
        major_radius=1.0, minor_radius=0.3, major_sections=48, minor_sections=12
    )
    v = np.asarray(mesh.vertices)
    core = v * [1, 1, 0]
    core /= np.linalg.norm(core, axis=1, keepdims=True)
    con = _squeeze(v, core, seed=1)
    c = collapse(con, np.asarray(mesh.faces))
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == 1 and s["leaves"] == 0


def test_fat_and_weakly_contracted_torus_keeps_its_loop():
    orig, core, faces = _torus_surface(64, 32, big=1.0, small=0.8)
    rng = np.random.default_rng(3)
    con = core + 0.2 * (orig - core) + 1e-3 * rng.standard_normal(orig.shape)
    s = graph_summary(collapse(con, faces))
    assert s["components"] == 1 and s["cycle_rank"] == 1


def test_cylinder_gives_a_path_along_the_axis():
    orig, con, faces = cylinder()
    c = collapse(con, faces)
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == 0
    assert s["leaves"] <= 4  # two ends, and at most a twig at each cap
    nodes = refine_embedding(c.node_of_vertex, c.nodes, con, orig)
    assert np.hypot(nodes[:, 0], nodes[:, 1]).max() < 0.05 * 0.3
    assert nodes[:, 2].min() < 0.2 and nodes[:, 2].max() > 3.8


@pytest.mark.parametrize("genus", [2, 3])
def test_torus_chain_has_cycle_rank_equal_to_genus(genus):
    orig, con, faces = torus_chain(genus)
    assert euler_characteristic(orig.shape[0], faces) == 2 - 2 * genus  # the test mesh itself
    c = collapse(con, faces)
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == genus
    assert s["junctions"] >= 2 * (genus - 1)  # where the connecting tubes meet the loops


def hole_centres(holes):
    """(holes, 2) centres of the holes of `holed_sheet`: evenly along y = 0.5, x from 0.5 to 2.5."""
    return np.stack([0.5 + np.arange(holes) * 2.0 / max(holes - 1, 1), np.full(holes, 0.5)], 1)


def holed_sheet(holes=3, spacing=0.05, seed=0):
    """Flat triangulated plate [0, 3] × [0, 1] with `holes` round holes of radius 0.25.

    Delaunay triangles whose centroid lies in a hole are dropped. Returns (vertices, faces); its
    cycle rank is `holes`.
    """
    rng = np.random.default_rng(seed)
    centres = hole_centres(holes)
    x, y = np.meshgrid(np.arange(0, 3 + 1e-9, spacing), np.arange(0, 1 + 1e-9, spacing))
    grid = np.stack([x.ravel(), y.ravel()], 1)
    grid[:, 0] += 0.2 * spacing * rng.standard_normal(grid.shape[0]) * (grid[:, 0] % 3 > 0)
    angle = np.arange(32) * 2 * np.pi / 32
    rims = [c + 0.25 * np.stack([np.cos(angle), np.sin(angle)], 1) for c in centres]
    dist = np.linalg.norm(grid[:, None] - centres[None], axis=2).min(axis=1)
    points = np.concatenate([grid[dist > 0.25 + 0.5 * spacing], *rims])
    faces = Delaunay(points).simplices
    mid = points[faces].mean(axis=1)
    faces = faces[np.linalg.norm(mid[:, None] - centres[None], axis=2).min(axis=1) > 0.25]
    vertices = np.concatenate([points, 0 * points[:, :1]], axis=1)
    return vertices, faces


def plate(holes):
    """The 0.2-thick plate around `holed_sheet(holes)` as a closed mesh: the sheet moved up and
    down by 0.1, joined along its boundary (outline and hole rims) by walls."""
    vertices, faces = holed_sheet(holes)
    n = len(vertices)
    sides = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    edge, count = np.unique(sides, axis=0, return_counts=True)
    a, b = edge[count == 1].T
    walls = np.concatenate([np.stack([a, b, b + n], 1), np.stack([a, b + n, a + n], 1)])
    top, bottom = vertices + [0, 0, 0.1], vertices - [0, 0, 0.1]
    closed = np.concatenate([faces, faces[:, ::-1] + n, walls])
    return np.concatenate([top, bottom]), closed


@pytest.mark.parametrize("holes", [1, 3])
def test_solid_aware_collapse_keeps_the_holes_of_a_plate(holes):
    # A thick plate contracts to a sheet, shrunk as a whole; its holes are loops of the
    # skeleton, because no disc inside the plate fills them. Where the contraction also pinched
    # a hole's rim onto a point, its loop is as short as a tube's meridian and the cost alone
    # kills it; the inside test keeps it.
    vertices, faces = holed_sheet(holes)
    assert euler_characteristic(vertices.shape[0], faces) == 1 - holes  # the test mesh itself
    centres = hole_centres(holes)
    dist = np.linalg.norm(vertices[:, None, :2] - centres[None], axis=2)
    near, rim = centres[dist.argmin(axis=1)], dist.min(axis=1) < 0.3
    pinched = vertices.copy()
    pinched[rim, :2] = near[rim] + 0.02 * (vertices[rim, :2] - near[rim])
    shrunk = (vertices - [1.5, 0.5, 0]) * [0.3, 0.3, 0.0]
    solid_v, solid_f = plate(holes)
    assert euler_characteristic(len(solid_v), solid_f) == 2 - 2 * holes  # genus = holes
    solid = FaceTree(solid_v, solid_f)
    for contracted in (vertices, shrunk, pinched):
        c = collapse(contracted, faces, original=vertices, solid=solid)
        check_valid(c, contracted)
        s = graph_summary(c)
        assert s["components"] == 1 and s["cycle_rank"] == holes
    assert graph_summary(collapse(pinched, faces))["cycle_rank"] == 0


@pytest.mark.parametrize(
    "mesh", [torus(64, 16), torus(8, 6), torus_chain(3)], ids=["64x16", "8x6", "chain3"]
)
def test_solid_aware_collapse_still_kills_tube_meridians(mesh):
    orig, con, faces = mesh
    genus = 3 if con.shape[0] > 64 * 16 else 1
    c = collapse(con, faces, original=orig, solid=FaceTree(orig, faces))
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == genus


class _NoDiscs:
    """A solid in which no loop bounds a disc: every collapse that kills a 3-cycle is refused."""

    def inside(self, points, level=0.5):
        return np.zeros(len(points), dtype=bool)

    def crosses(self, triangles):
        return np.ones(len(triangles), dtype=bool)


@pytest.mark.parametrize(
    "mesh, b1", [(torus(24, 8), 2), (cylinder(12, 8), 0), (torus_chain(2), 4)],
    ids=["torus", "capped-cylinder", "chain2"],
)
def test_refused_collapses_give_way_to_elementary_collapses_that_keep_every_loop(mesh, b1):
    # With no loop allowed to die, the surgery gets stuck with triangles left; it then removes
    # triangles with a free edge, or opens a closed pocket, neither of which changes the first
    # Betti number. So the skeleton keeps all 2g loops of the surface (a meridian and a
    # longitude per handle), and the sphere-like cylinder none.
    orig, con, faces = mesh
    assert euler_characteristic(len(orig), faces) == 2 - b1
    c = collapse(con, faces, original=orig, solid=_NoDiscs())
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == b1
    if b1:
        # Stuck at some point: a closed surface is one pocket until a triangle is opened.
        assert c.removed > 0 and c.opened >= 1


class _AllDiscs:
    """A solid in which every loop bounds a disc: the geometry never refuses a collapse."""

    def inside(self, points, level=0.5):
        return np.ones(len(points), dtype=bool)

    def crosses(self, triangles):
        return np.zeros(len(triangles), dtype=bool)


@pytest.mark.parametrize("mesh, genus", [(torus(8, 6), 1), (torus(64, 16), 1),
                                         (torus_chain(3), 3)], ids=["8x6", "64x16", "chain3"])
def test_no_more_than_g_classes_die_whatever_the_geometry_allows(mesh, genus):
    # The surface has 2g classes; once g independent ones have died (the meridians), the
    # homology refuses every collapse that would kill another, so g loops are left even where
    # the solid would let every loop die.
    orig, con, faces = mesh
    c = collapse(con, faces, original=orig, solid=_AllDiscs())
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == genus


def test_solid_aware_collapse_rejects_bad_arguments():
    tri = np.array([[0, 1, 2]])
    with pytest.raises(InputError, match="original"):
        collapse(np.zeros((3, 3)), tri, original=np.zeros((2, 3)),
                 solid=FaceTree(np.eye(3), tri))
    with pytest.raises(InputError, match="both or neither"):
        collapse(np.zeros((3, 3)), tri, original=np.zeros((3, 3)))


def test_tee_gives_a_tree_with_a_junction():
    orig, con, faces, junction = tee()
    assert euler_characteristic(orig.shape[0], faces) == 2  # a sphere
    c = collapse(con, faces)
    check_valid(c, con)
    s = graph_summary(c)
    assert s["components"] == 1 and s["cycle_rank"] == 0
    assert 3 <= s["leaves"] <= 6 and s["junctions"] >= 1
    degree = np.bincount(c.edges.ravel(), minlength=c.nodes.shape[0])
    nodes = refine_embedding(c.node_of_vertex, c.nodes, con, orig)
    assert np.linalg.norm(nodes[degree >= 3] - junction, axis=1).min() < 0.5


# --- the rounds ----------------------------------------------------------------------------------


def _neighbours(surgery):
    sets = [set() for _ in range(surgery.m)]
    for a, b in surgery.edges():
        sets[a].add(b)
        sets[b].add(a)
    return sets


@pytest.mark.parametrize(
    "mesh",
    [torus(24, 3), torus(24, 4), torus(16, 4, seed=5), torus(64, 16), cylinder(20, 4)],
    ids=["torus24x3", "torus24x4", "torus16x4", "torus64x16", "cylinder20x4"],
)
def test_rounds_merge_no_more_than_their_collapses_alone(mesh):
    # A collapse i → j merges the edge pairs (i, k), (j, k) for the common neighbours k of i and
    # j; every merge kills one independent cycle of the graph. Within a round, collapses must
    # not create common neighbours for one another (e.g. by shortening the same 4-cycle), so the
    # merges of a round are at most the sum of the merges of its collapses taken alone.
    _, con, faces = mesh
    surgery = _Surgery(con, faces.astype(np.int64), (1.0, 0.1))
    while surgery.faces.shape[1]:
        before = surgery.edges().shape[0]
        nbr = _neighbours(surgery)
        src, dst = surgery.step()
        used = np.concatenate([src, dst])
        assert np.unique(used).size == used.size  # no vertex in two collapses
        alone = sum(len(nbr[i] & nbr[j]) for i, j in zip(src, dst, strict=True))
        merged = before - src.size - surgery.edges().shape[0]
        assert merged <= alone


def test_vertex_order_does_not_matter():
    orig, con, faces = torus(48, 12, seed=2)
    c = collapse(con, faces)
    perm = np.random.default_rng(7).permutation(con.shape[0])
    inverse = np.argsort(perm)
    f2 = inverse[faces][np.random.default_rng(8).permutation(faces.shape[0])]
    f2 = np.roll(f2, 1, axis=1)  # rotate the corners, too
    c2 = collapse(con[perm], f2)
    s, s2 = graph_summary(c), graph_summary(c2)
    assert s == s2
    # The same skeleton up to renumbering: same node positions, same edges between them.
    assert np.array_equal(np.sort(c.nodes, axis=0), np.sort(c2.nodes, axis=0))
    key = {tuple(p): i for i, p in enumerate(c.nodes)}
    relabel = np.array([key[tuple(p)] for p in c2.nodes])
    e2 = np.sort(relabel[c2.edges], axis=1)
    assert sorted(map(tuple, e2)) == sorted(map(tuple, c.edges))
    assert np.array_equal(relabel[c2.node_of_vertex][inverse], c.node_of_vertex)


def test_deterministic():
    _, con, faces = torus_chain(2)
    a, b = collapse(con, faces), collapse(con, faces)
    for name in ("node_of_vertex", "nodes", "edges"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.rounds == b.rounds


def test_invariant_to_scale_and_translation():
    _, con, faces = torus(40, 10, seed=4)
    c = collapse(con, faces)
    scaled = collapse(con * 1024.0, faces)  # a power of two: bit-identical costs
    assert np.array_equal(scaled.node_of_vertex, c.node_of_vertex)
    assert np.array_equal(scaled.edges, c.edges)
    moved = collapse(con + [1e3, -2e3, 5e2], faces)
    assert graph_summary(moved) == graph_summary(c)


def test_coincident_vertices_give_no_nan():
    orig, con, faces = torus(32, 8)
    con = con.copy()
    con[8:16] = con[8]  # one whole meridian on a single point: zero-length edges
    con[100] = con[101]
    with np.errstate(divide="raise", invalid="raise"):
        c = collapse(con, faces)
    check_valid(c, con)
    assert graph_summary(c)["cycle_rank"] == 1
    # Everything on one point: nothing to order by but the indices, still a valid graph.
    with np.errstate(divide="raise", invalid="raise"):
        c = collapse(np.zeros_like(con), faces)
    check_valid(c, np.zeros_like(con))
    assert c.edges.shape[0] >= c.nodes.shape[0] - 1


def test_rounds_grow_slowly_and_large_mesh_is_fast():
    rounds = {}
    for nu, nv in [(100, 10), (1000, 100)]:
        _, con, faces = torus(nu, nv)
        start = time.perf_counter()
        c = collapse(con, faces)
        elapsed = time.perf_counter() - start
        s = graph_summary(c)
        assert s["cycle_rank"] == 1 and s["components"] == 1
        rounds[nu * nv] = c.rounds
    assert rounds[100_000] <= 3 * rounds[1_000]  # 100× the vertices, at most 3× the rounds (6, 15)
    assert elapsed < 60.0  # about 1 s on one core; generous for slow shared machines


def test_unique_faces_without_packed_keys():
    # Above about 2 million vertices faces cannot be packed into one int64 key; the lexsort
    # path must give the same answer.
    rng = np.random.default_rng(0)
    for m in (50, 3_000_000):
        t = np.sort(rng.integers(0, m, size=(3, 400)), axis=0)
        t = np.concatenate([t, t[:, :50]], axis=1)
        t = t[:, (t[0] != t[1]) & (t[1] != t[2])]
        got = _unique_faces(t, m)
        assert np.array_equal(got.T, np.unique(t.T, axis=0))


# --- refine_embedding ----------------------------------------------------------------------------


def test_refine_embedding_adds_the_mean_displacement():
    node_of_vertex = np.array([0, 0, 1, 2, 2, 2])
    nodes = np.array([[0.0, 0, 0], [1, 1, 1], [5, 5, 5]])
    contracted = np.arange(18, dtype=float).reshape(6, 3)
    original = contracted + np.array(
        [[1, 0, 0], [3, 0, 0], [0, 2, 0], [0, 0, 1], [0, 0, 2], [0, 0, 6]], dtype=float
    )
    out = refine_embedding(node_of_vertex, nodes, contracted, original)
    assert np.allclose(out, [[2, 0, 0], [1, 3, 1], [5, 5, 8]])
    # A node without vertices stays put.
    out = refine_embedding(node_of_vertex, np.vstack([nodes, [[9, 9, 9]]]), contracted, original)
    assert np.allclose(out[3], [9, 9, 9])


def test_refine_embedding_recovers_shifted_axis():
    # Contraction that also shifted the tube sideways: refinement moves the nodes back.
    orig, con, faces = cylinder()
    shifted = con + [0.05, 0.0, 0.0]
    c = collapse(shifted, faces)
    nodes = refine_embedding(c.node_of_vertex, c.nodes, shifted, orig)
    assert np.abs(c.nodes[:, 0]).min() > 0.04
    assert np.abs(nodes[:, 0]).max() < 0.02


# --- input errors --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "vertices,faces",
    [
        (np.zeros((3, 2)), [[0, 1, 2]]),
        (np.zeros((3, 3)), [[0, 1]]),
        (np.zeros((3, 3)), [[0, 1, 3]]),
        (np.zeros((3, 3)), [[0, 1, -1]]),
        (np.zeros((3, 3)), [[0.0, 1.0, 2.0]]),
        (np.full((3, 3), np.nan), [[0, 1, 2]]),
    ],
)
def test_collapse_rejects_bad_input(vertices, faces):
    with pytest.raises(InputError, match="collapse"):
        collapse(vertices, np.asarray(faces))


def test_collapse_rejects_negative_weights():
    with pytest.raises(InputError, match="sampling_weight"):
        collapse(np.zeros((3, 3)), np.array([[0, 1, 2]]), sampling_weight=-1.0)


def test_refine_embedding_rejects_bad_input():
    good = (np.array([0, 1]), np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)))
    with pytest.raises(InputError, match="outside"):
        refine_embedding(np.array([0, 2]), *good[1:])
    with pytest.raises(InputError, match="shape"):
        refine_embedding(good[0], good[1], np.zeros((3, 3)), good[3])
    with pytest.raises(InputError, match="integer"):
        refine_embedding(good[0].astype(float), *good[1:])
