"""HOST input: read meshes and point clouds from files and in-memory objects into numpy arrays.

:func:`read_mesh` returns ``(vertices (N, 3) float64, faces (F, 3) int64)`` and
:func:`read_points` ``(points (N, 3) float64, normals (N, 3) float64 or None)``, in the input's
own order and units; cleaning happens later, in :mod:`jaxskel.meshgraph` and
:mod:`jaxskel.cloud`.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .errors import InputError


def _trimesh():
    """trimesh, imported on first use: arrays and the files read here (plain OFF, MEDIT) never
    need it, and its import (with networkx) is 0.25-0.27 s of every command-line start."""
    import trimesh

    return trimesh


def _is_a(obj, *kinds: str) -> bool:
    """``isinstance(obj, trimesh.<kind>)`` for any of ``kinds``, without importing trimesh:
    while it was never imported, nothing is one of its objects."""
    tm = sys.modules.get("trimesh")
    return tm is not None and isinstance(obj, tuple(getattr(tm, k) for k in kinds))


class _Mesh(NamedTuple):
    """A triangle mesh read without trimesh: vertices (N, 3) float64, faces (F, 3) int64."""

    vertices: np.ndarray
    faces: np.ndarray


def _mesh_arrays(obj, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a mesh read from a file: a :class:`_Mesh` or a trimesh object
    (a scene's meshes concatenated)."""
    if _is_a(obj, "Scene"):
        tm = _trimesh()
        geoms = [g for g in obj.dump() if isinstance(g, tm.Trimesh)]
        if not geoms:
            raise InputError(
                f"{where}: the scene holds no triangle mesh (only points, paths or nothing). "
                "Pass a file with faces."
            )
        obj = tm.util.concatenate(geoms)
    if _is_a(obj, "PointCloud"):
        raise InputError(
            f"{where}: this is a point cloud with no faces; jaxskel.load reads it as a cloud, "
            "read_mesh needs triangles."
        )
    if not isinstance(obj, _Mesh) and not _is_a(obj, "Trimesh"):
        raise InputError(f"{where}: cannot read a {type(obj).__name__} as a triangle mesh.")
    return np.asarray(obj.vertices, dtype=np.float64), np.asarray(obj.faces, dtype=np.int64)


#: Suffixes read as point clouds: text with 3 or more columns (x y z [nx ny nz] [...]), and
#: NumPy arrays of shape (N, 3) or (N, 6).
POINT_SUFFIXES = (".xyz", ".txt", ".csv", ".pts", ".asc", ".npy")


def check_finite(array: np.ndarray, what: str, where: str) -> None:
    """Raise InputError naming the rows of an (N, 3) array that hold NaN or inf.

    ``what`` names one row: "vertex" or "point".
    """
    bad = ~np.isfinite(array).all(axis=1)
    if bad.any():
        many = {"vertex": "vertices"}.get(what, what + "s")
        raise InputError(
            f"{where}: {int(bad.sum())} {many} have NaN or inf coordinates (first: {what} "
            f"{int(np.flatnonzero(bad)[0])}). Remove or repair them before skeletonizing."
        )


def _split_columns(table: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray | None]:
    """xyz and, when columns 3-5 hold unit vectors, normals."""
    if table.ndim != 2 or table.shape[1] < 3:
        raise InputError(
            f"{where}: a point cloud needs at least 3 columns (x y z), got shape {table.shape}."
        )
    points = np.ascontiguousarray(table[:, :3], dtype=np.float64)
    normals = None
    if table.shape[1] >= 6:
        cand = np.asarray(table[:, 3:6], dtype=np.float64)
        length = np.linalg.norm(cand, axis=1)
        # Colours (0-255) are not normals: take columns 3-5 only if nearly all are unit length.
        if np.all(np.isfinite(length)) and np.mean(np.abs(length - 1.0) < 0.05) > 0.95 and \
                np.all(length > 0):
            normals = cand
    return points, normals


