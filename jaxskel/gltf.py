"""HOST output and input: skinned meshes as glTF 2.0 binary files (``.glb``).

:func:`write_glb` writes a triangle mesh, a joint hierarchy and per-vertex skin weights as one
self-contained ``.glb`` (a JSON chunk and a BIN chunk), written by hand to the glTF 2.0
specification (https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html) with no dependency
beyond numpy, so that Blender's importer, three.js and other viewers open it as a rigged mesh.
:func:`read_glb` reads such a file back, and skinned ``.glb`` / ``.gltf`` files written by other
tools (general node transforms, strided and offset accessors, normalized integer weights,
sparse accessors), into numpy arrays.

Units are those of the input (glTF itself reads them as metres); the file keeps the input's
axes (glTF's convention is +Y up, which jaxskel does not enforce).

The file written holds, in this node order::

    node 0 .. J-1   the joints, joint j as node j: translation = joints[j] - joints[parent],
                    (the root: joints[root]), no rotation or scale (the bind pose is unrotated)
    node J          "skeleton": no transform, parent of the root joint(s); the skin's skeleton
    node J+1        "mesh": the skinned mesh ("mesh": 0, "skin": 0), no transform
    scene 0         nodes [J+1, J]: the mesh and the skeleton are separate top-level nodes, so
                    the mesh node is a child of no joint (nor of any node whose transform the
                    skinned mesh would have to ignore)
"""

from __future__ import annotations

import base64
import json
import os
import struct
from pathlib import Path

import numpy as np

from .errors import InputError
from .io import check_finite

# --- glTF 2.0 constants (values from the specification's GLB and accessor sections) ---------

#: GLB header magic: the ASCII bytes "glTF" read as a little-endian uint32 (spec, GLB header).
GLB_MAGIC = 0x46546C67
#: GLB container version written and read (spec, GLB header).
GLB_VERSION = 2
#: Chunk type of the JSON chunk: ASCII "JSON" as a little-endian uint32 (spec, GLB chunks).
CHUNK_JSON = 0x4E4F534A
#: Chunk type of the binary buffer chunk: ASCII "BIN\\0" as a little-endian uint32 (spec, GLB
#: chunks).
CHUNK_BIN = 0x004E4942
#: Chunks start and end on 4-byte boundaries; JSON is padded with spaces, BIN with zeros.
GLB_ALIGN = 4
#: Size of the GLB header (magic, version, length) and of a chunk header (length, type), bytes.
GLB_HEADER_BYTES = 12
CHUNK_HEADER_BYTES = 8

#: accessor.componentType codes (they are the OpenGL enums) and their numpy dtypes.
BYTE, UNSIGNED_BYTE, SHORT, UNSIGNED_SHORT, UNSIGNED_INT, FLOAT = 5120, 5121, 5122, 5123, 5125, 5126
COMPONENT_DTYPE = {BYTE: np.dtype("<i1"), UNSIGNED_BYTE: np.dtype("<u1"),
                   SHORT: np.dtype("<i2"), UNSIGNED_SHORT: np.dtype("<u2"),
                   UNSIGNED_INT: np.dtype("<u4"), FLOAT: np.dtype("<f4")}
#: Components per element of each accessor.type.
TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: bufferView.target codes: vertex attributes and vertex indices (the OpenGL enums).
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
#: mesh.primitive.mode codes read (spec, meshes): triangle lists, strips and fans.
TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN = 4, 5, 6

#: Joint indices (JOINTS_n) are UNSIGNED_BYTE or UNSIGNED_SHORT (spec, skinned mesh attributes),
#: so a skin has at most 65536 joints; UNSIGNED_BYTE holds indices up to 255, i.e. 256 joints.
MAX_JOINTS_UBYTE = 256
MAX_JOINTS = 65536
#: Vertex indices must not hold the largest value of their type (the primitive restart value,
#: spec, meshes), so UNSIGNED_SHORT indices address at most 65535 vertices.
MAX_VERTICES_USHORT = 65535
#: Influences per JOINTS_n / WEIGHTS_n attribute set (both are VEC4).
INFLUENCES_PER_SET = 4
#: read_glb takes a file to be in its bind pose when every world_j @ inverse_bind_j is within
#: this of the identity (relative to the mesh extent for the translation column): float32
#: matrices composed down a ~10-joint chain stay within about 1e-6 of it (the Khronos Fox: 4e-7).
BIND_POSE_TOLERANCE = 1e-5
#: Extensions that change how geometry is stored; read_glb cannot decode them.
UNSUPPORTED_EXTENSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression",
                          "KHR_meshopt_compression")


# --- writing ----------------------------------------------------------------------------------

