"""Speed of jaxskel, CGAL's mean-curvature-flow skeleton and skeletor on a mesh ladder.

Runs, in one process and on the same meshes:

- jaxskel ``skeletonize`` cold (first call of its size bucket in this process, compiling unless
  the persistent cache has the kernel) and warm (later calls), with the contraction's outer
  and CG iteration counts;
- the ``jaxskel skeletonize`` command line in a fresh process (import, compilation or cache
  load, file I/O), with its peak resident memory, after one unmeasured start that leaves
  jaxskel's bytecode on disk as an installed package has it;
- CGAL (``benchmarks/cgal_mcf.cpp``, the extraction timed inside the driver);
- skeletor's ``contract`` + ``by_vertex_clusters`` (its contraction time is reported apart).

and prints one row per mesh with the ratios jaxskel/CGAL and skeletor-contraction/jaxskel.
Warm calls, command-line starts and CGAL runs are repeated ``--repeat`` times, interleaved (a
warm call, a start, a CGAL run, then again), and each column gives the median: on a shared
machine one sample can be off by a fifth or more, and interleaving exposes the peers to the
same slow spells. skeletor runs once (it is 20-60 times slower).

The ladder: the seed's Table 1 case rebuilt (two crossed cylinders, about 3,660 vertices), the
bundled quadruped at increasing grid resolutions, and a real figure from ``../shared/data``
refined by midpoint subdivision (×4 vertices per step). ``--max-vertices`` bounds the ladder
(default 60k, which fits a routine run; the 200k and 1M rungs take many minutes).

    python benchmarks/speed.py [--max-vertices 60000] [--repeat 3] [--no-skeletor]
                               [--dtype float64] [--json rows.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import jax
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402

import jaxskel  # noqa: E402
from jaxskel import shapes  # noqa: E402

DATA = HERE.parent.parent / "shared" / "data"
#: A real closed figure for the subdivision ladder (5,002 vertices; see MANIFEST.md).
LADDER_SOURCE = DATA / "poses" / "sumner_camel_gallop_pyfm" / "camel-gallop-03.off"
#: skeletor above this many vertices takes longer than the rest of the run together.
SKELETOR_MAX_VERTICES = 60_000


def ladder(max_vertices: int):
    """(label, vertices, faces) of every rung up to ``max_vertices``."""
    table1 = shapes.crossed_cylinders()
    cases = [("crossed cylinders (seed Table 1)", table1.vertices, table1.faces)]
    for res in (44, 88, 140, 280):
        n_est = 5300 * (res / 44) ** 2
        if n_est > max_vertices:
            break
        f = shapes.quadruped(resolution=res)
        cases.append((f"quadruped r{res}", f.vertices, f.faces))
    if LADDER_SOURCE.exists():
        import trimesh

        m = trimesh.load(LADDER_SOURCE, process=False, force="mesh")
        v, f = np.asarray(m.vertices), np.asarray(m.faces)
        level = 0
        while len(v) <= max_vertices:
            cases.append((f"camel ×{4 ** level}", v, f))
            v, f = trimesh.remesh.subdivide(v, f)
            level += 1
    return [c for c in cases if len(c[1]) <= max_vertices]


def run_jaxskel(vertices, faces, params=None) -> dict:
    """One ``skeletonize`` call: wall time, contraction time and iteration counts."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        s = jaxskel.skeletonize((vertices, faces), params)
        wall = time.perf_counter() - t
    d = s.diagnostics
    return {"seconds": wall, "contract": s.timings["contract"],
            "iterations": d["contraction_iterations"], "cg": d["cg_iterations"]}


def measure(vertices, faces, params, repeat: int, cli: bool, cgal: bool, float64: bool) -> dict:
    """jaxskel cold, then ``repeat`` rounds of (warm call, command line, CGAL): medians, and
    every sample under ``*_runs``."""
    cold = run_jaxskel(vertices, faces, params)
    runs: dict[str, list] = {"warm": [], "contract": [], "cli": [], "rss_mb": [], "cgal": []}
    for _ in range(max(1, repeat)):
        warm = run_jaxskel(vertices, faces, params)
        runs["warm"].append(warm["seconds"])
        runs["contract"].append(warm["contract"])
        if cli:
            start = run_cli(vertices, faces, float64=float64)
            runs["cli"].append(start["cli"])
            runs["rss_mb"].append(start["rss_mb"])
        if cgal:
            res = peers.run_cgal(vertices, faces)
            runs["cgal"].append(res["seconds"] if res else float("nan"))
    # The same input gives the same iteration counts on every call.
    row = {"cold": cold["seconds"], "iterations": cold["iterations"], "cg": cold["cg"]}
    for key, values in runs.items():
        if values:
            row[key] = max(values) if key == "rss_mb" else float(np.median(values))
            row[f"{key}_runs"] = values
    return row


