"""Rig structure, geodesic skin weights (seed eq. 3–4), and rig files."""

import functools

import numpy as np
import pytest

import jaxskel
from jaxskel.errors import InputError
from jaxskel.rig import hierarchy, read_dmat, read_tgf, split_branches


@functools.cache
def _y(influences=4, smooth=False):
    f = jaxskel.shapes.y_shape()
    skel = _y_skeleton()
    return f, jaxskel.rig((f.vertices, f.faces), skel, influences, smooth=smooth)


@functools.cache
def _y_skeleton():
    f = jaxskel.shapes.y_shape()
    return jaxskel.skeletonize((f.vertices, f.faces))


def test_hierarchy_is_breadth_first_and_cuts_loops():
    nodes = np.zeros((5, 3))
    edges = np.array([[0, 1], [1, 2], [2, 0], [2, 3], [4, 3]])  # a triangle with a tail
    order, parents = hierarchy(nodes, edges, root=2)
    assert order[0] == 2 and parents[0] == -1
    assert sorted(order.tolist()) == list(range(5))
    assert all(parents[j] < j for j in range(1, 5))
    assert (parents >= 0).sum() == 4  # a tree: the loop is cut


def test_each_branch_of_a_junction_gets_its_own_joint():
    joints = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    parents = np.array([-1, 0, 0, 0])
    j, p, node = split_branches(joints, parents, np.arange(4))
    assert len(j) == 7 and (p[1:] < np.arange(1, 7)).all() and p[0] == -1
    at_root = np.flatnonzero(np.linalg.norm(j, axis=1) == 0)
    assert len(at_root) == 4  # the junction and one joint per branch
    tips = np.flatnonzero(np.linalg.norm(j, axis=1) == 1)
    assert set(p[tips]) <= set(at_root[1:])  # each tip hangs from its own branch joint
    assert len(set(p[tips])) == 3


@pytest.mark.parametrize("influences", [1, 4])
def test_weights_are_a_partition_of_unity_with_at_most_the_influences(influences):
    f, r = _y(influences)
    w = r.weights.toarray()
    assert w.shape == (len(f.vertices), len(r.joints))
    assert (w >= 0).all()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert ((w > 0).sum(axis=1) <= influences).all()
    assert r.parents[0] == -1 and (r.parents[1:] < np.arange(1, len(r.parents))).all()


def test_each_limb_tip_is_dominated_by_its_own_joint():
    f, r = _y()
    tips = [np.asarray(a)[-1] for a in f.axes]  # the axis ends at the limb tips
    near = [np.argsort(np.linalg.norm(f.vertices - t, axis=1))[:20] for t in tips]
    owners = [np.bincount(r.dominant[i]).argmax() for i in near]
    assert len(set(owners)) == len(tips)


def test_smooth_weights_vary_less_across_edges():
    f, plain = _y()
    _, smooth = _y(smooth=True)
    e = np.concatenate([f.faces[:, [0, 1]], f.faces[:, [1, 2]]])

    def roughness(r):
        w = r.weights.toarray()
        return np.abs(w[e[:, 0]] - w[e[:, 1]]).sum()

    ws = smooth.weights.toarray()
    np.testing.assert_allclose(ws.sum(axis=1), 1.0, atol=1e-6)
    assert (ws >= 0).all() and ((ws > 0).sum(axis=1) <= 4).all()
    assert roughness(smooth) < roughness(plain)


def test_rig_files_round_trip(tmp_path):
    f, r = _y()
    back = jaxskel.Rig.load(r.save(tmp_path / "y.npz"))
    np.testing.assert_array_equal(back.joint_index, r.joint_index)
    r.save(tmp_path / "y.dmat")
    w = read_dmat(tmp_path / "y.dmat")
    np.testing.assert_allclose(w, r.weights.toarray(), atol=1e-15)
    joints, bones = read_tgf(tmp_path / "y.tgf")
    np.testing.assert_allclose(joints, r.joints)
    assert len(bones) == (r.parents >= 0).sum()
    g = jaxskel.Rig.load(r.save(tmp_path / "y.glb"))
    np.testing.assert_array_equal(g.parents, r.parents)
    np.testing.assert_allclose(g.joints, r.joints, atol=1e-5)
    np.testing.assert_allclose(g.weights.toarray(), r.weights.toarray(), atol=1e-6)
    with pytest.raises(InputError, match="glb"):
        r.save(tmp_path / "y.fbx")


def test_a_point_cloud_can_be_rigged():
    f = jaxskel.shapes.y_shape()
    pts = f.vertices[::2]
    r = jaxskel.rig(pts)
    assert r.joint_index.shape[0] == len(pts) and len(r.faces) == 0
    np.testing.assert_allclose(r.weights.sum(axis=1), 1.0, atol=1e-6)
    with pytest.raises(InputError, match="npz"):
        r.save("cloud.glb")


def test_bad_rig_requests_are_rejected():
    f = jaxskel.shapes.y_shape()
    skel = _y_skeleton()
    with pytest.raises(InputError, match="influences"):
        jaxskel.rig((f.vertices, f.faces), skel, influences=0)
    other = jaxskel.shapes.cylinder()
    with pytest.raises(InputError, match="skeleton"):
        jaxskel.rig((other.vertices, other.faces), skel)
    with pytest.raises(InputError, match="MeshGraph"):
        jaxskel.rig(jaxskel.load((f.vertices, f.faces)), skel)
