import json

import numpy as np
import pytest

from jaxskel import InputError, Skeleton
from jaxskel.skeleton import choose_root, trace_segments


def _star():
    # A junction (0) with three arms of 3 nodes each, plus a detached loop of 4 nodes.
    nodes = [[0, 0, 0]]
    edges = []
    for d in np.eye(3):
        prev = 0
        for s in (1, 2, 3):
            nodes.append(list(d * s))
            edges.append((prev, len(nodes) - 1))
            prev = len(nodes) - 1
    base = len(nodes)
    for a in range(4):
        t = a * np.pi / 2
        nodes.append([10 + np.cos(t), np.sin(t), 0])
    edges += [(base + a, base + (a + 1) % 4) for a in range(4)]
    return np.array(nodes, float), np.array(edges)


def test_trace_segments_chains_and_loops():
    nodes, edges = _star()
    segs = trace_segments(len(nodes), edges)
    lens = sorted(len(s) for s in segs)
    assert lens == [4, 4, 4, 5]  # three arms (junction + 3 nodes) and a closed loop (4 + repeat)
    loop = [s for s in segs if s[0] == s[-1]]
    assert len(loop) == 1 and len(set(loop[0].tolist())) == 4
    # Every edge is covered exactly once.
    covered = sorted(tuple(sorted(e)) for s in segs for e in zip(s[:-1], s[1:], strict=True))
    assert covered == sorted(tuple(sorted(e)) for e in edges.tolist())


def test_root_hierarchy_and_vertex_coordinates():
    nodes, edges = _star()
    assert choose_root(nodes, edges) == 0
    # Surface points: around each arm node, a small ring.
    pts, vn = [], []
    for k in range(1, 10):
        for a in range(6):
            t = a * np.pi / 3
            ring = [[0, np.cos(t), np.sin(t)], [np.cos(t), 0, np.sin(t)], [np.cos(t), np.sin(t), 0]]
            off = np.array(ring[(k - 1) // 3])
            pts.append(nodes[k] + 0.1 * off)
            vn.append(k)
    pts = np.array(pts)
    skel = Skeleton.from_graph(nodes, edges, np.array(vn), pts)
    assert skel.root == 0 and skel.cycle_rank == 1
    assert len(skel.leaves) == 3 and list(skel.junctions) == [0]
    arms = [i for i, s in enumerate(skel.segments) if s[0] != s[-1]]
    for i in arms:
        assert skel.segments[i][0] == 0  # oriented away from the root
        assert skel.segment_parent[i] == -1
    # Points around arm node at distance s ∈ {1,2,3} along an arm of length 3 → t = s/3.
    t_expected = np.repeat(np.tile([1, 2, 3], 3) / 3.0, 6)
    np.testing.assert_allclose(skel.vertex_t, t_expected, atol=1e-2)
    np.testing.assert_allclose(skel.radii[1:10], 0.1, rtol=1e-9)


def test_json_and_obj_roundtrip(tmp_path):
    nodes, edges = _star()
    pts = nodes + 0.01
    skel = Skeleton.from_graph(nodes, edges, np.arange(len(nodes)), pts,
                               params={"wl0": 0.1}, timings={"total": 1.0})
    p = skel.save(tmp_path / "s.json")
    back = Skeleton.load(p)
    np.testing.assert_array_equal(back.nodes, skel.nodes)
    np.testing.assert_array_equal(back.edges, skel.edges)
    np.testing.assert_array_equal(back.vertex_node, skel.vertex_node)
    assert [s.tolist() for s in back.segments] == [s.tolist() for s in skel.segments]
    d = json.loads(p.read_text())
    for key in ("nodes", "edges", "vertex_node", "radii", "params", "timings"):
        assert key in d
    obj = skel.save(tmp_path / "s.obj").read_text().splitlines()
    assert sum(line.startswith("v ") for line in obj) == len(nodes)
    ls = [line for line in obj if line.startswith("l ")]
    assert len(ls) == len(skel.edges)
    assert min(int(t) for line in ls for t in line.split()[1:]) == 1  # OBJ is 1-based
    with pytest.raises(InputError):
        skel.save(tmp_path / "s.txt")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(InputError):
        Skeleton.load(tmp_path / "bad.json")
