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


def test_collapse_small_loops_merges_knots_and_keeps_loops_round_holes():
    from jaxskel.curve import collapse_small_loops
    from jaxskel.quality import cycle_rank

    # A ring of radius 1 (12 nodes, tube radius 0.1: a loop round a hole) with a limb whose
    # junction is a knot: a triangle of side 0.05 among nodes of radius 0.2.
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(12)], axis=1)
    knot = np.array([[1.5, 0, 0], [1.55, 0.0, 0], [1.525, 0.043, 0]])
    limb = np.array([[2.0, 0, 0], [2.5, 0, 0]])
    nodes = np.concatenate([ring, knot, limb])
    edges = [(i, (i + 1) % 12) for i in range(12)] + [(0, 12), (12, 13), (13, 14), (14, 12),
                                                       (13, 15), (15, 16)]
    radii = np.concatenate([np.full(12, 0.1), np.full(3, 0.2), np.full(2, 0.1)])
    vn = np.arange(len(nodes))
    assert cycle_rank(len(nodes), np.array(edges)) == 2
    for loops, rank, count in ((0, 1, 15), (1, 1, 15), (2, 2, 17)):
        n, e, v, r = collapse_small_loops(nodes, np.array(edges), vn, radii, loops)
        assert cycle_rank(len(n), e) == rank and len(n) == count
        assert v.max() < len(n)
    # The knot's nodes went into one junction between the ring and the limb.
    n, e, v, _ = collapse_small_loops(nodes, np.array(edges), vn, radii, 0)
    assert v[12] == v[13] == v[14]
    assert np.bincount(e.ravel())[v[12]] == 2


def test_cut_redundant_loops_removes_the_chain_alongside_the_rest():
    from jaxskel.curve import cut_redundant_loops
    from jaxskel.quality import cycle_rank, leaf_count

    # Two junctions joined by two chains (a spurious loop), each junction with a limb, and a
    # third limb running just below the lower chain, which therefore duplicates it.
    nodes = np.array([[0, 0, 0], [4, 0, 0],                         # 0, 1: junctions
                      [1, 1, 0], [2, 1, 0], [3, 1, 0],              # 2-4: upper chain
                      [1, -0.3, 0], [2, -0.3, 0], [3, -0.3, 0],     # 5-7: lower chain
                      [-2, 0, 0], [6, 0, 0],                        # 8, 9: limb ends
                      [1, -0.5, 0], [2, -0.5, 0], [3, -0.5, 0]])    # 10-12: the third limb
    edges = np.array([(0, 2), (2, 3), (3, 4), (4, 1), (0, 5), (5, 6), (6, 7), (7, 1),
                      (0, 8), (1, 9), (0, 10), (10, 11), (11, 12)])
    vn = np.arange(len(nodes))
    ones = np.ones(len(nodes))
    (n, e, v, _), cut = cut_redundant_loops(nodes, edges, vn, ones, 0)
    assert cut == 1 and cycle_rank(len(n), e) == 0 and leaf_count(len(n), e) == 3
    assert len(n) == 10 and v.max() < 10
    # The upper chain stays; the lower chain's vertices went to the junctions at its ends.
    assert {tuple(p) for p in n[v[[2, 3, 4]]]} == {(1, 1, 0), (2, 1, 0), (3, 1, 0)}
    assert {tuple(p) for p in n[v[[5, 6, 7]]]} <= {(0, 0, 0), (4, 0, 0)}
    # With the loop allowed, nothing changes.
    (n, e, _, _), cut = cut_redundant_loops(nodes, edges, vn, ones, 1)
    assert cut == 0 and len(n) == len(nodes) and len(e) == len(edges)
    # A ring alone opens at its edge nearest the rest (a node by edge 4-5).
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(8)], 1)
    ring = np.concatenate([ring, [0.8 * (ring[4] + ring[5]) / 2]])
    redges = np.array([(i, (i + 1) % 8) for i in range(8)])
    (n, e, _, _), cut = cut_redundant_loops(ring, redges, np.arange(9), np.ones(9), 0)
    assert cut == 1 and cycle_rank(len(n), e) == 0 and len(n) == 9
    assert {tuple(x) for x in e.tolist()} == {tuple(sorted(x)) for x in redges.tolist()} - {(4, 5)}
    # A limb folded into two strands (a loop hanging from its junction): the longer strand up
    # to the fold stays, as a limb with its leaf at the fold.
    up = [[1, 0.1, 0], [2, 0.4, 0], [3, 0.1, 0], [4, 0.4, 0]]  # the longer, zigzagging
    down = [[x, -0.1, 0] for x in (3.2, 2.2, 1.2)]
    hair = np.array([[0, 0, 0], [-2, 0, 0], *up, [5, 0, 0], *down], dtype=float)
    path = [0, 2, 3, 4, 5, 6, 7, 8, 9, 0]
    hedges = np.array([(0, 1)] + list(zip(path[:-1], path[1:], strict=True)))
    (n, e, v, _), cut = cut_redundant_loops(hair, hedges, np.arange(10), np.ones(10), 0)
    assert cut == 1 and cycle_rank(len(n), e) == 0 and leaf_count(len(n), e) == 2
    assert len(n) == 7 and {tuple(p) for p in n} == {tuple(p) for p in hair[:7]}
    # The dropped strand's vertices went to the nearest nodes of the kept one.
    np.testing.assert_allclose(n[v[7:]][:, 0], [3, 2, 1])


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


