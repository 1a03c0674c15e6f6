"""jaxskel.gltf: skinned glTF 2.0 binary files, written to the specification and read back."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pytest
import trimesh

from jaxskel import InputError
from jaxskel.gltf import read_glb, write_glb

from .conftest import data_file

COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
COMPONENT_DTYPE = {5121: "<u1", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def rig(influences: int = 2):
    """A subdivided cylinder along z, 3 joints on its axis, ``influences`` columns per vertex."""
    mesh = trimesh.creation.cylinder(radius=0.2, height=2.0, sections=12).subdivide()
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    joints = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    parents = np.array([-1, 0, 1])
    lower = (v[:, 2] >= 0).astype(np.int64)
    t = np.clip(v[:, 2] - joints[lower, 2], 0.0, 1.0)
    ji = np.stack([lower, lower + 1], axis=1)
    w = np.stack([1.0 - t, t], axis=1)
    if influences == 1:
        ji, w = np.where(t[:, None] < 0.5, ji[:, :1], ji[:, 1:]), np.ones((len(v), 1))
    elif influences > 2:
        rng = np.random.default_rng(0)
        extra = influences - 2
        ji = np.concatenate([ji, rng.integers(0, 3, (len(v), extra))], axis=1)
        w = np.concatenate([w, rng.random((len(v), extra))], axis=1)
    return v, f, joints, parents, ji, w


def dense(joint_index, weight, n_joints):
    """(N, J) weights, each row normalised."""
    out = np.zeros((len(joint_index), n_joints))
    np.add.at(out, (np.arange(len(joint_index))[:, None], joint_index), weight)
    return out / out.sum(axis=1, keepdims=True)


def split(data: bytes):
    """Header fields, JSON document and BIN chunk, parsed here independently of read_glb."""
    magic, version, length = struct.unpack_from("<III", data, 0)
    json_len, json_type = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20:20 + json_len])
    bin_at = 20 + json_len
    bin_len, bin_type = struct.unpack_from("<II", data, bin_at)
    return dict(magic=magic, version=version, length=length, json_len=json_len,
                json_type=json_type, bin_len=bin_len, bin_type=bin_type, bin_at=bin_at,
                json_text=data[20:20 + json_len]), doc, data[bin_at + 8:bin_at + 8 + bin_len]


def accessor_data(doc, blob, index):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    width = TYPE_COMPONENTS[acc["type"]]
    return np.frombuffer(blob, COMPONENT_DTYPE[acc["componentType"]], acc["count"] * width,
                         start).reshape(acc["count"], width)


def test_round_trip(tmp_path):
    v, f, joints, parents, ji, w = rig()
    out = write_glb(tmp_path / "cyl.glb", v, f, joints, parents, ji, w,
                    joint_names=["hip", "mid", "tip"])
    assert out == tmp_path / "cyl.glb"
    d = read_glb(out)
    np.testing.assert_allclose(d["vertices"], v, atol=1e-6)
    np.testing.assert_array_equal(d["faces"], f)
    np.testing.assert_allclose(d["joints"], joints, atol=1e-6)
    np.testing.assert_array_equal(d["parents"], parents)
    assert d["joint_names"] == ["hip", "mid", "tip"]
    assert d["joint_index"].shape == (len(v), 4) and d["weight"].shape == (len(v), 4)
    np.testing.assert_allclose(dense(d["joint_index"], d["weight"], 3), dense(ji, w, 3),
                               atol=1e-6)
    assert d["vertices"].dtype == np.float64 and d["faces"].dtype == np.int64
    assert d["parents"].dtype == np.int64 and d["joint_index"].dtype == np.int64
    world = np.tile(np.eye(4), (3, 1, 1))
    world[:, :3, 3] = d["joints"]
    np.testing.assert_allclose(d["inverse_bind"] @ world, np.tile(np.eye(4), (3, 1, 1)),
                               atol=1e-6)
    assert np.all(np.abs(np.linalg.norm(d["normals"], axis=1) - 1) < 1e-6)
    # Normals point away from the axis on the side of the cylinder.
    side = np.abs(np.abs(v[:, 2]) - 1) > 1e-9
    assert np.all(np.einsum("ij,ij->i", d["normals"][side, :2], v[side, :2]) > 0)
    # trimesh, another reader, opens it as a mesh with the same faces.
    scene = trimesh.load(str(out), process=False)
    geometry = list(scene.geometry.values())[0]
    assert len(geometry.faces) == len(f)


@pytest.mark.parametrize("influences, sets", [(6, 2), (1, 1), (4, 1), (9, 3)])
def test_influence_sets(tmp_path, influences, sets):
    v, f, joints, parents, ji, w = rig(influences)
    path = write_glb(tmp_path / "rig.glb", v, f, joints, parents, ji, w)
    _, doc, _ = split(path.read_bytes())
    attributes = doc["meshes"][0]["primitives"][0]["attributes"]
    assert {f"JOINTS_{s}" for s in range(sets)} | {f"WEIGHTS_{s}" for s in range(sets)} <= \
        set(attributes)
    assert f"JOINTS_{sets}" not in attributes
    d = read_glb(path)
    assert d["joint_index"].shape == (len(v), 4 * sets)
    np.testing.assert_allclose(dense(d["joint_index"], d["weight"], 3), dense(ji, w, 3),
                               atol=1e-6)
    # Unused slots hold weight 0 and joint 0; no joint appears twice with non-zero weight.
    assert np.all(d["joint_index"][d["weight"] == 0] == 0)
    for row_j, row_w in zip(d["joint_index"], d["weight"], strict=True):
        used = row_j[row_w > 0]
        assert len(used) == len(set(used.tolist()))


def test_glb_structure(tmp_path):
    v, f, joints, parents, ji, w = rig(6)
    data = write_glb(tmp_path / "rig.glb", v, f, joints, parents, ji, w).read_bytes()
    head, doc, blob = split(data)
    assert head["magic"] == 0x46546C67 and data[:4] == b"glTF"
    assert head["version"] == 2 and head["length"] == len(data)
    assert head["json_type"] == 0x4E4F534A and head["bin_type"] == 0x004E4942
    assert head["json_len"] % 4 == 0 and head["bin_len"] % 4 == 0 and head["bin_at"] % 4 == 0
    assert 20 + head["json_len"] + 8 + head["bin_len"] == len(data)
    assert doc["asset"]["version"] == "2.0"
    assert doc["buffers"] == [{"byteLength": head["bin_len"]}]
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and "byteStride" not in view
        assert view["byteOffset"] + view["byteLength"] <= head["bin_len"]
    for acc in doc["accessors"]:
        view = doc["bufferViews"][acc["bufferView"]]
        size = COMPONENT_BYTES[acc["componentType"]] * TYPE_COMPONENTS[acc["type"]]
        assert acc.get("byteOffset", 0) + acc["count"] * size <= view["byteLength"]
    prim = doc["meshes"][0]["primitives"][0]
    position = doc["accessors"][prim["attributes"]["POSITION"]]
    stored = accessor_data(doc, blob, prim["attributes"]["POSITION"])
    assert position["min"] == stored.min(axis=0).tolist()
    assert position["max"] == stored.max(axis=0).tolist()
    assert doc["bufferViews"][doc["accessors"][prim["indices"]]["bufferView"]]["target"] == 34963
    for name, index in prim["attributes"].items():
        assert doc["bufferViews"][doc["accessors"][index]["bufferView"]]["target"] == 34962
        acc = doc["accessors"][index]
        if name.startswith("JOINTS_"):
            assert acc["type"] == "VEC4" and acc["componentType"] == 5121
        if name.startswith("WEIGHTS_"):
            assert acc["type"] == "VEC4" and acc["componentType"] == 5126
    weights = np.concatenate([accessor_data(doc, blob, i) for n, i in prim["attributes"].items()
                              if n.startswith("WEIGHTS_")], axis=1)
    assert np.all(np.abs(weights.sum(axis=1, dtype=np.float32) - 1) <= 1e-6)
    assert np.all(np.abs(weights.astype(np.float64).sum(axis=1) - 1) <= 1e-7)
    skin = doc["skins"][0]
    ibm = doc["accessors"][skin["inverseBindMatrices"]]
    assert ibm["type"] == "MAT4" and ibm["componentType"] == 5126
    assert "target" not in doc["bufferViews"][ibm["bufferView"]]
    # Column-major: the translation -joints[j] sits in elements 12..14.
    np.testing.assert_allclose(accessor_data(doc, blob, skin["inverseBindMatrices"])[:, 12:15],
                               -joints)
    # The mesh node is top level, a child of no node; joint nodes carry translations only.
    nodes = doc["nodes"]
    mesh_node = next(i for i, n in enumerate(nodes) if "mesh" in n)
    assert nodes[mesh_node]["skin"] == 0
    assert mesh_node in doc["scenes"][doc["scene"]]["nodes"]
    assert all(mesh_node not in n.get("children", []) for n in nodes)
    for k in skin["joints"]:
        assert not {"rotation", "scale", "matrix"} & set(nodes[k])


def test_large_counts_use_wider_types(tmp_path):
    v, f, _, _, _, _ = rig()
    rng = np.random.default_rng(1)
    n_joints = 300
    joints = rng.normal(size=(n_joints, 3))
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, n_joints)])
    ji = rng.integers(0, n_joints, (len(v), 3))
    w = rng.random((len(v), 3))
    path = write_glb(tmp_path / "many.glb", v, f, joints, parents, ji, w)
    _, doc, _ = split(path.read_bytes())
    attributes = doc["meshes"][0]["primitives"][0]["attributes"]
    assert doc["accessors"][attributes["JOINTS_0"]]["componentType"] == 5123
    d = read_glb(path)
    np.testing.assert_array_equal(d["parents"], parents)
    np.testing.assert_allclose(d["joints"], joints, atol=1e-5)
    np.testing.assert_allclose(dense(d["joint_index"], d["weight"], n_joints),
                               dense(ji, w, n_joints), atol=1e-6)


def test_fox_reads():
    d = read_glb(data_file("rigged/gltf_fox/Fox.glb"))
    n, n_joints = len(d["vertices"]), len(d["joints"])
    assert n > 0 and len(d["faces"]) > 0 and n_joints > 1
    for key in ("vertices", "joints", "weight", "inverse_bind"):
        assert np.all(np.isfinite(d[key])), key
    assert d["faces"].min() >= 0 and d["faces"].max() < n
    assert d["joint_index"].shape == d["weight"].shape == (n, 4)
    assert d["joint_index"].min() >= 0 and d["joint_index"].max() < n_joints
    np.testing.assert_allclose(d["weight"].sum(axis=1), 1.0, atol=1e-5)
    parents = d["parents"]
    assert parents.shape == (n_joints,) and (parents == -1).sum() == 1
    for j in range(n_joints):  # every joint reaches the root without a cycle
        k, steps = j, 0
        while parents[k] >= 0:
            k, steps = parents[k], steps + 1
            assert steps <= n_joints
    assert len(d["joint_names"]) == n_joints
    # The file is in its bind pose: joints lie within the mesh's bounding box.
    lo, hi = d["vertices"].min(axis=0), d["vertices"].max(axis=0)
    assert np.all(d["joints"] >= lo - 1e-3) and np.all(d["joints"] <= hi + 1e-3)


def test_fox_rewrites(tmp_path):
    d = read_glb(data_file("rigged/gltf_fox/Fox.glb"))
    assert np.all(d["parents"] < np.arange(len(d["parents"])))  # the Fox lists parents first
    path = write_glb(tmp_path / "fox.glb", d["vertices"], d["faces"], d["joints"], d["parents"],
                     d["joint_index"], d["weight"], joint_names=d["joint_names"],
                     normals=d["normals"])
    e = read_glb(path)
    scale = np.abs(d["vertices"]).max()
    np.testing.assert_allclose(e["vertices"], d["vertices"], atol=1e-6 * scale)
    np.testing.assert_allclose(e["joints"], d["joints"], atol=1e-5 * scale)
    np.testing.assert_array_equal(e["parents"], d["parents"])
    assert e["joint_names"] == d["joint_names"]
    n_joints = len(d["joints"])
    np.testing.assert_allclose(dense(e["joint_index"], e["weight"], n_joints),
                               dense(d["joint_index"], d["weight"], n_joints), atol=1e-6)


def _glb(doc: dict, blob: bytes) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    return b"".join([struct.pack("<III", 0x46546C67, 2, 28 + len(text) + len(blob)),
                     struct.pack("<II", len(text), 0x4E4F534A), text,
                     struct.pack("<II", len(blob), 0x004E4942), blob])


def _other_tool(bind_pose: bool):
    """A file as other exporters write it: TRS and matrix nodes, a non-joint node between two
    joints, the skin's joints out of hierarchy order, interleaved POSITION/NORMAL with a
    byteStride, UNSIGNED_SHORT joints, normalized UNSIGNED_BYTE weights, a sparse accessor."""
    s = np.sqrt(0.5)
    nodes = [
        {"name": "A", "translation": [1, 0, 0], "rotation": [0, 0, s, s], "scale": [2, 2, 2],
         "children": [2]},
        {"name": "B", "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 1]},
        {"name": "group", "children": [1]},
        {"name": "body", "mesh": 0, "skin": 0},
    ]
    world_a = np.array([[0, -2, 0, 1], [2, 0, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1.0]])
    world_b = world_a @ np.array([[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    world = np.stack([world_b, world_a])  # skin joint order: B, A
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]], np.float32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    interleaved = np.concatenate([positions, normals], axis=1).tobytes()
    joint_index = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], np.uint16)
    weight = np.array([[255, 0, 0, 0], [128, 127, 0, 0], [255, 0, 0, 0], [255, 0, 0, 0]],
                      np.uint8)
    indices = np.array([0, 1, 2, 2, 1, 3], np.uint16)
    ibm = np.linalg.inv(world) if bind_pose else np.tile(np.eye(4), (2, 1, 1))
    sparse_row, sparse_value = np.array([3], np.uint16), np.array([2, 2, 0], np.float32)
    chunks = [interleaved, joint_index.tobytes(), weight.tobytes(), indices.tobytes(),
              ibm.transpose(0, 2, 1).astype(np.float32).tobytes(), sparse_row.tobytes(),
              sparse_value.tobytes()]
    blob, views = b"", []
    for chunk in chunks:
        blob += b"\0" * (-len(blob) % 4)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(chunk)})
        blob += chunk
    views[0]["byteStride"] = 24
    accessors = [
        {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
         "min": [0, 0, 0], "max": [2, 2, 0],
         "sparse": {"count": 1, "indices": {"bufferView": 5, "componentType": 5123},
                    "values": {"bufferView": 6}}},
        {"bufferView": 0, "byteOffset": 12, "componentType": 5126, "count": 4, "type": "VEC3"},
        {"bufferView": 1, "componentType": 5123, "count": 4, "type": "VEC4"},
        {"bufferView": 2, "componentType": 5121, "normalized": True, "count": 4,
         "type": "VEC4"},
        {"bufferView": 3, "componentType": 5123, "count": 6, "type": "SCALAR"},
        {"bufferView": 4, "componentType": 5126, "count": 2, "type": "MAT4"},
    ]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [3, 0]}],
           "nodes": nodes, "skins": [{"joints": [1, 0], "inverseBindMatrices": 5}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1,
                                                      "JOINTS_0": 2, "WEIGHTS_0": 3},
                                       "indices": 4}]}],
           "accessors": accessors, "bufferViews": views,
           "buffers": [{"byteLength": len(blob)}]}
    stored = positions.astype(np.float64)
    stored[3] = sparse_value
    return doc, blob, world, stored, weight / 255.0


def test_reads_general_files(tmp_path):
    doc, blob, world, stored, weight = _other_tool(bind_pose=True)
    path = tmp_path / "other.glb"
    path.write_bytes(_glb(doc, blob))
    d = read_glb(path)
    np.testing.assert_allclose(d["joints"], [[1, 2, 0], [1, 0, 0]], atol=1e-12)
    np.testing.assert_array_equal(d["parents"], [1, -1])  # B's nearest joint ancestor is A
    assert d["joint_names"] == ["B", "A"]
    np.testing.assert_allclose(d["vertices"], stored, atol=1e-6)  # bind pose: unchanged
    np.testing.assert_array_equal(d["faces"], [[0, 1, 2], [2, 1, 3]])
    np.testing.assert_allclose(d["weight"], weight)
    np.testing.assert_array_equal(d["joint_index"][:, 0], [1, 0, 1, 0])
    np.testing.assert_allclose(d["normals"], np.tile([0, 0, 1.0], (4, 1)))
    np.testing.assert_allclose(d["inverse_bind"] @ world, np.tile(np.eye(4), (2, 1, 1)),
                               atol=1e-6)

    # Identity inverse bind matrices: the rest pose moves each vertex by its joints' world
    # transforms, and vertices come back skinned.
    doc, blob, world, stored, weight = _other_tool(bind_pose=False)
    path.write_bytes(_glb(doc, blob))
    d = read_glb(path)
    w = weight / weight.sum(axis=1, keepdims=True)
    blend = np.einsum("ni,nirc->nrc", w, world[d["joint_index"]])
    expect = np.einsum("nrc,nc->nr", blend[:, :3, :3], stored) + blend[:, :3, 3]
    np.testing.assert_allclose(d["vertices"], expect, atol=1e-6)


def test_reads_gltf_with_data_uri(tmp_path):
    v, f, joints, parents, ji, w = rig()
    head, doc, blob = split(write_glb(tmp_path / "a.glb", v, f, joints, parents, ji, w)
                            .read_bytes())
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + \
        base64.b64encode(blob).decode()
    (tmp_path / "a.gltf").write_text(json.dumps(doc))
    d = read_glb(tmp_path / "a.gltf")
    np.testing.assert_allclose(d["vertices"], v, atol=1e-6)


def test_bad_inputs(tmp_path):
    v, f, joints, parents, ji, w = rig()
    out = tmp_path / "bad.glb"
    with pytest.raises(InputError, match="weight must have the shape"):
        write_glb(out, v, f, joints, parents, ji, w[:, :1])
    with pytest.raises(InputError, match=r"joint_index must have shape \(N, I\)"):
        write_glb(out, v, f, joints, parents, ji[:-1], w[:-1])
    with pytest.raises(InputError, match="parents must have shape"):
        write_glb(out, v, f, joints, parents[:2], ji, w)
    with pytest.raises(InputError, match="topological"):
        write_glb(out, v, f, joints, np.array([-1, 2, 0]), ji, w)
    with pytest.raises(InputError, match="non-negative"):
        write_glb(out, v, f, joints, parents, ji, w - 0.5)
    with pytest.raises(InputError, match="all weights 0"):
        write_glb(out, v, f, joints, parents, ji, np.zeros_like(w))
    with pytest.raises(InputError, match=r"joint_index must lie in \[0, 2\]"):
        write_glb(out, v, f, joints, parents, ji + 1, w)
    with pytest.raises(InputError, match="face indices"):
        write_glb(out, v, f + len(v), joints, parents, ji, w)
    with pytest.raises(InputError, match="NaN or inf"):
        write_glb(out, np.where(np.arange(len(v))[:, None] == 3, np.nan, v), f, joints,
                  parents, ji, w)
    with pytest.raises(InputError, match="joint_names has 2 names"):
        write_glb(out, v, f, joints, parents, ji, w, joint_names=["a", "b"])
    with pytest.raises(InputError, match="at most 65536 joints"):
        write_glb(out, v, f, np.zeros((65537, 3)), np.arange(65537) - 1, ji, w)
    with pytest.raises(InputError, match="does not exist"):
        write_glb(tmp_path / "nope" / "x.glb", v, f, joints, parents, ji, w)
    assert not out.exists()

    text = tmp_path / "mesh.glb"
    text.write_text("solid cube\nendsolid cube\n")
    with pytest.raises(InputError, match="not a glTF binary"):
        read_glb(text)
    with pytest.raises(InputError, match="no such file"):
        read_glb(tmp_path / "missing.glb")
    truncated = tmp_path / "short.glb"
    truncated.write_bytes(write_glb(out, v, f, joints, parents, ji, w).read_bytes()[:200])
    with pytest.raises(InputError, match="truncated"):
        read_glb(truncated)
    _, doc, blob = split(out.read_bytes())
    doc["skins"], doc["nodes"][-1] = [], {"mesh": 0}
    (tmp_path / "static.glb").write_bytes(_glb(doc, blob))
    with pytest.raises(InputError, match="no skinned mesh"):
        read_glb(tmp_path / "static.glb")
    _, doc, blob = split(out.read_bytes())
    doc["nodes"][2]["children"] = [3]  # the last joint's child is the skeleton node: a cycle
    (tmp_path / "cycle.glb").write_bytes(_glb(doc, blob))
    with pytest.raises(InputError, match="cycle"):
        read_glb(tmp_path / "cycle.glb")
    _, doc, blob = split(out.read_bytes())
    doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    (tmp_path / "draco.glb").write_bytes(_glb(doc, blob))
    with pytest.raises(InputError, match="compressed"):
        read_glb(tmp_path / "draco.glb")
    _, doc, blob = split(out.read_bytes())
    del doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 99
    (tmp_path / "broken.glb").write_bytes(_glb(doc, blob))
    with pytest.raises(InputError, match="accessor 99"):
        read_glb(tmp_path / "broken.glb")
    _, doc, blob = split(out.read_bytes())
    doc["scene"] = 5
    (tmp_path / "scene.glb").write_bytes(_glb(doc, blob))
    with pytest.raises(InputError, match="malformed glTF"):
        read_glb(tmp_path / "scene.glb")
