"""One test per bad-input case: each raises jaxskel.InputError naming the problem."""

import os

import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import InputError


def test_input_error_is_value_error():
    assert issubclass(InputError, ValueError)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        jaxskel.load(tmp_path / "nope.obj")


def test_empty_file(tmp_path):
    p = tmp_path / "empty.obj"
    p.write_text("")
    with pytest.raises(InputError, match="empty"):
        jaxskel.load(p)


def test_unreadable_file(tmp_path):
    p = tmp_path / "junk.off"
    p.write_bytes(b"OFF\n3 1 0\nthis is not a mesh\n")
    with pytest.raises(InputError):
        jaxskel.load(p)


def test_no_faces(tmp_path):
    # A mesh file without faces is a point cloud, here with too few points.
    p = tmp_path / "points.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InputError, match="fewer than k"):
        jaxskel.load(p)
    with pytest.raises(InputError, match="no faces"):
        jaxskel.load((np.zeros((3, 3)), np.zeros((0, 3), int)))


def test_nan_and_inf_coordinates():
    m = trimesh.creation.icosphere(subdivisions=1)
    for bad in (np.nan, np.inf):
        v = m.vertices.copy()
        v[5, 1] = bad
        with pytest.raises(InputError, match="NaN or inf"):
            jaxskel.load((v, m.faces))


def test_face_index_out_of_range():
    m = trimesh.creation.icosphere(subdivisions=1)
    f = m.faces.copy()
    f[0, 0] = len(m.vertices)
    with pytest.raises(InputError, match="out of range|must lie in"):
        jaxskel.load((m.vertices, f))
    f[0, 0] = -1
    with pytest.raises(InputError, match="must lie in"):
        jaxskel.load((m.vertices, f))


def test_wrong_shapes_and_types():
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        jaxskel.load((np.zeros((4, 2)), np.array([[0, 1, 2]])))
    with pytest.raises(InputError, match="triangles"):
        jaxskel.load((np.zeros((4, 3)), np.array([[0, 1, 2, 3]])))
    with pytest.raises(InputError, match="integers"):
        jaxskel.load((np.eye(3), np.array([[0.0, 1.5, 2.0]])))
    with pytest.raises(InputError, match="expected a path"):
        jaxskel.load(42)


def test_all_vertices_coincide():
    with pytest.raises(InputError, match="coincide"):
        jaxskel.load((np.ones((3, 3)), np.array([[0, 1, 2]])))


def test_only_degenerate_faces():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    with pytest.raises(InputError, match="no usable triangle"):
        jaxskel.load((v, np.array([[0, 1, 2]])))


def test_file_formats_roundtrip(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=2)
    for ext in ("obj", "ply", "off", "stl", "glb"):
        p = tmp_path / f"s.{ext}"
        m.export(p)
        g = jaxskel.load(p)
        assert g.n == len(m.vertices) and len(g.faces) == len(m.faces)


def test_medit_mesh(tmp_path):
    # A tetrahedron as MEDIT: once with its triangles, once as one tet (boundary extracted).
    v = "Vertices\n4\n0 0 0 0\n1 0 0 0\n0 1 0 0\n0 0 1 0\n"
    (tmp_path / "tri.mesh").write_text(
        "MeshVersionFormatted 1\nDimension 3\n" + v
        + "Triangles\n4\n1 3 2 0\n1 2 4 0\n1 4 3 0\n2 3 4 0\nEnd\n")
    (tmp_path / "tet.mesh").write_text(
        "MeshVersionFormatted 1\nDimension 3\n" + v + "Tetrahedra\n1\n1 2 3 4 0\nEnd\n")
    from jaxskel.io import read
    for name in ("tri.mesh", "tet.mesh"):
        kind, vertices, faces = read(tmp_path / name)
        assert kind == "mesh" and vertices.shape == (4, 3) and faces.shape == (4, 3)
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        assert mesh.is_watertight and mesh.volume > 0, name
    (tmp_path / "bad.mesh").write_text("Vertices\n3\n0 0 zero 0\n")
    with pytest.raises(InputError, match="MEDIT"):
        read(tmp_path / "bad.mesh")


