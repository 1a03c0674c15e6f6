"""Point clouds: neighbourhoods, the point path of load/skeletonize, inputs and bad input."""

import warnings

import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import InputError, quality, shapes
from jaxskel.cloud import cloud_graph, default_k, estimate_normals, local_rings, mesh_cloud


@pytest.fixture(scope="module")
def capsule_points():
    return shapes.cylinder().scan(2000)


def test_default_k_is_the_seeds():
    assert default_k(100) == 8 and default_k(500) == 10 and default_k(10_000) == 12


def test_local_ring_of_a_hexagon_is_closed():
    angles = np.arange(6) * np.pi / 3 + 0.1
    uv = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    # Two far points outside the hexagon's ring, shuffled order.
    uv = np.concatenate([uv, [[3.0, 0.2], [-2.5, 2.9]]])[[4, 6, 0, 2, 7, 1, 5, 3]]
    order, size, closed = local_rings(uv[None], np.ones((1, 8), bool))
    assert size[0] == 6
    ring = uv[order[0, :6]]
    theta = np.unwrap(np.arctan2(ring[:, 1], ring[:, 0]))
    assert np.all(np.diff(theta) > 0)  # counter-clockwise
    assert closed[0, :6].all() and not closed[0, 6:].any()


def test_local_ring_at_a_boundary_leaves_the_gap_open():
    # Centre on the edge of a half-disc: the neighbours span less than π.
    angles = np.linspace(0.2, np.pi - 0.2, 5)
    uv = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    order, size, closed = local_rings(uv[None], np.ones((1, 5), bool))
    assert size[0] == 5 and closed[0].sum() == 4


def test_collinear_neighbourhood_has_no_ring():
    uv = np.stack([np.linspace(-1, 1, 6), np.zeros(6)], axis=1)
    order, size, closed = local_rings(uv[None], np.ones((1, 6), bool))
    assert size[0] == 0 and not closed.any()


def test_sphere_vertices_give_back_the_sphere():
    sphere = trimesh.creation.icosphere(3)
    g = cloud_graph(sphere.vertices)
    assert g.report["cloud"] and not g.report["closed"]
    assert len(g.faces) == len(sphere.faces)
    point = np.argsort(g.vertex_of_input)  # the graph's vertices come in a canonical order
    assert {tuple(f) for f in np.sort(point[g.faces], axis=1)} == \
        {tuple(f) for f in np.sort(sphere.faces, axis=1)}
    # The operator is a mesh's: every slot is matched by its reverse.
    pairs = {(i, int(j)) for i, row in enumerate(g.ring) for j, m in zip(row, g.ring_mask[i],
                                                                     strict=True) if m}
    assert all((j, i) in pairs for i, j in pairs)


def test_normals_are_oriented_outwards_on_a_torus():
    fig = shapes.torus()
    pts = fig.scan(3000)
    n = estimate_normals(pts)
    core = pts.copy()
    core[:, 2] = 0.0
    core[:, :2] *= (1.0 / np.linalg.norm(core[:, :2], axis=1))[:, None]
    assert np.mean(np.einsum("nd,nd->n", n, pts - core) > 0) > 0.99


@pytest.mark.parametrize("seed", range(6))
def test_orientation_undoes_random_flips(seed):
    # Two spheres (two components of the kNN graph), normals flipped at random: every normal
    # comes back outwards, whichever sign the roots start with.
    from scipy.spatial import cKDTree

    from jaxskel.cloud import _orient

    sphere = np.asarray(trimesh.creation.icosphere(3).vertices)
    pts = np.concatenate([sphere, sphere + [5.0, 0.0, 0.0]])
    outward = np.concatenate([sphere, sphere])
    flips = np.random.default_rng(seed).choice([-1.0, 1.0], len(pts))
    idx = cKDTree(pts).query(pts, k=13)[1][:, 1:]
    n = _orient(pts, outward * flips[:, None], idx)
    assert np.all(np.einsum("nd,nd->n", n, outward) > 0)


def test_capsule_cloud_gives_its_axis(capsule_points):
    skel = jaxskel.skeletonize(capsule_points)
    assert skel.cycle_rank == 0 and len(skel.leaves) == 2
    off_axis = np.linalg.norm(skel.nodes[:, 1:], axis=1)  # the axis is x, the radius 0.2
    # The nodes inside the caps are the least centred: about half the radius off the axis
    # (0.099, 0.103 with the soft slab of curve.recentre).
    assert np.median(off_axis) < 0.02 and off_axis.max() < 0.12
    assert skel.vertex_node.shape == (len(capsule_points),)
    assert np.isfinite(skel.nodes).all()