def test_recentre_moves_a_leaf_sideways_and_keeps_sparsely_sampled_nodes():
    axis = np.stack([np.linspace(0, 4, 9), np.zeros(9), np.zeros(9)], 1)
    pts = _tube_points(axis)
    vn = np.clip(np.round(pts[:, 0] / 0.5).astype(int), 0, 8)
    off = axis.copy()
    off[8] += [0.0, 0.1, 0.0]  # the leaf, half a radius off the axis
    skel = Skeleton.from_graph(off, np.stack([np.arange(8), np.arange(1, 9)], 1), vn, pts)
    out = recentre(skel, pts, iterations=1)
    # Sideways (across the tilted limb) towards its vertices' centroid, not along the limb.
    assert abs(out.nodes[8, 1]) < 0.05 and abs(out.nodes[8, 0] - 4.0) < 0.05
    # Three nodes with four vertices in all: no slab holds six, nothing moves.
    few = np.array([[0, 0.3, 0], [1, -0.3, 0], [2, 0.3, 0], [1, 0.3, 0.0]])
    zig = np.array([[0, 0, 0], [1, 0.2, 0], [2, 0, 0.0]])
    sparse = Skeleton.from_graph(zig, np.array([[0, 1], [1, 2]]), np.array([0, 1, 2, 1]), few)
    np.testing.assert_array_equal(recentre(sparse, few).nodes, zig)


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


def test_densify_spaces_an_edge_by_the_end_that_has_a_radius():
    # Nodes 2 and 3 have no vertices; node 2 takes node 1's radius, node 3 (no neighbour with
    # vertices) keeps 0. The edge 2-3 was cut by that 0 into the cap's 64 pieces (69 nodes in
    # all; on shapes.tree a pile of 63 nodes at one tip that the centring spread into 22
    # folds); by node 2's radius it is cut in three, like the edge before it.
    axis = np.c_[np.arange(4.0), np.zeros(4), np.zeros(4)]
    pts = _tube_points(axis[:2], per=20)
    vn = np.where(pts[:, 0] < 0.5, 0, 1)
    skel = Skeleton.from_graph(axis, np.array([[0, 1], [1, 2], [2, 3]]), vn, pts)
    assert skel.radii[3] == 0 and skel.radii[2] > 0
    dense = densify(skel, pts, relative=1.0)
    steps = np.linalg.norm(np.diff(dense.nodes[dense.segments[0]], axis=0), axis=1)
    assert len(dense.nodes) == 11 and steps.min() >= 0.25 and dense.cycle_rank == 0


