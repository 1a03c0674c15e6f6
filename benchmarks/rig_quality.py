"""Skin weights against the rigged models of ``../shared/data/rigged``: pose error and speed.

For every CraGL rig (rest mesh, ``.tgf`` skeleton, ``.DMAT`` weights, per-pose bone transforms
``.Tmat`` and the shipped posed meshes), linear blend skinning with the rig's own bone transforms
and three sets of weights:

- *reference*: the rig's own weights (the floor: what LBS with these transforms reproduces);
- *ours on their skeleton*: jaxskel's geodesic weights (seed eq. 3–4) over the rig's bones;
- *ours, own skeleton*: jaxskel's extracted skeleton and rig; each of its bones takes the
  transform of the reference bone nearest to it (the matched joints).

Errors are vertex distances to the shipped pose, as a fraction of the bounding-box diagonal
(mean and max over vertices, then the worst pose). Also: the time of the weights for a
50k-vertex mesh, and the weights' invariants (non-negative, partition of unity, influences).

    python benchmarks/rig_quality.py [--smooth] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import trimesh

import jaxskel
from jaxskel.rig import bone_weights, read_dmat, read_tgf
from jaxskel.weights import point_segment_distance, surface_visibility

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "rigged"


def read_tmat(path) -> np.ndarray:
    """(B, 4, 3) bone transforms, row-vector convention: posed = [v 1] · T_b."""
    m = np.loadtxt(path)
    return m.reshape(-1, 4, 3)


def lbs_rows(v: np.ndarray, w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Σ_b w_ib [v_i 1] T_b for dense weights (N, B) and transforms (B, 4, 3)."""
    vh = np.c_[v, np.ones(len(v))]
    per_bone = np.einsum("nk,bkd->nbd", vh, t)
    return np.einsum("nb,nbd->nd", w, per_bone)


def dense(index: np.ndarray, weight: np.ndarray, cols: int) -> np.ndarray:
    out = np.zeros((len(index), cols))
    np.add.at(out, (np.repeat(np.arange(len(index)), index.shape[1]), index.ravel()),
              weight.ravel())
    return out


def errors(posed: np.ndarray, target: np.ndarray, diag: float) -> tuple[float, float]:
    d = np.linalg.norm(posed - target, axis=1) / diag
    return float(d.mean()), float(d.max())


def rigs():
    out = []
    for d in sorted(DATA.glob("cragl_*")):
        tgf = next(d.glob("*.tgf"), None)
        dm = next(d.glob("*.DMAT"), None)
        obj = [p for p in d.glob("*.obj")]
        if tgf is None or dm is None or not obj:
            continue
        poses = sorted((d / "poses").glob("*.Tmat"))
        out.append((d.name, obj[0], tgf, dm, poses))
    return out


