import sys

import numpy as np
import pytest
import trimesh

import jaxskel
from jaxskel import ContractionWarning
from jaxskel.meshgraph import build

from .conftest import data_file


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


def test_a_fin_left_by_the_collapse_is_dropped_with_its_tip():
    from jaxskel.decimate import _drop_fins

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    a, b = f[0, 0], f[0, 1]
    tip = len(v)
    # Two copies of one triangle glued along their edges: edge (a, b) in four faces.
    v_fin = np.vstack([v, 0.5 * (v[a] + v[b]) * 1.01])
    f_fin = np.vstack([f, [[a, b, tip], [b, a, tip]]])
    mapping = np.r_[np.arange(len(v)), tip, tip, -1]
    v2, f2, m2 = _drop_fins(v_fin, f_fin, mapping)
    assert len(v2) == len(v) and np.array_equal(f2, f)
    assert m2[len(v)] in (a, b) and m2[len(v) + 1] == m2[len(v)] and m2[-1] == -1
    assert np.array_equal(m2[: len(v)], np.arange(len(v)))


def test_the_subdivided_camel_decimates_to_the_cap():
    """Its quadric collapse to 10k vertices leaves one fin; without the repair the retries
    contracted it at 15k vertices."""
    pytest.importorskip("fast_simplification")
    m = trimesh.load(data_file("poses/sumner_camel_gallop_pyfm/camel-gallop-03.off"),
                     process=False, force="mesh")
    v, f = trimesh.remesh.subdivide(np.asarray(m.vertices), np.asarray(m.faces))
    g = build(v, f, max_vertices=10_000)
    assert g.report["decimated_from"] == len(v) and g.n <= 10_100
    assert g.report["closed"] and jaxskel.quality.genus(g.faces, g.n) == 0


def _ellipsoid(rings: int, sectors: int):
    """A closed UV ellipsoid of ``rings * sectors + 2`` vertices and ``2 * rings * sectors``
    faces (poles included), long along x."""
    theta = np.pi * np.arange(1, rings + 1) / (rings + 1)
    phi = 2 * np.pi * np.arange(sectors) / sectors
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.stack([3.0 * np.cos(t), np.sin(t) * np.cos(p), np.sin(t) * np.sin(p)], -1)
    v = np.concatenate([[[3.0, 0, 0]], body.reshape(-1, 3), [[-3.0, 0, 0]]])
    ring = lambda i: 1 + i * sectors + np.arange(sectors)  # noqa: E731
    nxt = lambda a: np.roll(a, -1)  # noqa: E731
    f = [np.stack([np.zeros(sectors, int), nxt(ring(0)), ring(0)], 1)]
    for i in range(rings - 1):
        a, b = ring(i), ring(i + 1)
        f += [np.stack([a, nxt(a), b], 1), np.stack([nxt(a), nxt(b), b], 1)]
    last = ring(rings - 1)
    f.append(np.stack([last, nxt(last), np.full(sectors, len(v) - 1)], 1))
    return v, np.concatenate(f)


def _torus_grid(a: int, b: int):
    t = trimesh.creation.torus(1.0, 0.3, major_sections=a, minor_sections=b)
    return np.asarray(t.vertices), np.asarray(t.faces)


@pytest.mark.parametrize("make, n, faces", [
    (lambda: _torus_grid(100, 100), 10_000, 20_000),
    (lambda: _ellipsoid(99, 101), 10_001, 19_998),
    (lambda: _ellipsoid(100, 100), 10_002, 20_000),
])
def test_meshes_at_and_just_above_the_cap_load_whole(make, n, faces):
    # F ≈ 2V puts the face target of a mesh just above the cap at or above its own face count:
    # such a mesh is as small as the target already and is kept at full resolution.
    v, f = make()
    assert (len(v), len(f)) == (n, faces)
    g = build(v, f, max_vertices=10_000)
    assert g.n == n and "decimated_from" not in g.report and g.report["closed"]


def test_a_mesh_just_above_the_cap_skeletonizes():
    v, f = _ellipsoid(100, 100)
    s = jaxskel.skeletonize((v, f))
    assert s.vertex_node.shape == (len(v),) and s.vertex_node.min() >= 0
    assert np.isfinite(s.nodes).all() and s.cycle_rank == 0


def test_a_decimation_that_cannot_reach_its_target_keeps_full_resolution(monkeypatch):
    fs = pytest.importorskip("fast_simplification")

    def refuse(*args, **kwargs):
        raise ValueError("`target_count` must be less than the number of faces")

    monkeypatch.setattr(fs, "simplify", refuse)
    v, f = _fine_torus()
    with pytest.warns(ContractionWarning, match="full resolution"):
        g = build(v, f, max_vertices=2000)
    assert g.n == len(v) and "decimated_from" not in g.report
