import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import jaxskel
from jaxskel import quality, shapes

from .conftest import data_file, figure, skeleton_of


@pytest.mark.parametrize("name, resolution", [("torus", 20), ("double_torus", 30)])
def test_loops_survive(name, resolution):
    f = figure(name, resolution)
    s = skeleton_of(name, resolution)
    assert s.cycle_rank == f.genus
    assert len(s.leaves) == f.limbs == 0


@pytest.mark.parametrize("name, resolution", [("cylinder", 30), ("y_shape", 30)])
def test_limbs_become_leaves(name, resolution):
    f = figure(name, resolution)
    s = skeleton_of(name, resolution)
    assert len(s.leaves) == f.limbs and s.cycle_rank == 0
    assert quality.inside_fraction(f.vertices, f.faces, s.nodes, s.edges) >= 0.995


def test_cylinder_skeleton_is_its_axis():
    f = figure("cylinder", 30)
    s = skeleton_of("cylinder", 30)
    err = quality.axis_error(s.nodes, f.axes, f.axis_radii)
    inner = np.setdiff1d(np.arange(len(s.nodes)), s.leaves)
    assert np.median(err) < 0.1 and err[inner].max() < 0.5
    # The leaves sit in the caps, beyond the ends of the true axis, but on its line.
    a, b = f.axes[0][0], f.axes[0][-1]
    t = (b - a) / np.linalg.norm(b - a)
    off = s.nodes[s.leaves] - a
    lateral = np.linalg.norm(off - (off @ t)[:, None] * t, axis=1)
    assert lateral.max() < 0.5 * f.axis_radii[0][0]
    assert quality.axis_coverage(s.nodes, f.axes, f.axis_radii, tol=1.0) > 0.9


@pytest.mark.parametrize("resolution", [40, 48])
def test_cylinder_cap_leaves_stay_on_the_axis(resolution):
    # A leaf's section is taken across the chord two nodes back: across its neighbour alone,
    # the cap's section tilted and the leaf ended 0.54 r (48) and 0.64 r (30, float32) off.
    f = shapes.cylinder(resolution=resolution)
    s = jaxskel.skeletonize((f.vertices, f.faces))
    a, b = f.axes[0][0], f.axes[0][-1]
    t = (b - a) / np.linalg.norm(b - a)
    off = s.nodes[s.leaves] - a
    lateral = np.linalg.norm(off - (off @ t)[:, None] * t, axis=1)
    assert len(s.leaves) == 2 and lateral.max() < 0.35 * f.axis_radii[0][0]


def test_the_quadrupeds_legs_run_straight_into_its_body():
    # A leg's last nodes inside the torso see the torso's section across the leg: centred in
    # it, they moved towards the torso's middle and folded the legs (8 folds; the leg segments
    # 1.42-1.87 times their chord, median 1.53). Measured since: 2 folds, median 1.12.
    f = figure("quadruped")
    s = skeleton_of("quadruped")
    assert len(s.leaves) == f.limbs and s.cycle_rank == 0
    assert quality.fold_count(s.nodes, s.edges) <= 3
    leaf = np.zeros(len(s.nodes), bool)
    leaf[s.leaves] = True
    detours = []
    for seg in s.segments:
        p = s.nodes[seg]
        # The legs: segments with a leaf at the bottom (the tail and head end higher up).
        if (leaf[seg[0]] or leaf[seg[-1]]) and p[:, 1].min() < -0.6:
            detours.append(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
                           / np.linalg.norm(p[-1] - p[0]))
    assert len(detours) == 4 and np.median(detours) < 1.25


def test_every_input_vertex_is_mapped_and_nothing_is_nan():
    f = figure("y_shape", 30)
    s = skeleton_of("y_shape", 30)
    n = len(f.vertices)
    assert s.vertex_node.shape == (n,) and s.vertex_node.min() >= 0
    assert s.vertex_node.max() < len(s.nodes)
    assert s.vertex_segment.shape == (n,) and s.vertex_segment.min() >= 0
    assert np.all((s.vertex_t >= 0) & (s.vertex_t <= 1))
    for arr in (s.nodes, s.radii, s.vertex_t):
        assert np.isfinite(arr).all()
    assert (s.radii > 0).all()
    # Segments cover every edge exactly once and hang from a rooted hierarchy.
    covered = sorted(tuple(sorted(e)) for seg in s.segments for e in zip(seg[:-1], seg[1:],
                                                                          strict=True))
    assert covered == sorted(map(tuple, s.edges.tolist()))
    assert s.root in s.junctions
    assert (s.segment_parent >= -1).all() and (s.segment_parent < len(s.segments)).all()
    assert {"load", "contract", "skeleton", "total"} <= set(s.timings)


