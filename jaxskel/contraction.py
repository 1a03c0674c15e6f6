"""JIT iterative Laplacian contraction (seed eq. 1–2; Au et al. 2008).

Each iteration solves, in least squares, ``[W_L L; W_H] V′ = [0; W_H V]`` through its normal
equations ``(Lᵀ W_L² L + W_H²) V′ = W_H² V`` with matrix-free preconditioned CG, warm-started at
``V``; ``L`` is the cotangent Laplacian of the *current* positions over fixed neighbourhoods.
Then ``W_L ← s_L W_L`` and ``W_H,i ← W_H,i⁰ √(A⁰ᵢ / Aᵢ)``. The outer loop is one ``lax.scan``
with a fixed maximum; iterations after the stop skip their solve (``lax.cond``), so reverse-mode
differentiation works through it and a stop after 4 of 8 iterations costs 4 solves, not 8. One
scan is a batch of one: a batch of scans (:func:`contract_batch`) runs the same loop with its
solves vmapped, skipped once every scan has stopped.
The CG is preconditioned by ``P⁻²`` with ``P`` a second-order operator (see :func:`step`), each
``P⁻¹`` by aggregation multigrid (:mod:`jaxskel.multigrid`) or inner Jacobi-CG.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import constants as C
from . import kernel_cache
from . import laplacian as lap
from . import multigrid as mg
from .errors import ContractionWarning
from .solve import SolveInfo, fixed_pcg, spd_solve

#: Why a contraction stopped (``ContractionResult.reason``).
REASONS = ("running", "volume", "area", "max_iterations", "unstable", "stalled", "slow")
#: Values of ``ContractionParams.preconditioner``.
PRECONDITIONERS = ("auto", "multigrid", "jacobi")
#: Values of ``ContractionParams.dtype``.
DTYPES = ("float32", "float64")
#: ``preconditioner="auto"`` takes multigrid from this many graph vertices on, Jacobi below: on
#: small meshes the cycle's many small kernels cost more than the inner CG steps they replace.
#: (Closed meshes of 3k-5k vertices, warm contraction: multigrid 20.0 s in all against 23.1 s,
#: faster on 9 of 13; 3.6× slower on the anisotropic ``trimesh/torus.STL``.)
MULTIGRID_MIN_VERTICES = 3000
#: From this many graph vertices on, the hierarchy's finest level has a smoothed prolongator
#: (:func:`jaxskel.multigrid.build_hierarchy`, ``smooth``): fewer CG iterations at a higher
#: cost per cycle, a gain that grows with the mesh. Contraction alone, warm, both hierarchies in
#: turn in one process: camel ×4 (20k vertices) 2.77 → 2.12 s (CG 170 → 97), ×16 (80k) 36.0 →
#: 19.3 s (436 → 185), camel ×4 decimated to 15k 3.01 → 2.66 s; the quadruped r88 at 23k
#: 1.58 / 1.61 s (61 → 39); at 5k-10k vertices even or slower (r44 +11%, r88 at 10k +8%, camel
#: ×4 at 10k −9%), where the default resolution cap contracts.
MULTIGRID_SMOOTH_MIN_VERTICES = 15000


def _static(default, **kw):
    return dataclasses.field(default=default, metadata={"static": True, **kw})


@dataclasses.dataclass(frozen=True)
class ContractionParams:
    """Parameters of the contraction. Floats are pytree leaves (differentiable); the rest is
    static (changing it recompiles).

    Attributes
    ----------
    wl0 : float
        Initial contraction weight, *relative*: ``W_L⁰ = wl0 ρ² / h²`` with ``h²`` the mean face
        area and ``ρ² = A / 4π`` the squared radius of the sphere of the model's total area
        ``A``. Departs from Au et al.'s ``10⁻³√A``, which depends on the mesh's units; this form
        depends on neither units nor resolution, because the cotangent Laplacian of a tube of
        radius r scales like ``h²/r²``, nor on the pose of an articulated figure, whose area
        stays while its extent changes. (Until this form, ρ was the RMS radius of the vertices;
        ``A / 4π`` is 0.8 of its square on the median benchmark model, hence the default 0.125,
        the old 0.1 over 0.8.)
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
        Stop (reason "stalled") when the area ratio of an iteration is above this multiple of
        the previous one; that iteration is discarded (its iterate is not kept, its History row
        not active), so the area ratio falls at every kept iteration.
    slow_ratio, slow_below : float
        Stop (reason "slow", keeping the iterate) when the area ratio, already below
        ``slow_below``, fell by less than ``1 − slow_ratio`` of itself in the last iteration: a
        shape that has contracted creeps on by a few percent an iteration (a camel at 0.1:
        4-8% an iteration for eight more iterations) while each solve gets dearer. (0.9 stopped
        a noisy scan of the Y one iteration early, 0.0327 against 0.0316, with its skeleton
        0.81 inside the figure against 0.994.)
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
        Multigrid only: cycles per ``P⁻¹``, Chebyshev smoothing steps, and coarse
        repetitions (1: V-cycle, 2: W-cycle); see :func:`jaxskel.multigrid.vcycle`.
    multigrid_low : float
        Multigrid only: the cycles of each ``P⁻¹`` are accelerated by the Chebyshev polynomial
        of ``[multigrid_low, alpha]`` (:func:`jaxskel.multigrid.apply_inverse`); 0 repeats them
        as a stationary iteration. Static.
    dtype : str
        Floating-point type of the kernel: ``"float32"`` (default: half the memory traffic of
        every gather; 5-12% faster warm on a 2-core CPU, where the number of gathers rather
        than their width sets the time) or ``"float64"``. The host-side set-up
        (neighbourhoods, SDF, surgery) is float64 either way, and so are the returned
        positions. The two agree on the skeleton-quality figures (docs/benchmarks.md); gradients for
        ``jax.test_util.check_grads`` want ``"float64"``.
    """

    wl0: float = 0.125
    wh0: float = 1.0
    sl: float = 2.0
    wh_exponent: float = 1.0
    wc: float = 0.0
    sdf_bias: float = 0.01
    sdf_weights: bool = _static(False)
    sdf_grouping: bool = _static(False)
    ggt: float = _static(0.05)
    gmt: float = _static(1.25)
    max_iterations: int = _static(16)
    volume_ratio: float = _static(1e-5)
    area_ratio: float = _static(2e-3)
    sheet_area_ratio: float = _static(1.0)
    stall_ratio: float = _static(1.0)
    slow_ratio: float = _static(0.95)
    slow_below: float = _static(0.1)
    cg_tol: float = _static(1e-5)
    cg_max_iterations: int = _static(200)
    cg_inner_iterations: int = _static(24)
    preconditioner: str = _static("auto")
    multigrid_cycles: int = _static(2)
    multigrid_degree: int = _static(3)
    multigrid_gamma: int = _static(2)
    multigrid_low: float = _static(mg.CHEBYSHEV_LOW)
    dtype: str = _static("float32")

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
        if self.dtype not in DTYPES:
            raise ValueError(f"ContractionParams.dtype must be one of {DTYPES}, got "
                             f"{self.dtype!r}.")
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
        weight at ``constants.SDF_WC`` and at most ``constants.SDF_MAX_ITERATIONS``
        iterations; other fields as in ``kw``."""
        kw = {"max_iterations": C.SDF_MAX_ITERATIONS, **kw}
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


