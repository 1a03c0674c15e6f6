"""Fit the contraction's float parameters by gradient descent on a differentiable quality loss.

The loss (:func:`contraction_loss`) is computed on the contracted points of a set of training
figures; its gradient flows through the whole contraction (implicit differentiation of every
CG solve, see :mod:`jaxskel.solve`). :func:`tune` minimises it with L-BFGS-B (jaxopt's wrapper
of scipy's) over the logarithms of the chosen parameters, so they stay positive and are fitted
on a relative scale.

The loss has three terms, each free of units:

- **centring**: ``mean_i log(1 + ‖y_i − c_i‖² / r_i²) / log 2``, the distance of each
  contracted point ``y_i`` to its medial target ``c_i = v_i − r_i n_i`` (``r_i`` half the shape
  diameter, seed eq. 7), relative to ``r_i`` and robust to the far points of thin creases: 1 for
  a point that did not move, 0 on the target;
- **completeness**: the area still left, ``Σ A_i(y) / Σ A_i(v)`` (Au et al.'s stopping
  measure): a contraction that stops early leaves surface behind;
- **smoothness**: ``mean_i ‖y_i − ȳ_i‖² / r_i²`` with ``ȳ_i`` the mean of the one-ring: a
  collapsed cross-section is one point, so neighbours should end close together.
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import laplacian as lap
from .contraction import ContractionParams, batch_inputs, contract_inputs, medial_targets
from .errors import InputError
from .meshgraph import MeshGraph, load
from .sdf import graph_sdf

#: The parameters :func:`tune` fits by default (``wh0`` only rescales the whole system
#: together with ``wl0``, so it is left out).
DEFAULT_FIELDS = ("wl0", "sl", "wh_exponent")
#: How far :func:`tune` may move a parameter from its start (a factor either way).
MAX_FACTOR = 4.0


class LossWeights(NamedTuple):
    """Weights of the three loss terms (see the module notes)."""

    centring: float = 1.0
    completeness: float = 1.0
    smoothness: float = 1.0


class Target(NamedTuple):
    """What the loss compares a contraction of one figure with (a pytree of arrays, padded to
    ``n`` rows; build with :func:`target`): start positions ``x0`` (n, 3), neighbourhoods,
    medial targets ``centres`` (n, 3) and squared half shape diameters ``r2`` (n,), all in
    the graph's normalised frame."""

    x0: jax.Array
    nb: lap.Neighbourhoods
    centres: jax.Array
    r2: jax.Array


def target(graph: MeshGraph, sdf=None, nb: lap.Neighbourhoods | None = None) -> Target:
    """Host: the :class:`Target` of a graph (its SDF computed unless given), over the padded
    neighbourhoods ``nb`` the contraction uses (by default the graph's own, unpadded)."""
    sdf = graph_sdf(graph) if sdf is None else np.asarray(sdf)
    nb = lap.from_graph(graph) if nb is None else nb
    n, n_pad = graph.n, nb.ring.shape[0]
    radius = 0.5 * sdf / graph.scale
    radius = np.maximum(radius, 1e-6 * np.median(radius))
    centres = medial_targets(graph, sdf)
    pad = np.zeros((n_pad - n, 3))
    return Target(jnp.asarray(np.concatenate([graph.positions, pad])), nb,
                  jnp.asarray(np.concatenate([centres, pad])),
                  jnp.asarray(np.concatenate([radius ** 2, np.ones(n_pad - n)])))


def contraction_loss(contracted, t: Target, weights: LossWeights | None = None):
    """Differentiable quality of a contraction.

    Parameters
    ----------
    contracted : (n, 3) array
        Contracted positions in the graph's normalised frame (``ContractionResult.normalised``,
        padded like ``t``).
    t : Target
    weights : LossWeights, optional
        Of the three terms (default: 1 each).

    Returns
    -------
    loss : () array
        ``centring + completeness + smoothness``, weighted; see the module notes.
    terms : dict of () arrays
        The three terms, unweighted.
    """
    weights = LossWeights() if weights is None else weights
    y, nb = contracted, t.nb
    real = nb.vertex_mask.astype(y.dtype)
    count = jnp.maximum(jnp.sum(real), 1.0)
    # Robust: log(1 + d²/r²) / log 2, not d²/r². Where the SDF is far smaller than the part
    # (creases, small bumps) a good curve skeleton is many r away from v − r·n: on four real
    # meshes the 90th percentile of d²/r² after the default contraction was 5-54, and the plain
    # mean (1.1-18) rewarded contracting less (L-BFGS ran to the bounds in its first step).
    rel = jnp.sum((y - t.centres) ** 2, axis=1) / t.r2
    centring = jnp.sum(real * jnp.log1p(rel)) / (count * jnp.log(2.0))
    area = jnp.sum(lap.one_ring_areas(y, nb)) / jnp.sum(lap.one_ring_areas(t.x0, nb))
    mask = nb.ring_mask.astype(y.dtype)
    mean = jnp.sum(y[nb.ring] * mask[..., None], axis=1) / \
        jnp.maximum(jnp.sum(mask, axis=1), 1.0)[:, None]
    smoothness = jnp.sum(real * jnp.sum((y - mean) ** 2, axis=1) / t.r2) / count
    terms = {"centring": centring, "completeness": area, "smoothness": smoothness}
    loss = (weights.centring * centring + weights.completeness * area
            + weights.smoothness * smoothness)
    return loss, terms


class TuneResult(NamedTuple):
    """What :func:`tune` returns.

    params : the fitted ContractionParams. initial, final : the mean loss over the training
    figures before and after. history : the loss after each step.
    """

    params: ContractionParams
    initial: float
    final: float
    history: list