def test_same_input_same_output_and_invariance(rng):
    f = figure("y_shape", 30)
    s = skeleton_of("y_shape", 30)
    again = jaxskel.skeletonize((f.vertices, f.faces))
    np.testing.assert_array_equal(again.nodes, s.nodes)
    np.testing.assert_array_equal(again.vertex_node, s.vertex_node)
    # Units, rigid motion and vertex order.
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    perm = rng.permutation(len(f.vertices))
    inv = np.argsort(perm)
    moved = (f.vertices[perm] @ q.T) * 250.0 + np.array([10.0, -3.0, 7.0])
    s2 = jaxskel.skeletonize((moved, inv[f.faces]))
    assert len(s2.leaves) == len(s.leaves) and s2.cycle_rank == s.cycle_rank
    back = (s2.nodes - np.array([10.0, -3.0, 7.0])) / 250.0 @ q
    from scipy.spatial import cKDTree

    r = float(np.median(s.radii))
    assert cKDTree(s.nodes).query(back)[0].max() < 0.5 * r
    assert cKDTree(back).query(s.nodes)[0].max() < 0.5 * r
    # The vertex map follows the vertices.
    d = np.linalg.norm(back[s2.vertex_node[inv]] - s.nodes[s.vertex_node], axis=1)
    assert np.median(d) < 0.5 * r


def test_rigid_motion_and_units_give_the_same_skeleton_node_for_node():
    """The kernels and the ray frames work in the model's principal axes, and ties are broken
    the same way whatever the rounding, so a rigid motion and a change of units move every node
    with the model and keep every vertex on its node."""
    f = shapes.quadruped()
    s = jaxskel.skeletonize((f.vertices, f.faces))
    q = Rotation.from_euler("zyx", [2.1, -0.4, 0.9]).as_matrix()
    shift = np.array([10.0, -3.0, 7.0])
    s2 = jaxskel.skeletonize(((f.vertices @ q.T) * 250.0 + shift, f.faces))
    np.testing.assert_array_equal(s2.vertex_node, s.vertex_node)
    diag = np.linalg.norm(np.ptp(f.vertices, axis=0))
    np.testing.assert_allclose((s2.nodes - shift) / 250.0 @ q, s.nodes, atol=1e-8 * diag)


def test_a_turned_real_mesh_gives_the_same_skeleton():
    # Teddy (13.8k vertices, decimated to 10k): in the input's frame, one of the kernel's
    # 43,008 float32 coordinates rounded the other way after a rotation, and the decimation
    # and the clean-up followed rounding too: 39 nodes against 40 and 45.
    m = trimesh.load(data_file("meshes/tendocat/teddy.off"), process=False)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    q = Rotation.random(random_state=2).as_matrix()
    s = jaxskel.skeletonize((v, f))
    s2 = jaxskel.skeletonize((v @ q.T + [3.0, -1.0, 2.0], f))
    np.testing.assert_array_equal(s2.vertex_node, s.vertex_node)
    np.testing.assert_array_equal(s2.edges, s.edges)
    diag = np.linalg.norm(np.ptp(v, axis=0))
    np.testing.assert_allclose((s2.nodes - [3.0, -1.0, 2.0]) @ q, s.nodes, atol=1e-9 * diag)


def test_segment_skeleton_is_coarse_and_inside():
    f = figure("y_shape", 30)
    s = jaxskel.skeletonize((f.vertices, f.faces), segments=True)
    full = skeleton_of("y_shape", 30)
    assert len(s.nodes) < len(full.nodes) / 2
    assert len(s.leaves) == 3 and len(s.junctions) == 1
    assert quality.inside_fraction(f.vertices, f.faces, s.nodes, s.edges) >= 0.995


def test_progress_goes_to_stderr(capsys):
    f = figure("cylinder", 30)
    jaxskel.skeletonize((f.vertices, f.faces), quiet=False)
    err = capsys.readouterr().err
    assert "contraction 1:" in err and "skeleton:" in err
    jaxskel.skeletonize((f.vertices, f.faces), quiet=True)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("rel, genus", [
    ("meshes/tendocat/tore.off", 1),
    ("meshes/tendocat/double-torus.off", 2),
    ("meshes/libigl/fertility.off", 4),
    ("meshes/libigl/decimated-knight.off", 0),
    ("meshes/libigl/3holes.off", 3),  # a thick plate: contracts to a sheet, not to curves
])
def test_real_closed_meshes_keep_their_topology(rel, genus):
    path = data_file(rel)
    s = jaxskel.skeletonize(path)
    g = jaxskel.load(path)
    assert quality.genus(g.faces, g.n) == genus
    assert s.cycle_rank == genus
    assert np.isfinite(s.nodes).all() and len(s.vertex_node) == len(g.input_vertices)


