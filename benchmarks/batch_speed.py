"""Throughput of ``jaxskel.contract_batch`` against a loop of ``jaxskel.contract`` over poses.

Poses of the generated quadruped (a smooth bend and a random rotation each), warm timings of
both after one call of each has compiled.

    python benchmarks/batch_speed.py [--poses 8]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import jax
import numpy as np
from scipy.spatial.transform import Rotation

import jaxskel


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=8)
    args = ap.parse_args(argv)
    f = jaxskel.shapes.quadruped()
    g = jaxskel.load((f.vertices, f.faces))
    rng = np.random.default_rng(0)
    poses = np.stack([(f.vertices + 0.03 * np.sin(3 * f.vertices[:, [1, 2, 0]] + b))
                      @ Rotation.random(random_state=rng).as_matrix().T
                      for b in range(args.poses)])
    p = jaxskel.ContractionParams()
    rep = np.empty(g.n, dtype=np.int64)
    rep[g.vertex_of_input[::-1]] = np.arange(len(f.vertices))[::-1]

    def loop():
        return jax.block_until_ready([
            jaxskel.contract(g, p, positions=(x[rep] - g.center) / g.scale).positions
            for x in poses])

    def batch():
        return jax.block_until_ready(jaxskel.contract_batch(g, poses, p).positions)

    loop()
    batch()
    print(f"# {platform.machine()}, devices {jax.devices()}")
    for name, fn in (("loop", loop), ("batch", batch)):
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        print(f"{name}: {args.poses} poses of {g.n} vertices in {dt:.2f} s "
              f"({dt / args.poses:.2f} s per pose)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
