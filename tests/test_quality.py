
"""Tests for jaxskel.quality: analytic cases for every skeleton quality figure."""

import numpy as np
import pytest
import trimesh

from jaxskel import quality
from jaxskel.bvh import perpendicular_basis
from jaxskel.errors import InputError

RNG_SEED = 0


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=4)


@pytest.fixture(scope="module")
def torus():
    # Major radius 1, tube radius 0.3: the core circle lies in the z = 0 plane.
    return trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=32)


@pytest.fixture(scope="module")
def cylinder():
    # Radius 1, height 4, axis along z from -2 to 2.
    return trimesh.creation.cylinder(radius=1.0, height=4.0, sections=128)


def _circle(n=48, radius=1.0):
    t = 2 * np.pi * np.arange(n) / n
    nodes = np.c_[radius * np.cos(t), radius * np.sin(t), np.zeros(n)]
    edges = np.c_[np.arange(n), (np.arange(n) + 1) % n]
    return nodes, edges


# --- graph topology --------------------------------------------------------------------------
def test_cycle_rank_triangle_tree_and_components():
    assert quality.cycle_rank(3, [[0, 1], [1, 2], [2, 0]]) == 1
    assert quality.cycle_rank(5, [[0, 1], [1, 2], [1, 3], [3, 4]]) == 0
    # A triangle plus a square with one diagonal (two cycles), in two components.
    two = [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 6], [6, 3], [3, 5]]
    assert quality.cycle_rank(7, two) == 3
    # Duplicates in either direction and self-loops do not add cycles; isolated nodes add none.
    assert quality.cycle_rank(6, [[0, 1], [1, 0], [0, 1], [2, 2], [1, 2]]) == 0
    assert quality.cycle_rank(4, np.zeros((0, 2), int)) == 0


def test_leaves_and_junctions():
    star = [[0, 1], [0, 2], [0, 3], [3, 4], [3, 5], [3, 6]]
    assert quality.leaf_count(7, star) == 5
    assert quality.junction_count(7, star) == 2
    # A duplicated edge does not raise a leaf's degree.
    assert quality.leaf_count(2, [[0, 1], [1, 0]]) == 2


def test_fold_count_counts_chains_that_turn_back():
    line = np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)]
    chain = np.c_[np.arange(4), np.arange(1, 5)]
    assert quality.fold_count(line, chain) == 0
    # A right angle is a bend, not a fold; a sharper turn is one.
    bend = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    assert quality.fold_count(bend, [[0, 1], [1, 2]]) == 0
    assert quality.fold_count(bend + [[0, 0, 0], [0, 0, 0], [-0.1, 0, 0]], [[0, 1], [1, 2]]) == 1
    # A zigzag folds at each inner node; a circle of 48 nodes at none.
    zig = np.c_[np.arange(6.0) * 0.2, np.tile([0.0, 1.0], 3), np.zeros(6)]
    assert quality.fold_count(zig, np.c_[np.arange(5), np.arange(1, 6)]) == 4
    assert quality.fold_count(*_circle()) == 0
    # Junctions and leaves are not chains' inner nodes; duplicate edges do not make one.
    star = np.array([[0, 0, 0], [1, 0, 0], [0.9, 0.1, 0], [0.9, -0.1, 0]], float)
    assert quality.fold_count(star, [[0, 1], [1, 2], [1, 3], [0, 1]]) == 0
    with pytest.raises(InputError):
        quality.fold_count(line, [[0, 9]])


def test_graph_rejects_bad_indices():
    with pytest.raises(InputError):
        quality.cycle_rank(2, [[0, 2]])
    with pytest.raises(InputError):
        quality.cycle_rank(3, [[0.0, 1.0]])


# --- mesh topology ---------------------------------------------------------------------------
def test_genus_sphere_torus_and_two_tori(sphere, torus):
    assert quality.genus(sphere.faces, len(sphere.vertices)) == 0
    assert quality.genus(torus.faces) == 1
    two = np.r_[torus.faces, torus.faces + len(torus.vertices)]
    assert quality.genus(two) == 2


def test_genus_rejects_open_or_misoriented_meshes(torus):
    # Opening the mesh (one face removed) makes it non-closed; the genus is then refused.
    opened = torus.faces[1:]
    assert not quality.is_closed_manifold(opened)
    with pytest.raises(InputError):
        quality.genus(opened)
    # Inconsistent orientation: one face flipped.
    flipped = torus.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not quality.is_closed_manifold(flipped)