jax.export.register_namedtuple_serialization(History, serialized_name="jaxskel.History")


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


def _volume(x, faces):
    # (Padding faces are (0, 0, 0): a · (a × a) = 0.)
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    return jnp.sum(a * jnp.cross(b, c)) / 6.0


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

    lt = lap.transpose_table(w, nb)

    def matvec(v):
        return lap.apply_transpose(w, nb, wl2[:, None] * lap.apply(w, nb, v), lt) + \
            wh2[:, None] * v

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
            return mg.apply_inverse(levels, r, p.multigrid_cycles, low=p.multigrid_low or None,
                                    degree=p.multigrid_degree, gamma=p.multigrid_gamma)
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


class _Frame(NamedTuple):
    """Per-scan constants of a contraction, fixed by its start positions."""

    area0: jax.Array      # (n,) one-ring areas A⁰
    total0: jax.Array     # () total of A⁰
    wl_init: jax.Array    # () W_L⁰ (absolute)
    vol0: jax.Array       # () |volume⁰|
    diag0: jax.Array      # () bounding-box diagonal


class _State(NamedTuple):
    """Per-scan carry of the outer loop."""

    x: jax.Array          # (n, 3)
    wl: jax.Array         # (n,)
    wh: jax.Array         # (n,)
    done: jax.Array       # () bool
    reason: jax.Array     # () int32, index into REASONS (0 while running)
    it: jax.Array         # () int32
    prev_ratio: jax.Array  # () area ratio of the last iteration done


