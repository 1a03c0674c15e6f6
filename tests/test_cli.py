import json
import os
import subprocess
import sys

import numpy as np
import trimesh

from jaxskel.cli import main

from .conftest import figure


def test_demo_writes_json_obj_and_png(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "-q"]) == 0
    for name in ("demo.json", "demo.obj", "demo.png"):
        assert (tmp_path / name).stat().st_size > 0
    d = json.loads((tmp_path / "demo.json").read_text())
    assert len(d["vertex_node"]) > 1000 and len(d["nodes"]) > 10
    assert "leaves" in capsys.readouterr().out


def test_skeletonize_file(tmp_path, capsys):
    f = figure("cylinder", 30)
    src = tmp_path / "cyl.off"
    trimesh.Trimesh(f.vertices, f.faces, process=False).export(src)
    out = tmp_path / "s.json"
    code = main(["skeletonize", str(src), "-o", str(out), "--obj", str(tmp_path / "s.obj"),
                 "--preview", str(tmp_path / "s.png")])
    assert code == 0
    d = json.loads(out.read_text())
    assert len(d["vertex_node"]) == len(f.vertices)
    assert np.isfinite(np.array(d["nodes"])).all()
    assert (tmp_path / "s.png").stat().st_size > 0
    assert "contraction" in capsys.readouterr().err
    assert d["params"]["dtype"] == "float32"
    # --float64 contracts in float64: the same skeleton to within the CG tolerance.
    out64 = tmp_path / "s64.json"
    assert main(["skeletonize", str(src), "-o", str(out64), "--float64", "-q"]) == 0
    d64 = json.loads(out64.read_text())
    assert d64["params"]["dtype"] == "float64"
    assert len(d64["edges"]) - len(d64["nodes"]) == len(d["edges"]) - len(d["nodes"])


