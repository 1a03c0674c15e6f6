"""Contraction at full resolution, from 20k to 1.3M vertices, on whatever device JAX has.

``skeletonize`` contracts a decimated copy of meshes above 10k vertices, so its time hardly
grows with the input (``speed.py``). This script measures the kernel itself at scale: the
camel of ``speed.py``'s ladder refined by midpoint subdivision (×4 vertices per step: 20k, 80k,
320k, 1.28M vertices), loaded with ``max_vertices=None`` and contracted with the default
parameters. Per mesh: the host set-up (neighbourhoods and multigrid hierarchy), the first call
(compiling, or loading the persistent cache), the median of ``--repeat`` later calls, the outer
and CG iterations, and the device's peak memory where JAX reports it. Without the shared data
the quadruped figure at growing grid resolutions stands in.

The same script runs unchanged on a CPU and on a GPU (``JAX_PLATFORMS=cuda``); the device is
named in the first line of its output. The issue's GPU target is the 1M rung under 5 s warm.

    python benchmarks/contraction_scale.py [--max-vertices 1300000] [--repeat 3]
                                           [--dtype float32] [--json rows.json]
"""

from __future__ import annotations

import argparse
import json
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
from jaxskel import contraction, shapes  # noqa: E402


def ladder(max_vertices: int):
    """(label, vertices, faces) of the camel refined until ``max_vertices``, or quadrupeds."""
    if LADDER_SOURCE.exists():
        import trimesh

        m = trimesh.load(LADDER_SOURCE, process=False, force="mesh")
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
        level, out = 0, []
        while len(v) <= max_vertices:
            if level:
                out.append((f"camel ×{4 ** level}", v, f))
            v, f = trimesh.remesh.subdivide(v, f)
            level += 1
        return out
    out = []
    for res in (88, 176, 352, 704):
        if 5300 * (res / 44) ** 2 > max_vertices:
            break
        fig = shapes.quadruped(resolution=res)
        out.append((f"quadruped r{res}", fig.vertices, fig.faces))
    return out


def peak_memory_mb(device) -> float:
    """The device's peak bytes in use (MB), where the backend reports it (GPUs); else NaN."""
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if not stats or "peak_bytes_in_use" not in stats:
        return float("nan")
    return stats["peak_bytes_in_use"] / 2**20


def measure(label, vertices, faces, params, repeat: int) -> dict:
    t = time.perf_counter()
    graph = jaxskel.load((vertices, faces), max_vertices=None)
    load = time.perf_counter() - t
    t = time.perf_counter()
    # The host set-up of every call: padded neighbourhoods and the multigrid hierarchy.
    contraction._kernel_inputs([graph], params, True)
    setup = time.perf_counter() - t

    def once():
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = jaxskel.contract(graph, params)
        jax.block_until_ready(r.positions)
        return time.perf_counter() - t, r

    cold, r = once()
    warm = [once()[0] for _ in range(max(1, repeat))]
    cg = np.asarray(r.history.cg_iterations)[np.asarray(r.history.active)].tolist()
    return {"mesh": label, "vertices": graph.n, "load": load, "setup": setup, "cold": cold,
            "warm": float(np.median(warm)), "warm_runs": warm, "iterations": int(r.iterations),
            "reason": r.reason_name, "cg": cg,
            "peak_mb": peak_memory_mb(jax.devices()[0])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-vertices", type=int, default=1_300_000)
    ap.add_argument("--repeat", type=int, default=3, help="warm calls per mesh (median)")
    ap.add_argument("--dtype", choices=contraction.DTYPES, default="float32")
    ap.add_argument("--json", help="write all rows to this file")
    args = ap.parse_args(argv)
    params = jaxskel.ContractionParams(dtype=args.dtype)
    dev = jax.devices()[0]
    print(f"# device: {dev.platform} {dev.device_kind}, {len(jax.devices())} device(s), "
          f"jax {jax.__version__}, kernel {args.dtype}", flush=True)
    header = ("| mesh | V | load s | host set-up s | first call s | warm s | outer it | "
              "CG it | peak device MB |")
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    rows = []
    for label, v, f in ladder(args.max_vertices):
        row = measure(label, v, f, params, args.repeat)
        rows.append(row)
        print(f"| {label} | {row['vertices']} | {row['load']:.2f} | {row['setup']:.2f} | "
              f"{row['cold']:.2f} | {row['warm']:.2f} | {row['iterations']} ({row['reason']}) | "
              f"{sum(row['cg'])} ({'/'.join(map(str, row['cg']))}) | {row['peak_mb']:.0f} |",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
