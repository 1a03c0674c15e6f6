"""PNG previews of a mesh and its skeleton: three orthographic views, pillow and numpy only.

HOST code. The mesh is drawn as an opaque, flat-shaded silhouette with a painter's algorithm
(faces sorted far to near, one ``ImageDraw.polygon`` call each; all projection and shading is
vectorised). Sheet triangles of the skeleton are composited over it as a translucent layer, and
the skeleton curves and nodes are drawn last, so they are always visible over the mesh.

View conventions (right-handed, orthographic, camera looking along the named direction):

========  ===================  ==========  ==========
view      looks along          screen x    screen up
========  ===================  ==========  ==========
front     -z                   +x          +y
side      -x                   -z          +y
top       -y                   +x          -z
========  ===================  ==========  ==========

Every view uses the same scale (pixels per unit), fitted to the joint bounding box of the mesh
vertices and skeleton nodes, so the picture does not depend on units or offset.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .errors import InputError

__all__ = [
    "EDGE_COLOR",
    "JUNCTION_COLOR",
    "LEAF_COLOR",
    "MESH_COLOR",
    "NODE_COLOR",
    "SHEET_COLOR",
    "VIEWS",
    "palette",
    "render",
    "save_preview",
]

# (right, up, towards the camera) unit vectors of each view; right x up = towards the camera.
VIEWS: dict[str, tuple[tuple[float, float, float], ...]] = {
    "front": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "side": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),
    "top": ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
}

MESH_COLOR = (205, 208, 214)  # light blue-grey, before shading
EDGE_COLOR = (214, 39, 40)  # skeleton curves
NODE_COLOR = (120, 16, 16)  # skeleton nodes of degree 0 or 2
LEAF_COLOR = (31, 119, 180)  # degree 1
JUNCTION_COLOR = (255, 187, 0)  # degree >= 3
SHEET_COLOR = (255, 140, 26)  # skeleton sheet triangles, before shading
_SHEET_ALPHA = 120  # of 255
_HALO_COLOR = (255, 255, 255)  # drawn under skeleton curves, separates them from the mesh
_DOT_OUTLINE = (40, 40, 40)
_BACKGROUND = (255, 255, 255)
_LABEL_COLOR = (90, 90, 90)

# Flat Lambert shading with a headlight: intensity = ambient + (1 - ambient) |n . v|. The
# absolute value makes faces two-sided, so open meshes and inconsistent winding shade the same.
_AMBIENT = 0.3
_SHEET_AMBIENT = 0.55

_MARGIN_FRACTION = 0.07  # of the panel size, on each side of the fitted bounding box
_MIN_MARGIN_PX = 16  # leaves room for the view label in the top-left corner
_TITLE_HEIGHT_PX = 20
# Closed components with |volume| below this times area^(3/2) count as flat (a sphere has
# 1 / (6 sqrt(pi)) ~ 0.094); their faces are not culled. Well above float64 rounding.
_FLAT_VOLUME = 1e-9
_MIN_SIZE_PX = 32


def render(
    vertices: np.ndarray,
    faces: np.ndarray,
    nodes: np.ndarray | None = None,
    edges: np.ndarray | None = None,
    *,
    node_colors: np.ndarray | None = None,
    vertex_colors: np.ndarray | None = None,
    faces_skeleton: np.ndarray | None = None,
    size: int = 360,
    views: Sequence[str] = ("front", "side", "top"),
    title: str | None = None,
) -> Image.Image:
    """Draw a mesh and its skeleton in orthographic views side by side.

    Parameters
    ----------
    vertices : (n, 3) float
        Mesh vertex positions, in any units and at any offset.
    faces : (F, 3) int
        Mesh triangles, indices into ``vertices``. Degenerate (zero-area) faces are allowed.
    nodes : (K, 3) float, optional
        Skeleton node positions, in the units of ``vertices``. ``K = 0`` is allowed.
    edges : (E, 2) int, optional
        Skeleton curve segments, indices into ``nodes``. Drawn as lines with a white halo over
        the mesh; nodes of degree 1 (leaves) and degree >= 3 (junctions) get larger dots in
        ``LEAF_COLOR`` and ``JUNCTION_COLOR``, the others small dots in ``NODE_COLOR``.
    node_colors : (K, 3) uint8, optional
        Per-node colours (e.g. bone or segment ids through :func:`palette`). Replaces the dot
        fill of every node; edges take the mean colour of their two nodes. Leaves and junctions
        stay marked by their larger, outlined dots.
    vertex_colors : (n, 3) uint8, optional
        Per-vertex colours (e.g. skin weights, segment ids). Each face takes the mean colour of
        its vertices, then is shaded. Default: a light grey, ``MESH_COLOR``.
    faces_skeleton : (T, 3) int, optional
        Sheet triangles of the skeleton, indices into ``nodes``; drawn as translucent orange.
    size : int
        Side of each square view panel, pixels (at least 32).
    views : sequence of str
        Names from ``VIEWS`` (``"front"``, ``"side"``, ``"top"``), drawn left to right.
    title : str, optional
        Drawn in a strip of 20 pixels above the panels.

    Returns
    -------
    PIL.Image.Image
        RGB image, ``len(views) * size`` pixels wide and ``size`` (plus 20 with a title) high,
        white background. The same input gives the same pixels.

    Raises
    ------
    InputError
        On arrays of the wrong shape, indices out of range, an unknown view or a too small size.

    Notes
    -----
    Each panel is centred on the joint bounding box of ``vertices`` and ``nodes``; the scale is
    shared by all panels and chosen so that the largest extent seen in any requested view spans
    the panel minus a margin of 7 % (at least 16 pixels) on each side. Coordinates are centred
    before scaling, in float64, so scaling and translating the input gives the same image.

    The mesh is opaque: faces are sorted by the depth of their centroid and drawn far to near,
    each filled in its own colour (pillow's fill includes the boundary, so neighbouring triangles
    leave no cracks).
    This is exact for the separated surfaces of typical meshes; intersecting triangles may be
    ordered wrongly where they cross, as with any painter's algorithm. When the mesh is closed
    and consistently oriented (every directed edge has exactly one reverse twin), back faces are
    skipped: they are hidden anyway, and this halves the drawing time.

    Examples
    --------
    >>> import trimesh
    >>> from jaxskel.preview import render
    >>> mesh = trimesh.creation.icosphere(subdivisions=2)
    >>> nodes = [[-0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
    >>> image = render(mesh.vertices, mesh.faces, nodes, [[0, 1], [1, 2]], size=120)
    >>> image.size
    (360, 120)
    """
    vertices = _points(vertices, "vertices")
    faces = _indices(faces, 3, len(vertices), "faces", "vertices")
    nodes = _points(nodes, "nodes")
    edges = _indices(edges, 2, len(nodes), "edges", "nodes")
    faces_skeleton = _indices(faces_skeleton, 3, len(nodes), "faces_skeleton", "nodes")
    vertex_colors = _colors(vertex_colors, len(vertices), "vertex_colors", "vertices")
    node_colors = _colors(node_colors, len(nodes), "node_colors", "nodes")
    if isinstance(views, str):
        views = (views,)
    views = tuple(views)
    unknown = [v for v in views if v not in VIEWS]
    if not views or unknown:
        raise InputError(
            f"render(views={views!r}): unknown or no view names {unknown!r}; "
            f"pass a non-empty sequence of names from {sorted(VIEWS)}."
        )
    if int(size) != size or size < _MIN_SIZE_PX:
        raise InputError(
            f"render(size={size!r}): the panel size must be an integer of at least "
            f"{_MIN_SIZE_PX} pixels."
        )
    size = int(size)

    top = _TITLE_HEIGHT_PX if title else 0
    image = Image.new("RGB", (len(views) * size, size + top), _BACKGROUND)
    draw = ImageDraw.Draw(image)
    frames = _fit(np.concatenate([vertices, nodes]), views, size, top)
    line_width = max(2, round(size / 180))

    if len(faces):
        base = (
            np.full((len(faces), 3), MESH_COLOR, dtype=np.float64)
            if vertex_colors is None
            else vertex_colors[faces].mean(axis=1)
        )
        normals = _unit_normals(vertices, faces)
        outward = _outward_normals(vertices, faces, normals)
        for frame in frames:
            _draw_triangles(draw, frame, vertices, faces, normals, base, _AMBIENT, outward=outward)

    if len(faces_skeleton):
        layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
        layer_draw = ImageDraw.Draw(layer)
        base = np.full((len(faces_skeleton), 3), SHEET_COLOR, dtype=np.float64)
        normals = _unit_normals(nodes, faces_skeleton)
        for frame in frames:
            _draw_triangles(
                layer_draw,
                frame,
                nodes,
                faces_skeleton,
                normals,
                base,
                _SHEET_AMBIENT,
                alpha=_SHEET_ALPHA,
            )
        image = Image.alpha_composite(image.convert("RGBA"), layer).convert("RGB")
        draw = ImageDraw.Draw(image)

    if len(nodes):
        for frame in frames:
            _draw_skeleton(draw, frame, nodes, edges, node_colors, line_width, faces_skeleton)

    for frame in frames:
        draw.text((frame.x0 + 6, frame.y0 + 4), frame.name, fill=_LABEL_COLOR)
    if title:
        draw.text((6, 4), str(title), fill=(0, 0, 0))
    return image


def save_preview(path: str | os.PathLike[str], *args, **kwargs) -> Path:
    """Render with :func:`render` and save the image as PNG.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written as PNG whatever its suffix.
    *args, **kwargs
        Passed to :func:`render`.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import tempfile, trimesh
    >>> from jaxskel.preview import save_preview
    >>> mesh = trimesh.creation.box()
    >>> out = save_preview(tempfile.mkdtemp() + "/box.png", mesh.vertices, mesh.faces, size=64)
    >>> out.suffix
    '.png'
    """
    path = Path(path)
    render(*args, **kwargs).save(path, format="PNG")
    return path


def palette(k: int) -> np.ndarray:
    """``k`` visually distinct colours, for colouring segments or bones.

    Hues follow the golden-ratio sequence, so any prefix is spread over the colour wheel and
    ``palette(k)[:m]`` equals ``palette(m)``: colour ``i`` does not depend on ``k``. Saturation
    and value cycle through three levels to separate hues that come close for large ``k``; all
    colours are dark enough to see on white and saturated enough to tell from the grey mesh.

    Parameters
    ----------
    k : int
        Number of colours, ``k >= 0``.

    Returns
    -------
    (k, 3) uint8
        RGB colours.

    Examples
    --------
    >>> from jaxskel.preview import palette
    >>> palette(3).tolist()
    [[230, 57, 57], [37, 71, 153], [140, 204, 51]]
    """
    if int(k) != k or k < 0:
        raise InputError(f"palette(k={k!r}): k must be a non-negative integer number of colours.")
    i = np.arange(int(k))
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    hue = (i * golden) % 1.0
    saturation = np.array([0.75, 0.76, 0.75])[i % 3]
    value = np.array([0.9, 0.6, 0.8])[i % 3]
    return _hsv_to_rgb(hue, saturation, value)


class _Frame:
    """Where one view lands in the image: pixel = offset + scale * (R @ (p - centre))."""

    def __init__(self, name: str, x0: int, y0: int, size: int, centre, scale: float):
        self.name = name
        self.x0 = x0
        self.y0 = y0
        axes = np.asarray(VIEWS[name], dtype=np.float64)
        self.right, self.up, self.toward = axes
        self.centre = centre
        self.scale = scale
        half = (size - 1) / 2.0  # pixel centres sit at integer coordinates
        self.cx = x0 + half
        self.cy = y0 + half

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (m, 2) and depth (m,), larger = nearer, of points (m, 3)."""
        q = points - self.centre
        xy = np.empty((len(q), 2))
        xy[:, 0] = self.cx + self.scale * (q @ self.right)
        xy[:, 1] = self.cy - self.scale * (q @ self.up)
        return xy, q @ self.toward


def _fit(points: np.ndarray, views: tuple[str, ...], size: int, top: int) -> list[_Frame]:
    """One frame per view, sharing the scale that fits the bounding box of ``points``."""
    if len(points):
        lo, hi = points.min(axis=0), points.max(axis=0)
    else:
        lo = hi = np.zeros(3)
    centre = (lo + hi) / 2.0
    extent = hi - lo
    seen = max(float(np.max(np.abs(np.asarray(VIEWS[name][:2])) @ extent)) for name in views)
    # A point (up to rounding of the coordinates, hence relative to their magnitude), or a
    # segment seen end-on in every view: any scale works.
    tiny = 64 * np.finfo(np.float64).eps * float(np.abs(np.stack([lo, hi])).max())
    margin = max(_MIN_MARGIN_PX, round(_MARGIN_FRACTION * size))
    scale = (size - 2 * margin) / seen if seen > tiny else 1.0
    return [_Frame(name, i * size, top, size, centre, scale) for i, name in enumerate(views)]


def _unit_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit face normals (T, 3); zero for degenerate triangles."""
    a, b, c = (points[triangles[:, j]] for j in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def _draw_triangles(
    draw: ImageDraw.ImageDraw,
    frame: _Frame,
    points: np.ndarray,
    triangles: np.ndarray,
    normals: np.ndarray,
    base: np.ndarray,
    ambient: float,
    alpha: int | None = None,
    outward: np.ndarray | None = None,
) -> None:
    """Painter's algorithm: shade, sort far to near, fill each triangle.

    With ``outward`` (T, 3) from :func:`_outward_normals`, back faces are skipped.
    """
    xy, depth = frame.project(points)
    if outward is not None:
        front = outward @ frame.toward >= 0.0
        triangles, normals, base = triangles[front], normals[front], base[front]
    order = np.argsort(depth[triangles].mean(axis=1), kind="stable")
    shade = ambient + (1.0 - ambient) * np.abs(normals @ frame.toward)
    rgb = np.clip(np.rint(base * shade[:, None]), 0, 255).astype(np.uint8)[order]
    if alpha is not None:
        rgb = np.concatenate([rgb, np.full((len(rgb), 1), alpha, dtype=np.uint8)], axis=1)
    polygons = xy[triangles[order]].reshape(-1, 6).tolist()
    fills = list(zip(*rgb.T.tolist(), strict=True))
    polygon = draw.polygon
    # Pillow's fill covers the edges of the polygon, so shared edges leave no cracks.
    for p, c in zip(polygons, fills, strict=True):
        polygon(p, fill=c)


def _outward_normals(
    vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray
) -> np.ndarray | None:
    """Unit normals (F, 3) turned outwards, or None if back faces may be visible.

    On a closed, consistently oriented surface without self-intersections every back face is
    hidden behind a front face, so the opaque render does not change when they are skipped; it
    halves the drawing time. The test: every directed edge (a, b) of the faces occurs once, and
    so does (b, a). Each connected component is turned by the sign of its enclosed volume
    (divergence theorem, sum of det[a, b, c] / 6); faces of components enclosing no volume get
    a zero normal and are always drawn.
    """
    n = len(vertices)
    tail = faces.ravel()
    head = np.roll(faces, -1, axis=1).ravel()
    keys = np.sort(tail * n + head)
    if np.any(np.diff(keys) == 0) or not np.array_equal(keys, np.sort(head * n + tail)):
        return None
    graph = coo_matrix((np.ones(len(tail)), (tail, head)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    q = vertices - (vertices.min(axis=0) + vertices.max(axis=0)) / 2.0
    a, b, c = (q[faces[:, j]] for j in range(3))
    component = label[faces[:, 0]]
    volume = np.bincount(component, weights=np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0)
    area = np.bincount(component, weights=np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2)
    # A component whose volume is negligible against area^(3/2) is flat: leave it two-sided.
    flat = np.abs(volume) <= _FLAT_VOLUME * area**1.5
    sign = np.where(flat, 0.0, np.sign(volume))[component]
    return normals * sign[:, None]


def _draw_skeleton(
    draw: ImageDraw.ImageDraw,
    frame: _Frame,
    nodes: np.ndarray,
    edges: np.ndarray,
    node_colors: np.ndarray | None,
    width: int,
    sheet: np.ndarray | None = None,
) -> None:
    """Curves (white halo, then colour, far to near), then node dots (far to near). Nodes of
    sheet triangles get small dots: inside a sheet, degree says nothing about leaves or
    junctions."""
    xy, depth = frame.project(nodes)
    degree = np.bincount(edges.ravel(), minlength=len(nodes))
    if sheet is not None and len(sheet):
        degree[np.unique(sheet)] = 2
    if len(edges):
        order = np.argsort(depth[edges].mean(axis=1), kind="stable")
        segments = xy[edges[order]].reshape(-1, 4).tolist()
        if node_colors is None:
            colors = [EDGE_COLOR] * len(segments)
        else:
            mean = np.rint(node_colors[edges[order]].mean(axis=1)).astype(np.uint8)
            colors = list(map(tuple, mean.tolist()))
        for s in segments:
            draw.line(s, fill=_HALO_COLOR, width=width + 2)
        for s, c in zip(segments, colors, strict=True):
            draw.line(s, fill=c, width=width)

    leaf, junction = degree == 1, degree >= 3
    if node_colors is None:
        fill = np.where(leaf[:, None], LEAF_COLOR, NODE_COLOR)
        fill = np.where(junction[:, None], JUNCTION_COLOR, fill)
        # Leaves and junctions: larger dots with a dark outline.
        outline = np.broadcast_to(np.asarray(_DOT_OUTLINE), fill.shape)
        ring = 1
    else:
        fill = node_colors
        # The fill shows the node's colour, the ring tells leaves from junctions.
        outline = np.where(leaf[:, None], LEAF_COLOR, JUNCTION_COLOR)
        ring = 2
    fills = list(map(tuple, fill.astype(np.uint8).tolist()))
    outlines = list(map(tuple, outline.astype(np.uint8).tolist()))
    marked = (leaf | junction).tolist()
    for k in np.argsort(depth, kind="stable").tolist():
        x, y = xy[k]
        if marked[k]:
            r = width + 2
            draw.ellipse(
                (x - r, y - r, x + r, y + r), fill=fills[k], outline=outlines[k], width=ring
            )
        else:
            r = width
            draw.ellipse((x - r, y - r, x + r, y + r), fill=fills[k])


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectorised HSV (each in [0, 1]) to (m, 3) uint8 RGB."""
    h6 = h * 6.0
    sector = np.floor(h6).astype(np.int64) % 6
    f = h6 - np.floor(h6)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    table = np.stack(
        [
            np.stack([v, t, p], axis=-1),
            np.stack([q, v, p], axis=-1),
            np.stack([p, v, t], axis=-1),
            np.stack([p, q, v], axis=-1),
            np.stack([t, p, v], axis=-1),
            np.stack([v, p, q], axis=-1),
        ]
    )
    rgb = table[sector, np.arange(len(h))] if len(h) else np.zeros((0, 3))
    return np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)


def _points(a, name: str) -> np.ndarray:
    if a is None:
        return np.zeros((0, 3))
    a = np.asarray(a, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 3))
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"render({name}=...): expected an (m, 3) float array, got {a.shape}.")
    if not np.all(np.isfinite(a)):
        raise InputError(f"render({name}=...): contains NaN or inf; remove those points first.")
    return a


def _indices(a, width: int, count: int, name: str, target: str) -> np.ndarray:
    if a is None:
        return np.zeros((0, width), dtype=np.int64)
    a = np.asarray(a)
    if a.size == 0:
        return np.zeros((0, width), dtype=np.int64)
    if a.ndim != 2 or a.shape[1] != width or not np.issubdtype(a.dtype, np.integer):
        raise InputError(
            f"render({name}=...): expected an (m, {width}) integer array, got {a.shape} {a.dtype}."
        )
    if a.min() < 0 or a.max() >= count:
        raise InputError(
            f"render({name}=...): indices must lie in [0, {count}) (the number of {target}); "
            f"got [{a.min()}, {a.max()}]."
        )
    return a.astype(np.int64)


def _colors(a, count: int, name: str, target: str) -> np.ndarray | None:
    if a is None:
        return None
    a = np.asarray(a)
    if a.shape != (count, 3):
        raise InputError(
            f"render({name}=...): expected one RGB colour per {target[:-1]}, shape "
            f"({count}, 3), got {a.shape}."
        )
    return np.rint(np.clip(a.astype(np.float64), 0, 255))