def test_two_tetrahedra_touching_at_a_vertex_are_not_manifold():
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    # Second tetrahedron shares vertex 0 only.
    other = np.where(tet == 0, 0, tet + 3)
    faces = np.r_[tet, other]
    assert quality.is_closed_manifold(tet)
    assert not quality.is_closed_manifold(faces)


# --- sampling --------------------------------------------------------------------------------
def test_sample_edges_spacing_and_interior():
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0.05, 0], [1.0, 0.05, 0]])
    edges = np.array([[0, 1], [1, 2], [2, 3]])
    points, index, tangents = quality.sample_edges(nodes, edges, 0.1)
    assert np.bincount(index).tolist() == [10, 1, 1]
    # Samples are interior to their edge and at most `spacing` apart.
    x = points[index == 0, 0]
    assert 0 < x.min() and x.max() < 1
    assert np.allclose(np.diff(x), 0.1)
    np.testing.assert_allclose(points[index == 1], [[1.0, 0.025, 0]])
    np.testing.assert_allclose(tangents[index == 0], [[1.0, 0, 0]] * 10)
    # The zero-length edge has no direction.
    assert np.all(tangents[index == 2] == 0)


# --- winding number and rays -----------------------------------------------------------------
def test_winding_number_inside_outside_sphere(sphere):
    rng = np.random.default_rng(RNG_SEED)
    direction = rng.normal(size=(400, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    radius = rng.uniform(0.0, 2.0, 400)
    points = direction * radius[:, None]
    points = points[np.abs(radius - 1.0) > 0.02]
    w = quality.winding_number(sphere.vertices, sphere.faces, points)
    expected = np.linalg.norm(points, axis=1) < 1.0
    np.testing.assert_allclose(w, expected.astype(float), atol=0.05)
    assert np.array_equal(quality.inside(sphere.vertices, sphere.faces, points), expected)
    # Reversing every face reverses the sign (exactly for the exact sum; the fast sum builds a
    # slightly different tree from the rounded centroids).
    exact = quality.winding_number(sphere.vertices, sphere.faces, points, beta=np.inf)
    flipped = quality.winding_number(sphere.vertices, sphere.faces[:, ::-1], points, beta=np.inf)
    np.testing.assert_allclose(flipped, -exact, atol=1e-12)


def test_winding_number_fast_matches_exact(torus):
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = torus.bounds
    points = rng.uniform(lo - 0.2, hi + 0.2, (500, 3))
    exact = quality.winding_number(torus.vertices, torus.faces, points, beta=np.inf)
    fast = quality.winding_number(torus.vertices, torus.faces, points)
    assert np.abs(fast - exact).max() < 0.05
    # Ring radius and height give the true inside for points away from the surface.
    ring = np.hypot(np.hypot(points[:, 0], points[:, 1]) - 1.0, points[:, 2])
    away = np.abs(ring - 0.3) > 0.02
    assert np.array_equal((exact > 0.5)[away], (ring < 0.3)[away])


def test_winding_number_on_the_surface_is_finite():
    small = trimesh.creation.icosphere(subdivisions=2)
    edge_midpoints = small.vertices[small.edges_unique].mean(axis=1)
    on_surface = np.r_[small.vertices, small.triangles_center, edge_midpoints]
    for beta in (2.0, np.inf):
        w = quality.winding_number(small.vertices, small.faces, on_surface, beta=beta)
        assert np.all(np.isfinite(w))


def test_ray_distance_from_sphere_centre(sphere):
    rng = np.random.default_rng(RNG_SEED)
    d = rng.normal(size=(200, 3))
    dist = quality.ray_mesh_distance(sphere.vertices, sphere.faces, np.zeros((200, 3)), d)
    # The faces of a subdivision-4 icosphere lie within 0.3% of the unit sphere.
    assert np.all((dist > 0.996) & (dist <= 1.0 + 1e-12))


def test_ray_distance_in_a_box_is_exact():
    box = trimesh.creation.box(extents=(2.0, 4.0, 6.0))
    half = np.array([1.0, 2.0, 3.0])
    rng = np.random.default_rng(RNG_SEED)
    origins = rng.uniform(-0.9, 0.9, (300, 3)) * half
    d = rng.normal(size=(300, 3))
    unit = d / np.linalg.norm(d, axis=1)[:, None]
    # Distance to the wall each ray leaves through.
    expected = np.min((np.sign(unit) * half - origins) / unit, axis=1)
    dist = quality.ray_mesh_distance(box.vertices, box.faces, origins, d)
    np.testing.assert_allclose(dist, expected, rtol=1e-10)
    # Rays from outside pointing away miss; t_max cuts hits beyond it.
    away = quality.ray_mesh_distance(box.vertices, box.faces, [[5.0, 0, 0]], [[1.0, 0, 0]])
    assert np.isinf(away[0])
    towards = quality.ray_mesh_distance(
        box.vertices, box.faces, [[5.0, 0, 0], [5.0, 0, 0]], [[-1.0, 0, 0]] * 2, t_max=[4.5, 3.5]
    )
    np.testing.assert_allclose(towards, [4.0, np.inf])


def test_ray_distance_rejects_zero_direction(sphere):
    with pytest.raises(InputError):
        quality.ray_mesh_distance(sphere.vertices, sphere.faces, [[0.0, 0, 0]], [[0.0, 0, 0]])


# --- inside fraction -------------------------------------------------------------------------
def test_inside_fraction_axis_and_poking_out(cylinder):
    v, f = cylinder.vertices, cylinder.faces
    assert quality.inside_fraction(v, f, [[0, 0, -1.8], [0, 0, 1.8]], [[0, 1]]) == 1.0
    # Half of this segment is above the top cap at z = 2.
    frac = quality.inside_fraction(v, f, [[0, 0, 0], [0, 0, 4.0]], [[0, 1]], spacing=0.01)
    assert abs(frac - 0.5) < 0.01


# --- centredness -----------------------------------------------------------------------------
def test_centredness_on_and_off_axis(cylinder):
    v, f = cylinder.vertices, cylinder.faces
    values, valid = quality.centredness(v, f, [[0, 0, -1.5], [0, 0, 1.5]], [[0, 1]])
    assert valid.all() and values.max() < 1e-9
    # Off axis by 0.4: the pair at angle θ to the offset has d± = sqrt(1 - δ² sin²θ) ∓ δ cos θ,
    # asymmetry |δ cos θ| / sqrt(1 - δ² sin²θ); the basis is not aligned with the offset, so
    # compare the mean over the pairs at the actual angles via the direction of the first pair.
    delta = 0.4
    values, valid = quality.centredness(v, f, [[delta, 0, -1.5], [delta, 0, 1.5]], [[0, 1]])
    assert valid.all()
    u, _ = perpendicular_basis(np.array([[0.0, 0.0, 1.0]]))
    theta0 = np.arctan2(u[0, 1], u[0, 0])
    theta = theta0 + np.pi * np.arange(4) / 4
    expected = np.mean(np.abs(delta * np.cos(theta)) / np.sqrt(1 - (delta * np.sin(theta)) ** 2))
    np.testing.assert_allclose(values, expected, atol=2e-3)
    assert quality.median_centredness(v, f, [[delta, 0, -1.5], [delta, 0, 1.5]], [[0, 1]]) > 0.2


def test_centredness_skips_outside_and_junction_samples(sphere):
    v, f = sphere.vertices, sphere.faces
    # One edge leaves the sphere: its outer samples are not valid.
    values, valid = quality.centredness(v, f, [[0, 0, 0], [0, 0, 2.0]], [[0, 1]], spacing=0.1)
    points, _, _ = quality.sample_edges([[0, 0, 0], [0, 0, 2.0]], [[0, 1]], 0.1)
    assert not valid[points[:, 2] > 1.0].any()
    assert valid[points[:, 2] < 0.9].all()
    assert np.all(values[~valid] == 0.0)
    # A star of three short arms at the centre: every sample is within one radius of the
    # junction, so nothing is scored and the median reports the worst value.
    nodes = [[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.2]]
    star = [[0, 1], [0, 2], [0, 3]]
    _, valid = quality.centredness(v, f, nodes, star)
    assert not valid.any()
    assert quality.median_centredness(v, f, nodes, star) == 1.0


# --- reliability -----------------------------------------------------------------------------
def test_reliability_convex_and_torus(sphere, torus):
    v, f = sphere.vertices, sphere.faces
    assert quality.reliability(v, f, v, np.zeros_like(v)) == 1.0
    # Torus: each vertex to the nearest point of the core circle stays in the tube ...
    tv, tf = torus.vertices, torus.faces
    core = tv.copy()
    core[:, 2] = 0.0
    core[:, :2] /= np.linalg.norm(core[:, :2], axis=1)[:, None]
    assert quality.reliability(tv, tf, tv, core) == 1.0
    # ... but every segment to the centre of the hole leaves the mesh.
    assert quality.reliability(tv, tf, tv, np.zeros_like(tv)) < 0.02


# --- known axes ------------------------------------------------------------------------------
def test_axis_error_and_coverage():
    axes = [np.array([[0.0, 0, 0], [2.0, 0, 0]]), np.array([[0.0, 5, 0], [0.0, 6, 0]])]
    radii = [np.array([0.5, 1.0]), np.array([0.2, 0.2])]
    points = np.array([[1.0, 0.3, 0], [0.0, 5.5, 0.1], [3.0, 0, 0]])
    err = quality.axis_error(points, axes, radii)
    # Radius 0.75 at x = 1; radius 0.2 on the second axis; 1 past the end where r = 1.
    np.testing.assert_allclose(err, [0.3 / 0.75, 0.1 / 0.2, 1.0])
    # Points covering the first axis only: 2 of the 3 units of length.
    dense = np.c_[np.linspace(0, 2, 50), np.zeros(50), np.zeros(50)]
    assert quality.axis_coverage(dense, axes, radii) == pytest.approx(2.0 / 3.0, abs=1e-9)
    # One point at x = 0 covers [0, 2/3] of the first axis (where x ≤ r(x) = 0.5 + x/4).
    cov = quality.axis_coverage([[0.0, 0, 0]], axes[:1], radii[:1])
    assert abs(cov - (2.0 / 3.0) / 2.0) < 0.02


# --- summary ---------------------------------------------------------------------------------
def test_summarize_torus_circle(torus):
    nodes, edges = _circle()
    s = quality.summarize(torus.vertices, torus.faces, nodes, edges)
    assert s["cycle_rank"] == 1 and s["genus"] == 1
    assert s["leaves"] == 0 and s["junctions"] == 0
    assert s["inside"] == 1.0
    # The polygonal circle cuts inwards between its nodes by 1 - cos(π/48) ≈ 0.2% of the radius.
    assert 0.0 <= s["median_centredness"] < 0.02
    # An open mesh has no genus.
    s = quality.summarize(torus.vertices, torus.faces[1:], nodes, edges)
    assert s["genus"] is None


def test_inward_thickness_is_the_diameter_of_a_sphere_either_orientation(sphere):
    t = quality.inward_thickness(sphere.vertices, sphere.faces)
    np.testing.assert_allclose(t, 2.0, atol=0.01)
    flipped = quality.inward_thickness(sphere.vertices, sphere.faces[:, ::-1])
    np.testing.assert_allclose(flipped, t)


def test_uncovered_sees_a_missing_limb():
    # A capsule along z (length 5, radius 0.5) with a side arm along x from its middle.
    from jaxskel import shapes

    def sdf(p):
        body = shapes.capsule_sdf(p, [0, 0, -2], [0, 0, 2], 0.5)
        return np.minimum(body, shapes.capsule_sdf(p, [0, 0, 0], [2.5, 0, 0], 0.3))

    v, f = shapes.implicit_mesh(sdf, [-0.7, -0.7, -2.7], [3.0, 0.7, 2.7], 40)
    body = [[0, 0, -2], [0, 0, 0], [0, 0, 2]]
    full = quality.uncovered(v, f, body + [[2.5, 0, 0]], [[0, 1], [1, 2], [1, 3]])
    lost = quality.uncovered(v, f, body, [[0, 1], [1, 2]])
    assert full < 0.01
    assert 0.1 < lost < 0.4  # the arm's share of the area, less its root
    # Units and vertex order do not matter.
    perm = np.random.default_rng(RNG_SEED).permutation(len(v))
    inv = np.argsort(perm)
    assert quality.uncovered(3.0 * v[perm], inv[f], 3.0 * np.array(body), [[0, 1], [1, 2]]) \
        == pytest.approx(lost, abs=1e-9)
