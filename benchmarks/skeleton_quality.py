"""Skeleton quality and wall time of jaxskel, CGAL's mean-curvature-flow skeleton and skeletor,
side by side on the same meshes, in one run.

Meshes: every closed manifold mesh of ``../shared/data`` (up to ``--max-vertices``) and the
generated figures of :mod:`jaxskel.shapes`, whose limb counts and genus are known. Figures, per
REFERENCE.md: cycle rank against genus, leaves against limbs, inside fraction, median
centredness asymmetry, every vertex mapped, no NaN; the folds of the chains
(:func:`jaxskel.quality.fold_count`), which the centredness does not see; the uncovered share
of the surface (:func:`jaxskel.quality.uncovered`), where a lost limb shows; and jaxskel's area
ratio when its contraction stopped. The summary compares jaxskel with CGAL mesh by mesh:
uncovered within CGAL's + 0.02, leaves against CGAL's, folds per real mesh.

    python benchmarks/skeleton_quality.py [--no-skeletor] [--max-vertices 15000] [--json out.json]
        [--draws 3]

The table's figures move with the last bits of the computation (a change that only reorders a
sum can move one mesh's centredness by 0.3 and the median by 0.01), so a change is judged
against the code's own spread: ``--draws K`` runs jaxskel K times, with ``wl0`` scaled by
1, 1 + 1e-6, 1 − 1e-6, 1 + 2e-6, ... (a few float32 ulps), and prints each draw's summary and
their range.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402

import jaxskel  # noqa: E402
from jaxskel import quality  # noqa: E402

DATA = HERE.parent.parent / "shared" / "data"


def closed_meshes(max_vertices: int):
    """(label, vertices, faces, genus) for every closed manifold mesh of the shared data."""
    if not DATA.is_dir():
        return []
    out = []
    seen_sizes = set()
    for path in sorted(DATA.rglob("*")):
        if path.suffix.lower() not in (".off", ".obj", ".ply", ".stl", ".mesh"):
            continue
        if "skel" in path.name:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                g = jaxskel.load(path)
        except Exception:  # unreadable or faceless files are not part of this table
            continue
        if (not g.report.get("closed") or g.report["components"] != 1 or g.n > max_vertices
                or not quality.is_closed_manifold(g.faces)):
            continue
        # Pose sets repeat one connectivity: keep one pose of each.
        key = (g.n, len(g.faces))
        if key in seen_sizes:
            continue
        seen_sizes.add(key)
        genus = quality.genus(g.faces, g.n)
        out.append((str(path.relative_to(DATA)), g.vertices, g.faces, genus, None))
    return out


def figures():
    """The standard figures, and holed plates (plates contract to sheets, not to curves)."""
    plates = [jaxskel.shapes.holed_plate(h) for h in (1, 3, 5)]
    return [(f"shapes.{f.name}", f.vertices, f.faces, f.genus, f.limbs)
            for f in jaxskel.shapes.figures() + plates]


def run_jaxskel(vertices, faces, params=None):
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = jaxskel.skeletonize((vertices, faces), params)
    return {"nodes": s.nodes, "edges": s.edges, "vertex_node": s.vertex_node,
            "seconds": time.perf_counter() - t,
            "iterations": s.diagnostics["contraction_iterations"],
            "area_ratio": s.diagnostics["area_ratio"][-1],
            "cg": int(np.sum(s.diagnostics["cg_iterations"]))}


def score(vertices, faces, result) -> dict:
    row = quality.summarize(vertices, faces, result["nodes"], result["edges"])
    vn = np.asarray(result["vertex_node"])
    row["mapped"] = float(np.mean(vn >= 0))
    row["finite"] = bool(np.isfinite(result["nodes"]).all())
    row["seconds"] = result["seconds"]
    for key in ("iterations", "cg", "area_ratio"):
        if key in result:
            row[key] = result[key]
    return row


def _fmt(x) -> str:
    return "" if x is None else f"{x:.3f}"


def against_cgal(by: dict) -> None:
    """jaxskel against CGAL on the real meshes both ran: uncovered, leaves, folds."""
    real = [m for m, d in by.items() if "jaxskel" in d and "cgal" in d
            and not m.startswith("shapes.")]
    if not real:
        return
    j = [by[m]["jaxskel"] for m in real]
    c = [by[m]["cgal"] for m in real]
    within = [m for m, a, b in zip(real, j, c, strict=True)
              if a["uncovered"] is not None and a["uncovered"] <= b["uncovered"] + 0.02]
    fewer = [f"{m.split('/')[-1]} {a['leaves']}/{b['leaves']}"
             for m, a, b in zip(real, j, c, strict=True) if a["leaves"] < b["leaves"]]
    more = sum(a["leaves"] > b["leaves"] for a, b in zip(j, c, strict=True))
    stopped = sum((a.get("area_ratio") or 1.0) <= 0.05 for a in j)
    print(f"- jaxskel vs cgal on {len(real)} real meshes: uncovered within CGAL's + 0.02 on "
          f"{len(within)}; leaves fewer than CGAL's on {len(fewer)} ({', '.join(fewer)}), more "
          f"on {more}; folds {sum(a['folds'] for a in j)} against {sum(b['folds'] for b in c)} "
          f"({sum(a['folds'] for a in j) / len(j):.2f} per mesh); contraction stopped at area "
          f"ratio <= 0.05 on {stopped}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-skeletor", action="store_true")
    ap.add_argument("--no-cgal", action="store_true")
    ap.add_argument("--max-vertices", type=int, default=15000)
    ap.add_argument("--only", default="", help="comma-separated substrings of mesh labels")
    ap.add_argument("--json", help="write all rows to this file")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="a jaxskel ContractionParams field (repeatable), e.g. wl0=0.2")
    ap.add_argument("--draws", type=int, default=1,
                    help="jaxskel runs with wl0 moved by 0, +1e-6, -1e-6, +2e-6, ... relative")
    args = ap.parse_args(argv)
    params = jaxskel.ContractionParams(**{k: type(getattr(jaxskel.ContractionParams(), k))(v)
                                          for k, v in (a.split("=", 1) for a in args.param)})
    steps = [0.0] + [(k // 2 + 1) * (-1) ** k * 1e-6 for k in range(args.draws - 1)]
    draws = [dataclasses.replace(params, wl0=params.wl0 * (1.0 + d)) for d in steps]

    cases = closed_meshes(args.max_vertices) + figures()
    if args.only:
        keys = args.only.split(",")
        cases = [c for c in cases if any(k in c[0] for k in keys)]
    runners = [("jaxskel" if k == 0 else f"jaxskel draw {k}",
                lambda v, f, p=p: run_jaxskel(v, f, p)) for k, p in enumerate(draws)]
    if not args.no_cgal:
        runners.append(("cgal", peers.run_cgal))
    if not args.no_skeletor:
        runners.append(("skeletor", peers.run_skeletor))

    print(f"# machine: {platform.processor() or platform.machine()}, {platform.system()}, "
          f"python {platform.python_version()}", flush=True)
    rows = []
    header = ("| mesh | V | genus | limbs | peer | time s | cycle rank | leaves | inside | "
              "centredness | folds | uncovered | area ratio | mapped |")
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for label, v, f, genus, limbs in cases:
        for name, runner in runners:
            try:
                res = runner(v, f)
            except Exception as exc:  # a peer failing on an input is a result too
                res = peers.Unavailable(f"{type(exc).__name__}: {exc}")
            if not res:
                rows.append({"mesh": label, "peer": name, "skipped": res.reason})
                print(f"| {label} | {len(v)} | {genus} | {limbs if limbs is not None else ''} | "
                      f"{name} | – | skipped: {res.reason[:40]} | | | | | | | |", flush=True)
                continue
            row = {"mesh": label, "peer": name, "vertices": len(v), "genus": genus,
                   "limbs": limbs, **score(v, f, res)}
            rows.append(row)
            print(f"| {label} | {len(v)} | {genus} | {limbs if limbs is not None else ''} | "
                  f"{name} | {row['seconds']:.2f} | {row['cycle_rank']} | {row['leaves']} | "
                  f"{row['inside']:.3f} | {row['median_centredness']:.3f} | {row['folds']} | "
                  f"{_fmt(row['uncovered'])} | {_fmt(row.get('area_ratio'))} | "
                  f"{row['mapped']:.3f} |", flush=True)

    print("\n## Summary")
    spread = []
    for name, _ in runners:
        rs = [r for r in rows if r["peer"] == name and "skipped" not in r]
        if not rs:
            continue
        closed = [r for r in rs if r["genus"] is not None]
        topo = sum(r["cycle_rank"] == r["genus"] for r in closed)
        inside = sum(r["inside"] >= 0.995 for r in rs)
        figs = [r for r in rs if r["limbs"] is not None]
        leaves = sum(r["leaves"] == r["limbs"] for r in figs)
        cent = np.median([r["median_centredness"] for r in rs])
        mean = np.mean([r["median_centredness"] for r in rs])
        secs = np.sum([r["seconds"] for r in rs])
        unfolded = sum(r["folds"] == 0 for r in rs)
        folds = sum(r["folds"] for r in rs)
        cg = sum(r.get("cg", 0) for r in rs)
        if name.startswith("jaxskel"):
            spread.append((cent, mean, folds, cg))
        print(f"- {name}: {len(rs)} meshes; cycle rank = genus on {topo}/{len(closed)}; "
              f"inside ≥ 0.995 on {inside}/{len(rs)}; leaves = limbs on {leaves}/{len(figs)} "
              f"figures; median of median centredness {cent:.3f} (mean {mean:.3f}); no folds "
              f"on {unfolded}/{len(rs)} ({folds} in all); all mapped "
              f"{all(r['mapped'] == 1.0 for r in rs)}; finite {all(r['finite'] for r in rs)}; "
              f"total {secs:.1f} s" + (f"; CG iterations {cg}" if cg else ""))
    if len(spread) > 1:
        lo, hi = np.min(spread, axis=0), np.max(spread, axis=0)
        print(f"- jaxskel over {len(spread)} draws: median centredness {lo[0]:.3f}-{hi[0]:.3f}, "
              f"mean {lo[1]:.3f}-{hi[1]:.3f}, folds {lo[2]:.0f}-{hi[2]:.0f}, CG iterations "
              f"{lo[3]:.0f}-{hi[3]:.0f}")
    # Head to head on the meshes every peer ran.
    names = [n for n, _ in runners]
    by = {}
    for r in rows:
        if "skipped" not in r:
            by.setdefault(r["mesh"], {})[r["peer"]] = r
    for other in [n for n in names if not n.startswith("jaxskel")]:
        common = [m for m, d in by.items() if "jaxskel" in d and other in d]
        if common:
            better = sum(by[m]["jaxskel"]["median_centredness"]
                         <= by[m][other]["median_centredness"] for m in common)
            ratio = np.median([by[m]["jaxskel"]["seconds"] / by[m][other]["seconds"]
                               for m in common])
            print(f"- jaxskel vs {other} on {len(common)} common meshes: centredness no worse "
                  f"on {better}; median time ratio jaxskel/{other} {ratio:.2f}")
    against_cgal(by)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
