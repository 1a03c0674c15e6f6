"""Skeleton sheets: the complex's loops, the two-sided-sheet test, and sheets on the seed's
C- and S-shaped walls with the SDF centring term."""

import functools
import json

import numpy as np
import pytest

import jaxskel
from jaxskel import quality
from jaxskel.sheet import first_betti, sheet_complex, sheet_vertices

NO_FACES = np.zeros((0, 3), np.int64)


def test_first_betti_counts_loops_that_no_triangle_fills():
    tri = np.array([[0, 1, 2]])
    ring = np.array([[0, 1], [1, 2], [0, 2]])
    assert first_betti(3, ring, NO_FACES) == 1
    assert first_betti(3, ring, tri) == 0
    assert first_betti(3, np.zeros((0, 2), np.int64), tri) == 0  # the triangle brings its edges
    # The surface of a tetrahedron encloses a pocket but has no open loop.
    tet = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    assert first_betti(4, np.zeros((0, 2), np.int64), tet) == 0
    # An annulus of 8 triangles between a square and a smaller square: one hole.
    outer, inner = [0, 1, 2, 3], [4, 5, 6, 7]
    ann = [[outer[i], outer[(i + 1) % 4], inner[i]] for i in range(4)]
    ann += [[outer[(i + 1) % 4], inner[(i + 1) % 4], inner[i]] for i in range(4)]
    assert first_betti(8, np.zeros((0, 2), np.int64), np.array(ann)) == 1
    # Two components, a tree and a bare loop.
    assert first_betti(6, np.array([[0, 1], [1, 2], [3, 4], [4, 5], [3, 5]]), NO_FACES) == 1


def test_skeleton_cycle_rank_uses_the_triangles():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 2, 0]], float)
    edges = np.array([[0, 1], [1, 2], [0, 2], [2, 3]])
    s = jaxskel.Skeleton(nodes, edges, np.zeros(1, np.int64), np.ones(4))
    assert s.cycle_rank == 1
    assert s.with_(faces=np.array([[0, 1, 2]])).cycle_rank == 0


def test_two_sided_sheet_is_found_and_a_tube_is_not():
    # Two sides of a thin wall, contracted onto one plane: normals ±z, positions interleaved.
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0), indexing="ij"), -1).reshape(-1, 2)
    top = np.c_[g, np.full(len(g), 1e-3)]
    bottom = np.c_[g + 0.5, np.zeros(len(g))]
    x = np.concatenate([top, bottom])
    up = np.tile([0, 0, 1.0], (len(g), 1))
    normals = np.concatenate([up, -up])
    from scipy.spatial import Delaunay

    tri = Delaunay(g).simplices
    faces = np.concatenate([tri, tri + len(g)])
    assert sheet_vertices(x, normals, faces).mean() > 0.9
    # A tube collapsed to its axis: its normals fan out over a circle.
    angle = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    z = np.arange(40.0)
    axis = np.repeat(np.c_[np.zeros(40), np.zeros(40), z], 12, axis=0)
    ring = np.tile(np.c_[np.cos(angle), np.sin(angle), np.zeros(12)], (40, 1))
    i, j = np.meshgrid(np.arange(39), np.arange(12), indexing="ij")
    a, b = i * 12 + j, i * 12 + (j + 1) % 12
    quads = np.stack([a, b, a + 12, b, b + 12, a + 12], -1).reshape(-1, 3)
    assert not sheet_vertices(axis + 1e-3 * ring, ring, quads).any()


def test_sheet_complex_merges_the_two_sides():
    faces = np.array([[0, 1, 2], [3, 5, 4], [0, 1, 6]])
    node = np.array([0, 1, 2, 0, 1, 2, 1])  # face 2 collapses to an edge
    tri, edges = sheet_complex(faces, node, np.ones(3, bool))
    np.testing.assert_array_equal(tri, [[0, 1, 2]])
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2]])


@functools.cache
def _wall(name: str, sdf: bool):
    fig = getattr(jaxskel.shapes, name)()
    p = jaxskel.ContractionParams.with_sdf() if sdf else jaxskel.ContractionParams()
    return fig, jaxskel.skeletonize((fig.vertices, fig.faces), p)


@pytest.mark.parametrize("name", ["c_shape", "s_shape"])
def test_sdf_centring_turns_a_non_convex_wall_into_a_sheet_inside_it(name):
    fig, s = _wall(name, True)
    assert len(s.faces) > 100
    assert s.cycle_rank == 0
    assert (s.vertex_node >= 0).all() and np.isfinite(s.nodes).all()
    tree = jaxskel.load((fig.vertices, fig.faces)).face_tree()
    assert tree.inside(s.nodes).all()
    # Sheet triangles lie inside too (their centroids).
    assert tree.inside(s.nodes[s.faces].mean(axis=1)).mean() > 0.99
    assert s.diagnostics["reliability"] > 0.99
    # The sheet follows the medial surface of the wall: its nodes are within half the wall's
    # thickness of it.
    sv, _, sr = fig.sheet
    from scipy.spatial import cKDTree

    d, _ = cKDTree(sv).query(s.nodes[np.unique(s.faces)])
    assert np.median(d) < 0.5 * sr[0]


def test_plain_contraction_of_the_c_wall_is_a_curve_that_sees_less():
    fig, plain = _wall("c_shape", False)
    _, sheet = _wall("c_shape", True)
    assert len(plain.faces) == 0
    rel = quality.reliability(fig.vertices, fig.faces, fig.vertices,
                              plain.nodes[plain.vertex_node])
    assert rel < sheet.diagnostics["reliability"]


def test_sheet_faces_are_saved(tmp_path):
    _, s = _wall("c_shape", True)
    back = jaxskel.Skeleton.load(s.save(tmp_path / "s.json"))
    np.testing.assert_array_equal(back.faces, s.faces)
    assert back.cycle_rank == s.cycle_rank
    obj = s.save(tmp_path / "s.obj").read_text()
    assert obj.count("\nf ") == len(s.faces)
    assert json.loads((tmp_path / "s.json").read_text())["faces"]
