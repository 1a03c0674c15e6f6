"""The closed surface around a point cloud (morphological closing of D on a voxel grid)."""

import warnings

import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import quality, shapes
from jaxskel.bvh import FaceTree
from jaxskel.reconstruct import closing_depth, cloud_surface


@pytest.fixture(scope="module")
def torus():
    return shapes.torus(resolution=40)


def surface_of(points):
    """The closed surface of a cloud's triangulation D, in the cloud's units."""
    g = jaxskel.load(points)
    return cloud_surface(g.vertices, g.faces)


@pytest.mark.parametrize("noise", [0.0, 0.01, 0.03])
def test_scan_of_a_torus_gives_a_closed_torus(torus, noise):
    v, f, genus = surface_of(torus.scan(3000, noise=noise))
    assert quality.is_closed_manifold(f) and quality.genus(f, len(v)) == 1 and genus == 1
    tree = FaceTree(v, f)
    # The core circle is inside; the hole's centre and a point beyond the rim are not.
    core = torus.axes[0]
    assert tree.inside(core).all()
    centre = core.mean(axis=0)
    far = centre + 2.0 * (core[0] - centre)
    assert not tree.inside(np.stack([centre, far])).any()


def test_the_surface_runs_through_the_middle_of_the_noise(torus):
    # On a noisy scan the closing's own surface is at the outermost points; the surface
    # returned is at the points' median depth, so about half of them are inside it.
    pts = torus.scan(3000, noise=0.03)
    v, f, _ = surface_of(pts)
    share = float(FaceTree(v, f).inside(pts).mean())
    assert 0.35 < share < 0.65


def test_the_surface_does_not_depend_on_units(torus):
    pts = torus.scan(2000, noise=0.01)
    v1, f1, _ = surface_of(pts)
    v2, f2, _ = surface_of(pts * 1000.0)
    assert len(f1) == len(f2)
    assert np.allclose(v1 * 1000.0, v2, atol=1e-6 * 1000.0)


def test_an_open_sheet_has_no_solid():
    g = np.linspace(-1.0, 1.0, 40)
    x, y = np.meshgrid(g, g)
    pts = np.stack([x.ravel(), y.ravel(), 0.05 * np.sin(3 * x.ravel())], axis=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert surface_of(pts) is None


def test_points_far_from_the_surface_make_it_unfit():
    # A sphere's triangles with one point in ten far away from them (no triangle covers
    # those): the surface fits the triangles but not the points.
    s = trimesh.creation.icosphere(subdivisions=3)
    assert cloud_surface(s.vertices, s.faces) is not None
    far = np.random.default_rng(0).normal(size=(len(s.vertices) // 10, 3))
    far *= 3.0 / np.linalg.norm(far, axis=1, keepdims=True)
    assert cloud_surface(np.concatenate([s.vertices, far]), s.faces) is None


def test_depth_is_zero_outside_and_grows_inwards():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(4000, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    lo, hi = np.full(3, -1.6), np.full(3, 1.6)
    depth = closing_depth(pts, 0.15, lo, hi, 48)
    d = depth(np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.5, 1.5, 1.5]]))
    assert d[2] == 0.0 and d[0] > d[1] > 0.15


def test_a_handle_thinner_than_a_cell_does_not_count():
    # The noisy hand of the third draw: its closing fills the gap between two finger roots
    # with a web that a tunnel runs through (a handle of the surface), which an erosion by one
    # cell removes; the handle of a torus stays.
    g = jaxskel.load(shapes.hand().scan(5000, noise=0.01, seed=2))
    s = cloud_surface(g.positions @ g.axes, g.faces)
    assert quality.euler_genus(s.faces) == 1 and s.genus == 0
    g = jaxskel.load(shapes.torus(resolution=40).scan(3000, noise=0.01))
    assert cloud_surface(g.positions @ g.axes, g.faces).genus == 1
