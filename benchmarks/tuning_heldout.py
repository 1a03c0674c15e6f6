"""Does :func:`jaxskel.tune` help on figures it was not trained on? Defaults against tuned
parameters, on held-out inputs, in one run.

Two sets:

- ``clouds``: 5,000 surface points of generated figures (trimesh, seed 0 for training and 1 for
  the held-out scans) with Gaussian noise of 1% of the bounding-box diagonal, where the
  defaults have room to improve (docs/benchmarks.md, point clouds). Training: Y, five-limbed
  star, cross, torus. Held out: hand, pretzel, quadruped, tree, double torus, thin limbs,
  handle figure, cylinder.
- ``meshes``: real closed meshes of ../shared/data. Training: horse, bunny, screwdriver,
  knight. Held out: ten others.

Quality figures (REFERENCE.md) against the source mesh: leaves against limbs and cycle rank
against genus (generated figures), inside fraction, median centredness.

    python benchmarks/tuning_heldout.py [--set clouds|meshes] [--steps 8] [--small]
                                        [--fields wl0 sl wh_exponent] [--train-points 5000]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import jaxskel
from jaxskel import quality, shapes
from jaxskel.tune import DEFAULT_FIELDS

NOISE = 0.01  # of the bounding-box diagonal
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
TRAIN_MESHES = ["meshes/libigl/horse_quad.obj", "meshes/libigl/bunny.off",
                "meshes/libigl/screwdriver.off", "meshes/libigl/decimated-knight.off"]
HELD_MESHES = ["meshes/libigl/cheburashka.off", "meshes/libigl/fertility.off",
               "meshes/libigl/decimated-max.obj", "meshes/tendocat/108_twirl.off",
               "meshes/tendocat/teddy.off", "meshes/trimesh/busted.STL", "meshes/libigl/bumpy.off",
               "meshes/jjcao_cloudcontr/simplejoint_v4770.off",
               "textured/spot/spot_quadrangulated.obj", "rigged/cragl_cow/cow_clean.obj"]


def inputs(which: str, small: bool, train_points: int | None = None):
    """(training sources, held-out [(label, source, vertices, faces, limbs, genus)])."""
    if which == "clouds":
        n = 1500 if small else 5000
        train = [shapes.y_shape(), shapes.star()] if small else \
            [shapes.y_shape(), shapes.star(), shapes.cross(), shapes.torus()]
        held = [shapes.hand(), shapes.torus()] if small else \
            [shapes.hand(), shapes.pretzel(), shapes.quadruped(), shapes.tree(),
             shapes.double_torus(), shapes.thin_limbs(), shapes.handle_figure(),
             shapes.cylinder()]
        return ([f.scan(train_points or n, NOISE, 0) for f in train],
                [(f.name, f.scan(n, NOISE, 1), f.vertices, f.faces, f.limbs, f.genus)
                 for f in held])
    if not DATA.is_dir():
        sys.exit(f"{DATA} not found: the meshes set needs the shared data.")
    train = [DATA / p for p in (TRAIN_MESHES[:2] if small else TRAIN_MESHES)]
    held = []
    for rel in HELD_MESHES[:2] if small else HELD_MESHES:
        g = jaxskel.load(DATA / rel)
        held.append((Path(rel).name, DATA / rel, g.vertices, g.faces, None,
                     quality.genus(g.faces, g.n)))
    return train, held


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=("clouds", "meshes"), default="clouds")
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--small", action="store_true", help="two figures each way, fewer points")
    ap.add_argument("--fields", nargs="+", default=list(DEFAULT_FIELDS),
                    help="the parameters to fit")
    ap.add_argument("--train-points", type=int, default=None,
                    help="points per training cloud (default: as many as the held-out ones)")
    args = ap.parse_args(argv)
    train, held = inputs(args.set, args.small, args.train_points)
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = jaxskel.tune(train, fields=args.fields, steps=args.steps)
    p = fit.params
    print(f"# {args.set}: trained on {len(train)} in {time.perf_counter() - t:.0f} s, loss "
          f"{fit.initial:.4f} -> {fit.final:.4f}; "
          + ", ".join(f"{f} {getattr(p, f):.4g}" for f in args.fields))
    print("| held out | params | leaves / limbs | cycle rank / genus | inside | centredness |")
    print("|---|---|---|---|---|---|")
    rows = []
    for label, source, vertices, faces, limbs, genus in held:
        g = jaxskel.load(source)
        for name, params in (("default", jaxskel.ContractionParams()), ("tuned", p)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                s = jaxskel.skeletonize(g, params)
            q = quality.summarize(vertices, faces, s.nodes, s.edges)
            rows.append((name, q, limbs, genus))
            print(f"| {label} | {name} | {q['leaves']} / {'' if limbs is None else limbs} | "
                  f"{q['cycle_rank']} / {genus} | {q['inside']:.3f} | "
                  f"{q['median_centredness']:.3f} |", flush=True)
    for name in ("default", "tuned"):
        rs = [r for r in rows if r[0] == name]
        with_limbs = [r for r in rs if r[2] is not None]
        print(f"- {name}: leaves right {sum(r[1]['leaves'] == r[2] for r in with_limbs)}/"
              f"{len(with_limbs)}, cycle rank right {sum(r[1]['cycle_rank'] == r[3] for r in rs)}"
              f"/{len(rs)}, inside >= 0.99 {sum(r[1]['inside'] >= 0.99 for r in rs)}/{len(rs)}, "
              f"median centredness {np.median([r[1]['median_centredness'] for r in rs]):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
