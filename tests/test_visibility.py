import numpy as np

import jaxskel
from jaxskel.visibility import visible_nodes


def test_hidden_vertices_move_to_the_nearest_node_they_see():
    fig = jaxskel.shapes.c_shape()
    tree = jaxskel.load((fig.vertices, fig.faces)).face_tree()
    arc = np.asarray(fig.axes[0])[::4]  # nodes along the medial arc at z = 0
    bad = np.zeros(len(fig.vertices), np.int64)  # everything mapped to one tip of the C
    vn, info = visible_nodes(tree, fig.vertices, arc, bad)
    assert info["reliability_before"] < 0.5
    assert info["reliability"] > 0.99 and info["remapped"] > 0
    # Visible assignments are kept; the new ones are among the 8 nearest nodes.
    assert (vn == 0).sum() >= round(info["reliability_before"] * len(vn))
    rank = np.argsort(np.argsort(np.linalg.norm(fig.vertices[:, None] - arc[None], axis=2),
                                 axis=1), axis=1)
    assert (rank[np.arange(len(vn)), vn][vn != 0] < 8).all()


def test_skeletonize_reliable_option_reports_both_figures():
    fig = jaxskel.shapes.c_shape()
    s = jaxskel.skeletonize((fig.vertices, fig.faces), reliable=True)
    d = s.diagnostics
    assert d["reliability"] >= d["reliability_before"]
    got = jaxskel.quality.reliability(fig.vertices, fig.faces, fig.vertices, s.nodes[s.vertex_node])
    assert abs(got - d["reliability"]) < 1e-12
    assert len(s.vertex_segment) == len(fig.vertices)
