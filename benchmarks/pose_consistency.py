"""Poses of one figure: does one batch give the skeleton of each pose file contracted alone?

For every pose set of ``../shared/data`` whose poses share one vertex order (closed meshes and
open ones alike), in one run:

- ``contract_batch(load(rest), poses)`` against ``contract(load(pose))`` for each pose: the
  median and 95th percentile distance between the two contracted positions of each input
  vertex, over the pose's bounding-box diagonal;
- whether the area ratio decreases at every iteration, in the batch and alone;
- the topology (leaves, junctions, cycle rank) of ``skeletonize`` of each pose file, which
  should be one for all the poses of a figure.

    python benchmarks/pose_consistency.py [--only cat,crane]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import jaxskel

DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"

SETS = {
    "cat": ["poses/sumner_cat_poses/cat-reference.obj", "poses/sumner_cat_poses/cat-01.obj",
            "poses/sumner_cat_poses/cat-02.obj"],
    "crane": ["poses/vlasic_crane/mesh_0000.obj", "poses/vlasic_crane/mesh_0030.obj",
              "poses/vlasic_crane/mesh_0060.obj"],
    "horse": ["poses/sumner_horse_poses/horse_ref.obj", "poses/sumner_horse_poses/horse-01.obj",
              "poses/sumner_horse_poses/horse-02.obj", "poses/sumner_horse_poses/horse-03.obj"],
    "cheburashka": ["rigged/cragl_cheburashka/cheburashka.obj"]
    + [f"rigged/cragl_cheburashka/poses/cheburashka-0{k}.obj" for k in range(1, 5)],
    "cow": ["rigged/cragl_cow/cow_clean.obj", "rigged/cragl_cow/poses/cow-1.obj",
            "rigged/cragl_cow/poses/cow-2.obj"],
    "cube": ["rigged/cragl_cube/cube.obj"]
    + [f"rigged/cragl_cube/poses/cube-{k}.obj" for k in range(1, 5)],
}


def _raw(path: Path) -> np.ndarray:
    import trimesh

    return np.asarray(trimesh.load(path, process=False, maintain_order=True,
                                   force="mesh").vertices, dtype=np.float64)


def _monotone(history) -> bool:
    ratio = np.asarray(history.area_ratio)[np.asarray(history.active)]
    return bool(np.all(np.diff(ratio) < 0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated set names")
    args = ap.parse_args(argv)
    names = [n for n in SETS if not args.only or n in args.only.split(",")]
    print(f"# machine: {platform.processor() or platform.machine()}, {platform.system()}, "
          f"python {platform.python_version()}")
    print("| set | pose | V | batch vs alone median / p95 (× diag) | area ratio falls: batch / "
          "alone | leaves | junctions | cycle rank | s alone |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst, same_topology = [], []
    for name in names:
        paths = [DATA / p for p in SETS[name]]
        if not all(p.is_file() for p in paths):
            print(f"| {name} | skipped: data not found | | | | | | | |")
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rest = jaxskel.load(paths[0])
            poses = np.stack([_raw(p) for p in paths])
            try:
                batch = jaxskel.contract_batch(rest, poses)
            except jaxskel.InputError as exc:  # an open mesh takes the point path
                print(f"| {name} | skipped: {str(exc)[:80]} | | | | | | | |")
                continue
            topo = set()
            for b, path in enumerate(paths):
                t = time.perf_counter()
                g = jaxskel.load(path)
                alone = jaxskel.contract(g)
                seconds = time.perf_counter() - t
                # Both over the input vertices (each graph maps them).
                xa = np.asarray(alone.positions)[g.vertex_of_input]
                xb = np.asarray(batch.positions[b])[rest.vertex_of_input]
                diag = float(np.linalg.norm(np.ptp(poses[b], axis=0)))
                gap = np.linalg.norm(xa - xb, axis=1) / diag
                hist_b = type(batch.history)(*(np.asarray(h)[b] for h in batch.history))
                s = jaxskel.skeletonize(path)
                key = (len(s.leaves), int(np.sum(s.degree >= 3)), s.cycle_rank)
                topo.add(key)
                worst.append(float(np.median(gap)))
                print(f"| {name} | {path.name} | {g.n} | {np.median(gap):.4f} / "
                      f"{np.percentile(gap, 95):.4f} | {_monotone(hist_b)} / "
                      f"{_monotone(alone.history)} | {key[0]} | {key[1]} | {key[2]} | "
                      f"{seconds:.2f} |", flush=True)
            same_topology.append((name, len(topo) == 1))
    if worst:
        print(f"\n- batch vs alone: median of medians {np.median(worst):.4f}, largest "
              f"{np.max(worst):.4f} of the diagonal")
        print("- one topology per figure: " + ", ".join(f"{n} {ok}" for n, ok in same_topology))
    return 0


if __name__ == "__main__":
    sys.exit(main())
