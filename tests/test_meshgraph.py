import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

import jaxskel
from jaxskel.meshgraph import MeshGraph


def _slots(g: MeshGraph):
    i = np.repeat(np.arange(g.n), g.ring.shape[1])[g.ring_mask.ravel()]
    j = g.ring[g.ring_mask]
    return set(zip(i.tolist(), j.tolist(), strict=True))


def test_icosphere_neighbourhoods_are_one_rings():
    m = trimesh.creation.icosphere(subdivisions=2)
    g = jaxskel.load(m)
    assert g.n == len(m.vertices)
    assert g.report["closed"] and g.report["components"] == 1
    slots = _slots(g)
    edges = {tuple(e) for e in m.edges_unique.tolist()}
    assert slots == edges | {(b, a) for a, b in edges}
    # Every slot on a closed manifold has exactly two opposite vertices, forming triangles.
    assert g.opposite_mask[g.ring_mask].all()
    faces = {tuple(sorted(f)) for f in m.faces.tolist()}
    i, k = np.nonzero(g.ring_mask)
    for p in range(2):
        tri = np.sort(np.stack([i, g.ring[i, k], g.opposite[i, k, p]], 1), axis=1)
        assert {tuple(t) for t in tri.tolist()} <= faces


def test_soup_is_welded_and_mapped(rng):
    m = trimesh.creation.box()
    soup = m.vertices[m.faces].reshape(-1, 3)  # 36 vertices, every face on its own
    faces = np.arange(len(soup)).reshape(-1, 3)
    g = jaxskel.load((soup, faces))
    assert g.n == 8 and g.report["welded"] == 28 and g.report["closed"]
    np.testing.assert_allclose(g.vertices[g.vertex_of_input], soup, atol=1e-12)


def test_degenerate_duplicate_and_unreferenced():
    m = trimesh.creation.icosphere(subdivisions=1)
    v = np.vstack([m.vertices, [[5.0, 5.0, 5.0]]])  # an unreferenced vertex
    f = np.vstack([m.faces, m.faces[:3], m.faces[:2, ::-1], [[0, 0, 1]], [[0, 1, 1]]])
    g = jaxskel.load((v, f))
    assert g.report["duplicate_faces"] == 5
    assert g.report["degenerate_faces"] == 2
    assert g.report["unreferenced_vertices"] == 1
    assert len(g.faces) == len(m.faces)
    assert 0 <= g.vertex_of_input[-1] < g.n


def test_units_and_rigid_motion_do_not_change_normalised_graph(rng):
    m = trimesh.creation.icosphere(subdivisions=2)
    g1 = jaxskel.load(m)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v2 = (m.vertices @ q.T) * 1000.0 + np.array([3e3, -2e3, 7e2])
    g2 = jaxskel.load((v2, m.faces))
    np.testing.assert_array_equal(g1.ring, g2.ring)
    np.testing.assert_allclose(g2.positions, g1.positions @ q.T, atol=1e-9)
    np.testing.assert_allclose(g2.vertices, v2, rtol=1e-12, atol=1e-9)


def test_the_canonical_twin_has_the_same_bits_for_every_placement():
    from jaxskel.meshgraph import canonical

    f = jaxskel.shapes.quadruped(resolution=24)
    q = Rotation.from_euler("zyx", [2.1, -0.4, 0.9]).as_matrix()
    shift = np.array([10.0, -3.0, 7.0])
    g1 = jaxskel.load((f.vertices, f.faces))
    g2 = jaxskel.load(((f.vertices @ q.T) * 250.0 + shift, f.faces))
    # Turned into the principal frame, the two differ in their last bits ...
    assert not np.array_equal(g1.positions @ g1.axes, g2.positions @ g2.axes)
    (t1, frame1), (t2, frame2) = canonical(g1), canonical(g2)
    # ... and on the grid they are the same numbers.
    np.testing.assert_array_equal(t1.positions, t2.positions)
    np.testing.assert_array_equal(t1.input_vertices, t2.input_vertices)
    assert t1.scale == 1.0 and not t1.center.any()
    for g, t, frame in ((g1, t1, frame1), (g2, t2, frame2)):
        np.testing.assert_allclose(frame.back(t.input_vertices), g.input_vertices,
                                   atol=2.0 ** -26 * frame.scale)


def test_touching_components_are_bridged():
    a = trimesh.creation.icosphere(subdivisions=2)
    b = a.copy()
    b.apply_translation([2.0 + 1e-3, 0, 0])  # touching spheres (gap ≪ edge length)
    far = a.copy()
    far.apply_translation([0, 10.0, 0])
    g = jaxskel.load(trimesh.util.concatenate([a, b]))
    assert g.report["bridges"] > 0 and g.report["components"] == 1
    g2 = jaxskel.load(trimesh.util.concatenate([a, far]))
    assert g2.report["bridges"] == 0 and g2.report["components"] == 2
    assert jaxskel.load(trimesh.util.concatenate([a, b]), bridge=False).report["bridges"] == 0


def test_spurious_long_edge_is_excluded():
    m = trimesh.creation.icosphere(subdivisions=3)
    far = m.copy()
    far.apply_translation([30.0, 0, 0])
    both = trimesh.util.concatenate([m, far])
    n = len(m.vertices)
    # A sliver triangle joining the two spheres across a gap 200× the edge length.
    spurious = np.array([[0, n, m.vertex_neighbors[0][0]]])
    g = jaxskel.load((both.vertices, np.vstack([both.faces, spurious])))
    assert g.report["spurious_edge_faces"] == 1
    assert g.report["components"] == 2


def test_padding_slots_point_at_own_row():
    g = jaxskel.load(trimesh.creation.cylinder(radius=1, height=2, sections=16))
    i, k = np.nonzero(~g.ring_mask)
    assert np.all(g.ring[i, k] == i)
    assert np.all(g.opposite[~g.opposite_mask] == np.nonzero(~g.opposite_mask)[0])


def test_principal_axes_turn_with_the_model():
    from scipy.spatial.transform import Rotation

    from jaxskel.meshgraph import principal_axes

    v = jaxskel.shapes.quadruped().vertices
    q = Rotation.from_euler("xyz", [0.7, -1.9, 2.4]).as_matrix()
    moved = v @ q.T + [5.0, -2.0, 1.0]
    a, b = principal_axes(v), principal_axes(moved)
    np.testing.assert_allclose(a.T @ a, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(a), 1.0)
    np.testing.assert_allclose((v - v.mean(axis=0)) @ a, (moved - moved.mean(axis=0)) @ b,
                               atol=1e-12)