def _with(params: ContractionParams, fields, values):
    return params.replace(**{f: v for f, v in zip(fields, values, strict=True)})


def tune(sources: Sequence, params: ContractionParams | None = None, *,
         fields: Sequence[str] = DEFAULT_FIELDS, steps: int = 20,
         weights: LossWeights | None = None, quiet: bool = False) -> TuneResult:
    """Fit float contraction parameters to training figures by gradient descent.

    Parameters
    ----------
    sources : sequence
        Training figures: anything :func:`jaxskel.load` reads, or MeshGraphs.
    params : ContractionParams, optional
        Start (default: the defaults); its static fields are kept.
    fields : sequence of str
        The float fields to fit (pytree leaves of ContractionParams: ``wl0``, ``wh0``, ``sl``,
        ``wh_exponent``, ``wc``, ``sdf_bias``). They are fitted as logarithms, so they stay
        positive.
    steps : int
        L-BFGS iterations (each one gradient and a few line-search evaluations of the loss
        over all figures).
    weights : LossWeights, optional
        Of the loss terms (default: 1 each).
    quiet : bool
        No progress lines on stderr.

    Returns
    -------
    TuneResult
    """
    p0 = ContractionParams() if params is None else params
    leaves = {f.name for f in dataclasses.fields(ContractionParams)
              if not f.metadata.get("static")}
    bad = [f for f in fields if f not in leaves]
    if bad or not fields:
        raise InputError(f"jaxskel.tune: fields must be among {sorted(leaves)}; got "
                         f"{list(fields)}.")
    for f in fields:
        if not float(getattr(p0, f)) > 0:
            raise InputError(f"jaxskel.tune: {f} starts at {getattr(p0, f)}; a field fitted as "
                             "a logarithm must start above 0 (turn the term on first, e.g. "
                             "ContractionParams.with_sdf()).")
    if steps < 1:
        raise InputError("jaxskel.tune: steps must be >= 1.")
    graphs = [s if isinstance(s, MeshGraph) else load(s) for s in sources]
    if not graphs:
        raise InputError("jaxskel.tune: no training figures.")
    fields = tuple(fields)
    sdfs = [graph_sdf(g) for g in graphs]
    # Each figure has its own compiled loss and gradient, with its arrays as arguments rather
    # than constants of the program (a jit over all figures with their arrays as constants
    # ran out of memory while compiling); figures of one size bucket share a compilation.
    # Jacobi-CG throughout (the solution does not depend on the preconditioner): with the
    # multigrid cycle the loss and gradient of a 1.7k-vertex figure took 14.1 s to compile
    # against 6.7 s, for the same 0.9 s per evaluation.
    # The fit runs in float64: L-BFGS-B's line search compares losses that differ in their
    # fifth digit, which float32 solves stopped at a relative residual of 1e-6 do not resolve.
    # The fitted parameters keep the caller's dtype.
    p0 = p0.replace(preconditioner="jacobi", dtype="float64")
    prepared = []
    for g, sdf in zip(graphs, sdfs, strict=True):
        inputs = batch_inputs([g], p0, sdf=[sdf] if p0.uses_sdf else None, shared=True)
        prepared.append((inputs, target(g, sdf, inputs.nb)))

    def objective(log_values, inputs, t):
        p = _with(p0, fields, jnp.exp(log_values))
        y = contract_inputs(inputs, p, shared=True)[0][0]
        return contraction_loss(y, t, weights)[0]

    compiled = jax.jit(jax.value_and_grad(objective))

    def value_and_grad(log_values):
        total, grad = 0.0, jnp.zeros_like(log_values)
        for inputs, t in prepared:
            v, gr = compiled(log_values, inputs, t)
            total, grad = total + v, grad + gr
        return total / len(prepared), grad / len(prepared)

    theta0 = np.log([float(getattr(p0, f)) for f in fields])
    say = (lambda m: None) if quiet else (
        lambda m: print(f"[jaxskel] tune: {m}", file=sys.stderr, flush=True))  # noqa: T201
    seen: dict[bytes, float] = {}

    def fun(theta):
        value, grad = value_and_grad(jnp.asarray(theta))
        seen[np.asarray(theta).tobytes()] = float(value)
        return float(value), np.asarray(grad, dtype=np.float64)

    initial = fun(theta0)[0]
    history = [initial]
    say(f"{len(graphs)} figures, fitting {', '.join(fields)}; loss {initial:.4f}")

    def progress(theta):
        history.append(seen.get(np.asarray(theta).tobytes(), fun(theta)[0]))
        values = ", ".join(f"{f} {v:.4g}" for f, v in zip(fields, np.exp(theta), strict=True))
        say(f"step {len(history) - 1}: loss {history[-1]:.4f} ({values})")

    # L-BFGS-B on the host (jaxopt's wrapper of scipy's): the optimiser only sees numbers, so
    # the compiled loss is never traced into an optimiser's own loops. Each parameter stays
    # within a factor MAX_FACTOR of its start, where the contraction is known to behave.
    with warnings.catch_warnings():
        # jaxopt warns on import that it is no longer developed; its scipy wrapper is stable.
        warnings.simplefilter("ignore", DeprecationWarning)
        import jaxopt

    solver = jaxopt.ScipyBoundedMinimize(
        fun=lambda theta: fun(theta), value_and_grad=True, method="l-bfgs-b", jit=False,
        maxiter=steps, callback=progress)
    res = solver.run(theta0, bounds=(theta0 - np.log(MAX_FACTOR), theta0 + np.log(MAX_FACTOR)))
    final = float(res.state.fun_val)
    theta = np.asarray(res.params) if final <= initial else theta0
    best = _with(params or ContractionParams(), fields, [float(v) for v in np.exp(theta)])
    return TuneResult(best, initial, min(final, initial), history)

