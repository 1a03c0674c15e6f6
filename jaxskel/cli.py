"""Command line: ``jaxskel skeletonize IN -o OUT.json``, ``jaxskel rig IN -o OUT.glb`` and
``jaxskel demo``.

Progress goes to stderr (``-q`` silences it); results go to the files named.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="jaxskel", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    sk = sub.add_parser("skeletonize", help="extract the curve skeleton of a mesh or point cloud")
    sk.add_argument("input", help="mesh (OBJ, PLY, OFF, STL, GLB, MEDIT .mesh, ...) or point "
                                  "cloud (XYZ, TXT, CSV, PTS, NPY, PLY without faces)")
    sk.add_argument("-o", "--output", required=True, help="skeleton JSON to write")
    sk.add_argument("--obj", help="also write the skeleton as an OBJ polyline")
    sk.add_argument("--preview", help="also write a PNG preview (three views)")
    sk.add_argument("--segments", action="store_true",
                    help="low-sampled segment skeleton (nodes at ends, junctions and bends)")
    sk.add_argument("--no-bridge", action="store_true",
                    help="do not join nearly touching components")
    sk.add_argument("--max-vertices", type=int, default=None, metavar="N",
                    help="contract a decimated copy of meshes with more vertices (default "
                         "10000, needs jaxskel[large]) and subsample larger clouds; 0 keeps "
                         "full resolution")
    path = sk.add_mutually_exclusive_group()
    path.add_argument("--points", action="store_true",
                      help="take the point path on a mesh's vertices (by default only meshes "
                           "that are not closed manifolds do)")
    path.add_argument("--mesh", action="store_true",
                      help="take the mesh path even on open or non-manifold meshes")
    sk.add_argument("-k", type=int, default=None,
                    help="neighbours per point on the point path (default 0.02·n in [8, 12])")
    sdf = sk.add_argument_group("shape diameter function (seed §3.3)")
    sdf.add_argument("--sdf", action="store_true",
                     help="all three SDF extensions: centring term, SDF weights, SDF grouping")
    sdf.add_argument("--sdf-centre", action="store_true",
                     help="centring term towards the SDF/2 offset surface; walls of non-convex "
                          "cross-section become skeleton sheets (triangles)")
    sdf.add_argument("--sdf-weights", action="store_true",
                     help="SDF-modulated attraction weights, so thin parts survive thick ones")
    sdf.add_argument("--sdf-grouping", action="store_true",
                     help="local grouping distance from the SDF in simplification")
    sk.add_argument("--float64", action="store_true",
                    help="contract in float64 (default: float32, the faster; same quality)")
    sk.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")

    bt = sub.add_parser("batch", help="skeletonize several scans (poses of one mesh, or clouds) "
                                      "as one batch")
    bt.add_argument("inputs", nargs="+", help="meshes or point clouds, one per scan")
    bt.add_argument("-o", "--output-dir", required=True,
                    help="folder for one skeleton JSON (and OBJ) per scan, named after it")
    bt.add_argument("--preview", action="store_true", help="also write a PNG per scan")
    bt.add_argument("--sdf", action="store_true", help="all three SDF extensions")
    bt.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")

    rg = sub.add_parser("rig", help="bind a mesh to its skeleton: joints, hierarchy, skin weights")
    rg.add_argument("input", help="mesh or point cloud")
    rg.add_argument("-o", "--output", required=True,
                    help="rig to write: .glb (skinned glTF 2.0), .npz, or .dmat (with .tgf)")
    rg.add_argument("--influences", type=int, default=4, help="joints per vertex (default 4)")
    rg.add_argument("--smooth", action="store_true",
                    help="heat-diffused weights instead of inverse geodesic distance")
    rg.add_argument("--skeleton", help="a skeleton JSON of this mesh (default: extract one)")
    rg.add_argument("--preview", help="also write a PNG of the mesh coloured by dominant joint")
    rg.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")

    demo = sub.add_parser("demo", help="skeletonize the bundled example figure")
    demo.add_argument("-o", "--output-dir", default="jaxskel_demo",
                      help="folder for demo.json, demo.obj and demo.png")
    demo.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    return ap


def _write(skel, vertices, faces, json_path, obj_path, png_path) -> None:
    from .preview import save_preview

    skel.save(json_path)
    written = [str(json_path)]
    if obj_path:
        skel.save(obj_path)
        written.append(str(obj_path))
    if png_path:
        save_preview(png_path, vertices, faces, skel.nodes, skel.edges,
                     faces_skeleton=skel.faces if len(skel.faces) else None,
                     title=f"{len(skel.nodes)} nodes, {len(skel.leaves)} leaves, "
                           f"cycle rank {skel.cycle_rank}")
        written.append(str(png_path))
    print("wrote " + ", ".join(written))


def _rig(args) -> int:
    import numpy as np

    import jaxskel
    from jaxskel.preview import palette, save_preview

    skel = jaxskel.Skeleton.load(args.skeleton) if args.skeleton else None
    rig = jaxskel.rig(args.input, skel, args.influences, smooth=args.smooth, quiet=args.quiet)
    path = rig.save(args.output)
    written = [str(path)]
    if args.preview:
        bones = np.stack([np.flatnonzero(rig.parents >= 0), rig.parents[rig.parents >= 0]], 1)
        save_preview(args.preview, rig.vertices, rig.faces, rig.joints, bones,
                     vertex_colors=palette(len(rig.joints))[rig.dominant],
                     title=f"{len(rig.joints)} joints, {rig.joint_index.shape[1]} influences")
        written.append(str(args.preview))
    print("wrote " + ", ".join(written))
    return 0


def _use_cores(count: int) -> None:
    """Show JAX one CPU device per core (at most ``count``), so that a batch is split over the
    cores: one contraction keeps about 1.4 of 2 cores busy, and XLA does not spread a
    vmapped batch over more (benchmarks/batch_speed.py). Only before JAX's first
    computation; afterwards the devices stay as they are."""
    import os

    import jax

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    try:
        jax.config.update("jax_num_cpu_devices", max(1, min(count, cores or 1)))
    except RuntimeError:  # the backend is already up (jaxskel.cli.main called in a session)
        pass


def _batch(args) -> int:
    _use_cores(len(args.inputs))
    import jaxskel
    from jaxskel.constants import SKELETON_MAX_VERTICES
    from jaxskel.io import read
    from jaxskel.meshgraph import from_read

    names = [Path(p).stem for p in args.inputs]
    if len(set(names)) != len(names):
        raise jaxskel.InputError("jaxskel batch: two inputs share a file name; the outputs are "
                                 "named after the inputs, so rename one.")
    # Each file is read once: a mesh goes in as its arrays (poses are recognised from them), a
    # cloud as its graph, whose triangulation D its preview draws.
    items = [read(path, "jaxskel batch") for path in args.inputs]
    sources = [(it[1], it[2]) if it[0] == "mesh"
               else from_read(it, max_vertices=SKELETON_MAX_VERTICES) for it in items]
    params = jaxskel.ContractionParams.with_sdf() if args.sdf else None
    skels = jaxskel.skeletonize_batch(sources, params, quiet=args.quiet)
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    for source, name, skel in zip(sources, names, skels, strict=True):
        vertices, faces = (source.vertices, source.faces) if isinstance(source, jaxskel.MeshGraph) \
            else source
        _write(skel, vertices, faces, out / f"{name}.json", out / f"{name}.obj",
               out / f"{name}.png" if args.preview else None)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import gc

    import jaxskel
    from jaxskel.errors import InputError

    # The imports leave some 140k tracked objects that live as long as the process; frozen, the
    # cyclic collector stops walking them on every collection (r88: 0.17 → 0.05 s of collection).
    gc.freeze()

    try:
        if args.command == "demo":
            fig = jaxskel.shapes.demo_figure()
            out = Path(args.output_dir)
            out.mkdir(parents=True, exist_ok=True)
            skel = jaxskel.skeletonize((fig.vertices, fig.faces), quiet=args.quiet)
            _write(skel, fig.vertices, fig.faces, out / "demo.json", out / "demo.obj",
                   out / "demo.png")
            print(f"{fig.name}: {len(skel.leaves)} leaves (expected {fig.limbs}), cycle rank "
                  f"{skel.cycle_rank} (expected {fig.genus}), {skel.timings['total']:.2f} s")
            return 0
        if args.command == "rig":
            return _rig(args)
        if args.command == "batch":
            return _batch(args)
        from jaxskel.constants import SKELETON_MAX_VERTICES

        cap = SKELETON_MAX_VERTICES if args.max_vertices is None else args.max_vertices
        points = True if args.points else False if args.mesh else "auto"
        graph = jaxskel.load(args.input, bridge=not args.no_bridge, max_vertices=cap or None,
                             points=points, k=args.k)
        params = jaxskel.ContractionParams.with_sdf(
            centring=args.sdf or args.sdf_centre, weights=args.sdf or args.sdf_weights,
            grouping=args.sdf or args.sdf_grouping)
        if args.float64:
            params = params.replace(dtype="float64")
        skel = jaxskel.skeletonize(graph, params, segments=args.segments, quiet=args.quiet)
        _write(skel, graph.vertices, graph.faces, args.output, args.obj, args.preview)
        return 0
    except InputError as exc:
        print(f"jaxskel: error: {exc}", file=sys.stderr)
        return 2


def run() -> None:
    """The ``jaxskel`` command: :func:`main`, then an exit that skips the interpreter's
    finalisation (tearing down JAX's runtime and every module, after all output is written: r88
    from an OFF file on a 2-core CPU, eight alternated runs, median 2.86 → 2.76 s). Standard
    streams are flushed first; an exception from :func:`main` leaves the normal way, with its
    traceback."""
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