def _start(x0, nb: lap.Neighbourhoods, p: ContractionParams):
    """One scan's constants and initial state."""
    vmask = nb.vertex_mask
    area0 = lap.one_ring_areas(x0, nb)
    total0 = jnp.sum(area0)
    n_real = jnp.maximum(jnp.sum(vmask), 1)
    # Mean face area h² (each face is in three one-rings, and F ≈ 2n), and the squared radius
    # ρ² of the sphere of the same total area: W_L⁰ = wl0 ρ² / h² is dimensionless (the
    # cotangent weights are, and L x and x' − x are both lengths), so the contraction is the
    # same for any scale of x0, and it does not move with the pose (the area of an articulated
    # figure barely changes as it bends; its RMS radius, the old unit of ρ, does).
    h2 = total0 / (3.0 * n_real) * 1.5
    rho2 = total0 / (3.0 * 4.0 * jnp.pi)
    wl_init = p.wl0 * rho2 / jnp.maximum(h2, C.TINY)
    frame = _Frame(area0, total0, wl_init, jnp.abs(_volume(x0, nb.faces)),
                   _bbox_diag(x0, vmask))
    state = _State(x0, jnp.where(vmask, wl_init, 0.0), jnp.full_like(area0, 1.0) * p.wh0,
                   jnp.bool_(False), jnp.int32(0), jnp.int32(0), jnp.asarray(1.0, x0.dtype))
    return frame, state


def _centring_weights(s: _State, f: _Frame, nb: lap.Neighbourhoods, p: ContractionParams):
    """``W_C`` of eq. 6, grown with ``W_L`` so that the centring keeps its share."""
    return jnp.where(nb.vertex_mask, p.wc * p.wh0, 0.0) * (s.wl / f.wl_init)


def _advance(s: _State, f: _Frame, x_new, info: SolveInfo, nb: lap.Neighbourhoods, closed,
             p: ContractionParams, sdf_scale=None):
    """After a solve: the stopping tests and the weight updates of one scan.

    Returns the next state and this iteration's ``History`` row. A scan that had already
    stopped keeps its state; so does one whose solve went unstable (the last finite iterate).
    """
    vmask = nb.vertex_mask
    done = s.done
    area = lap.one_ring_areas(x_new, nb)
    ratio = jnp.sum(area) / f.total0
    vratio = jnp.where(closed, jnp.abs(_volume(x_new, nb.faces)) / f.vol0, 1.0)
    finite = jnp.all(jnp.isfinite(x_new))
    grew = _bbox_diag(jnp.where(finite, x_new, s.x), vmask) > 1.05 * f.diag0
    unstable = ~finite | grew
    # An iterate whose area is above the last one's is not kept (nor counted): the contraction
    # stops on the smallest area it reached, and the area ratio falls at every kept iteration.
    # Departure: Au et al. iterate a fixed schedule; here a rise means the attraction has
    # caught up with the contraction (a part that flattened into a sheet, whose rim W_H now
    # holds), and further iterations pull the limbs into the sheet as it shrinks.
    stall = ~unstable & (ratio > p.stall_ratio * s.prev_ratio) & (s.it >= 1)
    x_next = jnp.where(done | unstable | stall, s.x, x_new)
    slow = (ratio < p.slow_below) & (ratio > p.slow_ratio * s.prev_ratio) & (s.it >= 1)
    new_reason = jnp.select(
        [unstable, stall, (vratio < p.volume_ratio) & (ratio < p.sheet_area_ratio),
         ratio < p.area_ratio, slow],
        [4, 5, 1, 2, 6], 0)
    stop_now = ~done & (new_reason > 0)
    reason = jnp.where(stop_now, new_reason, s.reason)
    active = ~done
    it = s.it + jnp.where(active & ~unstable & ~stall, 1, 0)
    # Weight updates: W_L ← s_L·W_L (capped), W_H,i ← W_H⁰·√(A⁰/A) (capped).
    wl_next = jnp.where(done, s.wl, jnp.minimum(s.wl * p.sl, f.wl_init * C.WL_CAP_FACTOR))
    area_safe = jnp.maximum(area, f.area0 / C.WH_CAP**2 + C.TINY)
    growth = (jnp.where(vmask, f.area0, 1.0) / area_safe) ** p.wh_exponent
    # A point with no triangle around it (a degenerate cloud neighbourhood) has no area to
    # follow: it keeps W_H⁰.
    growth = jnp.where(f.area0 > C.TINY, growth, 1.0)
    if sdf_scale is not None:
        # Seed eq. 10: W_H,i / (SDFnorm_i (1 − bias) + bias); sdf_scale holds SDFnorm_i.
        growth = growth / (sdf_scale * (1.0 - p.sdf_bias) + p.sdf_bias)
    wh_new = jnp.minimum(p.wh0 * growth, C.WH_CAP)
    wh_next = jnp.where(done, s.wh, jnp.where(vmask, wh_new, p.wh0))
    kept = active & ~stall
    row = History(kept, jnp.where(kept, ratio, jnp.nan * 0), jnp.where(kept, vratio, 0.0),
                  jnp.where(kept, info.iterations, 0), jnp.where(kept, info.residual, 0.0))
    prev = jnp.where(kept, ratio, s.prev_ratio)
    return _State(x_next, wl_next, wh_next, done | stop_now, reason, it, prev), row