def _read_table(path: Path, where: str) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except Exception as exc:
            raise InputError(f"{where}: not a readable .npy array ({exc}).") from exc
    lines = path.read_text(encoding="utf-8", errors="replace").replace(",", " ") \
        .replace(";", " ").splitlines()

    def numeric(line: str) -> bool:
        try:
            return len([float(v) for v in line.split()]) > 0
        except ValueError:
            return False

    # A header is allowed before the numbers (only those lines are looked at one by one).
    start = next((i for i, line in enumerate(lines) if numeric(line)), None)
    if start is None:
        raise InputError(f"{where}: the file holds no points.")
    try:
        return np.loadtxt(lines[start:], comments=("#", "//"), ndmin=2)
    except ValueError as exc:
        raise InputError(
            f"{where}: after line {start + 1}, a line is not numeric or has another number of "
            f"columns ({exc}); a point cloud file holds one point per line, x y z first."
        ) from None


def is_point_source(source) -> bool:
    """True for inputs that are point clouds by their type or file suffix (PLY files without
    faces are recognised only once read: see :func:`read_points`)."""
    if _is_a(source, "PointCloud"):
        return True
    if isinstance(source, (str, os.PathLike)):
        return Path(source).suffix.lower() in POINT_SUFFIXES
    if isinstance(source, np.ndarray):
        return source.ndim == 2 and source.shape[1] in (3, 6)
    return False


def read_points(source, name: str = "jaxskel.load"):
    """Read a point cloud.

    Parameters
    ----------
    source : path, trimesh.PointCloud or (N, 3) / (N, 6) array
        Text files (``.xyz .txt .csv .pts .asc``: one point per line, x y z first, optionally
        normals in columns 4-6; commas, semicolons or spaces), ``.npy`` arrays, and any file
        trimesh reads as points (a PLY with no faces).
    name : str
        The public call, used in error messages.

    Returns
    -------
    points : (N, 3) float64
    normals : (N, 3) float64 or None
        Taken from columns 4-6 when they hold unit vectors.

    Raises
    ------
    InputError
        Unreadable, empty or non-numeric file, fewer than 3 columns, NaN or inf coordinates.
    """
    where, table = name, None
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        where = f"{name}({str(path)!r})"
        if path.suffix.lower() in POINT_SUFFIXES:
            _check_file(path, where)
            table = _read_table(path, where)
        else:
            source = _load_file(path, where)
    if _is_a(source, "PointCloud"):
        table = np.asarray(source.vertices, dtype=np.float64)
    elif isinstance(source, _Mesh) or _is_a(source, "Trimesh", "Scene"):
        raise InputError(f"{where}: the file holds a mesh, not a point cloud.")
    elif table is None:
        table = np.asarray(source, dtype=np.float64)
    points, normals = _split_columns(table, where)
    if len(points) == 0:
        raise InputError(f"{where}: the point cloud is empty.")
    check_finite(points, "point", where)
    return points, normals


def read(source, name: str = "jaxskel.load"):
    """Read a mesh or a point cloud, whichever the source holds.

    Returns
    -------
    ("mesh", vertices (N, 3), faces (F, 3)) or ("points", points (N, 3), normals (N, 3) or None)
    """
    if is_point_source(source):
        return ("points", *read_points(source, name))
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        where = f"{name}({str(path)!r})"
        obj = _load_file(path, where)
        scene = _is_a(obj, "Scene")
        if _is_a(obj, "PointCloud") or (
                scene and obj.geometry
                and all(_is_a(g, "PointCloud") for g in obj.geometry.values())):
            if scene:
                obj = _trimesh().PointCloud(np.concatenate([g.vertices for g in obj.dump()]))
            return ("points", *read_points(obj, where))
        return ("mesh", *validate(*_mesh_arrays(obj, where), where))
    return ("mesh", *read_mesh(source, name))