def _bent_tube():
    """A closed L-shaped tube (two capsules of radius 0.25 meeting at a right angle)."""
    from jaxskel import shapes

    def sdf(p):
        a = shapes.capsule_sdf(p, [0, 0, 0], [2, 0, 0], 0.25)
        b = shapes.capsule_sdf(p, [2, 0, 0], [2, 2, 0], 0.25)
        return np.minimum(a, b)

    return shapes.implicit_mesh(sdf, [-0.5, -0.5, -0.5], [2.5, 2.5, 0.5], 48)


def test_contain_brings_a_corner_cutting_chord_and_an_outside_node_inside():
    import jaxskel
    from jaxskel.curve import contain
    from jaxskel.quality import inside_fraction

    v, f = _bent_tube()
    g = jaxskel.load((v, f))
    # A skeleton that cuts the corner: 0 → 2 directly, and node 1 pushed off the surface.
    nodes = np.array([[0.0, 0, 0], [1.6, 1.2, 0.6], [2.0, 2.0, 0.0]])
    edges = np.array([[0, 1], [1, 2], [0, 2]])[[0, 1]]
    chord = np.array([[0, 2]])
    assert inside_fraction(v, f, nodes, chord) < 0.9
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    out, info = contain(skel, v, g.vertices, g.inward_normals(), g.face_tree(), 0.01 * g.diagonal)
    assert info["moved_nodes"] == 1 and info["split_edges"] >= 1
    assert inside_fraction(v, f, out.nodes, out.edges, spacing=0.005 * g.diagonal) == 1.0
    # Ends stay, topology stays, every vertex is still mapped.
    np.testing.assert_allclose(out.nodes[[0, 2]], nodes[[0, 2]])
    assert len(out.leaves) == 2 and out.cycle_rank == 0
    assert out.vertex_node.min() >= 0 and out.vertex_node.max() < len(out.nodes)
    # The moved node sits inside, well away from the wall (near the middle of an inward chord).
    moved = out.nodes[1]
    wall = np.min(np.linalg.norm(v - moved, axis=1))
    assert wall > 0.1


def _torus_ring(degrees):
    """A torus (core radius 1, tube 0.3) and a ring skeleton on its core circle at ``degrees``."""
    import jaxskel

    g = jaxskel.load(jaxskel.shapes.torus(1.0, 0.3))
    t = np.radians(np.asarray(degrees, dtype=np.float64))
    nodes = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    edges = np.stack([np.arange(len(t)), np.roll(np.arange(len(t)), -1)], axis=1)
    return g, nodes, edges


def test_an_edge_across_the_hole_is_routed_around_it_through_the_tube():
    from scipy.spatial import cKDTree

    from jaxskel.curve import clear_segments, inside_paths

    # The chord from 0 to 120 degrees passes 0.5 from the centre, in the hole (the tube's inner
    # wall is at 0.7).
    g, nodes, edges = _torus_ring([0, 120, 180, 240, 300])
    v, tree = g.vertices, g.face_tree()
    clear = clear_segments(tree, nodes[edges[:, 0]], nodes[edges[:, 1]])
    assert not clear[0]
    paths = inside_paths(nodes, edges[:1], v, g.inward_normals(), tree, cKDTree(v))
    path = paths[0]
    assert path is not None and len(path) >= 1
    chain = np.concatenate([nodes[:1], path, nodes[1:2]])
    assert clear_segments(tree, chain[:-1], chain[1:]).all()
    # It runs through the tube, near the core circle, not out around the torus.
    core = np.abs(np.hypot(path[:, 0], path[:, 1]) - 1.0)
    assert core.max() < 0.3 and np.abs(path[:, 2]).max() < 0.3
    # An edge in clear view needs no point; one with an end outside gets no path.
    out = nodes.copy()
    out[1] = [0.0, 3.0, 0.0]
    short, none = inside_paths(np.concatenate([nodes, out[1:2]]), np.array([[2, 3], [0, 5]]),
                               v, g.inward_normals(), tree, cKDTree(v))
    assert len(short) == 0 and none is None


