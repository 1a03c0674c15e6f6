"""Tests for jaxskel.preview: geometry of the views, layering, invariances, robustness."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from jaxskel import preview
from jaxskel.errors import InputError
from jaxskel.preview import (
    EDGE_COLOR,
    JUNCTION_COLOR,
    LEAF_COLOR,
    NODE_COLOR,
    palette,
    render,
    save_preview,
)

SIZE = 121  # odd: the panel centre falls on a pixel centre
WHITE = (255, 255, 255)


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _frames(points, views=("front", "side", "top"), size=SIZE, top=0):
    return preview._fit(np.asarray(points, dtype=np.float64), views, size, top)


def _pixel(image, frame, point):
    """RGB of the pixel where ``point`` (3,) lands in ``frame``."""
    xy, _ = frame.project(np.asarray([point], dtype=np.float64))
    x, y = xy[0]
    return tuple(np.asarray(image)[int(round(y)), int(round(x))].tolist())


def _panel(image, i, size=SIZE):
    return np.asarray(image)[:, i * size : (i + 1) * size]


def test_sphere_fills_its_disc_and_leaves_corners_white(sphere):
    vertices, faces = sphere
    image = render(vertices, faces, size=SIZE)
    assert image.size == (3 * SIZE, SIZE)
    assert image.mode == "RGB"
    assert render(vertices, faces, size=SIZE, title="t").size == (3 * SIZE, SIZE + 20)
    assert render(vertices, faces, size=SIZE, views=("top",)).size == (SIZE, SIZE)

    a = np.asarray(image)
    for corner in [(0, 0), (0, -1), (-1, 0), (-1, -1)]:
        assert tuple(a[corner].tolist()) == WHITE
    for frame in _frames(vertices):
        radius = frame.scale  # unit sphere: the radius in pixels is the scale
        assert radius > 0.3 * SIZE
        for angle in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            d = np.array([np.cos(angle), np.sin(angle)])
            ix, iy = np.rint([frame.cx, frame.cy] + 0.85 * radius * d).astype(int)
            ox, oy = np.rint([frame.cx, frame.cy] + 1.12 * radius * d).astype(int)
            assert tuple(a[iy, ix].tolist()) != WHITE
            assert tuple(a[oy, ox].tolist()) == WHITE
        # Headlight: the face pointing at the viewer is brighter than one near the rim.
        centre = a[int(frame.cy), int(frame.cx)].astype(int).sum()
        rim = a[int(frame.cy), int(round(frame.cx + 0.97 * radius))].astype(int).sum()
        assert centre > rim + 100


def test_skeleton_is_drawn_on_top_of_the_mesh(sphere):
    vertices, faces = sphere
    # A chain along x inside the sphere and a star with a junction at (0, 0.4, 0).
    nodes = np.array(
        [
            [-0.5, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.0, 0.4, 0.0],
            [0.0, 0.6, 0.0],
            [-0.3, 0.4, 0.0],
        ]
    )
    edges = np.array([[0, 1], [1, 2], [1, 3], [3, 4], [3, 5]])
    image = render(vertices, faces, nodes, edges, size=SIZE)
    front = _frames(vertices)[0]
    assert _pixel(image, front, [0.25, 0.0, 0.0]) == EDGE_COLOR
    assert _pixel(image, front, [0.0, 0.2, 0.0]) == EDGE_COLOR
    assert _pixel(image, front, [0.5, 0.0, 0.0]) == LEAF_COLOR
    assert _pixel(image, front, [-0.5, 0.0, 0.0]) == LEAF_COLOR
    assert _pixel(image, front, [0.0, 0.4, 0.0]) == JUNCTION_COLOR
    # Node 1 has degree 3 as well; the plain node colour needs a degree-2 node.
    chain = render(vertices, faces, nodes[:3], edges[:2], size=SIZE)
    assert _pixel(chain, front, [0.0, 0.0, 0.0]) == NODE_COLOR
    # Without the skeleton the same pixels are mesh grey.
    plain = render(vertices, faces, size=SIZE)
    assert _pixel(plain, front, [0.25, 0.0, 0.0]) not in (EDGE_COLOR, WHITE)


def test_view_conventions():
    # One edge from the origin towards (+x, +y, +z); find where its pixels lie in each panel.
    nodes = np.array([[0.0, 0.0, 0.0], [0.4, 0.5, 0.6], [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    edges = np.array([[0, 1]])
    image = render(np.zeros((0, 3)), np.zeros((0, 3), dtype=int), nodes, edges, size=SIZE)
    expected = {"front": (1, -1), "side": (-1, -1), "top": (1, 1)}  # sign of (dx, dy), y down
    for i, name in enumerate(("front", "side", "top")):
        red = np.all(_panel(image, i) == EDGE_COLOR, axis=-1)
        ys, xs = np.nonzero(red)
        assert len(xs) > 10
        dx, dy = xs.mean() - (SIZE - 1) / 2, ys.mean() - (SIZE - 1) / 2
        assert (np.sign(dx), np.sign(dy)) == expected[name], name


def test_same_image_for_any_units_and_offset(sphere):
    vertices, faces = sphere
    nodes = np.array([[-0.5, 0.1, 0.0], [0.2, 0.0, 0.3], [0.5, -0.2, 0.1]])
    edges = np.array([[0, 1], [1, 2]])
    sheet = np.array([[0, 1, 2]])
    base = render(vertices, faces, nodes, edges, faces_skeleton=sheet, size=SIZE)
    shift = np.array([1.0e4, -2.5e3, 7.0e3])
    moved = render(
        vertices * 1000 + shift, faces, nodes * 1000 + shift, edges, faces_skeleton=sheet, size=SIZE
    )
    assert np.array_equal(np.asarray(base), np.asarray(moved))
    # A non-uniform stretch is not an invariance: the check above can fail.
    stretched = render(vertices * [1.0, 2.0, 1.0], faces, size=SIZE)
    assert not np.array_equal(np.asarray(render(vertices, faces, size=SIZE)), np.asarray(stretched))


def test_deterministic(sphere):
    vertices, faces = sphere
    rng = np.random.default_rng(0)
    nodes = rng.uniform(-0.5, 0.5, (8, 3))
    edges = np.array([[i, i + 1] for i in range(7)])
    colors = rng.integers(0, 256, (len(vertices), 3)).astype(np.uint8)
    kwargs = dict(vertex_colors=colors, faces_skeleton=[[0, 1, 2]], node_colors=palette(8))
    first = render(vertices, faces, nodes, edges, size=SIZE, **kwargs)
    second = render(vertices.copy(), faces.copy(), nodes, edges, size=SIZE, **kwargs)
    assert first.tobytes() == second.tobytes()


def test_vertex_colors_show_up_shaded(sphere):
    vertices, faces = sphere
    colors = np.where(vertices[:, 1:2] > 0, [[230, 20, 20]], [[20, 20, 230]]).astype(np.uint8)
    image = render(vertices, faces, vertex_colors=colors, size=SIZE)
    front = _frames(vertices)[0]
    r, g, b = _pixel(image, front, [0.0, 0.5, 1.0])
    assert r > 150 and b < 60 and g < 60
    r, g, b = _pixel(image, front, [0.0, -0.5, 1.0])
    assert b > 150 and r < 60 and g < 60
    # Node colours replace the dot fill.
    nodes = np.array([[-0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    node_colors = np.array([[0, 200, 0], [0, 200, 0], [0, 200, 0]], dtype=np.uint8)
    dots = render(vertices, faces, nodes, [[0, 1], [1, 2]], node_colors=node_colors, size=SIZE)
    assert _pixel(dots, front, [0.0, 0.0, 0.0]) == (0, 200, 0)
    assert _pixel(dots, front, [0.25, 0.0, 0.0]) == (0, 200, 0)


def test_sheet_triangles_are_translucent_orange(sphere):
    vertices, faces = sphere
    nodes = np.array([[-0.6, -0.4, 0.0], [0.6, -0.4, 0.0], [0.0, 0.6, 0.0]])
    plain = render(vertices, faces, nodes, size=SIZE)
    sheet = render(vertices, faces, nodes, faces_skeleton=[[0, 1, 2]], size=SIZE)
    front = _frames(vertices)[0]
    grey = _pixel(plain, front, [0.0, 0.0, 0.0])
    r, g, b = _pixel(sheet, front, [0.0, 0.0, 0.0])
    assert r > b + 60  # orange tint
    assert b > 30  # translucent: the grey mesh still contributes
    assert (r, g, b) != grey
    # Seen edge-on from the top the sheet is a line: most of that panel is unchanged.
    changed = np.any(_panel(sheet, 2) != _panel(plain, 2), axis=-1)
    assert 0 < changed.mean() < 0.05


def test_empty_skeleton_and_isolated_nodes(sphere):
    vertices, faces = sphere
    plain = render(vertices, faces, size=SIZE)
    empty = render(vertices, faces, np.zeros((0, 3)), np.zeros((0, 2), dtype=int), size=SIZE)
    assert np.array_equal(np.asarray(plain), np.asarray(empty))
    assert not np.any(np.all(np.asarray(empty) == EDGE_COLOR, axis=-1))
    # Nodes without edges are still drawn, as plain dots.
    dots = render(vertices, faces, [[0.0, 0.0, 0.0]], [], size=SIZE)
    assert _pixel(dots, _frames(vertices)[0], [0.0, 0.0, 0.0]) == NODE_COLOR


def test_degenerate_meshes_do_not_crash():
    label_rows = 20  # the view label sits in the top-left corner
    point = render([[1.0, 2.0, 3.0]], np.zeros((0, 3), dtype=int), size=64)
    assert np.all(np.asarray(point)[label_rows:] == 255)
    nothing = render(np.zeros((0, 3)), np.zeros((0, 3), dtype=int), size=64)
    assert nothing.size == (192, 64)

    # A flat square in z = 0 with a zero-area face: a filled square in front, a line in side.
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 4, 2], [1, 1, 3]])
    image = render(square, faces, size=SIZE)
    front, side, top = (~np.all(_panel(image, i)[label_rows:] == 255, axis=-1) for i in range(3))
    assert front.sum() > 0.3 * SIZE * SIZE
    columns = np.nonzero(side.any(axis=0))[0]
    assert 0 < len(columns) <= 3
    rows = np.nonzero(top.any(axis=1))[0]
    assert 0 < len(rows) <= 3


def test_backface_culling_changes_no_pixel(sphere, monkeypatch):
    vertices, faces = sphere
    stretched = vertices * [1.0, 1.6, 0.7] + [0.3, 0.0, 0.0]
    outward = preview._outward_normals(stretched, faces, preview._unit_normals(stretched, faces))
    assert outward is not None
    culled = np.asarray(render(stretched, faces, size=SIZE))
    inward = np.asarray(render(stretched, faces[:, ::-1], size=SIZE))
    assert np.array_equal(culled, inward)
    monkeypatch.setattr(preview, "_outward_normals", lambda *args: None)
    full = np.asarray(render(stretched, faces, size=SIZE))
    assert np.array_equal(culled, full)
    # An open mesh (one face removed) is not culled: its inside shows through the hole.
    assert preview._outward_normals(vertices, faces[1:], np.zeros((len(faces) - 1, 3))) is None


def test_save_preview_writes_the_rendered_png(tmp_path, sphere):
    vertices, faces = sphere
    out = save_preview(tmp_path / "sphere.png", vertices, faces, size=64)
    assert out == tmp_path / "sphere.png"
    with Image.open(out) as saved:
        assert saved.format == "PNG"
        assert np.array_equal(np.asarray(saved), np.asarray(render(vertices, faces, size=64)))


def test_palette_is_distinct_stable_and_deterministic():
    colors = palette(12)
    assert colors.shape == (12, 3) and colors.dtype == np.uint8
    d = np.linalg.norm(colors[:, None].astype(float) - colors[None].astype(float), axis=-1)
    assert d[~np.eye(12, dtype=bool)].min() > 40
    assert len(np.unique(palette(200), axis=0)) == 200
    assert np.array_equal(palette(200)[:12], colors)
    assert palette(0).shape == (0, 3)
    # Not white and not grey: visible on the background and distinct from the mesh.
    assert np.all(colors.max(axis=1) < 250)
    assert np.all(colors.max(axis=1).astype(int) - colors.min(axis=1) > 60)
    with pytest.raises(InputError):
        palette(-1)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(vertices=np.zeros((4, 2))),
        dict(faces=np.array([[0, 1, 10**6]])),
        dict(faces=np.array([[0.0, 1.0, 2.0]])),
        dict(nodes=np.zeros((2, 3)), edges=np.array([[0, 2]])),
        dict(edges=np.array([[0, 1]])),
        dict(vertex_colors=np.zeros((3, 3), dtype=np.uint8)),
        dict(views=("front", "back")),
        dict(views=()),
        dict(size=8),
    ],
)
def test_bad_input_raises_input_error(sphere, kwargs):
    vertices, faces = sphere
    args = dict(vertices=vertices, faces=faces) | kwargs
    with pytest.raises(InputError):
        render(**args)