def _read_medit(path: Path, where: str) -> _Mesh:
    """A MEDIT ``.mesh`` file (libigl, TetGen): its triangles, or the boundary of its tets."""
    tokens = path.read_text(encoding="utf-8", errors="replace").split()
    sections: dict[str, np.ndarray] = {}
    widths = {"Vertices": 4, "Triangles": 4, "Tetrahedra": 5}  # each row ends with a label
    i = 0
    try:
        while i < len(tokens):
            key = tokens[i]
            if key in widths:
                count, w = int(tokens[i + 1]), widths[key]
                rows = np.array(tokens[i + 2:i + 2 + count * w], dtype=np.float64)
                sections[key] = rows.reshape(count, w)[:, : w - 1]
                i += 2 + count * w
            elif key == "Dimension":
                i += 2
            else:
                i += 1
    except (ValueError, IndexError) as exc:
        raise InputError(f"{where}: not a readable MEDIT .mesh file ({exc}).") from exc
    if "Vertices" not in sections:
        raise InputError(f"{where}: the MEDIT file has no Vertices section.")
    vertices = sections["Vertices"]
    if "Triangles" in sections:
        faces = sections["Triangles"].astype(np.int64) - 1
    elif "Tetrahedra" in sections:
        tets = sections["Tetrahedra"].astype(np.int64) - 1
        # The boundary: tet faces that belong to one tet only, oriented outwards.
        tri = np.concatenate([tets[:, [0, 2, 1]], tets[:, [0, 1, 3]], tets[:, [0, 3, 2]],
                              tets[:, [1, 2, 3]]])
        _, inverse, count = unique_rows(np.sort(tri, axis=1), return_inverse=True,
                                        return_counts=True)
        faces = tri[count[inverse] == 1]
    else:
        faces = np.zeros((0, 3), np.int64)
    return _Mesh(vertices, faces)


def unique_values(values) -> np.ndarray:
    """The sorted distinct values of an integer array (any shape), like ``np.unique(values)``
    without flags, by one sort: numpy 2.4's hash-based path for that case is 25× slower on the
    2.4M half-edges of a 400k-vertex mesh (1.77 s against 0.06 s)."""
    v = np.sort(np.asarray(values).ravel())
    return v[np.concatenate([[True], v[1:] != v[:-1]])] if len(v) else v


