import numpy as np

from jaxskel.curve import densify, merge_close, prune_twigs, recentre, segment_skeleton
from jaxskel.skeleton import Skeleton


def _tube_points(axis, radius=0.2, ring=12, per=6):
    """Rings of surface points around a polyline axis, one ring per 1/per of each edge."""
    pts = []
    for a, b in zip(axis[:-1], axis[1:], strict=True):
        t = (b - a) / np.linalg.norm(b - a)
        u = np.cross(t, [0.3, 0.5, 0.8])
        u /= np.linalg.norm(u)
        v = np.cross(t, u)
        for s in np.arange(per) / per:
            c = a + s * (b - a)
            for ang in np.arange(ring) * 2 * np.pi / ring:
                pts.append(c + radius * (np.cos(ang) * u + np.sin(ang) * v))
    return np.array(pts)


def test_merge_close_keeps_triangles_loops():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0], [1.0001, 0, 0], [2, 0, 0.0]])
    edges = np.array([[0, 1], [1, 2], [2, 0], [1, 3], [3, 4]])
    radii = np.ones(5)
    vn = np.arange(5)
    n, e, v, r = merge_close(nodes, edges, vn, radii, relative=0.25)
    assert len(n) == 4  # 1 and 3 merged
    # The triangle 0-1-2 is much shorter than... no: its edges are long relative to 0.25·r.
    k = len(n)
    from jaxskel.quality import cycle_rank
    assert cycle_rank(k, e) == 1
    # A short edge inside a triangle is not merged (it would kill the loop).
    nodes2 = np.array([[0, 0, 0], [0.01, 0, 0], [0.005, 0.01, 0]])
    n2, e2, _, _ = merge_close(nodes2, np.array([[0, 1], [1, 2], [2, 0]]), np.arange(3), np.ones(3))
    assert cycle_rank(len(n2), e2) == 1


def test_prune_twigs_removes_bumps_and_keeps_limbs():
    # A long path (0..10) with a limb at node 5 (length 3) and a bump at node 2 (length 0.3).
    nodes = [[i, 0, 0] for i in range(11)]
    edges = [(i, i + 1) for i in range(10)]
    nodes += [[5, 1, 0], [5, 2, 0], [5, 3, 0]]
    edges += [(5, 11), (11, 12), (12, 13)]
    nodes += [[2, 0.3, 0]]
    edges += [(2, 14)]
    nodes = np.array(nodes, float)
    radii = np.full(len(nodes), 0.25)
    vn = np.arange(len(nodes))
    n, e, v, r = prune_twigs(nodes, np.array(edges), vn, radii)
    deg = np.bincount(e.ravel(), minlength=len(n))
    assert (deg == 1).sum() == 3  # two path ends and the limb; the bump is gone
    assert len(n) == len(nodes) - 1
    # The bump's vertex now belongs to the junction it hung from.
    np.testing.assert_allclose(n[v[14]], [2, 0, 0])


def test_recentre_moves_zigzag_onto_axis():
    axis = np.stack([np.linspace(0, 4, 9), np.zeros(9), np.zeros(9)], 1)
    pts = _tube_points(axis)
    zig = axis.copy()
    zig[1:-1, 1] += 0.08 * (-1) ** np.arange(7)  # a zigzag of 0.4 radius
    vn = np.clip(np.round(pts[:, 0] / 0.5).astype(int), 0, 8)
    skel = Skeleton.from_graph(zig, np.stack([np.arange(8), np.arange(1, 9)], 1), vn, pts)
    out = recentre(skel, pts)
    assert np.abs(out.nodes[1:-1, 1]).max() < 0.01
    np.testing.assert_allclose(out.nodes[[0, -1]], zig[[0, -1]], atol=0.02)


def test_densify_and_segment_skeleton_on_a_bent_tube():
    axis = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0.0]])
    pts = _tube_points(axis, per=20)
    # A coarse skeleton: the two ends and the corner.
    vn = np.where(pts[:, 1] < 0.5, np.where(pts[:, 0] < 1.0, 0, 1), np.where(pts[:, 1] < 1.5, 1, 2))
    skel = Skeleton.from_graph(axis, np.array([[0, 1], [1, 2]]), vn, pts)
    dense = densify(skel, pts, relative=1.0)
    r = max(min(skel.radii[a], skel.radii[b]) for a, b in skel.edges)
    steps = np.linalg.norm(dense.nodes[dense.edges[:, 0]] - dense.nodes[dense.edges[:, 1]], axis=1)
    assert len(dense.nodes) > 6 and steps.max() <= r + 1e-12
    assert dense.cycle_rank == 0 and len(dense.leaves) == 2
    seg = segment_skeleton(dense, pts, tolerance=0.5)
    # Back to ends plus the bend: 3 nodes (the corner is a bend beyond tolerance).
    assert len(seg.nodes) == 3
    assert len(seg.vertex_node) == len(pts) and seg.vertex_node.max() < 3