def evaluate(name, obj, tgf, dm, poses, smooth: bool) -> dict:
    mesh = trimesh.load(obj, process=False, maintain_order=True)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    joints, bones = read_tgf(tgf)
    w_ref = read_dmat(dm)
    if w_ref.shape[0] != len(v) and w_ref.shape[1] == len(v):
        w_ref = w_ref.T
    g = jaxskel.load((v, f))
    tree = g.face_tree() if g.report.get("closed") else None
    visible = (surface_visibility(tree, g.vertices, g.inward_normals())
               if tree is not None else None)
    heads, tails = joints[bones[:, 0]], joints[bones[:, 1]]
    t0 = time.perf_counter()
    bi, bw = bone_weights(g.vertices, g.edges(), heads, tails, 4, faces=g.faces, visible=visible,
                          smooth=smooth)
    t_theirs = time.perf_counter() - t0
    w_ours = dense(bi, bw, len(bones))[g.vertex_of_input]
    # Our own skeleton and rig; each of our bones takes the nearest reference bone's transform.
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = jaxskel.rig((v, f), smooth=smooth)
    t_rig = time.perf_counter() - t0
    child = np.flatnonzero(r.parents >= 0)
    oh, ot = r.joints[r.parents[child]], r.joints[child]
    obi, obw = bone_weights(g.vertices, g.edges(), oh, ot, 4, faces=g.faces, visible=visible,
                            smooth=smooth)
    w_own = dense(obi, obw, len(child))[g.vertex_of_input]
    samples = np.linspace(0, 1, 5)
    mid = (oh[:, None] + samples[None, :, None] * (ot - oh)[:, None]).reshape(-1, 3)
    dist = point_segment_distance(mid, heads, tails).reshape(len(child), len(samples), -1)
    match = np.argmin(dist.mean(axis=1), axis=1)
    row = {"rig": name, "vertices": len(v), "bones": len(bones), "own_joints": len(r.joints),
           "seconds_weights_their_skeleton": t_theirs, "seconds_rig": t_rig, "poses": []}
    for tm in poses:
        target_path = tm.with_suffix(".obj")
        if not target_path.is_file():
            continue
        t = read_tmat(tm)
        target = np.asarray(trimesh.load(target_path, process=False, maintain_order=True).vertices)
        row["poses"].append({
            "pose": tm.stem,
            "reference": errors(lbs_rows(v, w_ref, t), target, diag),
            "ours_their_skeleton": errors(lbs_rows(v, w_ours, t), target, diag),
            "ours_own_skeleton": errors(lbs_rows(v, w_own, t[match]), target, diag),
        })
    return row


def speed(n_target: int = 50_000) -> dict:
    """Weights of a ~50k-vertex figure (a subdivided quadruped) over its own rig's bones."""
    fig = jaxskel.shapes.quadruped()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = jaxskel.rig((fig.vertices, fig.faces))
    # The same figure at a finer grid (resolution 128: about 50k vertices).
    big = jaxskel.shapes.quadruped(resolution=int(44 * np.sqrt(n_target / len(fig.vertices))))
    g = jaxskel.load((big.vertices, big.faces))
    child = np.flatnonzero(r.parents >= 0)
    t0 = time.perf_counter()
    visible = surface_visibility(g.face_tree(), g.vertices, g.inward_normals())
    idx, w = bone_weights(g.vertices, g.edges(), r.joints[r.parents[child]], r.joints[child], 4,
                          visible=visible)
    seconds = time.perf_counter() - t0
    return {"vertices": g.n, "bones": len(child), "seconds": seconds,
            "min_weight": float(w.min()), "max_row_sum_error": float(np.abs(w.sum(1) - 1).max()),
            "influences_max": int((w > 0).sum(axis=1).max())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smooth", action="store_true", help="heat-diffused weights")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    print(f"# machine: {platform.machine()}, jax {jaxskel._jax.__version__}, "
          f"weights: {'smooth' if args.smooth else 'inverse geodesic'}")
    rows = []
    if DATA.is_dir():
        print("| rig | vertices | bones (own joints) | pose | reference mean / max | ours, their "
              "skeleton | ours, own skeleton |")
        print("|---|---|---|---|---|---|---|")
        for case in rigs():
            row = evaluate(*case, smooth=args.smooth)
            rows.append(row)
            for p in row["poses"]:
                cells = " | ".join(f"{p[k][0]:.4f} / {p[k][1]:.4f}" for k in
                                   ("reference", "ours_their_skeleton", "ours_own_skeleton"))
                print(f"| {row['rig']} | {row['vertices']} | {row['bones']} "
                      f"({row['own_joints']}) | {p['pose']} | {cells} |", flush=True)
    out = {"rigs": rows}
    if not args.no_speed:
        out["speed"] = s = speed()
        print(f"\nweights for {s['vertices']} vertices and {s['bones']} bones: "
              f"{s['seconds']:.2f} s; min weight {s['min_weight']:.3g}, max |Σw − 1| "
              f"{s['max_row_sum_error']:.2g}, at most {s['influences_max']} influences")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