def unique_rows(rows: np.ndarray, return_index: bool = False, return_inverse: bool = False,
                return_counts: bool = False):
    """``np.unique(rows, axis=0, ...)`` for (M, K) non-negative integer rows, in the same
    lexicographic order, through one scalar key per row: several times faster than sorting
    rows (edge and face tables of large meshes). Falls back to numpy's row sort when the key
    would overflow int64."""
    rows = np.asarray(rows, dtype=np.int64)
    flags = {"return_index": return_index, "return_inverse": return_inverse,
             "return_counts": return_counts}
    k = rows.shape[1]
    base = int(rows.max(initial=-1)) + 1
    if base ** k >= 2 ** 62:
        out = np.unique(rows, axis=0, **flags)
        return tuple(a.ravel() if i else a for i, a in enumerate(out)) \
            if isinstance(out, tuple) else out
    place = base ** np.arange(k - 1, -1, -1, dtype=np.int64)
    if not any(flags.values()):
        return unique_values(rows @ place)[:, None] // place % base
    key, *rest = np.unique(rows @ place, **flags)
    return (key[:, None] // place % base, *rest)


def _check_file(path: Path, where: str) -> None:
    if not path.is_file():
        raise InputError(f"{where}: no such file. Check the path.")
    if path.stat().st_size == 0:
        raise InputError(f"{where}: the file is empty.")


def _read_off(path: Path) -> _Mesh | None:
    """A plain ASCII OFF file of triangles, read by two numpy parses; None for anything else
    (comments, colours, polygons, binary), which trimesh reads.

    trimesh's reader splits every line in Python: 0.24 s for the 23k-vertex quadruped on a
    2-core CPU, against 0.06 s here, most of it the decimal-to-float conversion. The values
    are the same bits (both parse with ``strtod``).
    """
    data = path.read_bytes().replace(b"\r\n", b"\n").strip()
    if b"#" in data or b"\r" in data:
        return None
    lines = data.split(b"\n")
    if b"\n\n" in data:
        lines = [line for line in lines if line.strip()]
    head = lines[0].split()
    if not head or head[0] != b"OFF":
        return None
    counts, i = head[1:], 1
    if not counts and len(lines) > 1:
        counts, i = lines[1].split(), 2
    if len(counts) != 3 or not all(c.isdigit() for c in counts):
        return None
    nv, nf = int(counts[0]), int(counts[1])
    if nv == 0 or nf == 0 or len(lines) != i + nv + nf:
        return None
    # (np.fromstring stops at the first token it cannot read: the sizes tell.)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        v = np.fromstring(b" ".join(lines[i:i + nv]), dtype=np.float64, sep=" ")
        f = np.fromstring(b" ".join(lines[i + nv:]), dtype=np.int64, sep=" ")
    if v.size != 3 * nv or f.size != 4 * nf or not np.all(f[::4] == 3):
        return None
    return _Mesh(v.reshape(nv, 3), f.reshape(nf, 4)[:, 1:])


def _load_file(path: Path, where: str):
    _check_file(path, where)
    if path.suffix.lower() == ".mesh":
        return _read_medit(path, where)
    if path.suffix.lower() == ".off":
        mesh = _read_off(path)
        if mesh is not None:
            return mesh
    try:
        # process=False keeps the file's vertex order, so vertex_node indexes the input.
        return _trimesh().load(str(path), process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputError(
            f"{where}: the file could not be read as a mesh ({exc}). "
            "Use a mesh format trimesh reads (OBJ, PLY, OFF, STL, GLB) or MEDIT .mesh."
        ) from exc


def read_mesh(source, name: str = "jaxskel.load") -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh without changing its vertices.

    Parameters
    ----------
    source : str or os.PathLike or trimesh.Trimesh or trimesh.Scene or tuple
        A file trimesh can read (OBJ, PLY, OFF, STL, GLB, ...; polygons are fan-triangulated),
        a trimesh object, or a pair ``(vertices (N, 3), faces (F, 3))``.
    name : str
        The public call, used in error messages.

    Returns
    -------
    vertices : (N, 3) float64
        In the input's units and order.
    faces : (F, 3) int64

    Raises
    ------
    InputError
        Unreadable or empty file, no faces, NaN/inf coordinates, face indices out of range.
    """
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        obj = _load_file(path, f"{name}({str(path)!r})")
        vertices, faces = _mesh_arrays(obj, f"{name}({str(path)!r})")
    elif _is_a(source, "Trimesh", "Scene", "PointCloud"):
        vertices, faces = _mesh_arrays(source, name)
    elif isinstance(source, (tuple, list)) and len(source) == 2 or (
            hasattr(source, "vertices") and hasattr(source, "faces")):
        # (vertices, faces), or any object carrying both (a jaxskel.shapes.Figure, ...).
        pair = (source.vertices, source.faces) if hasattr(source, "faces") else source
        vertices = np.asarray(pair[0], dtype=np.float64)
        faces = np.asarray(pair[1])
        if faces.size and not np.issubdtype(faces.dtype, np.integer):
            if not np.all(np.isfinite(faces)) or np.any(faces != np.round(faces)):
                raise InputError(f"{name}: face indices must be integers.")
        faces = faces.astype(np.int64)
    else:
        raise InputError(
            f"{name}: expected a path, a trimesh.Trimesh, (vertices, faces) or an object with "
            "`vertices` and `faces`, "
            f"not {type(source).__name__}."
        )
    return validate(vertices, faces, name)


def validate(vertices: np.ndarray, faces: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes, finiteness and index range; return contiguous arrays."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise InputError(f"{name}: vertices must have shape (N, 3), got {vertices.shape}.")
    if len(vertices) == 0:
        raise InputError(f"{name}: the mesh has no vertices.")
    if faces.size == 0:
        raise InputError(
            f"{name}: the mesh has no faces. Pass the vertices alone, as an (N, 3) array, to "
            "skeletonize them as a point cloud."
        )
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"{name}: faces must have shape (F, 3) (triangles), got {faces.shape}.")
    check_finite(vertices, "vertex", name)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(
            f"{name}: face indices must lie in [0, {len(vertices) - 1}], found "
            f"[{int(faces.min())}, {int(faces.max())}]. The faces do not match the vertices."
        )
    return np.ascontiguousarray(vertices), np.ascontiguousarray(faces, dtype=np.int64)
