"""Batches of scans: poses of one mesh, point-cloud scans of different sizes, sharding."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import jaxskel
from jaxskel import InputError, shapes

from .conftest import data_file


@pytest.fixture(scope="module")
def y_poses():
    """The Y figure and three poses: itself, and two rigid motions of small smooth bends."""
    f = shapes.y_shape(resolution=30)
    rng = np.random.default_rng(0)
    poses = [f.vertices]
    for _ in range(2):
        rot = Rotation.random(random_state=rng).as_matrix()
        bend = 0.05 * np.sin(2.0 * f.vertices[:, [1, 2, 0]])
        poses.append((f.vertices + bend) @ rot.T + rng.normal(size=3))
    return f, jaxskel.load((f.vertices, f.faces)), np.stack(poses)


def _assert_equal_to_a_loop(batch, results, scale):
    for b, one in enumerate(results):
        np.testing.assert_allclose(np.asarray(batch.positions[b]), np.asarray(one.positions),
                                   atol=1e-9 * scale)
        assert int(batch.iterations[b]) == int(one.iterations)
        assert int(batch.reason[b]) == int(one.reason)


def test_poses_equal_a_loop_over_poses(y_poses):
    f, g, poses = y_poses
    p = jaxskel.ContractionParams(max_iterations=4)
    batch = jaxskel.contract_batch(g, poses, p)
    assert batch.positions.shape == (3, g.n, 3)
    assert batch.history.active.shape == (3, 4)
    _assert_equal_to_a_loop(batch, [jaxskel.contract(g.posed(x), p) for x in poses], g.scale)
    # The first pose is the graph itself.
    np.testing.assert_allclose(np.asarray(batch.positions[0]),
                               np.asarray(jaxskel.contract(g, p).positions), atol=1e-9 * g.scale)


def test_chunks_of_the_batch_give_the_same_result(y_poses):
    f, g, poses = y_poses
    # float64: the vmapped and the chunked batch sum in different orders, and float32 CG
    # iterates that round differently part at the level of the CG tolerance.
    p = jaxskel.ContractionParams(max_iterations=3, dtype="float64")
    whole = jaxskel.contract_batch(g, poses, p, chunk=None)  # one vmap over the batch
    for chunk in (1, 2, "auto"):  # 2 pads the batch of 3 with a repeated scan
        part = jaxskel.contract_batch(g, poses, p, chunk=chunk)
        assert part.positions.shape == whole.positions.shape
        np.testing.assert_allclose(np.asarray(part.positions), np.asarray(whole.positions),
                                   atol=1e-9 * g.scale)
        np.testing.assert_array_equal(np.asarray(part.iterations), np.asarray(whole.iterations))
    with pytest.raises(InputError, match="chunk"):
        jaxskel.contract_batch(g, poses, p, chunk=0)


def test_poses_with_the_sdf_terms_use_each_poses_own_shape_diameter(y_poses):
    f, g, poses = y_poses
    p = jaxskel.ContractionParams.with_sdf().replace(max_iterations=2)
    batch = jaxskel.contract_batch(g, poses[:2], p)
    loop = [jaxskel.contract(g.posed(x), p) for x in poses[:2]]
    _assert_equal_to_a_loop(batch, loop, g.scale)


def test_a_posed_graph_moves_with_its_input_vertices(y_poses):
    f, g, poses = y_poses
    gp = g.posed(poses[1])
    np.testing.assert_allclose(gp.vertices, poses[1][:g.n], atol=1e-12)  # no welding here
    np.testing.assert_array_equal(gp.ring, g.ring)
    assert gp.scale == g.scale
    np.testing.assert_allclose(gp.positions.mean(axis=0), 0.0, atol=1e-12)


def test_point_cloud_scans_of_different_sizes_are_padded(rng):
    f = shapes.cylinder()
    mesh = trimesh.Trimesh(f.vertices, f.faces)
    graphs = []
    for n, seed in ((900, 0), (1300, 1), (1100, 2)):
        pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
        graphs.append(jaxskel.load(pts @ Rotation.random(random_state=rng).as_matrix().T))
    assert len({g.n for g in graphs}) == 3
    # float64: padding changes the order of the sums (see the chunk test).
    p = jaxskel.ContractionParams(max_iterations=4, preconditioner="jacobi", dtype="float64")
    batch = jaxskel.contract_batch(graphs, params=p)
    assert [r.positions.shape for r in batch] == [(g.n, 3) for g in graphs]
    for g, r in zip(graphs, batch, strict=True):
        one = jaxskel.contract(g, p)
        np.testing.assert_allclose(np.asarray(r.positions), np.asarray(one.positions),
                                   atol=1e-9 * g.scale)
        assert int(r.iterations) == int(one.iterations)


def test_bad_batches_are_refused(y_poses):
    f, g, poses = y_poses
    p = jaxskel.ContractionParams(max_iterations=2)
    with pytest.raises(InputError, match="shape"):
        jaxskel.contract_batch(g, poses[:, :10], p)
    with pytest.raises(InputError, match="no pose"):
        jaxskel.contract_batch(g, poses[:0], p)
    with pytest.raises(InputError, match="positions"):
        jaxskel.contract_batch(g, None, p)
    with pytest.raises(InputError, match="positions=None"):
        jaxskel.contract_batch([g, g], poses, p)
    with pytest.raises(InputError, match="list of MeshGraphs"):
        jaxskel.contract_batch([], params=p)
    with pytest.raises(InputError, match="NaN"):
        jaxskel.contract_batch(g, np.where(np.arange(3)[:, None, None] == 1, np.nan, poses), p)
    with pytest.raises(InputError, match="sdf"):
        jaxskel.contract_batch(g, poses, p, sdf=[np.ones(g.n)])
    with pytest.raises(InputError, match="devices"):
        jaxskel.contract_batch(g, poses, p, devices=[])
    with pytest.raises(InputError, match="devices"):
        jaxskel.contract_batch(g, poses, p, devices="gpu")
    cloud = jaxskel.load(shapes.cylinder().vertices[::3])
    with pytest.raises(InputError, match="correspondence"):
        cloud.posed(cloud.input_vertices)


def test_sharded_batch_equals_the_unsharded_one():
    """Two CPU devices (a fresh process: the device count is fixed when JAX starts)."""
    script = textwrap.dedent("""
        import jax, numpy as np, jaxskel
        assert jax.device_count() == 2, jax.devices()
        f = jaxskel.shapes.y_shape(resolution=30)
        g = jaxskel.load((f.vertices, f.faces))
        poses = np.stack([f.vertices + 0.05 * np.sin(2 * f.vertices[:, [1, 2, 0]] + b)
                          for b in range(3)])  # 3 scans on 2 devices: one padding scan
        p = jaxskel.ContractionParams(max_iterations=4)
        a = jaxskel.contract_batch(g, poses, p, devices=None)
        b = jaxskel.contract_batch(g, poses, p)  # "auto": both devices
        assert b.positions.shape == a.positions.shape
        np.testing.assert_allclose(np.asarray(b.positions), np.asarray(a.positions),
                                   atol=1e-9 * g.scale)
        np.testing.assert_array_equal(np.asarray(b.iterations), np.asarray(a.iterations))
        c = jaxskel.contract_batch(g, poses, p, devices=jax.devices(), chunk=1)
        np.testing.assert_allclose(np.asarray(c.positions), np.asarray(a.positions),
                                   atol=1e-9 * g.scale)
        s = jaxskel.skeletonize_batch([(x, f.faces) for x in poses[:2]])
        assert [k.diagnostics["batch"]["devices"] for k in s] == [2, 2]
        one = jaxskel.skeletonize_batch([(poses[0], f.faces)])
        assert one[0].diagnostics["batch"]["devices"] == 1  # one scan: no device to share
        print("sharded ok")
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "sharded ok" in out.stdout


