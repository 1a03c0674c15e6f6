import sys

import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import ContractionWarning
from jaxskel.meshgraph import build


def _fine_torus():
    t = trimesh.creation.torus(1.0, 0.3, major_sections=160, minor_sections=64)
    return np.asarray(t.vertices), np.asarray(t.faces)


def test_a_large_mesh_is_decimated_with_its_topology_and_every_vertex_mapped():
    pytest.importorskip("fast_simplification")
    v, f = _fine_torus()
    g = build(v, f, max_vertices=2000)
    assert g.report["decimated_from"] == len(v)
    assert 2000 <= g.n <= 4000
    assert g.report["closed"] and jaxskel.quality.genus(g.faces, g.n) == 1
    assert g.vertex_of_input.shape == (len(v),)
    assert g.vertex_of_input.min() >= 0 and g.vertex_of_input.max() < g.n
    # Each input vertex maps to a decimated vertex nearby (coarse edges are about 0.11 long).
    gap = np.linalg.norm(v - g.vertices[g.vertex_of_input], axis=1)
    assert np.percentile(gap, 99) < 0.25


def test_skeletonize_caps_the_resolution_and_keeps_the_loop():
    pytest.importorskip("fast_simplification")
    v, f = _fine_torus()
    s = jaxskel.skeletonize((v, f), max_vertices=2000)
    assert s.diagnostics["graph"]["decimated_from"] == len(v)
    assert s.cycle_rank == 1 and len(s.leaves) == 0
    assert s.vertex_node.shape == (len(v),) and s.vertex_node.min() >= 0


def test_small_meshes_and_no_cap_are_left_alone():
    v, f = _fine_torus()
    assert "decimated_from" not in build(v, f).report
    assert "decimated_from" not in build(v, f, max_vertices=10**6).report


def test_missing_package_warns_and_keeps_full_resolution(monkeypatch):
    monkeypatch.setitem(sys.modules, "fast_simplification", None)
    v, f = _fine_torus()
    with pytest.warns(ContractionWarning, match="jaxskel\\[large\\]"):
        g = build(v, f, max_vertices=2000)
    assert g.n == len(v) and "decimated_from" not in g.report
