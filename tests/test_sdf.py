import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel.sdf import cone_directions


def test_cone_directions_are_unit_and_inside_the_cone():
    d, angle = cone_directions(30, 120.0)
    assert d.shape == (30, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(np.arccos(np.clip(d[:, 2], -1, 1)), angle, atol=1e-12)
    assert angle[0] == 0.0 and angle.max() == pytest.approx(np.pi / 3)


def test_cylinder_measures_its_diameter_away_from_the_caps():
    fig = jaxskel.shapes.cylinder()
    sdf = jaxskel.shape_diameter(fig)
    a, b = fig.axes[0][0], fig.axes[0][-1]
    r = float(fig.axis_radii[0][0])
    axis = (b - a) / np.linalg.norm(b - a)
    t = (fig.vertices - a) @ axis
    length = np.linalg.norm(b - a)
    middle = (t > 0.2 * length) & (t < 0.8 * length)
    ratio = sdf[middle] / (2 * r)
    assert abs(np.median(ratio) - 1) < 0.05
    assert np.all(np.abs(ratio - 1) < 0.1)


@pytest.mark.parametrize("radius", [1e-3, 2.0])
def test_sphere_measures_its_diameter_in_any_units(radius):
    s = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    sdf = jaxskel.shape_diameter(s)
    assert sdf.shape == (len(s.vertices),) and np.all(np.isfinite(sdf)) and np.all(sdf > 0)
    assert abs(np.median(sdf) / (2 * radius) - 1) < 0.05


def test_inside_out_mesh_gives_the_same_values():
    s = trimesh.creation.icosphere(subdivisions=2)
    flipped = (s.vertices, s.faces[:, ::-1])
    np.testing.assert_allclose(jaxskel.shape_diameter(flipped), jaxskel.shape_diameter(s),
                               rtol=1e-2)


def test_bad_ray_settings_are_rejected():
    s = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(jaxskel.InputError, match="ray"):
        jaxskel.shape_diameter(s, rays=0)
    with pytest.raises(jaxskel.InputError, match="opening"):
        jaxskel.shape_diameter(s, opening_degrees=180)


# --- point clouds ------------------------------------------------------------------------------
def _cylinder_middle(fig, points):
    """Points between 20% and 80% of the cylinder's axis, and its radius."""
    a, b = fig.axes[0][0], fig.axes[0][-1]
    length = np.linalg.norm(b - a)
    t = (points - a) @ ((b - a) / length)
    return (t > 0.2 * length) & (t < 0.8 * length), float(fig.axis_radii[0][0])


def test_cylinder_cloud_measures_its_diameter_away_from_the_caps():
    # Random surface samples: D has holes and folds that the mesh has not.
    fig = jaxskel.shapes.cylinder()
    pts = trimesh.sample.sample_surface(trimesh.Trimesh(fig.vertices, fig.faces), 3000, seed=1)[0]
    g = jaxskel.load(pts)
    assert g.report["cloud"]
    sdf = jaxskel.shape_diameter(g)
    middle, r = _cylinder_middle(fig, pts)
    ratio = sdf[middle] / (2 * r)
    assert abs(np.median(ratio) - 1) < 0.05
    assert np.all(np.abs(np.percentile(ratio, [1, 99]) - 1) < 0.1)


@pytest.mark.parametrize("radius", [1e-3, 1.0])
def test_sphere_cloud_measures_its_diameter_in_any_units(radius):
    pts = np.asarray(trimesh.creation.icosphere(subdivisions=3, radius=radius).vertices)
    sdf = jaxskel.shape_diameter(pts)
    assert sdf.shape == (len(pts),) and np.all(np.isfinite(sdf)) and np.all(sdf > 0)
    assert abs(np.median(sdf) / (2 * radius) - 1) < 0.05
    # The cloud's D is not the icosphere's mesh, but a sphere looks the same from every point.
    np.testing.assert_allclose(sdf, jaxskel.shape_diameter(trimesh.creation.icosphere(3, radius)),
                               rtol=0.02)


def test_cloud_faces_need_no_consistent_orientation():
    # The outward side of each face of D comes from the point normals, not from its winding.
    import dataclasses

    fig = jaxskel.shapes.cylinder()
    pts = trimesh.sample.sample_surface(trimesh.Trimesh(fig.vertices, fig.faces), 2000, seed=2)[0]
    g = jaxskel.load(pts)
    flip = np.random.default_rng(0).random(len(g.faces)) < 0.5
    faces = g.faces.copy()
    faces[flip] = faces[flip][:, ::-1]
    np.testing.assert_allclose(jaxskel.shape_diameter(dataclasses.replace(g, faces=faces)),
                               jaxskel.shape_diameter(g), rtol=1e-9)


def _sphere_cloud():
    pts = np.asarray(trimesh.creation.icosphere(subdivisions=3).vertices)
    return pts, pts / np.linalg.norm(pts, axis=1, keepdims=True)


def test_pca_normals_give_the_sdf_of_the_true_normals():
    # Without normals the cloud's PCA normals (signs arbitrary) are oriented outwards on load.
    pts, outward = _sphere_cloud()
    np.testing.assert_allclose(jaxskel.shape_diameter(pts),
                               jaxskel.shape_diameter(np.hstack([pts, outward])), rtol=1e-2)


def test_normals_flipped_at_random_give_the_same_sdf():
    """Given normals are oriented like PCA normals before anything uses them."""
    pts, outward = _sphere_cloud()
    flips = np.random.default_rng(0).choice([-1.0, 1.0], len(pts))[:, None]
    np.testing.assert_allclose(jaxskel.shape_diameter(np.hstack([pts, outward * flips])),
                               jaxskel.shape_diameter(np.hstack([pts, outward])), rtol=1e-2)


# --- the ray walk ------------------------------------------------------------------------------
def _brute_first_hit(v, f, o, d, facing=None):
    """First hit of each ray against every face (Möller–Trumbore, as in jaxskel.bvh)."""
    a, e1, e2 = v[f[:, 0]], v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    p = np.cross(d[:, None], e2[None])
    det = np.einsum("fk,rfk->rf", e1, p)
    ok = np.abs(det) > 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    if facing is not None:
        ok &= facing * (d @ np.cross(e1, e2).T) > 0
    det = np.where(ok, det, 1.0)
    tv = o[:, None] - a[None]
    qv = np.cross(tv, e1[None])
    u = np.einsum("rfk,rfk->rf", tv, p) / det
    w = np.einsum("rk,rfk->rf", d, qv) / det
    t = np.einsum("fk,rfk->rf", e2, qv) / det
    ok &= (u >= -1e-9) & (w >= -1e-9) & (u + w <= 1 + 1e-9) & (t > 0)
    t = np.where(ok, t, np.inf)
    return t.min(axis=1)


def test_first_hit_matches_brute_force_with_and_without_facing():
    from jaxskel.bvh import FaceTree

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    rng = np.random.default_rng(3)
    n = 9000   # enough rays for the walk to split them over threads where there are cores
    o = rng.uniform(-1.5, 1.5, (n, 3))
    d = rng.normal(size=(n, 3))
    d[:500] = np.eye(3)[rng.integers(0, 3, 500)]           # axis-parallel rays
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tree = FaceTree(v, f)
    facing = rng.choice([-1.0, 1.0], len(f))
    for sign in (None, facing):
        t, face = tree.first_hit(o, d, np.full(n, np.inf), facing=sign)
        brute = np.concatenate([_brute_first_hit(v, f, o[i : i + 1000], d[i : i + 1000], sign)
                                for i in range(0, n, 1000)])
        np.testing.assert_allclose(t, brute, rtol=1e-9)
        hit = np.isfinite(t)
        assert hit.mean() > 0.1 and np.all(face[hit] >= 0) and np.all(face[~hit] == -1)
