"""What bounds the contraction kernel's speed on a CPU: the neighbour-table products and the cores.

At the resolution ``skeletonize`` contracts (10k vertices at most), a CG iteration is some
thirty sparse products on the finest multigrid level and about sixty on the next, each a
gather of every slot of a padded neighbour table (``laplacian.gather_table``). This script
measures, on the quadruped r88 decimated to 10k vertices:

* one finest-level product for 1, 2 and 3 right-hand sides (the contraction solves x, y and
  z together), in a compiled loop of chained products, and its cost per table slot: if the
  three columns cost little more than one, the time goes to the slots (index, weight and the
  gathered row's address), not to the arithmetic, and splitting the columns gains nothing;
* the warm contraction of r88 and camel ×4 (when the shared data is there) in a process that
  may use every core and in one held to a single core (``os.sched_setaffinity``, Linux): if
  the two agree, XLA runs the kernel on one core and a second core cannot shorten it.

    python benchmarks/kernel_bounds.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from speed import LADDER_SOURCE  # noqa: E402

import jaxskel  # noqa: E402
from jaxskel import constants, shapes  # noqa: E402
from jaxskel import laplacian as lap  # noqa: E402
from jaxskel import multigrid as mg  # noqa: E402

#: Chained products per timed call.
CHAIN = 300


def meshes() -> dict:
    """label → (vertices, faces): r88, and camel ×4 when the shared data is there."""
    fig = shapes.quadruped(resolution=88)
    out = {"quadruped r88": (fig.vertices, fig.faces)}
    if LADDER_SOURCE.exists():
        import trimesh

        m = trimesh.load(LADDER_SOURCE, process=False, force="mesh")
        out["camel ×4"] = trimesh.remesh.subdivide(np.asarray(m.vertices), np.asarray(m.faces))
    return out


def product_costs(repeat: int) -> list[dict]:
    """Median time of one finest-level product of r88's decimated graph, for d = 1, 2, 3."""
    fig = shapes.quadruped(resolution=88)
    graph = jaxskel.load((fig.vertices, fig.faces), max_vertices=constants.SKELETON_MAX_VERTICES)
    nb = lap.from_graph(graph)
    h = mg.build_hierarchy(np.asarray(nb.ring), np.asarray(nb.ring_mask))
    index = jax.device_put(np.asarray(h.nbr[0]))
    n, width = index.shape
    rng = np.random.default_rng(0)
    table = jax.device_put(rng.random((n, width)).astype(np.float32) / width)
    # Laid out once, outside the loop, as multigrid.setup does for the kernel's products.
    st = lap.slot_table(table, index)
    calls = {}
    for d in (1, 2, 3):
        @jax.jit
        def chain(x):
            return jax.lax.fori_loop(
                0, CHAIN, lambda _, y: 0.5 * (y - lap.gather_table(st, y)), x)

        x = jax.device_put(rng.random((n, d)).astype(np.float32))
        chain(x).block_until_ready()
        calls[d] = (chain, x)
    ts = {d: [] for d in calls}
    for _ in range(repeat):  # interleaved, so that a slow spell falls on every width
        for d, (chain, x) in calls.items():
            t = time.perf_counter()
            chain(x).block_until_ready()
            ts[d].append((time.perf_counter() - t) / CHAIN)
    rows = []
    for d in calls:
        t = float(np.median(ts[d]))
        rows.append({"d": d, "rows": n, "slots": n * width, "us": t * 1e6,
                     "ns_per_slot": t * 1e9 / (n * width)})
    return rows


def contraction_times(repeat: int) -> dict:
    """label → warm contraction medians (s), CG iterations, in this process."""
    out = {}
    for label, (v, f) in meshes().items():
        graph = jaxskel.load((v, f), max_vertices=constants.SKELETON_MAX_VERTICES)
        r = jaxskel.contract(graph)
        np.asarray(r.positions)
        ts = []
        for _ in range(repeat):
            t = time.perf_counter()
            r = jaxskel.contract(graph)
            np.asarray(r.positions)
            ts.append(time.perf_counter() - t)
        out[label] = {"seconds": float(np.median(ts)), "best": float(min(ts)),
                      "cg": int(np.sum(r.history.cg_iterations)), "vertices": len(graph.ring)}
    return out


def child(repeat: int, one_core: bool) -> dict:
    """:func:`contraction_times` in a fresh process, held to one core if asked."""
    code = (f"import os, sys, json; sys.path.insert(0, {str(HERE)!r})\n"
            + ("os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})\n" if one_core else "")
            + f"import kernel_bounds as k; print(json.dumps(k.contraction_times({repeat})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    warnings.simplefilter("ignore")
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=7, help="timed calls per figure (medians)")
    args = ap.parse_args(argv)
    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"jax {jax.__version__}, device {jax.devices()[0].device_kind}", flush=True)
    print("| right-hand sides | rows | table slots | one product µs | ns per slot |")
    print("|---|---|---|---|---|")
    for r in product_costs(args.repeat):
        print(f"| {r['d']} | {r['rows']} | {r['slots']} | {r['us']:.1f} | "
              f"{r['ns_per_slot']:.2f} |", flush=True)
    if not hasattr(os, "sched_setaffinity"):
        print("(one-core runs need os.sched_setaffinity: Linux only)")
        return 0
    print("\n| mesh | contracted V | cores | warm contraction s (best) | CG it | ms per CG it |")
    print("|---|---|---|---|---|---|")
    # Alternated, so that a slow spell of the machine falls on both.
    for _ in range(2):
        for one_core in (False, True):
            for label, r in child(args.repeat, one_core).items():
                cores = "1" if one_core else str(len(os.sched_getaffinity(0)))
                print(f"| {label} | {r['vertices']} | {cores} | {r['seconds']:.3f} "
                      f"({r['best']:.3f}) | {r['cg']} | {1e3 * r['seconds'] / r['cg']:.1f} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
