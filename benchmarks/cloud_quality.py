"""Point-cloud skeletons: sampled figures (clean and noisy), the real clouds, the messy meshes.

One run prints, as markdown tables:

1. every generated figure of :mod:`jaxskel.shapes`, sampled as a cloud of ``--points`` points
   without and with Gaussian noise of 1% of its bounding-box diagonal, against the mesh path on
   the same figure: cycle rank against genus, leaves against limbs, inside fraction and median
   centredness measured against the source mesh (definitions in REFERENCE.md), wall time;
2. the real point clouds of ``../shared/data/pointclouds``; for the WoodSKE tree branch, the
   distance to its reference skeleton (two-sided, median and 95th percentile, as fractions of
   the bounding-box diagonal);
3. speed: warm and cold ``skeletonize`` of the quadruped sampled as clouds of 10k, 100k and
   1M points, against the mesh path on the same figure;
4. every mesh of ``../shared/data`` that is not a closed manifold (open, non-manifold,
   multi-component, soups), which ``jaxskel.skeletonize`` sends down the point path: whether it
   gives a skeleton, its size, and the time; ``--previews DIR`` writes a PNG of each.

Usage::

    python benchmarks/cloud_quality.py [--points 5000] [--noise 0.01] [--only NAME]
        [--no-figures] [--no-real] [--no-speed] [--no-messy] [--previews DIR] [--json out.json]
        [--dtype float32|float64] [--pc-skeletor]

With ``--pc-skeletor`` (and ``JAXSKEL_PCSKELETOR_PYTHON`` naming an interpreter that has it, see
``peers.run_pcskeletor``), pc-skeletor's LBC runs on the same clouds; its seconds are the
skeletonization inside its driver, without start-up.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers  # noqa: E402

import jaxskel  # noqa: E402
from jaxskel import quality  # noqa: E402
from jaxskel.constants import SKELETON_MAX_VERTICES  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
MESH_SUFFIXES = (".off", ".obj", ".ply", ".stl", ".glb", ".mesh")


#: Contraction parameters of every run (``--dtype`` sets their kernel type).
PARAMS = jaxskel.ContractionParams()


def timed(source, **kw):
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        skel = jaxskel.skeletonize(source, PARAMS, **kw)
    return skel, time.perf_counter() - t


def load_and_skeletonize(path):
    """(graph, skeleton, seconds): one load at the default resolution cap, then skeletonize."""
    t = time.perf_counter()
    graph = jaxskel.load(path, max_vertices=SKELETON_MAX_VERTICES)
    skel, _ = timed(graph)
    return graph, skel, time.perf_counter() - t


def figure_rows(args):
    rows = []
    for fig in jaxskel.shapes.figures():
        if args.only and args.only not in fig.name:
            continue
        cases = [("mesh", (fig.vertices, fig.faces)),
                 ("cloud", fig.scan(args.points)),
                 (f"cloud {100 * args.noise:g}% noise",
                  fig.scan(args.points, args.noise))]
        for kind, source in cases:
            skel, seconds = timed(source)
            runs = [(kind, skel.nodes, skel.edges, seconds)]
            if args.pc_skeletor and kind != "mesh":
                runs += _pc_skeletor(source, f"{kind}, pc-skeletor")
            for label, nodes, edges, secs in runs:
                s = quality.summarize(fig.vertices, fig.faces, nodes, edges)
                rows.append({"figure": fig.name, "input": label, "genus": fig.genus,
                             "limbs": fig.limbs, "cycle_rank": s["cycle_rank"],
                             "leaves": s["leaves"], "inside": s["inside"],
                             "median_centredness": s["median_centredness"], "seconds": secs,
                             "finite": bool(np.isfinite(nodes).all())})
                r = rows[-1]
                print(f"| {fig.name} | {label} | {fig.genus} | {r['cycle_rank']} | {fig.limbs} | "
                      f"{r['leaves']} | {r['inside']:.3f} | {r['median_centredness']:.3f} | "
                      f"{secs:.1f} |", flush=True)
    return rows


def _pc_skeletor(points, label):
    """``[(label, nodes, edges, seconds)]`` of pc-skeletor on ``points``, or ``[]`` (and why,
    on stdout) where it did not run."""
    peer = peers.run_pcskeletor(points)
    if not peer:
        print(f"# pc-skeletor skipped: {peer.reason}", flush=True)
        return []
    return [(label, peer["nodes"], peer["edges"], peer["seconds"])]


def _polyline_samples(nodes, edges, spacing):
    pts, _, _ = quality.sample_edges(nodes, edges, spacing)
    return pts if len(pts) else nodes


def real_rows(args):
    rows = []
    clouds = sorted((DATA / "pointclouds").rglob("*"))
    reference = DATA / "pointclouds" / "woodske_tree" / "HS(SKE).txt"
    for path in clouds:
        if path.suffix.lower() not in (".xyz", ".csv", ".txt", ".ply") or path == reference \
                or "LICENSE" in path.name:
            continue
        graph, skel, seconds = load_and_skeletonize(path)
        pts = graph.input_vertices
        diag = float(np.linalg.norm(np.ptp(pts, axis=0)))
        runs = [(str(path.relative_to(DATA)), skel.nodes, skel.edges, seconds)]
        if args.pc_skeletor:
            runs += _pc_skeletor(pts, f"{path.relative_to(DATA)} (pc-skeletor)")
        ref = np.loadtxt(reference) if path.name == "HS-SIWOOD.csv" and reference.is_file() \
            else None
        for label, nodes, edges, secs in runs:
            row = {"cloud": label, "points": len(pts), "nodes": len(nodes),
                   "cycle_rank": quality.cycle_rank(len(nodes), edges),
                   "leaves": quality.leaf_count(len(nodes), edges), "seconds": secs,
                   "finite": bool(np.isfinite(nodes).all())}
            if ref is not None:
                ours = _polyline_samples(nodes, edges, 0.002 * diag)
                to_ref = cKDTree(ref).query(ours)[0] / diag
                from_ref = cKDTree(ours).query(ref)[0] / diag
                row.update(to_reference_median=float(np.median(to_ref)),
                           to_reference_p95=float(np.percentile(to_ref, 95)),
                           reference_to_ours_median=float(np.median(from_ref)),
                           reference_to_ours_p95=float(np.percentile(from_ref, 95)))
            rows.append(row)
            extra = ""
            if "to_reference_median" in row:
                extra = (f" skeleton→reference median {row['to_reference_median']:.4f}, p95 "
                         f"{row['to_reference_p95']:.4f}; reference→skeleton median "
                         f"{row['reference_to_ours_median']:.4f}, p95 "
                         f"{row['reference_to_ours_p95']:.4f} (× diagonal)")
            print(f"| {row['cloud']} | {row['points']} | {row['nodes']} | {row['cycle_rank']} | "
                  f"{row['leaves']} | {secs:.1f} |{extra}", flush=True)
        if args.previews:
            jaxskel.save_preview(Path(args.previews) / f"{path.stem}.png", graph.vertices,
                                 graph.faces, skel.nodes, skel.edges, title=path.name)
    return rows


def speed_rows(args):
    fig = jaxskel.shapes.quadruped()
    cases = [("mesh", (fig.vertices, fig.faces))]
    cases += [(f"cloud {n}", fig.scan(n)) for n in args.sizes]
    rows = []
    for name, source in cases:
        skel, cold = timed(source)
        skel, warm = timed(source)
        rows.append({"input": name, "cold": cold, "warm": warm, "nodes": len(skel.nodes),
                     "leaves": len(skel.leaves), "cycle_rank": skel.cycle_rank,
                     "contract": skel.timings["contract"]})
        print(f"| quadruped {name} | {cold:.1f} | {warm:.1f} | {skel.timings['contract']:.1f} | "
              f"{len(skel.leaves)} | {skel.cycle_rank} |", flush=True)
    return rows


def messy_rows(args):
    rows = []
    for path in sorted((DATA / "meshes").rglob("*")):
        if path.suffix.lower() not in MESH_SUFFIXES or "skel" in path.name:
            continue
        try:
            t = time.perf_counter()
            graph = jaxskel.load(path, max_vertices=SKELETON_MAX_VERTICES)
            loading = time.perf_counter() - t
        except jaxskel.InputError as exc:
            rows.append({"mesh": str(path.relative_to(DATA)), "error": str(exc)})
            print(f"| {rows[-1]['mesh']} | error: {exc} |", flush=True)
            continue
        if not graph.report.get("cloud"):
            continue  # closed manifolds take the mesh path (skeleton_quality.py)
        row = {"mesh": str(path.relative_to(DATA)), "vertices": len(graph.input_vertices)}
        try:
            skel, seconds = timed(graph)
            seconds += loading
            row.update(points=graph.n, samples=graph.report.get("samples", 0),
                       nodes=len(skel.nodes), cycle_rank=skel.cycle_rank,
                       leaves=len(skel.leaves), components=graph.report["components"],
                       seconds=seconds, finite=bool(np.isfinite(skel.nodes).all()),
                       mapped=bool(skel.vertex_node.shape == (len(graph.input_vertices),)))
            print(f"| {row['mesh']} | {row['vertices']} | {row['points']} | {row['nodes']} | "
                  f"{row['cycle_rank']} | {row['leaves']} | {row['components']} | "
                  f"{seconds:.1f} |", flush=True)
            if args.previews:
                jaxskel.save_preview(Path(args.previews) / f"{path.stem}.png", graph.vertices,
                                     graph.faces, skel.nodes, skel.edges, title=path.name)
        except Exception as exc:  # a benchmark reports failures instead of stopping
            row["error"] = f"{type(exc).__name__}: {exc}"
            print(f"| {row['mesh']} | error: {row['error']} |", flush=True)
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--noise", type=float, default=0.01)
    ap.add_argument("--only", default=None)
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--no-messy", action="store_true")
    ap.add_argument("--previews", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--pc-skeletor", action="store_true",
                    help="also run pc-skeletor on the figures' clouds (needs "
                         "JAXSKEL_PCSKELETOR_PYTHON; see benchmarks/peers.py)")
    ap.add_argument("--dtype", choices=("float32", "float64"), default=None,
                    help="the contraction kernel's type (default: the library's)")
    args = ap.parse_args(argv)
    global PARAMS
    if args.dtype:
        PARAMS = PARAMS.replace(dtype=args.dtype)
    if args.previews:
        Path(args.previews).mkdir(parents=True, exist_ok=True)
    out = {}
    if not args.no_figures:
        print("| figure | input | genus | cycle rank | limbs | leaves | inside | centredness | "
              "s |\n|---|---|---|---|---|---|---|---|---|")
        out["figures"] = rows = figure_rows(args)
        for kind in sorted({r["input"] for r in rows}):
            rs = [r for r in rows if r["input"] == kind]
            topo = sum(r["cycle_rank"] == r["genus"] and r["leaves"] == r["limbs"] for r in rs)
            inside = sum(r["inside"] >= 0.99 for r in rs)
            print(f"- {kind}: cycle rank and leaves right on {topo}/{len(rs)}; inside ≥ 0.99 on "
                  f"{inside}/{len(rs)}; median centredness "
                  f"{np.median([r['median_centredness'] for r in rs]):.3f}; "
                  f"{sum(r['seconds'] for r in rs):.0f} s")
    if DATA.is_dir() and not args.no_real:
        print("\n| cloud | points | nodes | cycle rank | leaves | s |\n|---|---|---|---|---|---|")
        out["real"] = real_rows(args)
    if not args.no_speed:
        print("\n| input | cold s | warm s | contraction s | leaves | cycle rank |\n"
              "|---|---|---|---|---|---|")
        out["speed"] = speed_rows(args)
    if DATA.is_dir() and not args.no_messy:
        print("\n| mesh | vertices | points | nodes | cycle rank | leaves | components | s |\n"
              "|---|---|---|---|---|---|---|---|")
        out["messy"] = rows = messy_rows(args)
        ok = sum("error" not in r and r.get("finite") and r.get("mapped") for r in rows)
        print(f"- messy meshes: {ok}/{len(rows)} give a finite skeleton over every vertex")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