def test_skeletonize_batch_of_poses_follows_each_pose(y_poses):
    f, g, poses = y_poses
    rot = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    moved = f.vertices @ rot.T + [2.0, -1.0, 0.5]
    skels = jaxskel.skeletonize_batch([(f.vertices, f.faces), (moved, f.faces)])
    alone = jaxskel.skeletonize((f.vertices, f.faces))
    assert [s.diagnostics["batch"]["kind"] for s in skels] == ["poses", "poses"]
    for s in skels:
        assert len(s.vertex_node) == len(f.vertices)
        assert s.cycle_rank == alone.cycle_rank == 0
        assert len(s.leaves) == len(alone.leaves) == 3
    # A rigid motion moves the skeleton with it (each pose works in its own principal axes).
    assert len(skels[0].nodes) == len(skels[1].nodes)
    np.testing.assert_allclose(skels[0].nodes @ rot.T + [2.0, -1.0, 0.5], skels[1].nodes,
                               atol=1e-8 * g.diagonal)
    np.testing.assert_array_equal(skels[0].vertex_node, skels[1].vertex_node)


def test_a_decimated_graph_follows_a_rigid_motion_of_its_pose_exactly():
    # A decimated vertex lies between input vertices. Moved with its nearest input vertex's
    # displacement alone, a turned pose bent the graph (vertices up to 1e-2 of the diagonal
    # off); in the frame of three input vertices it turns with them.
    f = shapes.quadruped()
    g = jaxskel.load((f.vertices, f.faces), max_vertices=2000)
    assert g.n < len(f.vertices)
    q = Rotation.from_euler("zyx", [2.1, -0.4, 0.9]).as_matrix()
    gp = g.posed(f.vertices @ q.T * 3.0 + [10.0, -3.0, 7.0])
    np.testing.assert_allclose(gp.vertices, g.vertices @ q.T * 3.0 + [10.0, -3.0, 7.0],
                               atol=1e-12 * 3.0 * g.diagonal)
    np.testing.assert_array_equal(gp.faces, g.faces)
    assert gp.scale == g.scale