def _as_int(array, what: str, where: str) -> np.ndarray:
    array = np.asarray(array)
    if array.size and not np.issubdtype(array.dtype, np.integer):
        if array.dtype == bool or not np.issubdtype(array.dtype, np.number) or \
                not np.all(np.isfinite(array)) or np.any(array != np.round(array)):
            raise InputError(f"{where}: {what} must be integers, got dtype {array.dtype}.")
    return array.astype(np.int64)


def _check_rows(array: np.ndarray, width: int, what: str, rows: str, where: str) -> None:
    if array.ndim != 2 or array.shape[1] != width:
        raise InputError(f"{where}: {what} must have shape ({rows}, {width}), got {array.shape}.")


def _check_float32(array: np.ndarray, what: str, where: str) -> None:
    """glTF stores positions as float32: values past its range would become inf."""
    if array.size and np.abs(array).max() > np.finfo(np.float32).max:
        raise InputError(f"{where}: {what} exceed the float32 range that glTF stores "
                         f"({float(np.abs(array).max()):g}); rescale the model.")


def _validate(vertices, faces, joints, parents, joint_index, weight, joint_names, normals,
              where: str):
    vertices = np.asarray(vertices, dtype=np.float64)
    _check_rows(vertices, 3, "vertices", "N", where)
    if len(vertices) == 0:
        raise InputError(f"{where}: the mesh has no vertices.")
    check_finite(vertices, "vertex", where)
    _check_float32(vertices, "vertices", where)
    n = len(vertices)

    faces = _as_int(faces, "face indices", where)
    _check_rows(faces, 3, "faces", "F", where)
    if len(faces) == 0:
        raise InputError(f"{where}: the mesh has no faces; a skinned glTF mesh needs triangles.")
    if faces.min() < 0 or faces.max() >= n:
        raise InputError(
            f"{where}: face indices must lie in [0, {n - 1}], found [{int(faces.min())}, "
            f"{int(faces.max())}]. The faces do not match the vertices."
        )

    joints = np.asarray(joints, dtype=np.float64)
    _check_rows(joints, 3, "joints", "J", where)
    n_joints = len(joints)
    if n_joints == 0:
        raise InputError(f"{where}: the skeleton has no joints; a skin needs at least one.")
    if n_joints > MAX_JOINTS:
        raise InputError(
            f"{where}: {n_joints} joints; glTF joint indices are at most 16-bit, so a skin holds "
            f"at most {MAX_JOINTS} joints. Simplify the skeleton first."
        )
    check_finite(joints, "joint", where)
    _check_float32(joints, "joints", where)

    parents = _as_int(parents, "parents", where)
    if parents.shape != (n_joints,):
        raise InputError(
            f"{where}: parents must have shape (J,) = ({n_joints},), one per joint, "
            f"got {parents.shape}."
        )
    order = np.arange(n_joints)
    bad = (parents < -1) | (parents >= order)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{where}: parents must be -1 (a root) or the index of an earlier joint "
            f"(parents[j] < j, a topological order); parents[{j}] = {int(parents[j])}. "
            "Reorder the joints so that every parent comes before its children."
        )

    joint_index = _as_int(joint_index, "joint_index", where)
    weight = np.asarray(weight, dtype=np.float64)
    if joint_index.ndim != 2 or len(joint_index) != n or joint_index.shape[1] == 0:
        raise InputError(
            f"{where}: joint_index must have shape (N, I) = ({n}, I) with I >= 1, one row per "
            f"vertex, got {joint_index.shape}."
        )
    if weight.shape != joint_index.shape:
        raise InputError(
            f"{where}: weight must have the shape of joint_index, {joint_index.shape}, "
            f"got {weight.shape}."
        )
    if joint_index.min() < 0 or joint_index.max() >= n_joints:
        raise InputError(
            f"{where}: joint_index must lie in [0, {n_joints - 1}] (J = {n_joints} joints), "
            f"found [{int(joint_index.min())}, {int(joint_index.max())}]."
        )
    if not np.all(np.isfinite(weight)):
        raise InputError(f"{where}: weight holds NaN or inf.")
    if weight.min() < 0:
        v = int(np.flatnonzero((weight < 0).any(axis=1))[0])
        raise InputError(
            f"{where}: weights must be non-negative, found {float(weight.min()):g} (first at "
            f"vertex {v}). Clip them at 0 before writing."
        )
    zero = weight.sum(axis=1) <= 0
    if zero.any():
        raise InputError(
            f"{where}: {int(zero.sum())} vertices have all weights 0 (first: vertex "
            f"{int(np.flatnonzero(zero)[0])}); every vertex must follow at least one joint."
        )

    if joint_names is None:
        joint_names = [f"joint_{j}" for j in range(n_joints)]
    else:
        if isinstance(joint_names, str):
            raise InputError(f"{where}: joint_names must be a sequence of J strings, not a str.")
        joint_names = [str(name) for name in joint_names]
        if len(joint_names) != n_joints:
            raise InputError(
                f"{where}: joint_names has {len(joint_names)} names for {n_joints} joints."
            )

    if normals is not None:
        normals = np.asarray(normals, dtype=np.float64)
        if normals.shape != vertices.shape:
            raise InputError(
                f"{where}: normals must have the shape of vertices, {vertices.shape}, "
                f"got {normals.shape}."
            )
        check_finite(normals, "normal", where)
        length = np.linalg.norm(normals, axis=1)
        if np.any(length == 0):
            raise InputError(
                f"{where}: {int((length == 0).sum())} normals have length 0 (first: vertex "
                f"{int(np.flatnonzero(length == 0)[0])}); glTF normals must be unit vectors. "
                "Pass normals=None to compute them."
            )
        normals = normals / length[:, None]
    return vertices, faces, joints, parents, joint_index, weight, joint_names, normals


