"""The shape diameter function's three extensions (seed §3.3), each alone and all together, against
plain contraction, on the same meshes in one run.

Meshes: the C- and S-shaped extrusions (non-convex cross-sections, whose medial structure is a
sheet), the generated figures of :mod:`jaxskel.shapes` (known limbs and genus; ``thin_limbs`` is
the thick body with thin limbs) and every closed manifold mesh of ``../shared/data`` up to
``--max-vertices``. Per mesh and mode: leaves, cycle rank, inside fraction, median centredness,
reliability (seed §3.3.1), sheet triangles and wall time; then a summary per mode and the checks
of the SDF issue (reliability with the SDF terms at least as high as without, leaf counts both
ways, no quality figure worse).

    python benchmarks/sdf_quality.py [--max-vertices 15000] [--only cow,shapes] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from skeleton_quality import closed_meshes  # noqa: E402

import jaxskel  # noqa: E402
from jaxskel import quality  # noqa: E402

P = jaxskel.ContractionParams
MODES = {
    "plain": P(),
    "visible": P(),  # plain, with the reliable re-mapping that the SDF modes get by default
    "centre": P.with_sdf(weights=False, grouping=False),
    "weights": P.with_sdf(centring=False, grouping=False),
    "grouping": P.with_sdf(centring=False, weights=False),
    "all": P.with_sdf(),
}


#: Limbs of real figures, counted by eye on the meshes (the thin-limbs acceptance of the SDF
#: weights needs figures whose limbs are known).
REAL_LIMBS = {
    "meshes/libigl/horse_quad.obj": 7,  # 4 legs, head, 2 ears
    "meshes/libigl/cheburashka.off": 6,  # 2 ears, 2 arms, 2 feet
    "meshes/libigl/octopus-low.mesh": 8,  # 8 arms
    "poses/sumner_camel_gallop_pyfm/camel-gallop-03.off": 6,  # 4 legs, head, tail
}


def cases(max_vertices: int):
    out = [(f"shapes.{f.name}", f.vertices, f.faces, f.genus, f.limbs)
           for f in (jaxskel.shapes.c_shape(), jaxskel.shapes.s_shape())]
    out += [(f"shapes.{f.name}", f.vertices, f.faces, f.genus, f.limbs)
            for f in jaxskel.shapes.figures()]
    return out + [(label, v, f, genus, REAL_LIMBS.get(label, limbs))
                  for label, v, f, genus, limbs in closed_meshes(max_vertices)]


def run(vertices, faces, params, reliable=None) -> dict:
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = jaxskel.skeletonize((vertices, faces), params, reliable=reliable)
    seconds = time.perf_counter() - t
    row = quality.summarize(vertices, faces, s.nodes, s.edges)
    row.update(
        cycle_rank=s.cycle_rank,  # of the complex: sheet triangles fill their loops
        reliability=quality.reliability(vertices, faces, vertices, s.nodes[s.vertex_node]),
        triangles=len(s.faces), seconds=seconds, leaves=len(s.leaves),
        finite=bool(np.isfinite(s.nodes).all()), mapped=bool((s.vertex_node >= 0).all()),
    )
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-vertices", type=int, default=15000)
    ap.add_argument("--only", default="", help="comma-separated substrings of mesh labels")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--json", help="write all rows to this file")
    args = ap.parse_args(argv)
    modes = args.modes.split(",")
    todo = cases(args.max_vertices)
    if args.only:
        keys = args.only.split(",")
        todo = [c for c in todo if any(k in c[0] for k in keys)]
    print(f"# machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"jax {jaxskel._jax.__version__}")
    print("| mesh | mode | leaves (limbs) | cycle rank (genus) | inside | centredness | "
          "reliability | sheet triangles | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for label, v, f, genus, limbs in todo:
        for mode in modes:
            r = run(v, f, MODES[mode], True if mode == "visible" else None)
            r.update(mesh=label, mode=mode, genus=genus, limbs=limbs, n=len(v))
            rows.append(r)
            print(f"| {label} | {mode} | {r['leaves']} ({'' if limbs is None else limbs}) | "
                  f"{r['cycle_rank']} ({genus}) | {r['inside']:.3f} | "
                  f"{r['median_centredness']:.3f} | {r['reliability']:.3f} | {r['triangles']} | "
                  f"{r['seconds']:.1f} |", flush=True)
        # Each mode and size bucket compiles its own kernels; without this a long run runs out
        # of memory maps for compiled code.
        jax.clear_caches()
    print("\n| mode | cycle rank = genus | leaves = limbs | inside ≥ 0.995 | median centredness "
          "| min reliability | median reliability | total s |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in modes:
        rs = [r for r in rows if r["mode"] == mode]
        topo = sum(r["cycle_rank"] == r["genus"] for r in rs)
        limbs = [r for r in rs if r["limbs"] is not None]
        leaves = sum(r["leaves"] == r["limbs"] for r in limbs)
        inside = sum(r["inside"] >= 0.995 for r in rs)
        rel = [r["reliability"] for r in rs]
        print(f"| {mode} | {topo}/{len(rs)} | {leaves}/{len(limbs)} | {inside}/{len(rs)} | "
              f"{np.median([r['median_centredness'] for r in rs]):.4f} | {min(rel):.3f} | "
              f"{np.median(rel):.3f} | {sum(r['seconds'] for r in rs):.0f} |")
    if "plain" in modes:
        print()
        by = {(r["mesh"], r["mode"]): r for r in rows}
        for mode in modes:
            if mode in ("plain", "visible"):
                continue
            meshes = sorted({r["mesh"] for r in rows})
            worse_rel = [m for m in meshes if by[m, mode]["reliability"] <
                         by[m, "plain"]["reliability"] - 1e-9]
            worse_leaves = [m for m in meshes if by[m, "plain"]["limbs"] is not None and
                            by[m, mode]["leaves"] != by[m, mode]["limbs"] and
                            by[m, "plain"]["leaves"] == by[m, "plain"]["limbs"]]
            worse_topo = [m for m in meshes if by[m, mode]["cycle_rank"] != by[m, mode]["genus"]
                          and by[m, "plain"]["cycle_rank"] == by[m, "plain"]["genus"]]
            below_visible = [m for m in meshes if "visible" in modes and
                             by[m, mode]["reliability"] < by[m, "visible"]["reliability"] - 1e-9]
            print(f"- {mode}: reliability below plain on {len(worse_rel)}/{len(meshes)} "
                  f"{worse_rel}; below plain re-mapped on {below_visible}; limbs lost where "
                  f"plain had them {worse_leaves}; topology lost {worse_topo}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