def test_the_filigree_keeps_its_65_loops():
    # Tendocat's filigree: 2,372 vertices around 65 holes, many of them a few edges across.
    # Before the solid-aware surgery followed the surface's homology it kept 64 (30 when a
    # 3-cycle was judged by the triangle of its nodes' centroids); CGAL keeps 38.
    path = data_file("meshes/tendocat/189_filigree-low.off")
    g = jaxskel.load(path)
    assert quality.genus(g.faces, g.n) == 65
    s = jaxskel.skeletonize(g)
    assert s.cycle_rank == 65


def test_only_a_surface_with_handles_gets_the_solid_aware_surgery():
    from jaxskel.pipeline import _has_handles
    sphere = trimesh.creation.icosphere(subdivisions=2)
    two = trimesh.util.concatenate([sphere, sphere.copy().apply_translation([3.0, 0, 0])])
    assert not _has_handles(jaxskel.load(sphere))
    assert not _has_handles(jaxskel.load(two, bridge=False))
    plate = shapes.holed_plate(1, resolution=30)
    assert _has_handles(jaxskel.load((plate.vertices, plate.faces)))


def test_a_holed_plate_keeps_its_holes():
    # The plate contracts to a shrunken, crumpled sheet on which one of the three holes is a
    # short loop like a tube's meridian; only the inside test of the solid tells them apart
    # (without it, this plate keeps 2 loops).
    f = shapes.holed_plate(3, resolution=40)
    s = jaxskel.skeletonize((f.vertices, f.faces))
    assert s.cycle_rank == f.genus == 3 and len(s.leaves) == 0
    assert quality.inside_fraction(f.vertices, f.faces, s.nodes, s.edges) >= 0.995
    # A plate flattens into a sheet that the attraction holds: the skeleton says so.
    loose = s.diagnostics["uncontracted"]
    assert 0 < loose["sheet"] <= loose["share"] < 1 and loose["nodes"]
    assert set(loose["nodes"]) <= set(range(len(s.nodes)))


def test_a_tube_reports_no_uncontracted_part():
    f = shapes.cylinder()
    s = jaxskel.skeletonize((f.vertices, f.faces))
    assert s.diagnostics["uncontracted"]["share"] < 0.02


def test_cross_spread_ignores_the_spread_along_the_curve():
    from jaxskel.pipeline import _cross_spread

    t = np.linspace(0.0, 1.0, 50)
    line = np.stack([t, 2 * t, -t], axis=1)
    rng = np.random.default_rng(0)
    disc = np.concatenate([rng.normal(size=(50, 2)) * 0.1, np.zeros((50, 1))], axis=1)
    spread = _cross_spread(np.concatenate([line, disc]), np.repeat([0, 1], 50), 2)
    assert spread[0] < 1e-6
    assert 0.05 < spread[1] < 0.15


def test_graph_work_built_beforehand_gives_the_same_skeleton():
    # skeletonize builds the graph's share of the skeleton stage in a second thread while the
    # contraction runs; skeleton_from_contraction builds it itself when it is not given.
    from jaxskel.pipeline import graph_work, skeleton_from_contraction

    g = jaxskel.load(shapes.torus())
    x = np.asarray(jaxskel.contract(g).normalised)
    alone, info = skeleton_from_contraction(g, x)
    given, info2 = skeleton_from_contraction(g, x, work=graph_work(g))
    assert graph_work(g).surgery is not None  # a torus has a handle
    np.testing.assert_array_equal(alone.nodes, given.nodes)
    np.testing.assert_array_equal(alone.vertex_node, given.vertex_node)
    assert list(info) == list(info2) and alone.cycle_rank == 1


def test_an_error_in_the_graph_work_thread_reaches_the_caller(monkeypatch):
    from jaxskel import pipeline

    def broken(graph):
        raise RuntimeError("graph work failed")

    monkeypatch.setattr(pipeline, "graph_work", broken)
    with pytest.raises(RuntimeError, match="graph work failed"):
        jaxskel.skeletonize(shapes.cylinder())
    with pytest.raises(RuntimeError, match="graph work failed"):
        jaxskel.skeletonize_batch([shapes.cylinder(), shapes.cylinder()])


def test_sdf_grouping_leaves_a_contracted_torus_alone():
    # A contracted tube's node covers a stretch of curve: spread along it is not "loose".
    # (Counting it grouped 13 of the torus's nodes and tripled its median centredness.)
    from jaxskel.pipeline import skeleton_from_contraction
    from jaxskel.sdf import graph_sdf

    g = jaxskel.load(shapes.torus())
    r = jaxskel.contract(g)
    plain, _ = skeleton_from_contraction(g, np.asarray(r.normalised))
    grouped, info = skeleton_from_contraction(g, np.asarray(r.normalised), sdf=graph_sdf(g))
    assert info["loose_nodes"] == 0 and info["grouped_nodes"] == 0
    assert len(grouped.nodes) == len(plain.nodes) and grouped.cycle_rank == 1