#: Fallback normal for vertices that no face with non-zero area touches (glTF requires unit
#: normals on every vertex).
FALLBACK_NORMAL = (0.0, 0.0, 1.0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int

    Returns
    -------
    (N, 3) float64
        The sum of the cross products (twice the area times the unit normal) of the faces at
        each vertex, normalised; :data:`FALLBACK_NORMAL` where that sum is zero.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    total = np.zeros_like(v)
    for k in range(3):
        np.add.at(total, f[:, k], cross)
    length = np.linalg.norm(total, axis=1)
    scale = float(np.abs(cross).max()) if len(cross) else 0.0
    ok = length > max(scale, np.finfo(np.float64).tiny) * 1e-12
    out = np.tile(np.asarray(FALLBACK_NORMAL), (len(v), 1))
    out[ok] = total[ok] / length[ok, None]
    return out


def _pack_influences(joint_index: np.ndarray, weight: np.ndarray, n_joints: int):
    """Influences as glTF wants them: (N, 4·S) joints and float32 weights.

    Duplicate joints of a vertex are merged (glTF forbids one joint twice with non-zero
    weights), each row sorted by decreasing weight (viewers that read JOINTS_0 only get the
    four largest), weights renormalised to sum to 1 in float32, and unused slots (weight 0)
    given joint 0, as the specification recommends.
    """
    ji = joint_index.copy()
    w = weight.copy()
    width = ji.shape[1]
    for k in range(1, width):
        for m in range(k):
            dup = ji[:, k] == ji[:, m]
            w[dup, m] += w[dup, k]
            w[dup, k] = 0.0
    order = np.argsort(-w, axis=1, kind="stable")
    ji = np.take_along_axis(ji, order, axis=1)
    w = np.take_along_axis(w, order, axis=1)
    sets = -(-width // INFLUENCES_PER_SET)
    pad = sets * INFLUENCES_PER_SET - width
    ji = np.pad(ji, ((0, 0), (0, pad)))
    w = np.pad(w, ((0, 0), (0, pad)))
    w32 = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    # Casting to float32 leaves each sum up to a few float32 ulps from 1: move the residual
    # onto the largest weight (column 0), twice, which brings |sum - 1| to about half an ulp.
    for _ in range(2):
        residual = 1.0 - w32.astype(np.float64).sum(axis=1)
        w32[:, 0] = (w32[:, 0].astype(np.float64) + residual).astype(np.float32)
    ji[w32 == 0] = 0
    dtype = np.uint8 if n_joints <= MAX_JOINTS_UBYTE else np.uint16
    return ji.astype(dtype), w32


class _Builder:
    """Accumulates bufferViews and accessors over one binary buffer."""

    def __init__(self):
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, component: int, kind: str, target: int | None = None,
            bounds: bool = False) -> int:
        array = np.ascontiguousarray(array, dtype=COMPONENT_DTYPE[component])
        self.blob.extend(b"\0" * (-len(self.blob) % GLB_ALIGN))
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": array.nbytes}
        if target is not None:
            view["target"] = target
        self.blob.extend(array.tobytes())
        self.views.append(view)
        count = len(array)
        accessor = {"bufferView": len(self.views) - 1, "componentType": component,
                    "count": count, "type": kind}
        if bounds:
            flat = array.reshape(count, -1)
            # Exact float32 values, so validators find min/max equal to the data.
            accessor["min"] = [float(x) for x in flat.min(axis=0)]
            accessor["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _glb_bytes(document: dict, blob: bytes) -> bytes:
    text = json.dumps(document, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % GLB_ALIGN)
    blob = bytes(blob) + b"\0" * (-len(blob) % GLB_ALIGN)
    total = GLB_HEADER_BYTES + CHUNK_HEADER_BYTES + len(text) + CHUNK_HEADER_BYTES + len(blob)
    return b"".join([
        struct.pack("<III", GLB_MAGIC, GLB_VERSION, total),
        struct.pack("<II", len(text), CHUNK_JSON), text,
        struct.pack("<II", len(blob), CHUNK_BIN), blob,
    ])


def write_glb(path, vertices, faces, joints, parents, joint_index, weight, *,
              joint_names=None, normals=None) -> Path:
    """Write a skinned triangle mesh as a glTF 2.0 binary file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.glb`` file to write (replaced if it exists); its folder must exist.
    vertices : (N, 3) float
        Vertex positions in the bind pose, in the input's units.
    faces : (F, 3) int
        Triangles, indices into ``vertices``, F >= 1.
    joints : (J, 3) float
        Joint positions in the bind pose, same frame and units as ``vertices``; 1 <= J <= 65536.
    parents : (J,) int
        Parent of each joint, -1 for a root, with ``parents[j] < j``.
    joint_index : (N, I) int
        The joints that move each vertex, in ``[0, J)``, I >= 1.
    weight : (N, I) float
        Their weights, non-negative, each row with a positive sum (rows are renormalised to 1).
    joint_names : sequence of J str, optional
        Joint node names; ``"joint_j"`` by default.
    normals : (N, 3) float, optional
        Vertex normals (normalised here); area-weighted normals of ``faces`` by default.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    InputError
        Shapes that do not match, NaN or inf, indices out of range, parents not in topological
        order, negative weights or rows of zeros, more than 65536 joints, a missing folder.

    Notes
    -----
    The bind pose has identity joint rotations: joint node j is translated by
    ``joints[j] - joints[parents[j]]`` and its inverse bind matrix (MAT4, column-major float32)
    is the translation by ``-joints[j]``. Influences go to ``JOINTS_0``/``WEIGHTS_0``,
    ``JOINTS_1``/``WEIGHTS_1``, ... in sets of 4, sorted by decreasing weight, padded with
    weight 0 and joint 0, duplicate joints of a vertex merged; joint indices are UNSIGNED_BYTE
    for J <= 256, else UNSIGNED_SHORT; weights are FLOAT and sum to 1 in float32 (to about
    6e-8). Vertex indices are UNSIGNED_SHORT for N <= 65535, else UNSIGNED_INT.
    """
    path = Path(path)
    where = f"write_glb({str(path)!r})"
    (vertices, faces, joints, parents, joint_index, weight, joint_names,
     normals) = _validate(vertices, faces, joints, parents, joint_index, weight, joint_names,
                          normals, where)
    if not path.parent.is_dir():
        raise InputError(f"{where}: the folder {str(path.parent)!r} does not exist. Create it "
                         "first.")
    n, n_joints = len(vertices), len(joints)
    if normals is None:
        normals = vertex_normals(vertices, faces)
    packed_joints, packed_weights = _pack_influences(joint_index, weight, n_joints)

    b = _Builder()
    attributes = {
        "POSITION": b.add(vertices, FLOAT, "VEC3", ARRAY_BUFFER, bounds=True),
        "NORMAL": b.add(normals, FLOAT, "VEC3", ARRAY_BUFFER),
    }
    joint_type = UNSIGNED_BYTE if n_joints <= MAX_JOINTS_UBYTE else UNSIGNED_SHORT
    for s in range(packed_joints.shape[1] // INFLUENCES_PER_SET):
        cols = slice(INFLUENCES_PER_SET * s, INFLUENCES_PER_SET * (s + 1))
        attributes[f"JOINTS_{s}"] = b.add(packed_joints[:, cols], joint_type, "VEC4",
                                          ARRAY_BUFFER)
        attributes[f"WEIGHTS_{s}"] = b.add(packed_weights[:, cols], FLOAT, "VEC4", ARRAY_BUFFER)
    index_type = UNSIGNED_SHORT if n <= MAX_VERTICES_USHORT else UNSIGNED_INT
    indices = b.add(faces.reshape(-1), index_type, "SCALAR", ELEMENT_ARRAY_BUFFER)
    inverse_bind = np.tile(np.eye(4), (n_joints, 1, 1))
    inverse_bind[:, :3, 3] = -joints
    # Column-major: each 4x4 written column after column, i.e. the transpose in C order.
    ibm = b.add(inverse_bind.transpose(0, 2, 1).reshape(n_joints, 16), FLOAT, "MAT4")

    local = joints.copy()
    has_parent = parents >= 0
    local[has_parent] -= joints[parents[has_parent]]
    children: list[list[int]] = [[] for _ in range(n_joints)]
    for j in np.flatnonzero(has_parent):
        children[int(parents[j])].append(int(j))
    nodes = []
    for j in range(n_joints):
        node = {"name": joint_names[j], "translation": [float(x) for x in local[j]]}
        if children[j]:
            node["children"] = children[j]
        nodes.append(node)
    skeleton, mesh_node = n_joints, n_joints + 1
    nodes.append({"name": "skeleton", "children": [int(j) for j in np.flatnonzero(~has_parent)]})
    nodes.append({"name": "mesh", "mesh": 0, "skin": 0})

    document = {
        "asset": {"version": "2.0", "generator": "jaxskel"},
        "scene": 0,
        "scenes": [{"name": "jaxskel", "nodes": [mesh_node, skeleton]}],
        "nodes": nodes,
        "meshes": [{"name": "mesh", "primitives": [
            {"attributes": attributes, "indices": indices, "mode": TRIANGLES}]}],
        "skins": [{"name": "skin", "inverseBindMatrices": ibm, "skeleton": skeleton,
                   "joints": list(range(n_joints))}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": len(b.blob) + (-len(b.blob) % GLB_ALIGN)}],
    }
    try:
        path.write_bytes(_glb_bytes(document, b.blob))
    except OSError as exc:
        raise InputError(f"{where}: the file could not be written ({exc}).") from exc
    return path


# --- reading ----------------------------------------------------------------------------------

def _split_glb(data: bytes, where: str) -> tuple[dict, bytes | None]:
    """The JSON document and the BIN chunk (None when absent) of GLB bytes."""
    if len(data) < GLB_HEADER_BYTES + CHUNK_HEADER_BYTES:
        raise InputError(f"{where}: the file is too short to be a glTF binary (.glb).")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC:
        raise InputError(
            f"{where}: not a glTF binary file (the first 4 bytes are {data[:4]!r}, not b'glTF'). "
            "Pass a .glb or .gltf file."
        )
    if version != GLB_VERSION:
        raise InputError(f"{where}: GLB container version {version}; only version 2 (glTF 2.0) "
                         "is read. Re-export the file as glTF 2.0.")
    if length > len(data):
        raise InputError(f"{where}: the GLB header says {length} bytes but the file has "
                         f"{len(data)}; the file is truncated.")
    chunks = []
    offset = GLB_HEADER_BYTES
    while offset + CHUNK_HEADER_BYTES <= length:
        size, kind = struct.unpack_from("<II", data, offset)
        start = offset + CHUNK_HEADER_BYTES
        if start + size > length:
            raise InputError(f"{where}: a GLB chunk runs past the end of the file; the file is "
                             "truncated or corrupt.")
        chunks.append((kind, data[start:start + size]))
        offset = start + size + (-size % GLB_ALIGN)
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise InputError(f"{where}: the GLB file does not start with a JSON chunk.")
    try:
        document = json.loads(chunks[0][1].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{where}: the JSON chunk is not valid JSON ({exc}).") from exc
    blob = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == CHUNK_BIN else None
    return document, blob


def _buffers(document: dict, blob: bytes | None, folder: Path, where: str) -> list[bytes]:
    out = []
    for i, buffer in enumerate(document.get("buffers", [])):
        uri = buffer.get("uri")
        if uri is None:
            if i != 0 or blob is None:
                raise InputError(f"{where}: buffer {i} has no uri and there is no BIN chunk "
                                 "for it.")
            data = blob
        elif uri.startswith("data:"):
            head, _, payload = uri.partition(",")
            if not head.endswith(";base64"):
                raise InputError(f"{where}: buffer {i} is a data URI that is not base64.")
            data = base64.b64decode(payload)
        else:
            from urllib.parse import unquote

            file = folder / unquote(uri)
            if not file.is_file():
                raise InputError(f"{where}: buffer {i} refers to {uri!r}, which is not beside "
                                 "the file. Keep the .bin next to the .gltf, or use a .glb.")
            data = file.read_bytes()
        if len(data) < buffer.get("byteLength", 0):
            raise InputError(f"{where}: buffer {i} holds {len(data)} bytes, fewer than its "
                             f"byteLength {buffer['byteLength']}.")
        out.append(data)
    return out


class _Reader:
    def __init__(self, document: dict, buffers: list[bytes], where: str):
        self.doc, self.buffers, self.where = document, buffers, where

    def _view(self, index: int) -> tuple[bytes, int, int, int | None]:
        try:
            view = self.doc["bufferViews"][index]
            data = self.buffers[view["buffer"]]
        except (KeyError, IndexError, TypeError):
            raise InputError(f"{self.where}: bufferView {index} or its buffer is missing.") \
                from None
        start, size = view.get("byteOffset", 0), view["byteLength"]
        if start + size > len(data):
            raise InputError(f"{self.where}: bufferView {index} runs past the end of its buffer.")
        return data, start, size, view.get("byteStride")

    def _strided(self, view_index: int, offset: int, count: int, dtype: np.dtype,
                 width: int) -> np.ndarray:
        data, start, size, stride = self._view(view_index)
        element = dtype.itemsize * width
        stride = stride or element
        if count and offset + (count - 1) * stride + element > size:
            raise InputError(f"{self.where}: an accessor on bufferView {view_index} reads past "
                             "the end of the view.")
        if count == 0:
            return np.zeros((0, width), dtype)
        return np.ndarray((count, width), dtype=dtype, buffer=data, offset=start + offset,
                          strides=(stride, dtype.itemsize)).copy()

    def accessor(self, index: int, float_out: bool = True) -> np.ndarray:
        """Accessor ``index`` as a (count, components) array: float64 (normalized integers
        mapped to [0, 1] or [-1, 1]) or, with ``float_out=False``, int64."""
        try:
            acc = self.doc["accessors"][index]
            dtype = COMPONENT_DTYPE[acc["componentType"]]
            width = TYPE_COMPONENTS[acc["type"]]
            count = int(acc["count"])
        except (KeyError, IndexError, TypeError):
            raise InputError(f"{self.where}: accessor {index} is missing or malformed.") from None
        if acc["type"] in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise InputError(f"{self.where}: accessor {index} is a {acc['type']} of "
                             f"{dtype.itemsize}-byte components (column-padded); not supported.")
        if "bufferView" in acc:
            out = self._strided(acc["bufferView"], acc.get("byteOffset", 0), count, dtype, width)
        else:
            out = np.zeros((count, width), dtype)
        sparse = acc.get("sparse")
        if sparse:
            n = int(sparse["count"])
            idx, val = sparse["indices"], sparse["values"]
            rows = self._strided(idx["bufferView"], idx.get("byteOffset", 0), n,
                                 COMPONENT_DTYPE[idx["componentType"]], 1)[:, 0].astype(np.int64)
            if n and (rows.min() < 0 or rows.max() >= count):
                raise InputError(f"{self.where}: sparse accessor {index} has indices out of "
                                 "range.")
            out[rows] = self._strided(val["bufferView"], val.get("byteOffset", 0), n, dtype,
                                      width)
        if not float_out:
            return out.astype(np.int64)
        result = out.astype(np.float64)
        if acc.get("normalized") and dtype.kind in "iu":
            result = result / float(np.iinfo(dtype).max)
            if dtype.kind == "i":
                result = np.maximum(result, -1.0)
        return result


def _quaternion_matrix(q) -> np.ndarray:
    """Rotation matrix of a glTF quaternion [x, y, z, w] (normalised here)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / max(np.linalg.norm(q), 1e-300)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    m[:3, :3] = _quaternion_matrix(node.get("rotation", [0, 0, 0, 1])) * \
        np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    m[:3, 3] = node.get("translation", [0, 0, 0])
    return m


def _world_matrices(nodes: list[dict], where: str) -> tuple[np.ndarray, np.ndarray]:
    """(node count, 4, 4) world matrices and each node's parent (-1 for none)."""
    parent = np.full(len(nodes), -1, dtype=np.int64)
    for i, node in enumerate(nodes):
        for c in node.get("children", []):
            if not 0 <= c < len(nodes) or parent[c] >= 0 or c == i:
                raise InputError(f"{where}: node {i} lists child {c}, which is out of range or "
                                 "has another parent; the node hierarchy is not a forest.")
            parent[c] = i
    world = np.zeros((len(nodes), 4, 4))
    done = np.zeros(len(nodes), dtype=bool)
    for i in range(len(nodes)):
        chain = []
        k = i
        while k >= 0 and not done[k]:
            chain.append(k)
            if len(chain) > len(nodes):
                raise InputError(f"{where}: the node hierarchy has a cycle.")
            k = parent[k]
        base = world[k] if k >= 0 else np.eye(4)
        for k in reversed(chain):
            base = base @ _local_matrix(nodes[k])
            world[k], done[k] = base, True
    return world, parent


def _triangles(mode: int, indices: np.ndarray) -> np.ndarray:
    if mode == TRIANGLES:
        return indices[: len(indices) // 3 * 3].reshape(-1, 3)
    i = np.arange(max(len(indices) - 2, 0))
    if len(i) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if mode == TRIANGLE_STRIP:
        odd = i % 2  # every other strip triangle is flipped to keep the winding
        return np.stack([indices[i], indices[i + 1 + odd], indices[i + 2 - odd]], axis=1)
    return np.stack([np.full_like(i, indices[0]), indices[i + 1], indices[i + 2]], axis=1)


def _scene_nodes(document: dict) -> list[int]:
    """Nodes of the default scene (all nodes if there is none), parents before children."""
    nodes = document.get("nodes", [])
    scenes = document.get("scenes", [])
    if not scenes:
        return list(range(len(nodes)))
    stack = list(reversed(scenes[document.get("scene", 0)].get("nodes", [])))
    order = []
    while stack:
        k = stack.pop()
        order.append(k)
        stack.extend(reversed(nodes[k].get("children", [])))
    return order


def _load_document(path: Path, where: str) -> tuple[dict, list[bytes]]:
    if not path.is_file():
        raise InputError(f"{where}: no such file. Check the path.")
    data = path.read_bytes()
    if not data:
        raise InputError(f"{where}: the file is empty.")
    if data[:4] == b"glTF":
        document, blob = _split_glb(data, where)
    elif data.lstrip()[:1] == b"{":
        try:
            document, blob = json.loads(data.decode("utf-8")), None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{where}: not a glTF file (not valid JSON: {exc}).") from exc
        if "asset" not in document:
            raise InputError(f"{where}: a JSON file without an 'asset' entry, not glTF.")
    else:
        raise InputError(
            f"{where}: not a glTF binary file (the first 4 bytes are {data[:4]!r}, not b'glTF'). "
            "Pass a .glb or .gltf file."
        )
    version = str(document.get("asset", {}).get("version", ""))
    if not version.startswith("2."):
        raise InputError(f"{where}: glTF version {version!r}; only glTF 2.0 is read. Re-export "
                         "the file as glTF 2.0.")
    required = set(document.get("extensionsRequired", [])) & set(UNSUPPORTED_EXTENSIONS)
    if required:
        raise InputError(f"{where}: the geometry is compressed ({', '.join(sorted(required))}), "
                         "which read_glb does not decode. Re-export without compression.")
    return document, _buffers(document, blob, path.parent, where)


def read_glb(path) -> dict:
    """Read the skinned mesh of a glTF 2.0 file (``.glb``, or ``.gltf`` with its buffers).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.glb`` (or ``.gltf``) holding a node with both a mesh and a skin. The first such
        node of the default scene picks the skin; every node with that skin contributes its
        mesh's triangle primitives (lists, strips and fans; others are skipped), concatenated.

    Returns
    -------
    dict with
        ``vertices`` : (N, 3) float64
            The mesh in the rest pose, in the scene's frame: POSITION skinned by
            ``world_j @ inverse_bind_j``, which is the identity for a file saved in its bind
            pose (then POSITION is returned unchanged), in the file's units.
        ``faces`` : (F, 3) int64
        ``joints`` : (J, 3) float64
            World positions of the skin's joint nodes in the rest pose (translations,
            rotations, scales and matrices composed down the node hierarchy).
        ``parents`` : (J,) int64
            Nearest ancestor of each joint that is in the skin, as an index into the skin's
            joint list; -1 for a root. In the file's joint order, which need not put parents
            before children.
        ``joint_index`` : (N, I) int64
        ``weight`` : (N, I) float64
            I = 4 × the number of JOINTS_n / WEIGHTS_n sets, as stored (normalized integers
            mapped to [0, 1]), not renormalised.
        ``inverse_bind`` : (J, 4, 4) float64
            Inverse bind matrices (identity where the file has none).
        ``joint_names`` : list of J str
            Node names (``"node_k"`` for unnamed node k).
        ``normals`` : (N, 3) float64 or None
            NORMAL, unit length, when every primitive has it.

    Raises
    ------
    InputError
        Missing, empty or non-glTF file, glTF 1.0, compressed geometry, no skinned mesh, a
        primitive without JOINTS_0/WEIGHTS_0, out-of-range indices, data that runs past its
        buffer.
    """
    path = Path(os.fspath(path))
    where = f"read_glb({str(path)!r})"
    try:
        return _read(path, where)
    except InputError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"{where}: malformed glTF ({type(exc).__name__}: {exc}); the file "
                         "does not follow the glTF 2.0 specification.") from exc


def _read(path: Path, where: str) -> dict:
    document, buffers = _load_document(path, where)
    reader = _Reader(document, buffers, where)
    nodes = document.get("nodes", [])
    world, node_parent = _world_matrices(nodes, where)  # first: it rejects cycles
    order = _scene_nodes(document)
    skinned = [k for k in order if "mesh" in nodes[k] and "skin" in nodes[k]]
    if not skinned:
        raise InputError(f"{where}: the file holds no skinned mesh (no node has both a mesh and "
                         "a skin). Export the mesh with its armature and skin weights.")
    skin_index = nodes[skinned[0]]["skin"]
    skin = document["skins"][skin_index]
    joint_nodes = [int(k) for k in skin["joints"]]
    n_joints = len(joint_nodes)

    if "inverseBindMatrices" in skin:
        ibm = reader.accessor(skin["inverseBindMatrices"])
        if ibm.shape != (n_joints, 16):
            raise InputError(f"{where}: the skin's inverseBindMatrices holds {len(ibm)} "
                             f"matrices for {n_joints} joints.")
        inverse_bind = ibm.reshape(n_joints, 4, 4).transpose(0, 2, 1)  # column-major
    else:
        inverse_bind = np.tile(np.eye(4), (n_joints, 1, 1))
    joint_world = world[joint_nodes]

    slot = {k: j for j, k in enumerate(joint_nodes)}
    parents = np.full(n_joints, -1, dtype=np.int64)
    for j, k in enumerate(joint_nodes):
        p = node_parent[k]
        while p >= 0 and p not in slot:
            p = node_parent[p]
        parents[j] = slot[p] if p >= 0 else -1

    positions, normals, faces, joint_sets, weight_sets = [], [], [], [], []
    base = 0
    for k in (k for k in skinned if nodes[k]["skin"] == skin_index):
        for p, prim in enumerate(document["meshes"][nodes[k]["mesh"]]["primitives"]):
            mode = prim.get("mode", TRIANGLES)
            if mode not in (TRIANGLES, TRIANGLE_STRIP, TRIANGLE_FAN):
                continue
            attrs = prim["attributes"]
            if "POSITION" not in attrs or "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
                raise InputError(f"{where}: primitive {p} of mesh {nodes[k]['mesh']} lacks "
                                 "POSITION, JOINTS_0 or WEIGHTS_0; a skinned mesh needs all "
                                 "three.")
            pos = reader.accessor(attrs["POSITION"])
            n = len(pos)
            if "indices" in prim:
                idx = reader.accessor(prim["indices"], float_out=False)[:, 0]
            else:
                idx = np.arange(n, dtype=np.int64)
            tri = _triangles(mode, idx)
            if tri.size and (tri.min() < 0 or tri.max() >= n):
                raise InputError(f"{where}: primitive {p} has vertex indices out of range.")
            sets = 0
            while f"JOINTS_{sets}" in attrs and f"WEIGHTS_{sets}" in attrs:
                sets += 1
            ji = np.concatenate([reader.accessor(attrs[f"JOINTS_{s}"], float_out=False)
                                 for s in range(sets)], axis=1)
            w = np.concatenate([reader.accessor(attrs[f"WEIGHTS_{s}"]) for s in range(sets)],
                               axis=1)
            if ji.shape != (n, INFLUENCES_PER_SET * sets) or w.shape != ji.shape:
                raise InputError(f"{where}: primitive {p}'s JOINTS_n / WEIGHTS_n are not VEC4 "
                                 "with one element per vertex.")
            if ji.size and (ji.min() < 0 or ji.max() >= n_joints):
                raise InputError(f"{where}: primitive {p} has joint indices outside the skin's "
                                 f"{n_joints} joints.")
            positions.append(pos)
            normals.append(reader.accessor(attrs["NORMAL"]) if "NORMAL" in attrs else None)
            faces.append(tri + base)
            joint_sets.append(ji)
            weight_sets.append(w)
            base += n
    if not positions:
        raise InputError(f"{where}: the skinned mesh has no triangle primitives.")
    width = max(ji.shape[1] for ji in joint_sets)
    joint_index = np.concatenate([np.pad(ji, ((0, 0), (0, width - ji.shape[1])))
                                  for ji in joint_sets])
    weight = np.concatenate([np.pad(w, ((0, 0), (0, width - w.shape[1]))) for w in weight_sets])
    vertices = np.concatenate(positions)
    normal = None if any(x is None for x in normals) else np.concatenate(normals)

    # Rest pose = bind pose when world_j @ inverse_bind_j is the identity for every joint;
    # otherwise skin POSITION (and NORMAL) by those matrices, as a viewer would draw it.
    skinning = joint_world @ inverse_bind
    extent = max(float(np.abs(vertices).max(initial=0.0)), 1.0)
    tol = np.full((4, 4), BIND_POSE_TOLERANCE)
    tol[:3, 3] *= extent
    if not np.all(np.abs(skinning - np.eye(4)) <= tol):
        blend = np.einsum("ni,nirc->nrc", weight / np.maximum(weight.sum(1, keepdims=True),
                                                              1e-300), skinning[joint_index])
        vertices = np.einsum("nrc,nc->nr", blend[:, :3, :3], vertices) + blend[:, :3, 3]
        if normal is not None:
            # The blended linear part stands in for its inverse transpose (exact for rotations
            # with uniform scale, which is what rigs hold).
            normal = np.einsum("nrc,nc->nr", blend[:, :3, :3], normal)
    if normal is not None:
        normal = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)

    names = [nodes[k].get("name") or f"node_{k}" for k in joint_nodes]
    return {
        "vertices": vertices,
        "faces": np.concatenate(faces).astype(np.int64),
        "joints": joint_world[:, :3, 3].copy(),
        "parents": parents,
        "joint_index": joint_index.astype(np.int64),
        "weight": weight,
        "inverse_bind": inverse_bind,
        "joint_names": names,
        "normals": normal,
    }
