import numpy as np
import pytest

from jaxskel import quality, shapes
from jaxskel.bvh import FaceTree
from jaxskel.limbs import grow_limbs, uncovered_parts
from jaxskel.meshgraph import vertex_normals
from jaxskel.skeleton import Skeleton


def _figure(part):
    """A body capsule along z (radius 0.5) and one ``part`` SDF joined to it: the closed mesh
    (its triangles face outwards) and the arguments of ``grow_limbs`` after the skeleton."""

    def sdf(p):
        return np.minimum(shapes.capsule_sdf(p, [0, 0, -1.5], [0, 0, 1.5], 0.5), part(p))

    v, f = shapes.implicit_mesh(sdf, [-0.8, -0.8, -2.2], [1.6, 0.8, 2.2], 44)
    assert quality.is_closed_manifold(f)
    return v, f, (v, v, f, -vertex_normals(v, f), FaceTree(v, f))


def _body_skeleton(v):
    nodes = np.array([[0, 0, z] for z in np.linspace(-1.5, 1.5, 9)], dtype=float)
    edges = np.stack([np.arange(8), np.arange(1, 9)], axis=1)
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    return Skeleton.from_graph(nodes, edges, vn, v)


def test_a_stubby_limb_without_a_branch_gets_one():
    # A leg of radius 0.3 reaching 0.7 beyond the body's surface: the body's chain alone
    # leaves it uncovered.
    v, f, mesh = _figure(lambda p: shapes.capsule_sdf(p, [0, 0, 0], [0.9, 0, 0], 0.3))
    skel = _body_skeleton(v)
    before = quality.uncovered(v, f, skel.nodes, skel.edges)
    assert before > 0.03
    out, info = grow_limbs(skel, *mesh)
    assert info["grown_limbs"] == 1
    assert len(out.leaves) == 3 and out.cycle_rank == 0
    assert quality.uncovered(v, f, out.nodes, out.edges) < 0.25 * before
    assert quality.inside_fraction(v, f, out.nodes, out.edges) == 1.0
    # The leg's vertices go to the new branch, whose tip lies inside the leg's end.
    tip = out.nodes[out.leaves[np.argmax(out.nodes[out.leaves, 0])]]
    assert 0.6 < tip[0] < 1.2 and abs(tip[1]) < 0.1 and abs(tip[2]) < 0.1
    leg = v[:, 0] > 0.8
    assert np.all(out.nodes[out.vertex_node[leg], 0] > 0.4)


def test_a_flat_fin_gets_no_branch():
    # A plate 0.08 thick and 0.9 wide standing off the body: uncovered, but no curve covers it.
    def fin(p):
        q = np.abs(np.asarray(p) - [0.8, 0, 0]) - [0.4, 0.04, 0.45]
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)

    v, f, mesh = _figure(fin)
    skel = _body_skeleton(v)
    out, info = grow_limbs(skel, *mesh)
    assert info["uncovered_parts"] >= 1 and info["grown_limbs"] == 0
    assert out is skel


def test_a_covered_skeleton_is_left_alone():
    v, f, mesh = _figure(lambda p: np.full(len(p), 10.0))
    skel = _body_skeleton(v)
    out, info = grow_limbs(skel, *mesh)
    assert info == {"uncovered_parts": 0, "grown_limbs": 0} and out is skel


def test_uncovered_parts_are_connected_and_ordered_by_area():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 2, 0]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    parts = uncovered_parts(v, f, np.ones(6), np.zeros(6), min_share=0.0)
    assert [p.tolist() for p in parts] == [[3, 4, 5], [0, 1, 2]]
    assert uncovered_parts(v, f, np.ones(6), np.full(6, 2.0)) == []


@pytest.mark.parametrize("seed", [0])
def test_grown_limbs_do_not_depend_on_vertex_order(seed):
    v, f, mesh = _figure(lambda p: shapes.capsule_sdf(p, [0, 0, 0], [0.9, 0, 0], 0.3))
    perm = np.random.default_rng(seed).permutation(len(v))
    inv = np.argsort(perm)
    a, _ = grow_limbs(_body_skeleton(v), *mesh)
    v2, f2 = v[perm], inv[f]
    b, _ = grow_limbs(_body_skeleton(v2), v2, v2, f2, -vertex_normals(v2, f2), FaceTree(v2, f2))
    np.testing.assert_allclose(a.nodes, b.nodes, atol=1e-9)
    np.testing.assert_array_equal(a.vertex_node[perm], b.vertex_node)