@pytest.mark.parametrize("figure", [shapes.torus, shapes.double_torus, shapes.star])
def test_cloud_topology_on_figures(figure):
    fig = figure()
    skel = jaxskel.skeletonize(fig.scan(5000))
    assert skel.cycle_rank == fig.genus
    assert len(skel.leaves) == fig.limbs


def test_given_normals_are_used(capsule_points):
    # Outward normals of the capsule (axis x, caps centred at ±0.8), scaled: lengths are ignored.
    p = capsule_points
    axis = np.zeros_like(p)
    axis[:, 0] = np.clip(p[:, 0], -0.8, 0.8)
    g = cloud_graph(p, 3.0 * (p - axis))
    assert g.report["normals"] == "input"
    assert np.allclose(np.linalg.norm(g.normals, axis=1), 1.0)
    with pytest.raises(InputError, match="normals"):
        cloud_graph(p, np.zeros((3, 3)))


def test_point_files_and_objects_load_as_clouds(tmp_path, capsule_points):
    pts = capsule_points
    normals = estimate_normals(pts)
    np.savetxt(tmp_path / "a.xyz", np.concatenate([pts, normals], axis=1))
    np.savetxt(tmp_path / "b.csv", pts, delimiter=",", header="x,y,z", comments="")
    np.save(tmp_path / "c.npy", pts)
    trimesh.PointCloud(pts).export(tmp_path / "d.ply")
    # Colour columns are not mistaken for normals.
    np.savetxt(tmp_path / "e.txt", np.concatenate([pts, np.full((len(pts), 3), 200.0)], axis=1))
    for name in ("a.xyz", "b.csv", "c.npy", "d.ply", "e.txt"):
        g = jaxskel.load(tmp_path / name)
        assert g.report["cloud"] and g.n == len(pts), name
        assert g.report["normals"] == ("input" if name == "a.xyz" else "pca"), name
    for obj in (pts, trimesh.PointCloud(pts)):
        assert jaxskel.load(obj).report["cloud"]


def test_bad_point_files(tmp_path):
    (tmp_path / "words.xyz").write_text("1 2 3\nfour five six\n")
    with pytest.raises(InputError, match="not numeric"):
        jaxskel.load(tmp_path / "words.xyz")
    (tmp_path / "two.xyz").write_text("1 2\n3 4\n")
    with pytest.raises(InputError, match="3 columns"):
        jaxskel.load(tmp_path / "two.xyz")
    (tmp_path / "empty.xyz").write_text("")
    with pytest.raises(InputError, match="empty"):
        jaxskel.load(tmp_path / "empty.xyz")
    (tmp_path / "nan.xyz").write_text("nan 0 0\n" + "1 2 3\n" * 20)
    with pytest.raises(InputError, match="NaN or inf"):
        jaxskel.load(tmp_path / "nan.xyz")


def test_too_few_points():
    rng = np.random.default_rng(1)
    with pytest.raises(InputError, match="fewer than k"):
        jaxskel.load(rng.normal(size=(8, 3)))
    with pytest.raises(InputError, match="fewer than k"):
        jaxskel.load(rng.normal(size=(20, 3)), k=20)
    with pytest.raises(InputError, match="at least 4"):
        jaxskel.load(rng.normal(size=(20, 3)), k=3)


def test_duplicate_points_share_a_node(capsule_points):
    pts = np.concatenate([capsule_points, capsule_points[:300]])
    skel = jaxskel.skeletonize(pts)
    assert skel.vertex_node.shape == (len(pts),)
    assert np.array_equal(skel.vertex_node[-300:], skel.vertex_node[:300])
    assert skel.cycle_rank == 0 and len(skel.leaves) == 2


def test_collinear_cloud_is_refused():
    pts = np.zeros((50, 3))
    pts[:, 0] = np.linspace(0, 1, 50)
    with pytest.raises(InputError, match="one line"):
        jaxskel.load(pts)


def test_planar_cloud_warns_and_stays_finite():
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.random((800, 2)), np.zeros((800, 1))], axis=1)
    with pytest.warns(jaxskel.ContractionWarning):
        skel = jaxskel.skeletonize(pts)
    assert np.isfinite(skel.nodes).all() and skel.vertex_node.shape == (800,)