def test_a_turned_pose_in_a_batch_gives_the_same_skeleton():
    # Teddy (decimated, 10k vertices: the rounding-sensitive mesh of the single-scan test) and
    # two turned copies as poses of one batch: 41 nodes each. Before the poses had their own
    # canonical twins, and before the decimated graph turned with each pose, 41, 42 and 36.
    m = trimesh.load(data_file("meshes/tendocat/teddy.off"), process=False)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    turns = [Rotation.random(random_state=s).as_matrix() for s in (2, 3)]
    shift = np.array([3.0, -1.0, 2.0])
    skels = jaxskel.skeletonize_batch([(v, f)] + [(v @ q.T + shift, f) for q in turns])
    diag = np.linalg.norm(np.ptp(v, axis=0))
    for q, s in zip(turns, skels[1:], strict=True):
        np.testing.assert_array_equal(s.vertex_node, skels[0].vertex_node)
        np.testing.assert_array_equal(s.edges, skels[0].edges)
        np.testing.assert_allclose((s.nodes - shift) @ q, skels[0].nodes, atol=1e-9 * diag)


def test_skeletonize_batch_equals_a_loop_over_the_shared_graphs_poses(y_poses):
    # What the batch computes: each pose moves the one graph it shares (MeshGraph.posed), so a
    # loop of skeletonize over those posed graphs is its reference, node for node.
    f, _, poses = y_poses
    p = jaxskel.ContractionParams(dtype="float64")
    skels = jaxskel.skeletonize_batch([(x, f.faces) for x in poses], p)
    g = jaxskel.load((f.vertices, f.faces), max_vertices=jaxskel.constants.SKELETON_MAX_VERTICES)
    for x, s in zip(poses, skels, strict=True):
        one = jaxskel.skeletonize(g.posed(x), p)
        assert len(s.nodes) == len(one.nodes) and len(s.leaves) == len(one.leaves) == 3
        np.testing.assert_allclose(s.nodes, one.nodes, atol=1e-7 * g.diagonal)
        np.testing.assert_array_equal(s.vertex_node, one.vertex_node)


def test_skeletonize_batch_of_point_clouds(rng):
    f = shapes.y_shape(resolution=30)
    mesh = trimesh.Trimesh(f.vertices, f.faces)
    clouds = [trimesh.sample.sample_surface(mesh, n, seed=s)[0]
              for n, s in ((2500, 0), (3000, 1))]
    skels = jaxskel.skeletonize_batch(clouds)
    assert [s.diagnostics["batch"]["kind"] for s in skels] == ["scans", "scans"]
    for pts, s in zip(clouds, skels, strict=True):
        assert len(s.vertex_node) == len(pts)
        assert s.cycle_rank == 0 and len(s.leaves) == 3
    with pytest.raises(InputError, match="no scans"):
        jaxskel.skeletonize_batch([])


def test_a_batch_of_real_poses_is_each_pose_contracted_alone():
    # Three poses of Sumner's cat, one vertex order. Each pose loaded alone has its own frame
    # (its RMS radius moves with the pose: 0.157 against 0.220 for the rest pose), and W_L⁰
    # comes from the area, which the pose does not change: one batch over the rest pose's
    # graph contracts each pose as its own file does.
    paths = [data_file(f"poses/sumner_cat_poses/{n}.obj")
             for n in ("cat-reference", "cat-01", "cat-02")]
    raw = [np.asarray(trimesh.load(p, process=False, maintain_order=True, force="mesh").vertices)
           for p in paths]
    rest = jaxskel.load(paths[0])
    batch = jaxskel.contract_batch(rest, np.stack(raw))
    for b, (path, pose) in enumerate(zip(paths, raw, strict=True)):
        g = jaxskel.load(path)
        alone = jaxskel.contract(g)
        xa = np.asarray(alone.positions)[g.vertex_of_input]
        xb = np.asarray(batch.positions[b])[rest.vertex_of_input]
        diag = np.linalg.norm(np.ptp(pose, axis=0))
        assert np.median(np.linalg.norm(xa - xb, axis=1)) < 0.01 * diag
        ratio = np.asarray(alone.history.area_ratio)[np.asarray(alone.history.active)]
        assert np.all(np.diff(ratio) < 0)  # the area falls at every kept iteration
