import json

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
