"""HOST input: read meshes from files and in-memory objects into plain numpy arrays.

Every reader returns ``(vertices (N, 3) float64, faces (F, 3) int64)`` in the input's own
vertex order and units; cleaning happens later, in :mod:`jaxskel.meshgraph`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from .errors import InputError


def _from_trimesh(obj, where: str) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(obj, trimesh.Scene):
        geoms = [g for g in obj.dump() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise InputError(
                f"{where}: the scene holds no triangle mesh (only points, paths or nothing). "
                "Pass a file with faces."
            )
        obj = trimesh.util.concatenate(geoms)
    if isinstance(obj, trimesh.PointCloud):
        raise InputError(
            f"{where}: this is a point cloud with no faces; contraction here needs a triangle "
            "mesh. Reconstruct a surface from the points first."
        )
    if not isinstance(obj, trimesh.Trimesh):
        raise InputError(f"{where}: cannot read a {type(obj).__name__} as a triangle mesh.")
    return np.asarray(obj.vertices, dtype=np.float64), np.asarray(obj.faces, dtype=np.int64)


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
        if not path.is_file():
            raise InputError(f"{name}({str(path)!r}): no such file. Check the path.")
        if path.stat().st_size == 0:
            raise InputError(f"{name}({str(path)!r}): the file is empty.")
        try:
            # process=False keeps the file's vertex order, so vertex_node indexes the input.
            obj = trimesh.load(str(path), process=False, maintain_order=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise InputError(
                f"{name}({str(path)!r}): the file could not be read as a mesh ({exc}). "
                "Use a mesh format trimesh reads (OBJ, PLY, OFF, STL, GLB)."
            ) from exc
        vertices, faces = _from_trimesh(obj, f"{name}({str(path)!r})")
    elif isinstance(source, (trimesh.Trimesh, trimesh.Scene, trimesh.PointCloud)):
        vertices, faces = _from_trimesh(source, name)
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
            f"{name}: the mesh has no faces. Contraction needs triangles; for a point cloud use a "
            "mesh reconstructed from it."
        )
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"{name}: faces must have shape (F, 3) (triangles), got {faces.shape}.")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise InputError(
            f"{name}: {int(bad.sum())} vertices have NaN or inf coordinates (first: vertex "
            f"{int(np.flatnonzero(bad)[0])}). Remove or repair them before skeletonizing."
        )
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(
            f"{name}: face indices must lie in [0, {len(vertices) - 1}], found "
            f"[{int(faces.min())}, {int(faces.max())}]. The faces do not match the vertices."
        )
    return np.ascontiguousarray(vertices), np.ascontiguousarray(faces, dtype=np.int64)