def test_thinning_keeps_one_point_per_cell_the_nearest_to_its_centre():
    from jaxskel.curve import _thinned

    pts = np.array([[0.1, 0.1, 0.1], [0.5, 0.5, 0.5], [0.9, 0.2, 0.4],  # one cell
                    [1.5, 0.5, 0.5],  # the next along x
                    [-0.45, 0.5, 0.5], [-0.9, 0.9, 0.9]])  # the cell below
    index = np.array([10, 11, 12, 13, 14, 15])
    kept = _thinned(index, pts, np.zeros(3), 1.0)
    assert kept.tolist() == [11, 13, 14]
    # A rigid shift of points and grid together keeps the same points.
    shift = np.array([3.25, -1.5, 7.0])
    assert _thinned(index, pts + shift, shift, 1.0).tolist() == [11, 13, 14]


def test_a_long_edge_is_routed_through_a_thinned_set_of_its_vertices(monkeypatch):
    from scipy.spatial import cKDTree

    from jaxskel import curve

    g, nodes, edges = _torus_ring([0, 120, 180, 240, 300])
    v, tree, kd = g.vertices, g.face_tree(), cKDTree(g.vertices)
    assert len(kd.query_ball_point(0.5 * (nodes[0] + nodes[1]),
                                   4.0 * np.linalg.norm(nodes[1] - nodes[0]))) > 256
    calls = []
    original = curve.inward_midpoints

    def counted(query, *args, **kw):
        calls.append(len(query))
        return original(query, *args, **kw)

    monkeypatch.setattr(curve, "inward_midpoints", counted)
    full, = curve.inside_paths(nodes, edges[:1], v, g.inward_normals(), tree, kd)
    thin, = curve.inside_paths(nodes, edges[:1], v, g.inward_normals(), tree, kd,
                               points_per_edge=256)
    assert calls[1] < 0.5 * calls[0] and calls[1] <= 2 * 256
    for path in (full, thin):
        chain = np.concatenate([nodes[:1], path, nodes[1:2]])
        assert curve.clear_segments(tree, chain[:-1], chain[1:]).all()
        assert np.abs(np.hypot(path[:, 0], path[:, 1]) - 1.0).max() < 0.3


def test_edges_routed_together_get_the_paths_they_get_alone():
    from scipy.spatial import cKDTree

    from jaxskel.curve import inside_paths

    g, nodes, edges = _torus_ring([0, 120, 180, 300])
    v, tree, kd = g.vertices, g.face_tree(), cKDTree(g.vertices)
    pairs = np.array([[0, 1], [2, 3], [1, 2]])  # two chords across the hole, one in clear view
    together = inside_paths(nodes, pairs, v, g.inward_normals(), tree, kd)
    alone = [inside_paths(nodes, pairs[i:i + 1], v, g.inward_normals(), tree, kd)[0]
             for i in range(3)]
    assert len(together[0]) >= 1 and len(together[1]) >= 1 and len(together[2]) == 0
    for a, b in zip(together, alone, strict=True):
        np.testing.assert_array_equal(a, b)


def test_contain_leaves_no_edge_that_meets_the_surface():
    from jaxskel.curve import clear_segments, contain

    g, nodes, edges = _torus_ring([0, 120, 180, 240, 300])
    v = g.vertices
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    out, info = contain(skel, v, v, g.inward_normals(), g.face_tree(), 0.01 * g.diagonal)
    assert clear_segments(g.face_tree(), out.nodes[out.edges[:, 0]],
                          out.nodes[out.edges[:, 1]]).all()
    assert out.cycle_rank == 1 and len(out.leaves) == 0
    np.testing.assert_allclose(out.nodes[:5], nodes)
    assert info["crossing_edges"] == info["routed_edges"]