#: Starts the command line and reports its wall time and peak RSS (KB). The harness starts this
#: small process, which starts the command line: a child's peak RSS counts what it shares with
#: its parent until it execs (Linux keeps the larger of the two), and the harness holds jax and
#: every kernel it ran, which made the column the harness's own size (600-700 MB).
_LAUNCH = """
import os, subprocess, sys, time
t = time.perf_counter()
proc = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)
_, status, usage = os.wait4(proc.pid, 0)
print(time.perf_counter() - t, usage.ru_maxrss, status)
"""


def run_cli(vertices, faces, float64: bool = False) -> dict:
    """The command line in a fresh process: wall time and peak RSS (MB)."""
    with tempfile.TemporaryDirectory(prefix="jaxskel_speed_") as tmp:
        mesh = Path(tmp) / "mesh.off"
        peers.write_off(mesh, np.asarray(vertices), np.asarray(faces))
        cmd = [sys.executable, "-m", "jaxskel.cli", "skeletonize", str(mesh), "-o",
               str(Path(tmp) / "out.json"), "-q"] + (["--float64"] if float64 else [])
        # As an installed package runs: Python keeps jaxskel's bytecode (an environment that
        # sets PYTHONDONTWRITEBYTECODE would recompile its 14k lines on every start).
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        done = subprocess.run([sys.executable, "-c", _LAUNCH, *cmd], capture_output=True,
                              text=True, env=env)
    try:
        wall, rss_kb, status = done.stdout.split()
    except ValueError:
        return {"cli": float("nan"), "rss_mb": float("nan"), "error": done.stderr[-300:]}
    if int(status) != 0:
        return {"cli": float("nan"), "rss_mb": float("nan"), "error": done.stderr[-300:]}
    return {"cli": float(wall), "rss_mb": int(rss_kb) / 1024.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-vertices", type=int, default=60_000)
    ap.add_argument("--no-skeletor", action="store_true")
    ap.add_argument("--no-cgal", action="store_true")
    ap.add_argument("--no-cli", action="store_true")
    ap.add_argument("--only", default="", help="comma-separated substrings of rung labels")
    ap.add_argument("--repeat", type=int, default=3,
                    help="warm calls, command-line starts and CGAL runs per mesh (medians)")
    ap.add_argument("--json", help="write all rows to this file")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                    help="jaxskel's contraction kernel type (default float32, the library's)")
    args = ap.parse_args(argv)
    params = jaxskel.ContractionParams(dtype=args.dtype)

    print(f"# machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, jax {jax.__version__}; jaxskel kernel "
          f"{args.dtype}", flush=True)
    header = ("| mesh | V | jaxskel warm s | cold s | CLI s | CLI peak MB | outer it | CG it | "
              "CGAL s | skeletor s (contract) | warm/CGAL | CLI/CGAL | skeletor contract/"
              "jaxskel contract |")
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    rows = []
    keys = [k for k in args.only.split(",") if k]
    if not args.no_cli:  # one unmeasured start, which writes jaxskel's bytecode
        small = shapes.cylinder()
        run_cli(small.vertices, small.faces, float64=args.dtype == "float64")
    for label, v, f in ladder(args.max_vertices):
        if keys and not any(k in label for k in keys):
            continue
        row = {"mesh": label, "vertices": len(v)}
        row.update(measure(v, f, params, args.repeat, cli=not args.no_cli,
                           cgal=not args.no_cgal, float64=args.dtype == "float64"))
        if not args.no_skeletor and len(v) <= SKELETOR_MAX_VERTICES:
            res = peers.run_skeletor(v, f)
            if res:
                row["skeletor"] = res["seconds"]
                row["skeletor_contract"] = res["contract_seconds"]
        rows.append(row)
        nan = float("nan")
        cg = row["cgal"] if "cgal" in row else nan
        sk = row.get("skeletor", nan)
        skc = row.get("skeletor_contract", nan)
        print(f"| {label} | {len(v)} | {row['warm']:.2f} | {row['cold']:.2f} | "
              f"{row.get('cli', nan):.2f} | {row.get('rss_mb', nan):.0f} | {row['iterations']} | "
              f"{sum(row['cg'])} ({'/'.join(map(str, row['cg']))}) | {cg:.2f} | "
              f"{sk:.2f} ({skc:.2f}) | {row['warm'] / cg:.2f} | "
              f"{row.get('cli', nan) / cg:.2f} | {skc / row['contract']:.2f} |", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
