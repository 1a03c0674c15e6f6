"""Peers run side by side with jaxskel: CGAL's mean-curvature-flow skeleton, skeletor and, on
point clouds, pc-skeletor.

Every runner takes a triangle mesh as plain arrays and returns the same dictionary::

    nodes        (K, 3) float   node positions, in the mesh's units
    edges        (E, 2) int     node index pairs
    vertex_node  (n,) int       node of each input vertex (-1 where the peer assigns none)
    seconds      float          wall time of the skeletonization, without file I/O

or, where the peer cannot run here (no compiler, headers or package, or a mesh it refuses), an
:class:`Unavailable` that is falsy and says why::

    result = run_cgal(vertices, faces)
    if not result:
        print("CGAL skipped:", result.reason)

Run as a script to score both peers with :mod:`jaxskel.quality`::

    python benchmarks/peers.py [MESH.off ...]      # default: a torus and fertility.off
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "cgal_mcf.cpp"
BUILD = HERE / "_build"
BINARY = BUILD / "cgal_mcf"
CGAL_HEADER = "CGAL/extract_mean_curvature_flow_skeleton.h"

#: skeletor's vertex clustering needs a distance (it has no default); this fraction of the
#: bounding-box diagonal. On fertility.off, where skeletor's default contraction stops at an area
#: ratio of about 0.34, 0.02 gives 804 nodes and 238 leaves, 0.05 gives 170 nodes and 47 leaves
#: (CGAL: about 400 nodes, no leaves); the coarser value is the fairer one to the peer.
SKELETOR_SAMPLING_RELATIVE = 0.05
#: skeletor checks its time limit after each contraction round; rounds beyond it are skipped.
SKELETOR_TIME_LIMIT = 300.0


class Unavailable:
    """A peer result that could not be computed. Falsy; ``reason`` says why.

    Parameters
    ----------
    reason : str
        What is missing or what the peer refused, and how to fix it where possible.
    """

    def __init__(self, reason: str):
        self.reason = reason

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return f"Unavailable({self.reason!r})"


# --- CGAL ------------------------------------------------------------------------------------
def _eigen_cflags() -> list[str] | None:
    if shutil.which("pkg-config"):
        done = subprocess.run(
            ["pkg-config", "--cflags", "eigen3"], capture_output=True, text=True, check=False
        )
        if done.returncode == 0:
            return done.stdout.split()
    if Path("/usr/include/eigen3/Eigen/Core").exists():
        return ["-I/usr/include/eigen3"]
    return None


def build_cgal(force: bool = False) -> Path | Unavailable:
    """Compile ``cgal_mcf.cpp`` into ``benchmarks/_build/`` once and return the binary's path.

    The binary is rebuilt when the source is newer or ``force`` is set. Compiling takes about a
    minute (CGAL is header-only).

    Parameters
    ----------
    force : bool, optional
        Rebuild even if an up-to-date binary exists.

    Returns
    -------
    Path or Unavailable
        The executable, or why it cannot be built here (no g++, no Eigen, no CGAL headers,
        or the compiler's error).
    """
    if not force and BINARY.exists() and BINARY.stat().st_mtime >= SOURCE.stat().st_mtime:
        return BINARY
    compiler = shutil.which("g++")
    if compiler is None:
        return Unavailable("no g++ on PATH; install a C++ compiler (Debian: g++).")
    eigen = _eigen_cflags()
    if eigen is None:
        return Unavailable("Eigen 3 headers not found; install them (Debian: libeigen3-dev).")
    if not any((Path(d) / CGAL_HEADER).exists() for d in ("/usr/include", "/usr/local/include")):
        return Unavailable(
            f"{CGAL_HEADER} not found; install CGAL (Debian: libcgal-dev, libgmp-dev, libmpfr-dev)."
        )
    BUILD.mkdir(parents=True, exist_ok=True)
    # Build under a unique name and rename, so concurrent builds never run a partial binary.
    partial = BUILD / f"cgal_mcf.{os.getpid()}.tmp"
    command = [
        compiler,
        "-O2",
        "-DNDEBUG",
        "-DCGAL_EIGEN3_ENABLED",
        *eigen,
        str(SOURCE),
        "-o",
        str(partial),
        "-lgmp",
        "-lmpfr",
    ]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        partial.unlink(missing_ok=True)
        tail = "\n".join(done.stderr.strip().splitlines()[-15:])
        return Unavailable(f"compiling {SOURCE.name} failed:\n{tail}")
    partial.replace(BINARY)
    return BINARY


def write_off(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a triangle mesh as OFF, keeping the vertex order.

    Parameters
    ----------
    path : str or Path
        Output file.
    vertices : (n, 3) float
        Vertex positions.
    faces : (F, 3) int
        Triangles.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    with open(path, "w") as out:
        out.write(f"OFF\n{len(v)} {len(f)} 0\n")
        np.savetxt(out, v, fmt="%.17g")
        np.savetxt(out, np.c_[np.full(len(f), 3), f], fmt="%d")


def _parse_cgal(path: Path, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lines = path.read_text().splitlines()
    k, e = (int(x) for x in lines[0].split())
    nodes = np.array([[float(x) for x in line.split()] for line in lines[1 : 1 + k]])
    edges = np.array(
        [[int(x) for x in line.split()] for line in lines[1 + k : 1 + k + e]], dtype=np.int64
    )
    vertex_node = np.full(n_vertices, -1, dtype=np.int64)
    for node, line in enumerate(lines[1 + k + e : 1 + 2 * k + e]):
        members = np.array(line.split()[1:], dtype=np.int64)
        vertex_node[members] = node
    return nodes.reshape(k, 3), edges.reshape(e, 2), vertex_node


def run_cgal(vertices, faces, timeout: float | None = 1800.0) -> dict | Unavailable:
    """Skeletonize with ``CGAL::extract_mean_curvature_flow_skeleton`` (default parameters).

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions of a closed, single-component, oriented triangle mesh.
    faces : (F, 3) int
        Triangles.
    timeout : float, optional
        Seconds before the run is abandoned.

    Returns
    -------
    dict or Unavailable
        ``nodes``, ``edges``, ``vertex_node`` and ``seconds`` (the extraction alone, timed
        inside the driver), plus ``wall_seconds`` including file I/O; or why it did not run.
    """
    binary = build_cgal()
    if not binary:
        return binary
    v = np.asarray(vertices, dtype=np.float64)
    with tempfile.TemporaryDirectory(prefix="cgal_mcf_") as tmp:
        mesh_path = Path(tmp) / "mesh.off"
        out_path = Path(tmp) / "skeleton.txt"
        write_off(mesh_path, v, faces)
        start = time.perf_counter()
        try:
            done = subprocess.run(
                [str(binary), str(mesh_path), str(out_path)],
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
        except subprocess.TimeoutExpired:
            return Unavailable(f"CGAL did not finish within {timeout} s.")
        wall = time.perf_counter() - start
        if done.returncode != 0:
            return Unavailable(done.stderr.strip() or f"cgal_mcf exited with {done.returncode}.")
        seconds = float(done.stdout.strip().split("seconds=")[-1])
        nodes, edges, vertex_node = _parse_cgal(out_path, len(v))
    return {
        "nodes": nodes,
        "edges": edges,
        "vertex_node": vertex_node,
        "seconds": seconds,
        "wall_seconds": wall,
    }


# --- pc-skeletor -----------------------------------------------------------------------------
#: A Python interpreter with pc-skeletor installed (its own environment: open3d, and mistree,
#: whose Fortran build needs numpy < 2 and a Fortran compiler); see :func:`run_pcskeletor`.
PCSKELETOR_PYTHON_ENV = "JAXSKEL_PCSKELETOR_PYTHON"


def run_pcskeletor(points, timeout: float = 600.0) -> dict | Unavailable:
    """Skeletonize a point cloud with pc-skeletor's LBC (defaults), in its own interpreter.

    pc-skeletor does not install beside jaxskel (open3d, and mistree's Fortran build against
    numpy < 2), so it runs through ``benchmarks/pcskeletor_driver.py`` under the Python named by
    the environment variable ``JAXSKEL_PCSKELETOR_PYTHON``. One way to make such an interpreter
    (Debian, Python 3.11): ``apt-get install gfortran libusb-1.0-0``; ``python -m venv pcs``;
    ``pcs/bin/pip install "numpy==1.26.4" "setuptools<60" wheel charset_normalizer``;
    ``pcs/bin/pip install --no-build-isolation mistree==1.2.0`` (with its ``setup.py`` opening
    README.md as UTF-8); ``pcs/bin/pip install "numpy==1.26.4" open3d robust_laplacian networkx
    imageio tqdm matplotlib``; ``pcs/bin/pip install --no-deps pc-skeletor``.

    Returns
    -------
    dict or Unavailable
        ``nodes``, ``edges`` (its skeleton graph: a minimum spanning tree, so loops are lost by
        construction) and ``seconds`` (inside the driver, without start-up and I/O); or why it
        did not run.
    """
    python = os.environ.get(PCSKELETOR_PYTHON_ENV)
    if not python:
        return Unavailable(f"pc-skeletor needs its own interpreter; set {PCSKELETOR_PYTHON_ENV} "
                           "(see peers.run_pcskeletor).")
    with tempfile.TemporaryDirectory(prefix="jaxskel_pcs_") as tmp:
        src, dst = Path(tmp) / "points.npy", Path(tmp) / "out.npz"
        np.save(src, np.asarray(points, dtype=np.float64))
        try:
            done = subprocess.run([python, str(HERE / "pcskeletor_driver.py"), str(src),
                                   str(dst)], capture_output=True, text=True, timeout=timeout,
                                  check=False)
        except subprocess.TimeoutExpired:
            return Unavailable(f"pc-skeletor took more than {timeout:.0f} s.")
        if done.returncode != 0 or not dst.exists():
            return Unavailable(f"pc-skeletor failed: {done.stderr.strip()[-300:]}")
        out = np.load(dst)
        return {"nodes": out["nodes"], "edges": out["edges"], "seconds": float(out["seconds"])}


# --- skeletor --------------------------------------------------------------------------------
def run_skeletor(
    vertices,
    faces,
    sampling_dist: float | None = None,
    time_lim: float | None = SKELETOR_TIME_LIMIT,
) -> dict | Unavailable:
    """Skeletonize with skeletor: ``pre.contract`` then ``skeletonize.by_vertex_clusters``.

    The contraction keeps skeletor's defaults (``epsilon=0.1``, ``SL=2``, ``WH0=1``,
    ``WL0=1e-3·sqrt(mean face area)``, at most 100 rounds; the cotangent operator unless
    ``robust_laplacian`` is installed) except ``validate=False``: validation may renumber the
    vertices, which would break ``vertex_node``, and the benchmark meshes are already clean.
    ``time_lim`` bounds the contraction (checked after each round).

    Parameters
    ----------
    vertices : (n, 3) float
        Vertex positions.
    faces : (F, 3) int
        Triangles.
    sampling_dist : float, optional
        Geodesic clustering distance on the contracted mesh, in the mesh's units (default:
        ``SKELETOR_SAMPLING_RELATIVE`` times the bounding-box diagonal).
    time_lim : float, optional
        Seconds after which no further contraction round starts.

    Returns
    -------
    dict or Unavailable
        ``nodes``, ``edges``, ``vertex_node``, ``seconds`` (contraction plus clustering),
        ``contract_seconds`` and ``epsilon`` (the area ratio reached); or why it did not run.
        skeletor's clustering returns a tree: loops of the shape are lost.
    """
    try:
        import skeletor
    except ImportError:
        return Unavailable("skeletor is not installed; `pip install skeletor`.")
    import trimesh

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    mesh = trimesh.Trimesh(v, f, process=False)
    if sampling_dist is None:
        sampling_dist = SKELETOR_SAMPLING_RELATIVE * float(np.linalg.norm(np.ptp(v, axis=0)))
    start = time.perf_counter()
    contracted = skeletor.pre.contract(mesh, time_lim=time_lim, progress=False, validate=False)
    middle = time.perf_counter()
    skeleton = skeletor.skeletonize.by_vertex_clusters(
        contracted, sampling_dist=sampling_dist, progress=False
    )
    stop = time.perf_counter()

    node_id = skeleton.swc["node_id"].to_numpy()
    row = np.full(int(node_id.max()) + 1, -1, dtype=np.int64)
    row[node_id] = np.arange(len(node_id))
    edges = row[np.asarray(skeleton.edges, dtype=np.int64).reshape(-1, 2)]
    mesh_map = np.asarray(skeleton.mesh_map, dtype=np.int64)
    vertex_node = np.where(mesh_map >= 0, row[np.maximum(mesh_map, 0)], -1)
    return {
        "nodes": np.asarray(skeleton.vertices, dtype=np.float64),
        "edges": edges,
        "vertex_node": vertex_node,
        "seconds": stop - start,
        "contract_seconds": middle - start,
        "epsilon": float(getattr(contracted, "epsilon", np.nan)),
    }


# --- scoring ---------------------------------------------------------------------------------
def _score(name: str, vertices, faces, result) -> dict:
    from jaxskel import quality

    if not result:
        return {"peer": name, "skipped": result.reason}
    row = {"peer": name}
    row.update(quality.summarize(vertices, faces, result["nodes"], result["edges"]))
    mapped = result["vertex_node"] >= 0
    if np.any(mapped):
        targets = result["nodes"][result["vertex_node"][mapped]]
        row["reliability"] = quality.reliability(vertices, faces, vertices[mapped], targets)
    row["mapped"] = float(np.mean(mapped))
    row["seconds"] = result["seconds"]
    if "contract_seconds" in result:
        row["contract_seconds"] = result["contract_seconds"]
    return row


def _load(path: str):
    import trimesh

    mesh = trimesh.load(path, process=False, force="mesh")
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("meshes", nargs="*", help="OFF/OBJ/PLY files (default: torus, fertility)")
    args = parser.parse_args(argv)

    import trimesh

    cases = []
    if args.meshes:
        cases = [(Path(p).name, *_load(p)) for p in args.meshes]
    else:
        torus = trimesh.creation.torus(1.0, 0.3, major_sections=64, minor_sections=32)
        cases.append(("torus (genus 1)", np.asarray(torus.vertices), np.asarray(torus.faces)))
        fertility = HERE.parent.parent / "shared" / "data" / "meshes" / "libigl" / "fertility.off"
        if fertility.exists():
            cases.append(("fertility.off (genus 4)", *_load(str(fertility))))
        else:
            print(f"{fertility} not found; scoring the torus only", file=sys.stderr)

    keys = ["cycle_rank", "genus", "leaves", "junctions", "inside", "median_centredness"]
    keys += ["reliability", "n_nodes", "n_edges", "seconds", "contract_seconds"]
    for label, v, f in cases:
        print(f"\n== {label}: {len(v)} vertices, {len(f)} faces")
        for name, runner in (("cgal", run_cgal), ("skeletor", run_skeletor)):
            row = _score(name, v, f, runner(v, f))
            if "skipped" in row:
                print(f"  {name:9s} skipped: {row['skipped']}")
                continue
            parts = []
            for key in keys:
                if key in row and row[key] is not None:
                    value = row[key]
                    parts.append(
                        f"{key}={value:.3g}" if isinstance(value, float) else f"{key}={value}"
                    )
            print(f"  {name:9s} " + " ".join(parts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