def test_outliers_are_mapped_and_do_not_break_the_skeleton(capsule_points):
    rng = np.random.default_rng(3)
    far = rng.normal(size=(10, 3)) * 3.0 + np.array([0.0, 3.0, 0.0])
    pts = np.concatenate([capsule_points, far])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        skel = jaxskel.skeletonize(pts)
    assert np.isfinite(skel.nodes).all() and skel.vertex_node.shape == (len(pts),)
    # Every point, outliers included, has its segment and its position along it.
    assert skel.vertex_segment.shape == skel.vertex_t.shape == (len(pts),)
    assert skel.vertex_segment.min() >= 0
    assert jaxskel.load(pts).report["outliers"] == 10
    # The capsule keeps its axis, as without the outliers.
    off_axis = np.linalg.norm(skel.nodes[:, 1:], axis=1)
    # The nodes inside the caps are the least centred: about half the radius off the axis
    # (0.099, 0.103 with the soft slab of curve.recentre).
    assert np.median(off_axis) < 0.02 and off_axis.max() < 0.12
    alone = jaxskel.skeletonize(capsule_points)
    assert np.allclose(skel.nodes, alone.nodes)


def test_a_clean_scan_is_centred_in_its_own_solid():
    # A clean scan's triangulation D closes around the shape, so its winding number is an
    # inside test the centring and containment use.
    fig = shapes.y_shape(resolution=30)
    clean = jaxskel.skeletonize(fig.scan(3000))
    assert clean.diagnostics["cloud_solid_agreement"] >= 0.95
    assert clean.diagnostics["graph"]["smoothing_steps"] == 0
    assert clean.diagnostics["section_centred_nodes"] > 0
    row = quality.summarize(fig.vertices, fig.faces, clean.nodes, clean.edges)
    assert row["median_centredness"] < 0.015 and row["inside"] >= 0.995  # 0.027 without


@pytest.mark.parametrize("noise, solid, seed", [(0.01, "D", 0), (0.02, "closing", 0),
                                               (0.03, None, 1)])
def test_noisy_scans_are_smoothed_and_centred_in_the_solid_they_fit(noise, solid, seed):
    # Noisy scans are projected onto their neighbourhoods' planes. At 1% of the diagonal the
    # smoothed D then closes (median centredness 0.027; 0.062 before smoothing); at 2% it does
    # not, and the closing of D is the solid (0.061, 0.075 without); at 3% the closing is too
    # ragged to centre on and neither is used; the contraction alone then keeps 0.92-1.00 of
    # the skeleton inside (six draws at 3%: median 0.98; at 2%: 0.99-1.00). At 3% two draws in
    # eight (seeds 0-7) keep a spurious loop, with stationary multigrid cycles (seeds 5, 6) as
    # with Chebyshev-accelerated ones (0, 6); at 2% none does. This case takes a draw that
    # both get right.
    fig = shapes.y_shape(resolution=30)
    skel = jaxskel.skeletonize(fig.scan(3000, noise=noise, seed=seed))
    d = skel.diagnostics
    assert d["graph"]["smoothing_steps"] == 2
    assert (d["cloud_solid_agreement"] >= 0.95) == (solid == "D")
    assert d.get("cloud_surface", False) == (solid == "closing")
    assert ("section_centred_nodes" in d) == (solid is not None)
    row = quality.summarize(fig.vertices, fig.faces, skel.nodes, skel.edges)
    assert row["cycle_rank"] == 0 and row["leaves"] == 3
    assert row["inside"] >= (0.99 if solid is not None else 0.95)
    assert row["median_centredness"] < {0.01: 0.04, 0.02: 0.07, 0.03: 0.09}[noise]
    if solid is not None:  # the closing's genus bounds the loops on D too
        assert d["cloud_surface_genus"] == 0


def test_loops_the_solid_does_not_have_lose_their_redundant_chain():
    # A noisy hand whose palm contracts to a sheet: the surgery leaves a loop inside the solid
    # (genus 0), which the cut opens. Which draws do depends on rounding and on the
    # contraction: 5000 points of seed 3 did while Lᵀ was a segment sum, 3000 of seed 4 with Lᵀ
    # by gathers; with W_L⁰ from the area (wl0 ρ²/h²) of seeds 0-7 at 3000, 4000 and 5000
    # points only 4000 of seed 4 does (6 leaves, inside 0.988: the closing's surface, which the
    # containment follows, is not the hand's).
    fig = shapes.hand()
    skel = jaxskel.skeletonize(fig.scan(4000, noise=0.01, seed=4))
    d = skel.diagnostics
    assert d["cloud_surface_genus"] == 0 and d["cut_chains"] >= 1
    row = quality.summarize(fig.vertices, fig.faces, skel.nodes, skel.edges)
    assert row["cycle_rank"] == 0 and row["inside"] >= 0.98


