"""JIT iterative Laplacian contraction (seed eq. 1–2; Au et al. 2008).

Each iteration solves, in least squares, ``[W_L L; W_H] V′ = [0; W_H V]`` through its normal
equations ``(Lᵀ W_L² L + W_H²) V′ = W_H² V`` with matrix-free preconditioned CG, warm-started at
``V``; ``L`` is the cotangent Laplacian of the *current* positions over fixed neighbourhoods.
Then ``W_L ← s_L W_L`` and ``W_H,i ← W_H,i⁰ √(A⁰ᵢ / Aᵢ)``. The outer loop is one ``lax.scan``
with a fixed maximum; iterations after the stop skip their solve (``lax.cond``), so reverse-mode
differentiation works through it and a stop after 4 of 8 iterations costs 4 solves, not 8.
The CG is preconditioned by ``P⁻²`` with ``P`` a second-order operator (see :func:`step`), each
``P⁻¹`` by aggregation multigrid (:mod:`jaxskel.multigrid`) or inner Jacobi-CG.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import constants as C
from . import laplacian as lap
from . import multigrid as mg
from .errors import ContractionWarning
from .solve import SolveInfo, fixed_pcg, spd_solve

#: Why a contraction stopped (``ContractionResult.reason``).
REASONS = ("running", "volume", "area", "max_iterations", "unstable", "stalled")
#: Values of ``ContractionParams.preconditioner``.
PRECONDITIONERS = ("auto", "multigrid", "jacobi")
#: ``preconditioner="auto"`` takes multigrid from this many graph vertices on, Jacobi below: on
#: small meshes the cycle's many small kernels cost more than the inner CG steps they replace.
MULTIGRID_MIN_VERTICES = 5000


def _static(default, **kw):
    return dataclasses.field(default=default, metadata={"static": True, **kw})


@dataclasses.dataclass(frozen=True)
class ContractionParams:
    """Parameters of the contraction. Floats are pytree leaves (differentiable); the rest is
    static (changing it recompiles).

    Attributes
    ----------
    wl0 : float
        Initial contraction weight, *relative*: ``W_L⁰ = wl0 / h²`` with ``h²`` the mean face
        area of the normalised mesh (RMS radius 1). Departs from Au et al.'s ``10⁻³√A``, which
        depends on the mesh's units; this form depends on neither units nor resolution, because
        the cotangent Laplacian of a tube of radius r scales like ``h²/r²``.
    wh0 : float
        Initial attraction weight ``W_H⁰`` (Au: 1).
    sl : float
        Growth factor of ``W_L`` per iteration (Au: 2).
    wh_exponent : float
        ``W_H,i = W_H⁰ (A⁰ᵢ/Aᵢ)^wh_exponent``. Au et al. use 1/2; with 1 the attraction grows
        as fast as a cross-section collapses, which stops the global shrinking (a torus loop or a
        long limb getting shorter) that 1/2 lets through once W_L is large.
    max_iterations : int
        Upper bound on outer iterations (static: the scan length).
    volume_ratio : float
        Stop when ``|volume| / |volume⁰|`` falls below this (closed meshes; seed criterion).
    area_ratio : float
        Stop when the total area ratio falls below this.
    sheet_area_ratio : float
        The volume criterion counts only once the area ratio is below this too: a shape can lose
        its volume by flattening into a sheet (a torus into an annulus) before it becomes a curve.
    stall_ratio : float
        Stop (reason "stalled") when, from the fourth iteration on, the area ratio is above this
        multiple of the previous one.
    wc : float
        Weight ``W_C`` of the SDF centring term (seed eq. 6–7), in units of ``W_H⁰``: each
        vertex is also pulled towards ``c_i = v_i − SDF_i/2 · n_i``, the point halfway through
        the model behind it, fixed before the first iteration. 0 (the default) turns it off and
        skips the SDF.
    sdf_weights : bool
        SDF-modulated attraction (seed eq. 9–10): after each update from the areas, ``W_H,i`` is
        divided by ``SDFnorm_i (1 − sdf_bias) + sdf_bias``, so thin parts (low SDF), contracted
        early, are held in place while thick parts go on contracting. Static.
    sdf_bias : float
        The bias of eq. 10 (seed: 0.01): thin parts get up to ``1/sdf_bias`` times the
        attraction.
    sdf_grouping : bool
        Local grouping distance in simplification (seed eq. 8): after the surgery, adjacent
        skeleton nodes closer than ``ggt · diag + gmt · SDF/2`` are merged, so parts that did
        not finish contracting (high SDF) collapse while thin details stay. Used by
        :func:`jaxskel.skeletonize`, not by the contraction itself. Static.
    ggt, gmt : float
        Global grouping tolerance (relative to the bounding-box diagonal) and SDF multiplier of
        eq. 8 (seed: 0.05 and 1.25). Static.
    cg_tol, cg_max_iterations : float, int
        Relative residual and iteration cap of each CG solve.
    preconditioner : str
        How the outer CG is preconditioned (see :func:`step`): ``"multigrid"``, each ``P⁻¹``
        ``multigrid_cycles`` aggregation multigrid cycles (:mod:`jaxskel.multigrid`, hierarchy
        built on the host once per call); ``"jacobi"``, each ``P⁻¹`` an inner Jacobi-CG of
        ``cg_inner_iterations`` steps; ``"auto"`` (default), multigrid from
        ``MULTIGRID_MIN_VERTICES`` graph vertices on, Jacobi below.
    cg_inner_iterations : int
        Steps of each inner Jacobi-CG solve (``preconditioner="jacobi"`` only).
    multigrid_cycles, multigrid_degree, multigrid_gamma : int
        Multigrid only: stationary cycles per ``P⁻¹``, Chebyshev smoothing steps, and coarse
        repetitions (1: V-cycle, 2: W-cycle); see :func:`jaxskel.multigrid.vcycle`.
    """

    wl0: float = 0.1
    wh0: float = 1.0
    sl: float = 2.0
    wh_exponent: float = 1.0
    wc: float = 0.0
    sdf_bias: float = 0.01
    sdf_weights: bool = _static(False)
    sdf_grouping: bool = _static(False)
    ggt: float = _static(0.05)
    gmt: float = _static(1.25)
    max_iterations: int = _static(8)
    volume_ratio: float = _static(1e-5)
    area_ratio: float = _static(2e-3)
    sheet_area_ratio: float = _static(1.0)
    stall_ratio: float = _static(1.0)
    cg_tol: float = _static(1e-6)
    cg_max_iterations: int = _static(200)
    cg_inner_iterations: int = _static(24)
    preconditioner: str = _static("auto")
    multigrid_cycles: int = _static(2)
    multigrid_degree: int = _static(3)
    multigrid_gamma: int = _static(2)

    def __post_init__(self):
        # Validate plain numbers only: JAX rebuilds the dataclass with tracers.
        for name in ("wl0", "wh0", "sl"):
            v = getattr(self, name)
            if isinstance(v, (int, float)) and not v > 0:
                raise ValueError(f"ContractionParams.{name} must be > 0, got {v}.")
        if isinstance(self.wc, (int, float)) and not self.wc >= 0:
            raise ValueError(f"ContractionParams.wc must be >= 0, got {self.wc}.")
        if isinstance(self.sdf_bias, (int, float)) and not 0 < self.sdf_bias <= 1:
            raise ValueError(f"ContractionParams.sdf_bias must lie in (0, 1], got "
                             f"{self.sdf_bias}.")
        if not (self.ggt >= 0 and self.gmt >= 0):
            raise ValueError(f"ContractionParams.ggt and gmt must be >= 0, got {self.ggt} and "
                             f"{self.gmt}.")
        if self.preconditioner not in PRECONDITIONERS:
            raise ValueError(f"ContractionParams.preconditioner must be one of {PRECONDITIONERS}, "
                             f"got {self.preconditioner!r}.")
        if self.max_iterations < 1:
            raise ValueError("ContractionParams.max_iterations must be >= 1.")

    def replace(self, **kw) -> ContractionParams:
        return dataclasses.replace(self, **kw)

    @property
    def centring(self) -> bool:
        """Whether the SDF centring term is on (``wc`` is not 0, or is traced)."""
        return isinstance(self.wc, jax.core.Tracer) or self.wc != 0

    @property
    def uses_sdf(self) -> bool:
        """Whether any of the three SDF extensions needs the shape diameter."""
        return self.centring or self.sdf_weights or self.sdf_grouping

    @classmethod
    def with_sdf(cls, centring: bool = True, weights: bool = True, grouping: bool = True,
                 **kw) -> ContractionParams:
        """Parameters with the chosen SDF extensions on (all three by default), the centring
        weight at ``constants.SDF_WC``; other fields as in ``kw``."""
        return cls(wc=C.SDF_WC if centring else 0.0, sdf_weights=weights,
                   sdf_grouping=grouping, **kw)

    def to_dict(self) -> dict:
        """Plain Python numbers (for JSON): floats for leaves, the static fields as they are."""
        return {f.name: getattr(self, f.name) if f.metadata.get("static")
                else float(getattr(self, f.name)) for f in dataclasses.fields(self)}


_FIELDS = dataclasses.fields(ContractionParams)
_LEAVES = tuple(f.name for f in _FIELDS if not f.metadata.get("static"))
_STATICS = tuple(f.name for f in _FIELDS if f.metadata.get("static"))

jax.tree_util.register_dataclass(ContractionParams, data_fields=list(_LEAVES),
                                 meta_fields=list(_STATICS))


class History(NamedTuple):
    """Per-iteration diagnostics, each ``(max_iterations,)``; rows after the stop repeat
    nothing and are masked by ``active``."""

    active: jax.Array
    area_ratio: jax.Array
    volume_ratio: jax.Array
    cg_iterations: jax.Array
    cg_residual: jax.Array


class ContractionResult(NamedTuple):
    """What :func:`contract` returns.

    positions : (n, 3) contracted positions in the *input's units*.
    iterations : () int, outer iterations done. reason : () int, index into ``REASONS``.
    history : History.
    normalised : (n, 3) the same positions in the graph's normalised frame.
    """

    positions: jax.Array
    iterations: jax.Array
    reason: jax.Array
    history: History
    normalised: jax.Array

    @property
    def reason_name(self) -> str:
        return REASONS[int(self.reason)]


def _volume(x, faces, face_mask):
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    return jnp.sum(jnp.where(face_mask, jnp.sum(a * jnp.cross(b, c), axis=1), 0.0)) / 6.0


def _bbox_diag(x, mask):
    big = 1e30
    lo = jnp.min(jnp.where(mask[:, None], x, big), axis=0)
    hi = jnp.max(jnp.where(mask[:, None], x, -big), axis=0)
    return jnp.sqrt(jnp.sum((hi - lo) ** 2))


def step(x, wl, wh, nb: lap.Neighbourhoods, p: ContractionParams, hierarchy=None, wc=None,
         centres=None):
    """One contraction solve (seed eq. 2, or eq. 6 with the centring term ``W_C (V′ − C)``).

    Parameters
    ----------
    x : (n, 3) float
        Current positions (normalised frame); also the warm start.
    wl, wh : (n,) float
        Contraction and attraction weights (``wl`` uniform over the real rows, 0 on padding).
    nb : Neighbourhoods
    p : ContractionParams
    hierarchy : multigrid.Hierarchy, optional
        Of ``nb``'s graph: the outer CG is then preconditioned by multigrid (unless
        ``p.preconditioner == "jacobi"``); without it, by inner Jacobi-CG.
    wc : (n,) float, optional
        Centring weights ``W_C``; with ``centres`` (n, 3), the targets ``C`` of eq. 6–7.

    Returns
    -------
    x′ : (n, 3) float
    info : SolveInfo
    """
    w = lap.cotangent_weights(x, nb)
    wl2, wh2 = wl * wl, wh * wh
    rhs = wh2[:, None] * x
    if wc is not None:
        wc2 = wc * wc
        rhs = rhs + wc2[:, None] * centres
        wh2 = wh2 + wc2
        # The diagonal of the normal equations is now W_H² + W_C²; the preconditioner below
        # uses its square root in place of W_H.
        wh = jnp.sqrt(wh2)

    def matvec(v):
        return lap.apply_transpose(w, nb, wl2[:, None] * lap.apply(w, nb, v)) + wh2[:, None] * v

    # Preconditioner: P⁻², P = W_H + W_L^½ (−L₊) W_L^½, with L₊ the Laplacian of the clamped
    # weights max(w, 0). For constant weights and L ⪯ 0, P² ⪰ A ⪰ P²/2 (2ab ≤ a² + b²), so the
    # outer CG sees a condition number near 2 instead of (W_L λ_max / W_H)². P is second order:
    # each P⁻¹ is a multigrid cycle (default) or an inner fixed-step Jacobi-CG.
    wp = jnp.maximum(w, 0.0)
    if p.preconditioner == "multigrid" and hierarchy is None:
        raise ValueError("contraction.step: the multigrid preconditioner needs a hierarchy "
                         "(multigrid.build_hierarchy of the neighbourhoods).")
    if hierarchy is not None and p.preconditioner != "jacobi":
        # W_L is uniform over the real rows (and 0 on padded ones, which have no slots), so
        # W_L^½ L₊ W_L^½ is the Laplacian of the weights W_L·w₊: P = diag(W_H) + Lap(W_L w₊).
        levels = mg.setup(hierarchy, wl[:, None] * wp, wh)

        def p_inv(r):
            return mg.apply_inverse(levels, r, p.multigrid_cycles, degree=p.multigrid_degree,
                                    gamma=p.multigrid_gamma)
    else:
        sq = jnp.sqrt(wl)

        def p_matvec(v):
            return wh[:, None] * v - sq[:, None] * lap.apply(wp, nb, sq[:, None] * v)

        p_inv_diag = 1.0 / (wh + wl * jnp.sum(wp, axis=1))

        def p_inv(r):
            return fixed_pcg(p_matvec, r, p_inv_diag, p.cg_inner_iterations)

    def precond(r):
        # P⁻¹ twice, as a loop: one copy of the inner solve to compile instead of two.
        return jax.lax.fori_loop(0, 2, lambda _, z: p_inv(z), r)

    return spd_solve(matvec, rhs, x, precond, tol=p.cg_tol, maxiter=p.cg_max_iterations)


def _contract(x0, nb: lap.Neighbourhoods, faces, face_mask, closed, p: ContractionParams,
              hierarchy=None, centres=None, sdf_scale=None):
    vmask = nb.vertex_mask
    area0 = lap.one_ring_areas(x0, nb)
    total0 = jnp.sum(area0)
    n_real = jnp.maximum(jnp.sum(vmask), 1)
    # Mean face area (each face is in three one-rings).
    h2 = total0 / (3.0 * n_real) * 1.5
    wl_init = p.wl0 / jnp.maximum(h2, C.TINY)
    wl = jnp.where(vmask, wl_init, 0.0)
    wh = jnp.full_like(area0, 1.0) * p.wh0
    vol0 = jnp.abs(_volume(x0, faces, face_mask))
    wc = None if centres is None else jnp.where(vmask, p.wc * p.wh0, 0.0)
    diag0 = _bbox_diag(x0, vmask)

    def body(carry, _):
        x, wl, wh, done, reason, it, prev_ratio = carry
        # Iterations after the stop are skipped, not computed and masked: the scan's length is
        # the static maximum, and a solve costs as much as any other once the shape has stopped.
        x_new, info = jax.lax.cond(
            done, lambda: (x, SolveInfo(jnp.int32(0), jnp.zeros((), x.dtype))),
            lambda: step(x, wl, wh, nb, p, hierarchy,
                         None if wc is None else wc * (wl / wl_init), centres))
        area = lap.one_ring_areas(x_new, nb)
        ratio = jnp.sum(area) / total0
        vratio = jnp.where(closed, jnp.abs(_volume(x_new, faces, face_mask)) / vol0, 1.0)
        finite = jnp.all(jnp.isfinite(x_new))
        grew = _bbox_diag(jnp.where(finite, x_new, x), vmask) > 1.05 * diag0
        unstable = ~finite | grew
        x_next = jnp.where(done | unstable, x, x_new)
        new_reason = jnp.select(
            [unstable, (vratio < p.volume_ratio) & (ratio < p.sheet_area_ratio),
             ratio < p.area_ratio,
             (ratio > p.stall_ratio * prev_ratio) & (it >= 3)],
            [4, 1, 2, 5], 0)
        stop_now = ~done & (new_reason > 0)
        reason = jnp.where(stop_now, new_reason, reason)
        active = ~done
        it = it + jnp.where(active & ~unstable, 1, 0)
        # Weight updates: W_L ← s_L·W_L (capped), W_H,i ← W_H⁰·√(A⁰/A) (capped).
        wl_next = jnp.where(done, wl, jnp.minimum(wl * p.sl, wl_init * C.WL_CAP_FACTOR))
        area_safe = jnp.maximum(area, area0 / C.WH_CAP**2 + C.TINY)
        growth = (jnp.where(vmask, area0, 1.0) / area_safe) ** p.wh_exponent
        # A point with no triangle around it (a degenerate cloud neighbourhood) has no area to
        # follow: it keeps W_H⁰.
        growth = jnp.where(area0 > C.TINY, growth, 1.0)
        if sdf_scale is not None:
            # Seed eq. 10: W_H,i / (SDFnorm_i (1 − bias) + bias); sdf_scale holds SDFnorm_i.
            growth = growth / (sdf_scale * (1.0 - p.sdf_bias) + p.sdf_bias)
        wh_new = jnp.minimum(p.wh0 * growth, C.WH_CAP)
        wh_next = jnp.where(done, wh, jnp.where(vmask, wh_new, p.wh0))
        done = done | stop_now
        out = History(active, jnp.where(active, ratio, jnp.nan * 0), jnp.where(active, vratio, 0.0),
                      jnp.where(active, info.iterations, 0), jnp.where(active, info.residual, 0.0))
        prev = jnp.where(active, ratio, prev_ratio)
        return (x_next, wl_next, wh_next, done, reason, it, prev), out

    carry0 = (x0, wl, wh, jnp.bool_(False), jnp.int32(0), jnp.int32(0), jnp.asarray(1.0, x0.dtype))
    (x, _, _, _, reason, it, _), hist = jax.lax.scan(body, carry0, None, length=p.max_iterations)
    reason = jnp.where(reason == 0, 3, reason)
    return x, it, reason, hist


_contract_jit = jax.jit(_contract)


def sdf_norm(sdf: np.ndarray) -> np.ndarray:
    """SDF normalised to [0, 1] (seed eq. 9), (n,) → (n,).

    Departs from the seed's ``(SDF − min) / (max − min)``: the range is that of the 1st to 99th
    percentile and values outside it are clipped, so that a few rays escaping through a gap (or
    a vertex in a crease) do not squeeze every other value towards 0. A shape of uniform
    thickness (range below 10⁻⁶ of the largest value) gets 1 everywhere: eq. 10 then leaves
    ``W_H`` as it is.
    """
    sdf = np.asarray(sdf, dtype=np.float64)
    lo, hi = np.percentile(sdf, [1.0, 99.0])
    if not hi - lo > 1e-6 * max(abs(hi), C.TINY):
        return np.ones_like(sdf)
    return np.clip((sdf - lo) / (hi - lo), 0.0, 1.0)


def size_bucket(n: int) -> int:
    """Round ``n`` up to a size bucket (steps of 1/8 of a power of two) to limit recompilation."""
    if n <= 256:
        return 256
    p = 1 << (int(n - 1).bit_length() - 3)
    return ((n + p - 1) // p) * p


def _kernel_inputs(graph, p: ContractionParams, pad: bool):
    """Host: the padded neighbourhoods, multigrid hierarchy (or None), faces, face mask,
    closedness and padded size that the kernels take for ``graph``."""
    n = graph.n
    n_pad = size_bucket(n) if pad else n
    r_pad = max(4, -(-graph.ring.shape[1] // 4) * 4) if pad else graph.ring.shape[1]
    nb = lap.from_graph(graph, n_pad, r_pad)
    pre = p.preconditioner
    if pre == "auto":
        pre = "multigrid" if n >= MULTIGRID_MIN_VERTICES else "jacobi"
    hierarchy = (mg.build_hierarchy(np.asarray(nb.ring), np.asarray(nb.ring_mask),
                                    bucket=size_bucket if pad else None)
                 if pre == "multigrid" else None)
    f = graph.faces
    f_pad = size_bucket(len(f)) if pad else len(f)
    faces = np.zeros((f_pad, 3), np.int32)
    faces[: len(f)] = f
    face_mask = np.zeros(f_pad, bool)
    face_mask[: len(f)] = True
    closed = bool(graph.report.get("closed", False))
    return nb, hierarchy, jnp.asarray(faces), jnp.asarray(face_mask), jnp.bool_(closed), n_pad


def contract(graph, params: ContractionParams | None = None, *, positions=None, centres=None,
             sdf=None, jit: bool = True, pad: bool = True) -> ContractionResult:
    """Contract a mesh graph towards its curve skeleton.

    Parameters
    ----------
    graph : MeshGraph
        From :func:`jaxskel.load`.
    params : ContractionParams, optional
    positions : (n, 3) array, optional
        Start positions in the graph's *normalised* frame (default ``graph.positions``); a JAX
        array here is differentiable.
    centres : (n, 3) array, optional
        Targets ``C`` of the centring term in the normalised frame, used when ``params.wc`` is
        not 0; by default ``v − SDF/2 · n``.
    sdf : (n,) array, optional
        Shape diameter per graph vertex in the input's units, for the centring term and the SDF
        weights; by default :func:`jaxskel.sdf.graph_sdf` when either is on.
    jit : bool
        Run compiled (default) or op by op (for debugging; same result).
    pad : bool
        Pad ``n`` to a size bucket so that similar meshes share one compilation.

    Returns
    -------
    ContractionResult

    Warns
    -----
    ContractionWarning
        When the shape did not collapse (for instance a flat open sheet); the positions are the
        last finite iterate.

    Examples
    --------
    >>> import jaxskel
    >>> g = jaxskel.load(jaxskel.shapes.cylinder())
    >>> r = jaxskel.contract(g)
    >>> r.positions.shape == g.vertices.shape
    True
    """
    p = ContractionParams() if params is None else params
    n = graph.n
    nb, hierarchy, faces, face_mask, closed, n_pad = _kernel_inputs(graph, p, pad)
    x = graph.positions if positions is None else positions
    x = jnp.zeros((n_pad, 3), dtype=jnp.asarray(x).dtype).at[:n].set(x)
    c_pad = s_pad = None
    if sdf is None and (p.sdf_weights or (p.centring and centres is None)):
        from .sdf import graph_sdf

        sdf = graph_sdf(graph)
    if p.centring:
        if centres is None:
            centres = graph.positions + (0.5 * np.asarray(sdf) / graph.scale)[:, None] * \
                graph.inward_normals()
        c_pad = jnp.zeros((n_pad, 3), dtype=x.dtype).at[:n].set(centres)
    if p.sdf_weights:
        s_pad = jnp.ones(n_pad, dtype=x.dtype).at[:n].set(sdf_norm(np.asarray(sdf)))
    fn = _contract_jit if jit else _contract
    if not jit:
        with jax.disable_jit():
            xs, it, reason, hist = fn(x, nb, faces, face_mask, closed, p, hierarchy, c_pad,
                                      s_pad)
    else:
        xs, it, reason, hist = fn(x, nb, faces, face_mask, closed, p, hierarchy, c_pad, s_pad)
    xs = xs[:n]
    result = ContractionResult(xs * graph.scale + jnp.asarray(graph.center), it, reason, hist, xs)
    sv = np.linalg.svd(graph.positions - graph.positions.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-6 * sv[0]:
        warnings.warn(
            "jaxskel.contract: the input is flat (all vertices lie in one plane), so it has no "
            "volume to contract; it shrinks within its plane instead, and the result is a "
            "curve inside the sheet rather than a curve skeleton of a solid.",
            ContractionWarning, stacklevel=2)
    elif not p.centring and \
            not any(isinstance(a, jax.core.Tracer) for a in (reason, hist.area_ratio, xs)) and \
            REASONS[int(reason)] in ("stalled", "unstable", "max_iterations"):
        # (With the centring term a wall contracts into a sheet, which keeps its area.)
        ratio = np.asarray(hist.area_ratio)[np.asarray(hist.active)]
        last = float(ratio[-1]) if len(ratio) else 1.0
        if last > 0.3:
            warnings.warn(
                f"jaxskel.contract: the shape did not collapse (stopped: {REASONS[int(reason)]}, "
                f"area ratio {last:.3g} after {int(it)} iterations); the result is the last finite "
                "iterate, partly contracted. Raise ContractionParams.max_iterations or wl0 to "
                "contract further.", ContractionWarning, stacklevel=2)
    return result


_contract_batch_jit = jax.jit(jax.vmap(_contract, in_axes=(0,) + (None,) * 8))


def contract_batch(graph, positions, params: ContractionParams | None = None, *,
                   pad: bool = True) -> ContractionResult:
    """Contract several poses of one mesh in one vmapped, compiled computation.

    Poses of one figure share its connectivity, so they share the fixed neighbourhoods (and the
    multigrid hierarchy) of ``graph``; only the positions differ. Each pose is normalised by
    the graph's centre and scale (the contraction does not depend on translation).

    Parameters
    ----------
    graph : MeshGraph
        Of one pose (the rest pose), loaded at full resolution.
    positions : (B, N, 3) array
        The input vertices of each pose, in the input's units and order (N = the number of
        input vertices of ``graph``).
    params : ContractionParams, optional
        Without the SDF terms (their targets depend on each pose's own shape diameter).

    Returns
    -------
    ContractionResult
        Every field with a leading batch axis B: ``positions (B, n, 3)`` over the graph's
        vertices, ``iterations (B,)``, ``reason (B,)``, history rows ``(B, max_iterations)``.
        Equal to a loop of :func:`contract` over the poses to within floating-point rounding.
    """
    from .errors import InputError

    p = ContractionParams() if params is None else params
    if p.centring or p.sdf_weights:
        raise InputError("contract_batch: the SDF terms need each pose's own shape diameter; "
                         "contract the poses one by one with jaxskel.contract, or turn wc and "
                         "sdf_weights off.")
    if graph.report.get("cloud"):
        raise InputError("contract_batch takes a mesh in several poses; point-cloud scans do not "
                         "share their points, so contract them one by one with jaxskel.contract.")
    if "decimated_from" in graph.report:
        raise InputError("contract_batch: the graph was decimated, so its vertices are not the "
                         "input's; load it with max_vertices=None, or contract the poses one by "
                         "one.")
    pos = np.asarray(positions, dtype=np.float64)
    n_in = len(graph.input_vertices)
    if pos.ndim != 3 or pos.shape[1:] != (n_in, 3):
        raise InputError(f"contract_batch: positions must have shape (B, {n_in}, 3), one row per "
                         f"input vertex of each pose; got {pos.shape}.")
    if not np.isfinite(pos).all():
        raise InputError("contract_batch: positions contain NaN or inf.")
    n = graph.n
    rep = np.empty(n, dtype=np.int64)
    rep[graph.vertex_of_input[::-1]] = np.arange(n_in)[::-1]  # first input vertex of each
    x = (pos[:, rep] - graph.center) / graph.scale
    nb, hierarchy, faces, face_mask, closed, n_pad = _kernel_inputs(graph, p, pad)
    xb = jnp.zeros((len(x), n_pad, 3)).at[:, :n].set(x)
    xs, it, reason, hist = _contract_batch_jit(xb, nb, faces, face_mask, closed, p, hierarchy,
                                               None, None)
    xs = xs[:, :n]
    return ContractionResult(xs * graph.scale + jnp.asarray(graph.center), it, reason, hist, xs)