def test_bad_input_exits_with_message(tmp_path, capsys):
    assert main(["skeletonize", str(tmp_path / "missing.obj"), "-o", str(tmp_path / "x.json")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_skeletonize_caps_the_resolution(tmp_path, capsys):
    import pytest

    pytest.importorskip("fast_simplification")
    t = trimesh.creation.torus(1.0, 0.3, major_sections=96, minor_sections=40)
    src = tmp_path / "torus.off"
    t.export(src)
    out = tmp_path / "t.json"
    assert main(["skeletonize", str(src), "-o", str(out), "--max-vertices", "1500"]) == 0
    d = json.loads(out.read_text())
    assert len(d["vertex_node"]) == len(t.vertices)
    assert d["diagnostics"]["graph"]["decimated_from"] == len(t.vertices)
    assert "decimated from" in capsys.readouterr().err


def test_skeletonize_point_cloud_file(tmp_path, capsys):
    f = figure("cylinder", 30)
    pts, _ = trimesh.sample.sample_surface(trimesh.Trimesh(f.vertices, f.faces), 1500, seed=0)
    src = tmp_path / "cyl.xyz"
    np.savetxt(src, pts)
    out = tmp_path / "c.json"
    code = main(["skeletonize", str(src), "-o", str(out), "--preview", str(tmp_path / "c.png"),
                 "-k", "10"])
    assert code == 0 and (tmp_path / "c.png").stat().st_size > 0
    d = json.loads(out.read_text())
    assert len(d["vertex_node"]) == len(pts)
    assert d["diagnostics"]["graph"]["cloud"] and d["diagnostics"]["graph"]["k"] == 10
    assert "cloud: 1500 points" in capsys.readouterr().err


def test_points_and_mesh_flags(tmp_path):
    f = figure("cylinder", 30)
    src = tmp_path / "cyl.off"
    trimesh.Trimesh(f.vertices, f.faces, process=False).export(src)
    for flag, cloud in (("--points", True), ("--mesh", False)):
        out = tmp_path / f"{flag[2:]}.json"
        assert main(["skeletonize", str(src), "-o", str(out), flag, "-q"]) == 0
        d = json.loads(out.read_text())
        assert bool(d["diagnostics"]["graph"].get("cloud")) == cloud
        assert len(d["vertex_node"]) == len(f.vertices)


def test_skeletonize_with_sdf_flags(tmp_path, capsys):
    from jaxskel import shapes

    f = shapes.c_shape()
    src = tmp_path / "c.off"
    trimesh.Trimesh(f.vertices, f.faces, process=False).export(src)
    out = tmp_path / "c.json"
    assert main(["skeletonize", str(src), "-o", str(out), "--sdf-centre",
                 "--preview", str(tmp_path / "c.png")]) == 0
    d = json.loads(out.read_text())
    assert len(d["faces"]) > 100 and d["params"]["wc"] > 0 and not d["params"]["sdf_weights"]
    assert d["diagnostics"]["reliability"] > 0.99
    err = capsys.readouterr().err
    assert "shape diameter" in err and "sheets:" in err and "reliability" in err
    assert (tmp_path / "c.png").stat().st_size > 0


def test_rig_writes_a_glb_and_a_preview(tmp_path, capsys):
    from jaxskel import shapes
    from jaxskel.gltf import read_glb

    f = shapes.y_shape()
    src = tmp_path / "y.off"
    trimesh.Trimesh(f.vertices, f.faces, process=False).export(src)
    out = tmp_path / "y.glb"
    assert main(["rig", str(src), "-o", str(out), "--influences", "2", "--preview",
                 str(tmp_path / "y.png"), "-q"]) == 0
    d = read_glb(out)
    assert len(d["vertices"]) == len(f.vertices) and (d["parents"] >= -1).all()
    w = d["weight"]
    assert ((w > 0).sum(axis=1) <= 2).all() and np.allclose(w.sum(axis=1), 1, atol=1e-6)
    assert (tmp_path / "y.png").stat().st_size > 0
    assert "wrote" in capsys.readouterr().out


def test_batch_writes_one_skeleton_per_pose(tmp_path, capsys):
    f = figure("cylinder", 30)
    bent = f.vertices + 0.05 * np.sin(2.0 * f.vertices[:, [1, 2, 0]])
    paths = []
    for name, v in (("rest", f.vertices), ("bent", bent)):
        paths.append(tmp_path / f"{name}.off")
        trimesh.Trimesh(v, f.faces, process=False).export(paths[-1])
    out = tmp_path / "out"
    assert main(["batch", *map(str, paths), "-o", str(out), "--preview", "-q"]) == 0
    for name in ("rest", "bent"):
        d = json.loads((out / f"{name}.json").read_text())
        assert len(d["vertex_node"]) == len(f.vertices)
        assert d["diagnostics"]["batch"]["kind"] == "poses"
        assert (out / f"{name}.png").stat().st_size > 0
    assert main(["batch", str(paths[0]), str(paths[0]), "-o", str(out)]) == 2
    assert "share a file name" in capsys.readouterr().err


def test_batch_of_point_cloud_files(tmp_path):
    f = figure("cylinder", 30)
    mesh = trimesh.Trimesh(f.vertices, f.faces)
    paths = []
    for n, seed in ((1200, 0), (1500, 1)):
        paths.append(tmp_path / f"scan{seed}.xyz")
        np.savetxt(paths[-1], trimesh.sample.sample_surface(mesh, n, seed=seed)[0])
    out = tmp_path / "out"
    assert main(["batch", *map(str, paths), "-o", str(out), "--preview", "-q"]) == 0
    for path, n in zip(paths, (1200, 1500), strict=True):
        d = json.loads((out / f"{path.stem}.json").read_text())
        assert len(d["vertex_node"]) == n
        assert d["diagnostics"]["batch"]["kind"] == "scans"
        assert len(d["edges"]) > 0 and (out / f"{path.stem}.png").stat().st_size > 0


def test_batch_command_shows_jax_one_cpu_device_per_core():
    """Before JAX's first computation (a fresh process), at most one device per scan."""
    script = ("import jax; from jaxskel.cli import _use_cores; _use_cores({}); "
              "print(jax.device_count())")
    cores = len(os.sched_getaffinity(0))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    for scans in (1, 8):
        out = subprocess.run([sys.executable, "-c", script.format(scans)], env=env,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        assert int(out.stdout.split()[-1]) == min(scans, cores)


def test_the_command_exits_quickly_with_its_output_written_and_its_code(tmp_path):
    # `python -m jaxskel.cli` runs cli.run, which leaves through os._exit after main(): the
    # files, stdout and stderr must all be complete, and the exit code main's.
    f = figure("cylinder", 30)
    src = tmp_path / "cyl.off"
    trimesh.Trimesh(f.vertices, f.faces, process=False).export(src)
    out = tmp_path / "s.json"
    done = subprocess.run([sys.executable, "-m", "jaxskel.cli", "skeletonize", str(src), "-o",
                           str(out), "--obj", str(tmp_path / "s.obj")], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert len(json.loads(out.read_text())["vertex_node"]) == len(f.vertices)
    assert (tmp_path / "s.obj").read_text().count("\nl ") > 0
    assert "wrote" in done.stdout and "skeleton:" in done.stderr
    bad = tmp_path / "bad.off"
    bad.write_text("OFF\n0 0 0\n")
    done = subprocess.run([sys.executable, "-m", "jaxskel.cli", "skeletonize", str(bad), "-o",
                           str(tmp_path / "b.json")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 2 and "jaxskel: error:" in done.stderr
