"""Face tree queries that the solid-aware surgery asks: surface crossings and the inside level."""

from __future__ import annotations

import numpy as np
import trimesh

from jaxskel.bvh import FaceTree


def _segment_hits(p, q, a, b, c):
    """(S, T) bool: segment p→q (S, 3) meets triangle (a, b, c) (T, 3), brute force."""
    d = q - p
    e1, e2 = b - a, c - a
    pv = np.cross(d[:, None], e2[None])
    det = np.einsum("stx,tx->st", pv, e1)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = p[:, None] - a[None]
    u = np.einsum("stx,stx->st", tv, pv) * inv
    qv = np.cross(tv, e1[None])
    v = np.einsum("sx,stx->st", d, qv) * inv
    t = np.einsum("stx,tx->st", qv, e2) * inv
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def test_crosses_sees_faces_and_edges_through_a_triangle():
    box = trimesh.creation.box()  # [-0.5, 0.5]³
    tree = FaceTree(np.asarray(box.vertices), np.asarray(box.faces))
    triangles = np.array([
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]],        # inside
        [[0, 0, 0], [1, 0, 0], [0, 1, 0]],            # its sides leave through two faces
        [[-2, -2, 0], [2, -2, 0], [0, 3, 0]],         # the box's vertical edges pierce it
        [[2, 2, 2], [3, 2, 2], [2, 3, 2]],            # outside
        [[0, 0, 0], [0, 0, 0], [0, 0, 0]],            # degenerate
    ], dtype=float)
    assert tree.crosses(triangles).tolist() == [False, True, True, False, False]
    assert tree.crosses(np.zeros((0, 3, 3))).shape == (0,)


def test_crosses_agrees_with_brute_force_on_a_torus():
    mesh = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=24,
                                  minor_sections=12)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    rng = np.random.default_rng(0)
    centre = rng.uniform(-1.4, 1.4, (300, 1, 3))
    triangles = centre + rng.normal(scale=rng.uniform(0.02, 0.6, (300, 1, 1)), size=(300, 3, 3))
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    sides = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges = np.unique(sides, axis=0)
    through = _segment_hits(v[edges[:, 0]], v[edges[:, 1]], a, b, c).any(axis=0)
    out = np.zeros(len(triangles), dtype=bool)
    for p, q in ((a, b), (b, c), (c, a)):
        out |= _segment_hits(p, q, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]).any(axis=1)
    expected = through | out
    assert 30 < expected.sum() < 270  # both kinds of triangle are tested
    assert np.array_equal(FaceTree(v, f).crosses(triangles), expected)


def test_inside_level_below_half_counts_the_surface_as_inside():
    box = trimesh.creation.box()
    tree = FaceTree(np.asarray(box.vertices), np.asarray(box.faces))
    points = np.array([[0.0, 0, 0], [0.0, 0.1, 0.5], [0, 0, 0.7]])  # inside, on a face, outside
    assert tree.inside(points, level=0.25).tolist() == [True, True, False]
    assert tree.inside(points[[0, 2]]).tolist() == [True, False]


def test_winding_of_many_points_in_threads_matches_one_range_and_a_sphere():
    from jaxskel import bvh, threads

    sphere = trimesh.creation.icosphere(subdivisions=3)
    tree = FaceTree(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    rng = np.random.default_rng(0)
    points = rng.uniform(-1.5, 1.5, (3000, 3))
    w = tree.winding(points, 2.0)
    one = tree._winding(points, 2.0)  # the whole set as one range
    np.testing.assert_allclose(w, one, atol=1e-12)
    r = np.linalg.norm(points, axis=1)
    clear = np.abs(r - 1.0) > 0.05  # away from the faceted surface
    np.testing.assert_array_equal(np.abs(w[clear]) > 0.5, r[clear] < 1.0)
    assert threads.WORKERS == 1 or len(points) // bvh._QUERIES_PER_WORKER > 1