def test_contain_cuts_crossing_edges_of_loops_the_solid_does_not_have():
    from jaxskel.curve import contain

    # The torus ring with a chord across the hole. Told the solid's genus (1), contain routes
    # the chord and keeps the loop; told 0 loops (as for two fingers bridged at their tips),
    # it cuts the chord instead, which lies on the loop, and keeps everything else.
    g, nodes, edges = _torus_ring([0, 120, 180, 240, 300])
    v = g.vertices
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    kept, info = contain(skel, v, v, g.inward_normals(), g.face_tree(), 0.01 * g.diagonal,
                         loops=1)
    assert kept.cycle_rank == 1 and info["cut_edges"] == 0
    cut, info = contain(skel, v, v, g.inward_normals(), g.face_tree(), 0.01 * g.diagonal,
                        loops=0)
    assert cut.cycle_rank == 0 and info["cut_edges"] == 1 and info["routed_edges"] == 0
    assert len(cut.leaves) == 2 and len(cut.nodes) == 5
    assert cut.vertex_node.min() >= 0 and cut.vertex_node.max() < 5


def test_a_cut_bridge_leaves_no_stub():
    import jaxskel
    from jaxskel.curve import contain

    # The Y's skeleton with a bridge between its two arms through a node in the gap (outside):
    # told 0 loops, contain cuts one of the bridge's edges, and the other, now a short leaf
    # branch, is pruned as a twig: the Y keeps its 3 leaves (without the pruning: 4).
    g = jaxskel.load(jaxskel.shapes.y_shape(resolution=30))
    s = jaxskel.skeletonize(g)
    assert len(s.leaves) == 3 and s.cycle_rank == 0
    j = int(np.flatnonzero(np.bincount(s.edges.ravel()) >= 3)[0])
    ends = s.nodes[s.leaves]
    arms = ends[np.argsort(ends[:, 1])[-2:]]  # the two upper arms of the Y

    def near(p):
        return int(np.argmin(np.linalg.norm(s.nodes - p, axis=1)))

    a, b = (near(s.nodes[j] + 0.6 * (end - s.nodes[j])) for end in arms)
    mid = 0.5 * (s.nodes[a] + s.nodes[b])
    assert not g.face_tree().inside(mid[None])[0]
    k = len(s.nodes)
    bridged = Skeleton.from_graph(np.concatenate([s.nodes, mid[None]]),
                                  np.concatenate([s.edges, [[a, k], [k, b]]]), s.vertex_node,
                                  g.input_vertices)
    assert bridged.cycle_rank == 1
    out, info = contain(bridged, g.input_vertices, g.vertices, g.inward_normals(),
                        g.face_tree(), 0.01 * g.diagonal, loops=0)
    assert info["cut_edges"] == 1
    assert out.cycle_rank == 0 and len(out.leaves) == 3 and len(out.nodes) == k
    assert out.vertex_node.min() >= 0 and out.vertex_node.max() < k


def test_inward_midpoints_are_inside_and_central():
    from scipy.spatial import cKDTree

    import jaxskel
    from jaxskel.curve import inward_midpoints

    g = jaxskel.load(jaxskel.shapes.cylinder())
    v = g.vertices
    q = v[::97] * 1.3  # points outside, around the cylinder
    cand, ok = inward_midpoints(q, v, g.inward_normals(), g.face_tree(), cKDTree(v))
    assert ok[:, 0].all()
    mid = cand[:, 0]
    assert g.face_tree().inside(mid).all()
    # Midpoints of inward chords of a cylinder lie near its axis (away from the caps).
    fig = jaxskel.shapes.cylinder()
    axis_dir = np.diff(fig.axes[0], axis=0)[0]
    axis_dir /= np.linalg.norm(axis_dir)
    rel = mid - fig.axes[0][0]
    radial = np.linalg.norm(rel - (rel @ axis_dir)[:, None] * axis_dir, axis=1)
    assert np.median(radial) < 0.1 * fig.axis_radii[0][0]


