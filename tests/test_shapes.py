"""Tests for jaxskel.shapes: closed test meshes with known skeleton topology."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from jaxskel import quality, shapes
from jaxskel.errors import InputError


@pytest.fixture(scope="module")
def all_figures():
    return shapes.figures()


def _mesh(vertices, faces):
    return trimesh.Trimesh(vertices, faces, process=False)


def _winding_number(points, vertices, faces, chunk=32):
    """Generalised winding number (Van Oosterom & Strackee solid angles), (m,) for (m, 3)."""
    tri = vertices[faces]
    result = []
    for block in np.array_split(points, max(1, -(-len(points) // chunk))):
        a, b, c = (tri[None, :, i] - block[:, None] for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ijk,ijk->ij", a, b) * lc
            + np.einsum("ijk,ijk->ij", b, c) * la
            + np.einsum("ijk,ijk->ij", c, a) * lb
        )
        result.append(np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi))
    return np.concatenate(result)


def _sphere(resolution, relax_steps=0, center=(0.1, -0.2, 0.05), radius=0.7):
    return shapes.implicit_mesh(
        lambda p: shapes.sphere_sdf(p, center, radius),
        (-1, -1, -1),
        (1, 1, 1),
        resolution,
        relax_steps,
    )


# --- signed distance functions ---------------------------------------------------------------


@pytest.mark.parametrize(("r0", "r1"), [(0.3, 0.3), (0.4, 0.1), (0.1, 0.45)])
def test_capsule_sdf_matches_union_of_balls(r0, r1):
    # A round cone is the union of the balls interpolated between its two end balls; outside
    # it, the distance is the minimum over those balls.
    rng = np.random.default_rng(0)
    a, b = np.array([0.1, -0.2, 0.3]), np.array([1.2, 0.5, -0.1])
    p = rng.uniform(-1.5, 2.5, (800, 3))
    t = np.linspace(0.0, 1.0, 2001)
    centres = a + t[:, None] * (b - a)
    radii = r0 + t * (r1 - r0)
    brute = np.min(np.linalg.norm(p[:, None] - centres[None], axis=-1) - radii, axis=1)
    d = shapes.capsule_sdf(p, a, b, r0, r1)
    outside = brute > 0
    np.testing.assert_allclose(d[outside], brute[outside], atol=1e-5)
    np.testing.assert_array_equal(np.sign(d), np.sign(brute))


def test_capsule_sdf_rejects_impossible_taper():
    with pytest.raises(InputError, match="capsule_sdf"):
        shapes.capsule_sdf(np.zeros((1, 3)), (0, 0, 0), (0.1, 0, 0), 0.5, 0.1)


def test_torus_sdf_any_axis():
    n = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    centre = np.array([0.2, 0.1, -0.3])
    ring = centre + 0.8 * u
    d = shapes.torus_sdf(np.stack([ring, centre, ring + 0.5 * n]), centre, 0.8, 0.2, n)
    np.testing.assert_allclose(d, [-0.2, 0.8 - 0.2, 0.5 - 0.2], atol=1e-12)


def test_smooth_union_bounds():
    rng = np.random.default_rng(1)
    d1, d2 = rng.normal(size=(2, 1000))
    k = 0.3
    u = shapes.smooth_union(d1, d2, k)
    hard = np.minimum(d1, d2)
    assert np.all(u <= hard)
    assert np.all(u >= hard - k / 4)
    far = np.abs(d1 - d2) >= k
    np.testing.assert_array_equal(u[far], hard[far])
    np.testing.assert_array_equal(shapes.smooth_union(d1, d2, 0.0), hard)


# --- marching tetrahedra ---------------------------------------------------------------------


@pytest.mark.parametrize("relax_steps", [0, 4])
def test_sphere_volume_and_orientation(relax_steps):
    r = 0.7
    v, f = _sphere(24, relax_steps, radius=r)
    mesh = _mesh(v, f)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.euler_number == 2
    assert abs(mesh.volume / (4.0 / 3.0 * np.pi * r**3) - 1.0) < 0.02
    # Every face normal points away from the centre, not just the total volume sign.
    outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center - [0.1, -0.2, 0.05])
    assert np.all(outward > 0)
    assert v.dtype == np.float64 and f.dtype == np.int64


def test_sphere_volume_converges():
    exact = 4.0 / 3.0 * np.pi * 0.7**3
    errors = [abs(_mesh(*_sphere(res)).volume - exact) for res in (10, 20, 40)]
    # Linear interpolation of the sdf: second-order convergence, so at least 3x per halving.
    assert errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3


def test_relaxed_vertices_lie_on_surface():
    v, _ = _sphere(20, relax_steps=3)
    np.testing.assert_allclose(np.linalg.norm(v - [0.1, -0.2, 0.05], axis=1), 0.7, atol=1e-8)


def test_torus_area_and_genus():
    major, minor, normal = 0.8, 0.3, (1.0, 1.0, 0.5)
    v, f = shapes.implicit_mesh(
        lambda p: shapes.torus_sdf(p, (0, 0, 0), major, minor, normal), (-1.2,) * 3, (1.2,) * 3, 32
    )
    mesh = _mesh(v, f)
    assert mesh.is_volume and mesh.body_count == 1
    assert mesh.euler_number == 0
    assert abs(mesh.area / (4.0 * np.pi**2 * major * minor) - 1.0) < 0.01


def test_surface_through_grid_nodes():
    # A cube whose faces pass exactly through grid nodes (spacing 0.25, values exactly 0): the
    # nudge must keep the surface closed, and the crossings must stay apart so that trimesh's
    # default vertex merging leaves the mesh as it is.
    def cube(p):
        return np.abs(p).max(axis=1) - 0.5

    v, f = shapes.implicit_mesh(cube, (-1, -1, -1), (1, 1, 1), 8)
    mesh = _mesh(v, f)
    assert mesh.is_volume and mesh.euler_number == 2
    assert np.all(mesh.area_faces > 0)
    processed = trimesh.Trimesh(v, f)
    assert len(processed.vertices) == len(v) and len(processed.faces) == len(f)
    # Nodes on the faces count as outside, so the surface sits just inside them.
    assert 0.49 < np.abs(v).max() <= 0.5
    assert mesh.volume > 0.7


def test_implicit_mesh_input_errors():
    def ball(p):
        return shapes.sphere_sdf(p, (0, 0, 0), 1.0)

    with pytest.raises(InputError, match="boundary"):
        shapes.implicit_mesh(ball, (-0.5,) * 3, (0.5,) * 3, 10)
    with pytest.raises(InputError, match="no surface"):
        shapes.implicit_mesh(lambda p: ball(p) + 5.0, (-1,) * 3, (1,) * 3, 10)
    with pytest.raises(InputError, match="resolution"):
        shapes.implicit_mesh(ball, (-2,) * 3, (2,) * 3, 1)
    with pytest.raises(InputError, match="hi > lo"):
        shapes.implicit_mesh(ball, (2,) * 3, (-2,) * 3, 10)
    with pytest.raises(InputError, match="NaN"):
        shapes.implicit_mesh(lambda p: ball(p) * np.nan, (-2,) * 3, (2,) * 3, 10)


# --- figures ---------------------------------------------------------------------------------


def test_figure_set(all_figures):
    names = [fig.name for fig in all_figures]
    assert len(names) == len(set(names)) >= 10
    assert {"torus", "double_torus", "pretzel"} <= set(names)
    assert {fig.genus for fig in all_figures} >= {0, 1, 2, 3}
    assert sum(fig.limbs >= 2 and fig.name != "cylinder" for fig in all_figures) >= 8


def test_figures_are_closed_manifolds_with_the_stated_genus(all_figures):
    for fig in all_figures:
        mesh = _mesh(fig.vertices, fig.faces)
        assert mesh.is_watertight, fig.name
        assert mesh.is_winding_consistent, fig.name
        assert mesh.is_volume and mesh.volume > 0, fig.name
        assert mesh.body_count == 1, fig.name
        assert (2 - mesh.euler_number) // 2 == fig.genus, fig.name
        # Every edge is shared by exactly two faces (manifold, no fans).
        edges = np.sort(mesh.edges, axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2), fig.name


def test_figures_are_smooth_and_well_shaped(all_figures):
    for fig in all_figures:
        mesh = _mesh(fig.vertices, fig.faces)
        assert np.all(mesh.area_faces > 0), fig.name
        # No fold-overs: neighbouring faces never turn by more than 120 degrees.
        assert mesh.face_adjacency_angles.max() < np.radians(120), fig.name
        # Relaxation removes the slivers of marching tetrahedra.
        assert mesh.face_angles.min() > np.radians(5), fig.name
        assert 3000 <= len(fig.vertices) <= 8000, fig.name
        assert _longest_edge_ratio(fig) < 4.0, fig.name


def test_axes_inside_at_tube_radius(all_figures):
    for fig in all_figures:
        assert len(fig.axes) == len(fig.axis_radii) > 0, fig.name
        points = np.concatenate(fig.axes)
        radii = np.concatenate(fig.axis_radii)
        assert points.shape == (len(radii), 3) and np.all(radii > 0), fig.name
        winding = _winding_number(points[::6], fig.vertices, fig.faces)
        np.testing.assert_allclose(winding, 1.0, atol=1e-6, err_msg=fig.name)
        # Unions only add material, so the surface is never closer than the tube radius; along
        # most of the axis it is exactly at that radius.
        distance, _ = cKDTree(fig.vertices).query(points)
        ratio = distance / radii
        assert ratio.min() > 0.97, fig.name
        assert abs(np.median(ratio) - 1.0) < 0.02, fig.name


def test_closed_axes_repeat_their_start(all_figures):
    torus = next(fig for fig in all_figures if fig.name == "torus")
    (axis,) = torus.axes
    np.testing.assert_array_equal(axis[0], axis[-1])
    np.testing.assert_allclose(np.linalg.norm(axis[:, :2], axis=1), 1.0)
    np.testing.assert_allclose(torus.axis_radii[0], 0.3)


def test_cylinder_axis_is_the_cap_segment():
    fig = shapes.cylinder(radius=0.2, length=2.0)
    (axis,) = fig.axes
    np.testing.assert_allclose(axis[[0, -1]], [[-0.8, 0, 0], [0.8, 0, 0]])
    extent = fig.vertices.max(axis=0) - fig.vertices.min(axis=0)
    np.testing.assert_allclose(extent, [2.0, 0.4, 0.4], atol=0.01)


def test_figures_are_deterministic():
    a, b = shapes.quadruped(), shapes.quadruped()
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    for x, y in zip(a.axes, b.axes, strict=True):
        np.testing.assert_array_equal(x, y)


def test_figure_arrays_are_read_only(all_figures):
    fig = all_figures[0]
    with pytest.raises(ValueError):
        fig.vertices[0, 0] = 1.0
    with pytest.raises(ValueError):
        fig.axes[0][0, 0] = 1.0


def test_star_limbs_not_coplanar():
    fig = shapes.star(4)
    tips = np.array([axis[-1] for axis in fig.axes])
    assert fig.limbs == 4 and len(tips) == 4
    # Singular values of the tip directions: a plane would leave the third one at zero.
    assert np.linalg.svd(tips, compute_uv=False)[-1] > 0.2


def test_builder_input_errors():
    with pytest.raises(InputError, match="star"):
        shapes.star(1)
    with pytest.raises(InputError, match="torus"):
        shapes.torus(major=1.0, minor=0.6)
    with pytest.raises(InputError, match="cylinder"):
        shapes.cylinder(radius=0.5, length=1.0)
    with pytest.raises(InputError, match="resolution"):
        shapes.hand(resolution=4)


def test_demo_figure():
    fig = shapes.demo_figure()
    assert fig.name == "quadruped" and fig.limbs == 6 and fig.genus == 0
    assert 4000 <= len(fig.vertices) <= 6000


def _longest_edge_ratio(f) -> float:
    edge = np.linalg.norm(f.vertices[f.faces] - f.vertices[np.roll(f.faces, 1, axis=1)], axis=2)
    return float(edge.max() / np.median(edge))


def test_crossed_cylinders_is_the_seed_table_1_model():
    f = shapes.crossed_cylinders()
    assert 3000 < len(f.vertices) < 4500  # the seed's model has 3,660 vertices
    assert quality.is_closed_manifold(f.faces) and quality.genus(f.faces, len(f.vertices)) == 0
    assert f.limbs == 4 and len(f.axes) == 2
    # The unblended crease does not throw vertices off the surface (it did: spikes 0.85 long,
    # z down to -0.73 on capsules of radius 0.2).
    assert np.abs(f.vertices[:, 2]).max() <= 0.2 + 1e-6
    assert _longest_edge_ratio(f) < 4.0


# --- sheet figures ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sheet_figures():
    return [shapes.c_shape(), shapes.s_shape()]


def test_sheet_figures_are_exported_but_not_in_the_curve_set(all_figures):
    assert {"c_shape", "s_shape"} <= set(shapes.__all__)
    assert shapes.__all__ == sorted(shapes.__all__)
    assert not {"c_shape", "s_shape"} & {fig.name for fig in all_figures}
    assert all(fig.sheet is None for fig in all_figures)


def test_sheet_figures_are_closed_genus_0_manifolds(sheet_figures):
    for fig in sheet_figures:
        mesh = _mesh(fig.vertices, fig.faces)
        assert mesh.is_watertight and mesh.is_winding_consistent, fig.name
        assert mesh.is_volume and mesh.volume > 0, fig.name
        assert mesh.body_count == 1 and mesh.euler_number == 2, fig.name
        edges = np.sort(mesh.edges, axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2), fig.name
        assert quality.is_closed_manifold(fig.faces), fig.name
        assert quality.genus(fig.faces, len(fig.vertices)) == 0, fig.name
        assert fig.limbs == 0 and fig.genus == 0, fig.name
        assert np.all(mesh.area_faces > 0), fig.name
        assert mesh.face_adjacency_angles.max() < np.radians(120), fig.name
        assert mesh.face_angles.min() > np.radians(5), fig.name
        assert 3000 <= len(fig.vertices) <= 8000, fig.name


def test_sheet_figure_sizes_and_volume(sheet_figures):
    c, s = sheet_figures
    r, t, length = 0.6, 0.12, 1.6
    for fig in sheet_figures:
        lo, hi = fig.vertices.min(axis=0), fig.vertices.max(axis=0)
        np.testing.assert_allclose([lo[2], hi[2]], [-length / 2, length / 2], atol=0.01)
    # The C's back wall reaches x = -(r + t); the S is 4 r + 2 t tall, its tips at x = +-r.
    assert abs(c.vertices[:, 0].min() + r + t) < 0.01
    np.testing.assert_allclose(np.ptp(s.vertices[:, 1]), 4 * r + 2 * t, atol=0.01)
    # Volume: stroke area (arc length * 2t + the two half-disc tips) times the length, less a
    # little for the rounded rims (at most 1.5% here).
    for fig, arc_length in ((c, 1.5 * np.pi * r), (s, 3.0 * np.pi * r)):
        stroke = (2.0 * t * arc_length + np.pi * t * t) * length
        volume = _mesh(fig.vertices, fig.faces).volume
        assert 0.97 * stroke < volume < stroke, fig.name


def test_sheet_figures_are_deterministic():
    for build in (shapes.c_shape, shapes.s_shape):
        a, b = build(), build()
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
        for x, y in zip(a.axes + a.sheet, b.axes + b.sheet, strict=True):
            np.testing.assert_array_equal(x, y)


def _mid_section(fig, half_height=0.04):
    """The vertices near z = 0, (k, 3): a ring around the cross-section."""
    ring = fig.vertices[np.abs(fig.vertices[:, 2]) < half_height]
    assert len(ring) > 100, fig.name
    return ring


def test_sheet_cross_sections_are_not_convex(sheet_figures):
    c, s = sheet_figures
    # The C: the centroid of its mid-height section lies in the hollow, outside the solid.
    ring = _mid_section(c)
    centroid = ring.mean(axis=0)
    assert not quality.inside(c.vertices, c.faces, centroid[None])[0]
    assert centroid[0] < -0.05  # shifted towards the closed back of the C (measured -0.10)
    # The S is point-symmetric, so its centroid is the join point on the medial curve, inside;
    # the centroid of each half of the section lies in that half's hollow.
    ring = _mid_section(s)
    halves = np.array([ring[ring[:, 1] > 0].mean(axis=0), ring[ring[:, 1] < 0].mean(axis=0)])
    np.testing.assert_allclose(ring.mean(axis=0), 0.0, atol=0.02)
    assert not np.any(quality.inside(s.vertices, s.faces, halves))
    for fig, ring in ((c, _mid_section(c)), (s, _mid_section(s))):
        # Chords between section points leave the solid: sample the midpoints of random pairs.
        rng = np.random.default_rng(0)
        i, j = rng.integers(0, len(ring), (2, 200))
        chords = 0.5 * (ring[i] + ring[j])
        assert np.mean(quality.inside(fig.vertices, fig.faces, chords)) < 0.8, fig.name


def test_sheet_figures_medial_curve_and_sheet(sheet_figures):
    t, h = 0.12, 0.8
    for fig in sheet_figures:
        (axis,) = fig.axes
        (radii,) = fig.axis_radii
        np.testing.assert_array_equal(axis[:, 2], 0.0)
        np.testing.assert_array_equal(radii, t)
        assert np.linalg.norm(np.diff(axis, axis=0), axis=1).max() <= shapes.AXIS_SPACING + 1e-12
        assert np.all(quality.inside(fig.vertices, fig.faces, axis)), fig.name
        # The surface is exactly one half-thickness from the medial curve (and its tips).
        ratio = cKDTree(fig.vertices).query(axis)[0] / radii
        assert ratio.min() > 0.97 and abs(np.median(ratio) - 1.0) < 0.03, fig.name

        sheet_vertices, sheet_faces, sheet_radii = fig.sheet
        assert sheet_faces.min() == 0 and sheet_faces.max() == len(sheet_vertices) - 1
        np.testing.assert_array_equal(sheet_radii, t)
        np.testing.assert_allclose(
            [sheet_vertices[:, 2].min(), sheet_vertices[:, 2].max()], [-(h - t), h - t]
        )
        sheet = _mesh(sheet_vertices, sheet_faces)
        assert sheet.euler_number == 1 and sheet.body_count == 1  # a disc
        samples = sheet_vertices[::7]
        assert np.all(quality.inside(fig.vertices, fig.faces, samples)), fig.name
        ratio = cKDTree(fig.vertices).query(samples)[0] / sheet_radii[::7]
        assert ratio.min() > 0.97 and abs(np.median(ratio) - 1.0) < 0.03, fig.name
    # The S's medial curve runs through the join at the origin with tangent +x: the S is
    # point-symmetric about it, so the steps into and out of the join are the same vector.
    (axis,) = sheet_figures[1].axes
    k = int(np.argmin(np.linalg.norm(axis, axis=1)))
    np.testing.assert_allclose(axis[k], 0.0, atol=1e-12)
    step_in, step_out = axis[k] - axis[k - 1], axis[k + 1] - axis[k]
    np.testing.assert_allclose(step_in, step_out, atol=1e-12)
    assert step_in[0] > 0 and abs(step_in[1]) < 0.05 * step_in[0]


def test_sheet_figure_input_errors():
    with pytest.raises(InputError, match="c_shape"):
        shapes.c_shape(sweep=340.0)  # the tips would merge
    with pytest.raises(InputError, match="c_shape"):
        shapes.c_shape(half_thickness=0.4)
    with pytest.raises(InputError, match="c_shape"):
        shapes.c_shape(length=0.3)
    with pytest.raises(InputError, match="resolution"):
        shapes.c_shape(resolution=10)  # wall thinner than two cells
    with pytest.raises(InputError, match="s_shape"):
        shapes.s_shape(sweep=60.0)
    with pytest.raises(InputError, match="s_shape"):
        shapes.s_shape(sweep=300.0)  # each tip would touch the other arc


def test_figure_sheet_must_be_a_mesh_with_radii():
    fig = shapes.c_shape()
    with pytest.raises(InputError, match="sheet"):
        shapes.Figure(
            fig.name, fig.vertices, fig.faces, 0, 0, fig.axes, fig.axis_radii,
            sheet=(fig.sheet[0], fig.sheet[1], fig.sheet[2][:-1]),
        )
    with pytest.raises(ValueError):
        fig.sheet[0][0, 0] = 1.0


def test_scan_samples_the_surface_with_the_noise_asked_for():
    fig = shapes.cylinder()
    clean = fig.scan(2000, seed=3)
    assert clean.shape == (2000, 3)
    np.testing.assert_array_equal(clean, fig.scan(2000, seed=3))
    # Clean samples lie on the surface: the mesh's own points are within a chord of them.
    mesh_dist = cKDTree(fig.vertices).query(clean)[0]
    assert mesh_dist.max() < 0.1
    noisy = fig.scan(2000, noise=0.01, seed=3)
    diag = np.linalg.norm(np.ptp(fig.vertices, axis=0))
    offset = np.linalg.norm(noisy - clean, axis=1) / diag
    # Per axis 0.01 of the diagonal: the 3D offset's RMS is 0.01·√3.
    assert abs(np.sqrt(np.mean(offset ** 2)) - 0.01 * np.sqrt(3)) < 0.002


@pytest.mark.parametrize("holes", [1, 3])
def test_holed_plate_is_a_closed_manifold_of_genus_holes(holes):
    f = shapes.holed_plate(holes, resolution=30)
    assert quality.is_closed_manifold(f.faces) and quality.genus(f.faces, len(f.vertices)) == holes
    assert f.limbs == 0 and f.axes == () and f.name == f"holed_plate{holes}"
    lo, hi = f.vertices.min(axis=0), f.vertices.max(axis=0)
    assert np.allclose(hi, [1.0, 0.48, 0.2], atol=0.03) and np.allclose(lo, -hi, atol=0.03)


def test_the_five_hole_plate_has_no_edge_across_it():
    # At the default resolution a vertex on a hole's crease used to land on the far side of the
    # plate: one edge 2.0 long.
    assert _longest_edge_ratio(shapes.holed_plate(5)) < 4.0


@pytest.mark.parametrize("holes", [0, 6, 2.5])
def test_holed_plate_rejects_a_bad_hole_count(holes):
    with pytest.raises(InputError, match="holes"):
        shapes.holed_plate(holes)
