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
    with pytest.raises(ValueError, match="ray"):
        jaxskel.shape_diameter(s, rays=0)
    with pytest.raises(ValueError, match="opening"):
        jaxskel.shape_diameter(s, opening_degrees=180)