@pytest.mark.parametrize("points, seed", [(3000, 1), (5000, 2)])
def test_clean_torus_scans_keep_one_loop_and_no_leaf(points, seed):
    # The surgery of clean torus scans used to leave a second loop now and then, shorter than
    # 2π times its radius, which the containment collapses (3000 points of seed 1 did while
    # W_L⁰ was wl0 / h² in the RMS frame; with W_L⁰ from the area none of seeds 0-7 at 3000,
    # 4000 and 5000 points does; the collapse itself is tested in test_curve).
    fig = next(f for f in shapes.figures() if f.name == "torus")
    skel = jaxskel.skeletonize(fig.scan(points, seed=seed))
    assert skel.cycle_rank == fig.genus == 1 and len(skel.leaves) == 0


def test_noisy_cloud_is_finite_with_the_right_leaves():
    fig = shapes.cylinder()
    skel = jaxskel.skeletonize(fig.scan(2500, noise=0.005))
    assert np.isfinite(skel.nodes).all()
    assert len(skel.leaves) == 2 and skel.cycle_rank == 0


def test_varying_density():
    fig = shapes.cylinder()
    pts = fig.scan(6000, seed=4)
    keep = (pts[:, 0] < 0) | (np.random.default_rng(4).random(len(pts)) < 0.25)  # 4:1 density
    skel = jaxskel.skeletonize(pts[keep])
    assert skel.cycle_rank == 0 and len(skel.leaves) == 2


def test_invariance_to_order_and_scale(capsule_points):
    a = jaxskel.skeletonize(capsule_points)
    perm = np.random.default_rng(5).permutation(len(capsule_points))
    b = jaxskel.skeletonize(capsule_points[perm] * 1000.0)
    assert b.cycle_rank == a.cycle_rank and len(b.leaves) == len(a.leaves)
    # Each point's node sits at the same place, up to the scale.
    da = a.nodes[a.vertex_node][perm]
    db = b.nodes[b.vertex_node] / 1000.0
    assert np.median(np.linalg.norm(da - db, axis=1)) < 0.02
    c = jaxskel.skeletonize(capsule_points)
    assert np.array_equal(a.nodes, c.nodes)  # the same input twice, the same output


def test_open_mesh_takes_the_point_path():
    tube = trimesh.creation.cylinder(radius=0.2, height=2.0, sections=32)
    # Drop the caps (faces whose normal is along the axis): an open tube with long slivers.
    side = np.abs(tube.face_normals[:, 2]) < 0.5
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[side])
    g = jaxskel.load(open_tube)
    assert g.report["cloud"] and g.report["samples"] > 0
    assert g.vertex_of_input.shape == (len(open_tube.vertices),)
    skel = jaxskel.skeletonize(open_tube)
    assert skel.vertex_node.shape == (len(open_tube.vertices),)
    off_axis = np.linalg.norm(skel.nodes[:, :2], axis=1)  # axis z, radius 0.2
    assert np.median(off_axis) < 0.03 and off_axis.max() < 0.15
    # Its slivers are all spurious for the mesh path, which has nothing left to contract.
    with pytest.raises(InputError, match="no usable triangle"):
        jaxskel.load(open_tube, points=False)


def test_points_flag():
    fig = shapes.cylinder(resolution=24)
    assert not jaxskel.load(fig).report.get("cloud")
    g = jaxskel.load(fig, points=True)
    assert g.report["cloud"] and g.vertex_of_input.shape == (len(fig.vertices),)
    assert len(g.input_vertices) == len(fig.vertices)
    with pytest.raises(InputError, match="point cloud"):
        jaxskel.load(np.random.default_rng(0).normal(size=(50, 3)), points=False)
    with pytest.raises(InputError, match="points="):
        jaxskel.load(fig, points="yes")


def test_mesh_cloud_samples_large_faces_only():
    sphere = trimesh.creation.icosphere(4)  # 2562 vertices, faces no larger than the spacing
    g = mesh_cloud(np.asarray(sphere.vertices), np.asarray(sphere.faces))
    assert g.report["samples"] == 0 and g.n == len(sphere.vertices)
    # One huge face on a fine sphere gets samples at the sphere's spacing; a bare box (8
    # vertices) gets enough to be triangulated locally.
    v = np.concatenate([sphere.vertices * 0.1, [[5.0, 0, 0], [0, 5.0, 0]]])
    f = np.concatenate([sphere.faces, [[0, len(sphere.vertices), len(sphere.vertices) + 1]]])
    assert mesh_cloud(v, f).report["samples"] > 1000
    box = trimesh.creation.box()
    g = mesh_cloud(np.asarray(box.vertices), np.asarray(box.faces))
    assert g.report["samples"] >= 900 and g.vertex_of_input.shape == (8,)