def _cylinder_frame(**kw):
    """``shapes.cylinder(**kw)``, its graph, axis ends a and b, radius, unit axis and a unit
    direction across it."""
    import jaxskel

    fig = jaxskel.shapes.cylinder(**kw)
    g = jaxskel.load(fig)
    a, b = fig.axes[0][0], fig.axes[0][-1]
    axis = (b - a) / np.linalg.norm(b - a)
    side = np.cross(axis, [0.3, 0.5, 0.8])
    return fig, g, a, b, float(fig.axis_radii[0][0]), axis, side / np.linalg.norm(side)


def test_centre_in_sections_moves_an_offset_chain_onto_the_axis():
    from jaxskel.curve import centre_in_sections
    from jaxskel.quality import axis_error, median_centredness

    fig, g, a, b, r, axis, side = _cylinder_frame()
    v = g.vertices
    # A chain parallel to the axis at 0.4 r from it, ends 1 r inside the caps.
    t = np.linspace(r, np.linalg.norm(b - a) - r, 12)
    nodes = a + t[:, None] * axis + 0.4 * r * side
    edges = np.stack([np.arange(11), np.arange(1, 12)], 1)
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    before = median_centredness(v, g.faces, nodes, edges)
    out, moved = centre_in_sections(skel, g.face_tree(), v)
    after = median_centredness(v, g.faces, out.nodes, out.edges)
    assert moved == 12 and before > 0.2 and after < 0.05
    assert np.median(axis_error(out.nodes, fig.axes, fig.axis_radii)) < 0.1
    np.testing.assert_array_equal(out.vertex_node, skel.vertex_node)
    assert g.face_tree().inside(out.nodes).all()



def test_merge_close_with_limits_keeps_limbs_and_positions():
    from jaxskel.curve import merge_close

    # A star: junction 0 with three arms of two nodes; arm 1 is short.
    nodes = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0, 1, 0], [0, 2, 0],
                      [0, -1, 0], [0, -2, 0]], float)
    edges = np.array([[0, 1], [1, 2], [0, 3], [3, 4], [0, 5], [5, 6]])
    vn = np.arange(7)
    radii = np.full(7, 0.1)
    limit = np.full(7, 0.15)
    out, e, _, _ = merge_close(nodes, edges, vn, radii, limit=limit, keep_limbs=True,
                               half_edge=True)
    deg = np.bincount(e.ravel(), minlength=len(out))
    assert (deg == 1).sum() == 3  # the short arm survives as one edge
    # Half-edge collapses keep surviving positions: every output node is an input node.
    assert all(np.isclose(np.linalg.norm(nodes - q, axis=1), 0).any() for q in out)
    out2, e2, _, _ = merge_close(nodes, edges, vn, radii, limit=np.full(7, 0.25))
    assert (np.bincount(e2.ravel(), minlength=len(out2)) == 1).sum() == 2


def test_centre_in_sections_keeps_a_limb_tip_on_the_limb_line():
    from jaxskel.curve import centre_in_sections

    # A capsule's chain on its axis, but the first end's tip (the leaf and the node within its
    # radius of it) hooks sideways, as the surgery and the slab centring can leave it: centred
    # across its own chords the tip walked further off (0.3 r → 0.8 r on the pipeline's cylinder).
    fig, g, a, b, r, axis, side = _cylinder_frame(resolution=48)
    v = g.vertices
    t = np.arange(-0.75 * r, np.linalg.norm(b - a) + 0.75 * r, 0.5 * r)
    nodes = a + t[:, None] * axis
    nodes[:2] += np.array([0.45, 0.3])[:, None] * r * side
    edges = np.stack([np.arange(len(t) - 1), np.arange(1, len(t))], 1)
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    out, _ = centre_in_sections(skel, g.face_tree(), v, axes=g.axes)
    off = out.nodes - a
    lateral = np.linalg.norm(off - (off @ axis)[:, None] * axis, axis=1)
    assert lateral.max() < 0.05 * r


