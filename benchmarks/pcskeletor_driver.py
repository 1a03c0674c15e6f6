"""Run pc-skeletor's Laplacian-based contraction (LBC) on one point cloud, in pc-skeletor's own
environment (it needs open3d, robust_laplacian and mistree, whose Fortran build wants
numpy < 2; see :func:`peers.run_pcskeletor`).

    PYTHON_WITH_PC_SKELETOR pcskeletor_driver.py points.npy out.npz

Writes ``nodes`` (K, 3), ``edges`` (E, 2) of the skeleton graph (pc-skeletor's minimum spanning
tree over farthest-point samples of the contracted cloud) and ``seconds`` (contraction plus
topology, without start-up and file I/O).
"""

import contextlib
import io
import sys
import time

import numpy as np

# mistree 1.2.0 (pc-skeletor's minimum spanning tree) still uses the aliases np.bool, np.int and
# np.float, which numpy removed in 1.24.
for _alias, _type in (("bool", bool), ("int", int), ("float", float)):
    if not hasattr(np, _alias):
        setattr(np, _alias, _type)

import mistree  # noqa: E402
import open3d as o3d  # noqa: E402
from pc_skeletor import LBC  # noqa: E402


def _mst_only(self, include_index=False, sub_divisions=1, k_neighbours=None,
              scale_cut_length=0.0):
    """mistree's ``get_stats`` without its branch statistics, which fail on numpy >= 1.24
    (ragged arrays) and which pc-skeletor does not use: it keeps only ``edge_index``."""
    if k_neighbours is not None:
        self.define_k_neighbours(k_neighbours)
    self.construct_mst()
    self.get_degree()
    return self.degree, self.edge_length, None, None, self.edge_index, None


mistree.GetMST.get_stats = _mst_only


def main(src: str, dst: str) -> int:
    points = np.load(src)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    t = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        lbc = LBC(point_cloud=cloud)  # pc-skeletor's defaults
        lbc.extract_skeleton()
        lbc.extract_topology()
    seconds = time.perf_counter() - t
    g = lbc.skeleton_graph
    index = {node: i for i, node in enumerate(g.nodes)}
    nodes = np.array([g.nodes[node]["pos"] for node in g.nodes], dtype=np.float64).reshape(-1, 3)
    edges = np.array([(index[a], index[b]) for a, b in g.edges], dtype=np.int64).reshape(-1, 2)
    np.savez(dst, nodes=nodes, edges=edges, seconds=seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