def test_noisy_clouds_take_more_neighbours(capsule_points):
    from jaxskel import constants as C

    noisy = shapes.cylinder().scan(2000, noise=0.01)
    clean, rough = jaxskel.load(capsule_points), jaxskel.load(noisy)
    assert clean.report["surface_variation"] < C.CLOUD_NOISY_VARIATION < \
        rough.report["surface_variation"]
    assert clean.report["k"] == 12 and rough.report["k"] == C.CLOUD_K_NOISY
    assert jaxskel.load(noisy, k=10).report["k"] == 10  # an explicit k is kept


def test_every_triangle_at_an_edge_counts():
    from jaxskel.meshgraph import _undirected_edges, neighbourhoods, opposites

    g = jaxskel.load(shapes.cylinder().scan(1500, noise=0.01, seed=3))
    _, inverse = _undirected_edges(g.faces)
    assert np.bincount(inverse).max() > 4  # the case that made the weights follow the order
    relabel = np.random.default_rng(1).permutation(g.n)
    faces = relabel[g.faces][np.random.default_rng(2).permutation(len(g.faces))]

    def triples(faces, ring, mask, corner, labels):
        opposite, opposite_mask = opposites(faces, corner)
        i, k, p = np.nonzero(opposite_mask & mask[:, :, None])
        return {(labels[a], labels[b], labels[c])
                for a, b, c in zip(i, ring[i, k], opposite[i, k, p], strict=True)}

    def of(faces):
        ring, mask, _, corner = neighbourhoods(g.n, faces, np.zeros((0, 2), int), 0.0,
                                               max_opposites=None)
        return faces, ring, mask, corner

    assert triples(*of(g.faces), relabel) == triples(*of(faces), np.arange(g.n))
    assert triples(*of(g.faces), relabel) == triples(g.faces, g.ring, g.ring_mask, g.corner,
                                                     relabel)


def test_a_noisy_skeleton_does_not_follow_the_point_order():
    pts = shapes.cylinder().scan(1500, noise=0.01, seed=3)
    perm = np.random.default_rng(1).permutation(len(pts))
    a, b = jaxskel.skeletonize(pts), jaxskel.skeletonize(pts[perm])
    # The same graph and contraction; the host's sums over each node's points run in the
    # input's order, so the nodes agree to rounding.
    assert np.array_equal(a.edges, b.edges) and np.allclose(a.nodes, b.nodes, rtol=0, atol=1e-12)
    assert np.array_equal(a.vertex_node[perm], b.vertex_node)


def test_normals_turn_with_the_points():
    from scipy.spatial.transform import Rotation

    pts = shapes.hand().scan(2000, noise=0.01, seed=0)
    turn = Rotation.random(random_state=2).as_matrix()
    a, b = jaxskel.load(pts), jaxskel.load(pts @ turn.T)
    dots = np.einsum("nd,nd->n", a.normals[a.vertex_of_input] @ turn.T,
                     b.normals[b.vertex_of_input])
    assert (dots > 0.999).all()


def test_subsampling_turns_with_the_points():
    from scipy.spatial.transform import Rotation

    from jaxskel.cloud import subsample

    fig = shapes.quadruped()
    pts = trimesh.sample.sample_surface(trimesh.Trimesh(fig.vertices, fig.faces), 20000,
                                        seed=0)[0]
    kept, nearest = subsample(pts, 2000)
    for seed in range(3):
        turned = pts @ Rotation.random(random_state=seed).as_matrix().T * 100.0 + 5.0
        kept_t, nearest_t = subsample(turned, 2000)
        assert np.array_equal(kept, kept_t) and np.array_equal(nearest, nearest_t)


def test_local_rings_in_threads_equal_one_range(monkeypatch):
    from jaxskel import cloud

    rng = np.random.default_rng(3)
    uv = rng.normal(size=(3000, 12, 2))
    mask = rng.random((3000, 12)) > 0.1
    threaded = local_rings(uv, mask)
    monkeypatch.setattr(cloud, "RING_ROWS_PER_WORKER", 10**9)  # one range, this thread
    monkeypatch.setattr(cloud, "BLOCK", 700)  # and several blocks in it
    for a, b in zip(threaded, local_rings(uv, mask), strict=True):
        np.testing.assert_array_equal(a, b)