def test_unfold_takes_out_the_node_where_a_chain_turns_back():
    from jaxskel.curve import unfold
    from jaxskel.quality import fold_count

    # A straight chain along x whose node 3 was pulled back behind node 2 (a zigzag).
    nodes = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [1.5, 0.8, 0], [3, 0, 0], [4, 0, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    axis = np.array([[0.0, 0, 0], [4, 0, 0]])
    points = _tube_points(axis, per=24)
    vn = np.argmin(np.linalg.norm(points[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, points)
    assert fold_count(nodes, edges) >= 1
    out, removed = unfold(skel, points)
    assert removed == 1 and len(out.nodes) == 5
    assert fold_count(out.nodes, out.edges) == 0
    assert len(out.leaves) == 2 and out.cycle_rank == 0
    # The removed node's vertices went to a neighbour; every vertex is still mapped.
    assert out.vertex_node.min() >= 0 and out.vertex_node.max() < 5


def test_unfold_keeps_a_loop_of_three_and_a_fold_whose_chord_leaves_the_model():
    import jaxskel
    from jaxskel.curve import unfold

    # A triangle loop: every node folds (60° corners), but joining two of them opens the loop.
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, 0.8, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 0]])
    skel = Skeleton.from_graph(tri, edges, np.arange(3), tri)
    out, removed = unfold(skel, tri)
    assert removed == 0 and out.cycle_rank == 1
    # A U-shaped tube whose chain turns back at its bottom: the chord between the two arms
    # crosses the gap between them, outside the model, so the turn stays.
    from jaxskel import shapes

    def sdf(p):
        arms = [([0, 2, 0], [0, 0, 0]), ([0, 0, 0], [0.6, 0, 0]), ([0.6, 0, 0], [0.6, 2, 0])]
        return np.min([shapes.capsule_sdf(p, a, b, 0.2) for a, b in arms], axis=0)

    v, f = shapes.implicit_mesh(sdf, [-0.4, -0.4, -0.4], [1.0, 2.4, 0.4], 48)
    g = jaxskel.load((v, f))
    nodes = np.array([[0.0, 1.5, 0], [0.3, 0.0, 0], [0.6, 1.5, 0]])
    assert g.face_tree().inside(nodes).all()
    path = np.array([[0, 1], [1, 2]])
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, path, vn, v)
    _, changed = unfold(skel, v, g.face_tree())
    assert changed == 0


def test_unfold_moves_a_fold_whose_chord_leaves_the_model_towards_it():
    import jaxskel
    from jaxskel.curve import clear_segments, unfold
    from jaxskel.quality import fold_count

    # An L-shaped tube (radius 0.25) whose chain's corner node sits out in the corner's bulge,
    # turning the chain back; the chord between its neighbours cuts the inner corner.
    v, f = _bent_tube()
    g = jaxskel.load((v, f))
    tree = g.face_tree()
    nodes = np.array([[1.0, 0.0, 0], [2.15, -0.15, 0], [2.0, 1.0, 0], [2.0, 1.5, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    assert fold_count(nodes, edges) == 1 and tree.inside(nodes).all()
    vn = np.argmin(np.linalg.norm(v[:, None] - nodes[None], axis=2), axis=1)
    skel = Skeleton.from_graph(nodes, edges, vn, v)
    out, changed = unfold(skel, v, tree)
    assert changed == 1 and len(out.nodes) == 4
    assert fold_count(out.nodes, out.edges) == 0
    a, b = out.nodes[out.edges[:, 0]], out.nodes[out.edges[:, 1]]
    assert clear_segments(tree, a, b).all()