def _contract(x0, nb: lap.Neighbourhoods, closed, p: ContractionParams,
              hierarchy=None, centres=None, sdf_scale=None, scans_own_graph: bool = False,
              chunk: int | None = None):
    """The contraction of a batch of scans; with ``chunk``, the batch (a multiple of it) runs
    as a ``lax.map`` over chunks of ``chunk`` scans, each chunk one vmapped
    :func:`_contract_vmapped`."""
    b = x0.shape[0]
    if chunk is None or chunk >= b:
        return _contract_vmapped(x0, nb, closed, p, hierarchy, centres, sdf_scale,
                                 scans_own_graph)
    if b % chunk:
        raise ValueError(f"contraction: a batch of {b} does not split into chunks of {chunk}.")
    graph = (nb, closed)
    per_scan = (x0, centres, sdf_scale) + (graph if scans_own_graph else ())

    def one(args):
        x, c, s, *own = args
        g = own if scans_own_graph else graph
        return _contract_vmapped(x, *g, p, hierarchy, c, s, scans_own_graph)

    out = jax.lax.map(one, jax.tree_util.tree_map(
        lambda a: a.reshape((b // chunk, chunk) + a.shape[1:]), per_scan))
    return jax.tree_util.tree_map(lambda a: a.reshape((b,) + a.shape[2:]), out)


def _contract_vmapped(x0, nb: lap.Neighbourhoods, closed, p: ContractionParams,
                      hierarchy=None, centres=None, sdf_scale=None,
                      scans_own_graph: bool = False):
    """The contraction of a batch of scans, compiled as one computation.

    ``x0`` (B, n, 3), ``centres`` (B, n, 3) and ``sdf_scale`` (B, n) carry one row per scan;
    ``nb``, ``closed`` and ``hierarchy`` are shared by the scans (poses
    of one mesh) or, with ``scans_own_graph``, stacked with a leading B axis as well (padded
    point clouds). One scan is a batch of one.

    The outer loop is a ``lax.scan`` of ``max_iterations`` steps. Each step solves every scan
    (``jax.vmap`` of :func:`step`) under one ``lax.cond`` that skips the solve once *all* scans
    have stopped: the test is outside the vmap, so it stays a branch and is not turned into a
    select that would run every solve. A scan that stops earlier than the others is solved on
    and masked (its state is kept).
    """
    g = 0 if scans_own_graph else None
    shared = (g, g)
    vmap = jax.vmap if x0.shape[0] > 1 or scans_own_graph else _as_batch_of_one
    frame, state = vmap(_start, in_axes=(0, g, None))(x0, nb, p)

    def solve_one(s, f, nb, hierarchy, centres):
        wc = None if centres is None else _centring_weights(s, f, nb, p)
        return step(s.x, s.wl, s.wh, nb, p, hierarchy, wc, centres)

    def body(s, _):
        skipped = (s.x, SolveInfo(jnp.zeros(s.it.shape, jnp.int32),
                                  jnp.zeros(s.it.shape, s.x.dtype)))
        x_new, info = jax.lax.cond(
            jnp.all(s.done), lambda: skipped,
            lambda: vmap(solve_one, in_axes=(0, 0, g, g, 0))(s, frame, nb, hierarchy, centres))
        return vmap(_advance, in_axes=(0, 0, 0, 0) + shared + (None, 0))(
            s, frame, x_new, info, nb, closed, p, sdf_scale)

    s, hist = jax.lax.scan(body, state, None, length=p.max_iterations)
    reason = jnp.where(s.reason == 0, 3, s.reason)
    # History rows come out as (max_iterations, B); the result is per scan.
    return s.x, s.it, reason, jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), hist)


_contract_jit = kernel_cache.traced(_contract, static_argnames=("scans_own_graph", "chunk"))


def _as_batch_of_one(fn, in_axes):
    """``jax.vmap(fn, in_axes)`` for a batch of one: the mapped arguments lose their leading
    axis of length 1, the outputs gain it. The same computation as the vmap, but traced without
    the batching interpreter, which took more than half of the time to trace a single
    contraction (the part of a first call that no compilation cache can skip)."""

    def mapped(*args):
        args = [a if axis is None else jax.tree_util.tree_map(lambda x: x[0], a)
                for a, axis in zip(args, in_axes, strict=True)]
        return jax.tree_util.tree_map(lambda x: x[None], fn(*args))

    return mapped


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


def _kernel_inputs(graphs, p: ContractionParams, pad: bool):
    # Host set-up: concrete arrays even when the caller is being traced (jax.jit of a loss over
    # contractions), so that the multigrid hierarchy can be built from them in numpy.
    with jax.ensure_compile_time_eval():
        nb, *rest = _kernel_arrays(graphs, p, pad)
        return (_as_kernel_dtype(nb, p), *rest)


def _as_kernel_dtype(tree, p: ContractionParams):
    """The floating arrays of a pytree in the kernel's type ``p.dtype`` (others unchanged).
    A cast, so gradients flow through it; host (numpy) arrays are cast on the host."""
    dtype = jnp.dtype(p.dtype)

    def cast(a):
        if not jnp.issubdtype(jnp.result_type(a), jnp.floating):
            return a
        return a.astype(dtype) if isinstance(a, jax.Array) else np.asarray(a, dtype)

    return jax.tree_util.tree_map(cast, tree)


def _kernel_arrays(graphs, p: ContractionParams, pad: bool):
    """Host: what the kernel takes for ``graphs`` besides the positions.

    One graph gives its padded neighbourhoods (with its faces), multigrid hierarchy (or None)
    and closedness; several graphs (scans with their own neighbourhoods) give the same arrays
    padded to common sizes and stacked with a leading axis, and no hierarchy (their levels
    differ: each scan's CG is then preconditioned by inner Jacobi-CG). Also returns the padded
    vertex count.
    """
    n = max(g.n for g in graphs)
    n_pad = size_bucket(n) if pad else n
    r = max(g.ring.shape[1] for g in graphs)
    r_pad = max(4, -(-r // 4) * 4) if pad else r
    o = max(g.corner.shape[2] for g in graphs)
    o_pad = (o if o <= 2 else -(-o // 4) * 4) if pad else o  # manifold meshes: 2; clouds: 4, 8
    nf = max(len(g.faces) for g in graphs)
    f_pad = size_bucket(nf) if pad else nf
    arrays = []
    for graph in graphs:
        nb = lap.from_graph(graph, n_pad, r_pad, o_pad, f_pad)
        closed = bool(graph.report.get("closed", False))
        arrays.append((nb, np.bool_(closed)))
    pre = p.preconditioner
    if pre == "auto":
        pre = "multigrid" if n >= MULTIGRID_MIN_VERTICES and len(graphs) == 1 else "jacobi"
    if len(graphs) > 1:
        if pre == "multigrid":
            raise ValueError("contract_batch: scans with their own neighbourhoods have no shared "
                             "multigrid hierarchy; use preconditioner 'auto' or 'jacobi'.")
        nb, closed = jax.tree_util.tree_map(lambda *a: np.stack(a), *arrays)
        return nb, None, closed, n_pad
    nb, closed = arrays[0]
    hierarchy = (mg.build_hierarchy(np.asarray(nb.ring), np.asarray(nb.ring_mask),
                                    bucket=size_bucket if pad else None,
                                    smooth=n >= MULTIGRID_SMOOTH_MIN_VERTICES)
                 if pre == "multigrid" else None)
    return nb, hierarchy, closed, n_pad


def medial_targets(graph, sdf) -> np.ndarray:
    """Host: the centring targets ``C = v − SDF/2 · n`` of seed eq. 7 (n, 3), in the graph's
    normalised frame, for a shape diameter ``sdf`` (n,) in the input's units."""
    return graph.positions + (0.5 * np.asarray(sdf) / graph.scale)[:, None] * \
        graph.inward_normals()


def _scan_inputs(graph, p: ContractionParams, n_pad: int, positions=None, centres=None,
                 sdf=None):
    """Host: one scan's padded start positions (n_pad, 3), centring targets (n_pad, 3) or None
    and SDF scale (n_pad,) or None, in the kernel's frame: the graph's normalised frame turned
    onto its principal axes (``@ graph.axes``; results turn back with ``@ axes.T``).

    Departure from the paper, which works in the input's axes: CG stopped at a tolerance on
    each coordinate column is not rotation-equivariant, and the surgery magnifies its
    differences: a rigid motion of the quadruped changed its
    skeleton's node count (99 against 101) and moved a node by 5% of the diagonal. In the
    principal frame the kernel sees the same numbers for every placement, up to the last bits
    of the turn, which :func:`jaxskel.meshgraph.canonical` removes for
    :func:`jaxskel.skeletonize`."""
    axes = graph.axes
    x = _pad_rows(_array(graph.positions if positions is None else positions) @ axes, n_pad, 0.0)
    c_pad = s_pad = None
    if sdf is None and (p.sdf_weights or (p.centring and centres is None)):
        from .sdf import graph_sdf

        sdf = graph_sdf(graph)
    if p.centring:
        if centres is None:
            centres = medial_targets(graph, sdf)
        c_pad = _pad_rows(_array(centres) @ axes, n_pad, 0.0)
    if p.sdf_weights:
        s_pad = _pad_rows(sdf_norm(np.asarray(sdf)), n_pad, 1.0)
    # Turned in float64, then cast: the rotation loses nothing to the kernel's type.
    return (*_as_kernel_dtype((x, c_pad, s_pad), p), axes)


def _array(a):
    """A JAX array as it is (it may be a tracer), anything else as a numpy array."""
    return a if isinstance(a, jax.Array) else np.asarray(a)


def _pad_rows(a, rows: int, fill: float):
    """``a`` (n, ...) padded with ``fill`` to ``rows`` rows: in numpy for a host array, in jnp
    for a JAX array (differentiable)."""
    xp = jnp if isinstance(a, jax.Array) else np
    a = xp.asarray(a)
    return xp.concatenate([a, xp.full((rows - a.shape[0],) + a.shape[1:], fill, a.dtype)])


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
    nb, hierarchy, closed, n_pad = _kernel_inputs([graph], p, pad)
    x, c_pad, s_pad, axes = _scan_inputs(graph, p, n_pad, positions, centres, sdf)
    fn = _contract_jit if jit else _contract
    args = (x[None], nb, closed, p, hierarchy,
            None if c_pad is None else c_pad[None], None if s_pad is None else s_pad[None])
    if not jit:
        with jax.disable_jit():
            out = fn(*args)
    else:
        out = fn(*args)
    traced = any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(out))
    # Untraced, the unpadding and the turn back happen on the host: as eager jnp operations they
    # compile one small program each in a fresh process.
    xp = jnp if traced else np
    xs, it, reason, hist = jax.tree_util.tree_map(lambda a: a[0], out if traced else
                                                  jax.device_get(out))
    xs = xs[:n] @ xp.asarray(axes).T
    result = ContractionResult(xs * graph.scale + xp.asarray(graph.center), it, reason, hist, xs)
    if not traced:
        result = jax.device_put(result)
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


class KernelInputs(NamedTuple):
    """The arrays the compiled contraction of a batch takes (a pytree; see
    :func:`batch_inputs`): start positions ``x`` (B, n_pad, 3), neighbourhoods and
    closedness (shared, or stacked with a leading B axis), multigrid hierarchy or
    None, centring targets (B, n_pad, 3) or None, SDF scale (B, n_pad) or None, and each
    scan's principal axes (B, 3, 3). Positions and targets are in the kernel's frame (see
    :func:`_scan_inputs`)."""

    x: jax.Array
    nb: lap.Neighbourhoods
    closed: jax.Array
    hierarchy: object
    centres: jax.Array | None
    sdf_scale: jax.Array | None
    axes: jax.Array


def batch_inputs(scans, params: ContractionParams, *, sdf=None, pad: bool = True,
                 shared: bool = False) -> KernelInputs:
    """Host: the kernel's inputs for a batch of graphs. With ``shared``, the scans are poses
    of one graph (the first one's neighbourhoods serve all); otherwise each keeps its own,
    padded to common sizes."""
    nb, hierarchy, closed, n_pad = _kernel_inputs(
        scans[:1] if shared else scans, params, pad)
    per_scan = [_scan_inputs(g, params, n_pad, sdf=None if sdf is None else sdf[b])
                for b, g in enumerate(scans)]
    x, c, s, axes = (None if parts[0] is None else jnp.stack(parts)
                     for parts in zip(*per_scan, strict=True))
    return KernelInputs(x, nb, closed, hierarchy, c, s, axes)


def contract_inputs(k: KernelInputs, params: ContractionParams, *, shared: bool = False):
    """The contraction of prepared inputs, traceable (for ``jax.jit`` of a loss over it, with
    the inputs as arguments rather than constants). Returns the positions in each graph's
    normalised frame (B, n_pad, 3), iterations (B,), reasons (B,) and History rows
    (B, max_iterations)."""
    xs, it, reason, hist = _contract(k.x, k.nb, k.closed, params, k.hierarchy, k.centres,
                                     k.sdf_scale, scans_own_graph=not shared)
    return _unturn(xs, k.axes), it, reason, hist


def _unturn(xs, axes):
    """Positions (B, n, 3) in the kernel's frame back to the graphs' normalised frames."""
    return jnp.einsum("bnk,bdk->bnd", xs, axes)


def batch_devices(devices, size: int) -> tuple | None:
    """The devices a batch of ``size`` scans is split over (None: the default device)."""
    from .errors import InputError

    if devices is None:
        return None
    if isinstance(devices, str):
        if devices not in ("all", "auto"):
            raise InputError(f"contract_batch: devices must be a sequence of jax.Device, 'all', "
                             f"'auto' or None; got {devices!r}.")
        devs = tuple(jax.devices())
        if devices == "auto":
            # A device with no scan of its own would only contract padding.
            devs = devs[: max(size, 1)]
            return devs if len(devs) > 1 else None
        return devs
    devs = tuple(devices)
    if not devs:
        raise InputError("contract_batch: devices is empty; give jax.devices(), 'all' or None.")
    return devs


@functools.lru_cache(maxsize=16)
def _sharded_contract(devices: tuple, scans_own_graph: bool, chunk: int | None):
    """``_contract`` with its batch axis split over ``devices`` (a 1-D mesh, axis "scans"):
    each device contracts its own scans with its own loops, so a device whose scans have
    stopped does not wait on the others' solves."""
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.asarray(devices, dtype=object), ("scans",))
    scans, shared = P("scans"), P()
    graph = scans if scans_own_graph else shared
    fn = functools.partial(_contract, scans_own_graph=scans_own_graph, chunk=chunk)
    return jax.jit(jax.shard_map(
        fn, mesh=mesh, in_specs=(scans, graph, graph, shared, shared, scans, scans),
        out_specs=scans, check_vma=False))


def contract_batch(graph, positions=None, params: ContractionParams | None = None, *,
                   sdf=None, pad: bool = True, devices="auto", chunk="auto"):
    """Contract several scans in one vmapped, compiled computation.

    Two kinds of batch:

    - **Poses of one mesh** (``graph`` a MeshGraph, ``positions`` (B, N, 3)): poses share the
      connectivity, so they share the fixed neighbourhoods and the multigrid hierarchy of
      ``graph``; only the positions differ (:meth:`MeshGraph.posed`).
    - **Scans with their own graphs** (``graph`` a sequence of MeshGraphs, ``positions`` None),
      for instance point-cloud scans of different sizes: each keeps its own neighbourhoods,
      padded with masks to a common size. Their CG is preconditioned by inner Jacobi-CG.

    Parameters
    ----------
    graph : MeshGraph or sequence of MeshGraph
        The rest pose, loaded at full resolution or decimated; or one graph per scan.
    positions : (B, N, 3) array, optional
        With one graph: the input vertices of each pose, in the input's units and order.
    params : ContractionParams, optional
        The SDF terms use each scan's own shape diameter.
    sdf : sequence of (n,) arrays, optional
        Shape diameter per graph vertex of each scan (computed when needed and not given).
    devices : sequence of jax.Device, "all", "auto" or None
        Split the batch over these devices (``jax.sharding``: a 1-D mesh over the scans, shared
        arrays replicated); each device contracts its share independently. The batch is padded
        to a multiple of the device count by repeating its last scan, and the padding dropped.
        Same result as without (to floating-point rounding). "auto" (default): every device of
        the default backend, at most one per scan; None: the default device only. On a CPU,
        JAX shows one device unless asked for more before its first computation, with
        ``jax.config.update("jax_num_cpu_devices", os.cpu_count())``; the ``jaxskel batch``
        command does so.
    chunk : int, None or "auto"
        Vmap over chunks of this many scans (on each device), and run the chunks one after
        another in the same compiled computation (``lax.map``); None vmaps the whole batch at
        once. A vmapped chunk runs until its slowest scan has stopped (each solve until its
        slowest scan has converged), which a GPU absorbs but a CPU, whose kernels are not
        faster per scan when batched, pays for. "auto" (default): 1 on CPU devices, None on
        others. The batch is padded to a multiple of the chunk (times the device count) by
        repeating its last scan.

    Returns
    -------
    ContractionResult or list of ContractionResult
        Poses: one result whose fields have a leading batch axis B (``positions (B, n, 3)`` in
        the input's units, ``iterations (B,)``, ``reason (B,)``, history rows
        ``(B, max_iterations)``). Scans with their own graphs: one result per scan. Either way
        equal to a loop of :func:`contract` over the scans to within floating-point rounding
        (scans with their own graphs: when :func:`contract` uses Jacobi-CG too).
    """
    from .errors import InputError
    from .meshgraph import MeshGraph

    p = ContractionParams() if params is None else params
    if isinstance(graph, MeshGraph):
        if positions is None:
            raise InputError("contract_batch: give the poses' positions (B, N, 3) with one "
                             "graph, or a list of graphs (one per scan) without positions.")
        pos = np.asarray(positions, dtype=np.float64)
        n_in = len(graph.input_vertices)
        if pos.ndim != 3 or pos.shape[1:] != (n_in, 3):
            raise InputError(f"contract_batch: positions must have shape (B, {n_in}, 3), one "
                             f"row per input vertex of each pose; got {pos.shape}.")
        if len(pos) == 0:
            raise InputError("contract_batch: positions holds no pose (B = 0).")
        scans, shared = [graph.posed(x) for x in pos], True
    else:
        scans, shared = list(graph), False
        if positions is not None:
            raise InputError("contract_batch: with one graph per scan, positions come from the "
                             "graphs; pass positions=None.")
        if not scans or not all(isinstance(g, MeshGraph) for g in scans):
            raise InputError("contract_batch: expected a MeshGraph with poses, or a non-empty "
                             "list of MeshGraphs (jaxskel.load each scan).")
    return contract_scans(scans, p, shared=shared, sdf=sdf, pad=pad, devices=devices,
                          chunk=chunk)


def contract_scans(scans, p: ContractionParams, *, shared: bool, sdf=None,
                   pad: bool = True, devices="auto", chunk="auto"):
    """:func:`contract_batch` of prepared graphs: with ``shared``, poses of one graph (the
    same connectivity and vertex count; the first one's neighbourhoods and hierarchy serve
    all), each with its own positions, centre and scale (a pose of :meth:`MeshGraph.posed`,
    or a pose's canonical twin). Returns what :func:`contract_batch` does, each scan in the
    units of its own graph."""
    from .errors import InputError

    if sdf is not None and len(sdf) != len(scans):
        raise InputError(f"contract_batch: sdf has {len(sdf)} entries for {len(scans)} scans.")
    k = batch_inputs(scans, p, sdf=sdf, pad=pad, shared=shared)
    args = [k.x, k.nb, k.closed, p, k.hierarchy, k.centres, k.sdf_scale]
    devs = batch_devices(devices, len(scans))
    if isinstance(chunk, str) and chunk == "auto":
        # Measured on a 2-core CPU, 8 crane poses of 10k vertices: one vmap 0.71x the
        # throughput of a loop of contract, chunks of 1 0.98x (benchmarks/batch_speed.py).
        platform = (devs or jax.devices())[0].platform
        chunk = 1 if platform == "cpu" else None
    if chunk is not None and not (isinstance(chunk, int) and chunk >= 1):
        raise InputError(f"contract_batch: chunk must be an int >= 1, None or 'auto'; got "
                         f"{chunk!r}.")
    # Pad the batch to a whole number of chunks on every device.
    extra = -len(scans) % ((1 if devs is None else len(devs)) * (chunk or 1))
    batched = (0, 5, 6) if shared else (0, 1, 2, 5, 6)

    def grow(a):
        return jnp.concatenate([a, jnp.repeat(a[-1:], extra, axis=0)])

    for i in batched:
        args[i] = jax.tree_util.tree_map(grow, args[i])
    if devs is None:
        out = _contract_jit(*args, scans_own_graph=not shared, chunk=chunk)
    else:
        out = _sharded_contract(devs, not shared, chunk)(*args)
    xs, it, reason, hist = jax.tree_util.tree_map(lambda a: a[: len(scans)], out)
    xs = _unturn(xs, k.axes)
    if shared:
        xs = xs[:, : scans[0].n]
        scales = jnp.asarray(np.array([g.scale for g in scans]))[:, None, None]
        centers = jnp.asarray(np.stack([g.center for g in scans]))[:, None]
        return ContractionResult(xs * scales + centers, it, reason, hist, xs)
    out = []
    for b, g in enumerate(scans):
        xb = xs[b, : g.n]
        out.append(ContractionResult(xb * g.scale + jnp.asarray(g.center), it[b], reason[b],
                                     jax.tree_util.tree_map(lambda a, b=b: a[b], hist), xb))
    return out