def test_off_reader_matches_trimesh(tmp_path):
    # The numpy OFF reader takes plain triangle files (LF or CRLF, counts on the header line
    # or the next, blank lines); comments and polygons go to trimesh. Both give the same bits.
    from jaxskel.io import _read_off, read_mesh

    sphere = trimesh.creation.icosphere(2)
    rng = np.random.default_rng(0)
    v = sphere.vertices * 10.0 ** rng.uniform(-4, 4, size=(len(sphere.vertices), 1))
    rows = [" ".join(repr(float(c)) for c in p) for p in v]
    rows[0] = "1e-3 -0.0 2.5E+2"
    tris = [f"3 {a} {b} {c}" for a, b, c in sphere.faces]
    n, m = len(rows), len(tris)
    files = {
        "lf": "OFF\n" + f"{n} {m} 0\n" + "\n".join(rows + tris) + "\n",
        "crlf": ("OFF\n" + f"{n} {m} 0\n" + "\n".join(rows + tris) + "\n").replace("\n", "\r\n"),
        "oneline": f"OFF {n} {m} 0\n" + "\n".join(rows + tris),
        "blank": "OFF\n\n" + f"{n} {m} 0\n\n" + "\n".join(rows) + "\n\n" + "\n".join(tris) + "\n\n",
        "comment": "OFF\n# a comment\n" + f"{n} {m} 0\n" + "\n".join(rows + tris) + "\n",
        "quad": "OFF\n" + f"{n + 1} {m + 1} 0\n" + "\n".join(rows + ["0 0 9"] + tris)
                + f"\n4 0 1 2 {n}\n",
    }
    for name, text in files.items():
        path = tmp_path / f"{name}.off"
        path.write_bytes(text.encode())
        fast = _read_off(path)
        assert (fast is None) == (name in ("comment", "quad")), name
        ref = trimesh.load(str(path), process=False, maintain_order=True)
        vertices, faces = read_mesh(path)
        assert np.array_equal(vertices, ref.vertices) and np.array_equal(faces, ref.faces), name


def test_unique_rows_matches_numpy():
    from jaxskel.io import unique_rows

    rng = np.random.default_rng(0)
    for k in (2, 3):
        rows = rng.integers(0, 40, (500, k))
        want = np.unique(rows, axis=0, return_index=True, return_inverse=True,
                         return_counts=True)
        got = unique_rows(rows, return_index=True, return_inverse=True, return_counts=True)
        for a, b in zip(want, got, strict=True):
            np.testing.assert_array_equal(a.reshape(b.shape), b)
        np.testing.assert_array_equal(unique_rows(rows), want[0])
    # Keys that would overflow int64 fall back to numpy's row sort.
    big = np.array([[2 ** 40, 1, 0], [0, 2, 2 ** 40], [2 ** 40, 1, 0]])
    np.testing.assert_array_equal(unique_rows(big), np.unique(big, axis=0))
    assert unique_rows(np.zeros((0, 2), np.int64)).shape == (0, 2)


def test_unique_values_matches_numpy():
    from jaxskel.io import unique_values

    x = np.random.default_rng(1).integers(0, 50, (300, 3))
    np.testing.assert_array_equal(unique_values(x), np.unique(x))
    assert unique_values(np.zeros(0, np.int64)).shape == (0,)


def test_plain_off_files_and_arrays_are_read_without_importing_trimesh(tmp_path):
    import subprocess
    import sys

    f = jaxskel.shapes.cylinder()
    path = tmp_path / "c.off"
    lines = ["OFF", f"{len(f.vertices)} {len(f.faces)} 0"]
    lines += [" ".join(repr(float(c)) for c in v) for v in f.vertices]
    lines += ["3 " + " ".join(str(int(i)) for i in t) for t in f.faces]
    path.write_text("\n".join(lines) + "\n")
    code = ("import sys, numpy as np, jaxskel\n"
            f"g = jaxskel.load({str(path)!r})\n"
            "h = jaxskel.load((np.asarray(g.vertices), np.asarray(g.faces)))\n"
            "assert g.n == h.n > 0\n"
            "print('trimesh' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "JAXSKEL_CACHE": "0"})
    assert out.stdout.strip() == "False", out.stderr
