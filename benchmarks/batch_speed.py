"""Throughput of ``jaxskel.contract_batch`` against a loop of ``jaxskel.contract`` over scans.

Two pose sets, each contracted both ways in one run:

- ``crane``: the three poses of Vlasic et al.'s crane (10,002 vertices, ../shared/data) and five
  in-between poses blended from them, eight scans in all, each under its own random rigid
  motion;
- ``quadruped``: the generated quadruped (5,314 graph vertices), eight poses, each a smooth
  bend and a random rigid motion (always available).

Contraction: the loop contracts each pose's graph (:meth:`jaxskel.MeshGraph.posed`, the same
connectivity) with :func:`jaxskel.contract`; the batch contracts all of them in one
:func:`jaxskel.contract_batch` call, and, when JAX sees several devices (for instance
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` on a CPU), also sharded over them. Whole
pipeline: one :func:`jaxskel.skeletonize_batch` (split over every device JAX shows, its
default) against a loop of :func:`jaxskel.skeletonize` over the pose meshes, each loaded (and,
above ``max_vertices``, decimated) on its own, and against a loop over the poses of the one
graph the batch shares (:meth:`MeshGraph.posed`), which is what the batch computes. Warm
timings: one call of each compiles first. Also checks that batch and loop agree.

    python benchmarks/batch_speed.py [--poses 8] [--sets crane quadruped] [--chunk 1]
                                     [--no-skeletons] [--dtype float64]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np
from scipy.spatial.transform import Rotation

import jaxskel

CRANE = Path(__file__).resolve().parents[2] / "shared" / "data" / "poses" / "vlasic_crane"


def crane_poses(count: int, rng):
    meshes = [jaxskel.io.read_mesh(p) for p in sorted(CRANE.glob("mesh_*.obj"))]
    rest = meshes[0]
    keys = [np.asarray(m[0], np.float64) for m in meshes]
    blends = [(0, 1, 1 / 3), (0, 1, 2 / 3), (1, 2, 1 / 3), (1, 2, 2 / 3), (0, 2, 1 / 2)]
    shapes = keys + [(1 - t) * keys[a] + t * keys[b] for a, b, t in blends]
    poses = [s @ Rotation.random(random_state=rng).as_matrix().T + rng.normal(size=3)
             for s in shapes[:count]]
    return (np.asarray(rest[0]), np.asarray(rest[1])), np.stack(poses)


def quadruped_poses(count: int, rng):
    f = jaxskel.shapes.quadruped()
    poses = [(f.vertices + 0.03 * np.sin(3 * f.vertices[:, [1, 2, 0]] + b))
             @ Rotation.random(random_state=rng).as_matrix().T for b in range(count)]
    return (f.vertices, f.faces), np.stack(poses)


def timed(fn):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    return out, time.perf_counter() - t


def run(name, mesh, poses, p, skeletons: bool, chunk):
    g = jaxskel.load(mesh, max_vertices=None)
    graphs = [g.posed(x) for x in poses]
    ways = {"loop": lambda: [jaxskel.contract(gp, p) for gp in graphs],
            "one device, one vmap": lambda: jaxskel.contract_batch(g, poses, p, devices=None,
                                                                   chunk=None)}
    if chunk:
        ways[f"one device, chunk {chunk}"] = lambda: jaxskel.contract_batch(
            g, poses, p, devices=None, chunk=chunk)
    if jax.device_count() > 1:
        ways["sharded, one vmap per device"] = lambda: jaxskel.contract_batch(
            g, poses, p, devices="all", chunk=None)
        if chunk:
            ways[f"sharded, chunk {chunk}"] = lambda: jaxskel.contract_batch(
                g, poses, p, devices="all", chunk=chunk)
    for fn in ways.values():
        timed(fn)  # compile
    out, secs = {}, {}
    for way, fn in ways.items():
        out[way], secs[way] = timed(fn)
    one = out["loop"]
    for way in ways:
        if way == "loop":
            continue
        many = out[way]
        err = max(float(np.abs(np.asarray(many.positions[b]) - np.asarray(r.positions)).max())
                  for b, r in enumerate(one)) / g.diagonal
        print(f"| {name} | contract_batch ({way}) | {len(poses)} × {g.n} | {secs['loop']:.2f} | "
              f"{secs[way]:.2f} | {secs['loop'] / secs[way]:.2f} | "
              f"{[int(r.iterations) for r in one]} | {err:.1e} |", flush=True)
    if not skeletons:
        return
    sources = [(x, mesh[1]) for x in poses]
    # The graph skeletonize_batch shares: loaded and decimated as skeletonize does it.
    shared = jaxskel.load(mesh, max_vertices=jaxskel.constants.SKELETON_MAX_VERTICES)
    jaxskel.skeletonize(sources[0], p)
    jaxskel.skeletonize_batch(sources, p)
    loop, t_loop = timed(lambda: [jaxskel.skeletonize(s, p) for s in sources])
    alike, t_alike = timed(lambda: [jaxskel.skeletonize(shared.posed(x), p) for x in poses])
    batch, t_batch = timed(lambda: jaxskel.skeletonize_batch(sources, p))
    for way, ref, t_ref in (("a loop over the meshes", loop, t_loop),
                            ("a loop over the shared graph's poses", alike, t_alike)):
        same = sum(len(a.leaves) == len(b.leaves) and a.cycle_rank == b.cycle_rank
                   for a, b in zip(ref, batch, strict=True))
        nodes = sum(len(a.nodes) == len(b.nodes) for a, b in zip(ref, batch, strict=True))
        print(f"| {name} | skeletonize_batch against {way} | {len(poses)} × {len(mesh[0])} "
              f"input | {t_ref:.2f} | {t_batch:.2f} | {t_ref / t_batch:.2f} | leaves and "
              f"cycle rank equal on {same}/{len(poses)}, node count on {nodes}/{len(poses)} | "
              f"{[(len(b.leaves), b.cycle_rank) for b in batch]} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=8)
    ap.add_argument("--sets", nargs="+", default=["crane", "quadruped"])
    ap.add_argument("--chunk", type=int, default=None,
                    help="also time contract_batch(chunk=N), vmapping N scans at a time")
    ap.add_argument("--no-skeletons", action="store_true",
                    help="time contract_batch only, not skeletonize_batch")
    ap.add_argument("--dtype", choices=jaxskel.contraction.DTYPES, default="float32")
    args = ap.parse_args(argv)
    p = jaxskel.ContractionParams(dtype=args.dtype)
    print(f"# {platform.machine()}, {jax.device_count()} device(s) {jax.devices()[0].platform}")
    print("| set | batch | scans × vertices | loop (s) | batch (s) | loop / batch | "
          "iterations per scan | max difference / diagonal |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.sets:
        rng = np.random.default_rng(0)
        if name == "crane":
            if not CRANE.exists():
                print(f"| crane | skipped: {CRANE} not found | | | | | | |")
                continue
            mesh, poses = crane_poses(args.poses, rng)
        else:
            mesh, poses = quadruped_poses(args.poses, rng)
        run(name, mesh, poses, p, not args.no_skeletons, args.chunk)
        jax.clear_caches()
    return 0


if __name__ == "__main__":
    sys.exit(main())
