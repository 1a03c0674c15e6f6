"""JIT linear solves: preconditioned CG for symmetric positive definite operators, matrix-free,
with implicit differentiation.

This is the only module that knows how the solves are done; the contraction asks for
``spd_solve(matvec, b, x0, diag)`` and receives the solution with diagnostics.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class SolveInfo(NamedTuple):
    """Diagnostics of one solve: ``iterations`` () int32, ``residual`` () float (the largest
    relative residual ‖b − Ax‖/‖b‖ over the right-hand sides)."""

    iterations: jax.Array
    residual: jax.Array


def _safe_div(a, b):
    ok = b != 0
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def _pcg(matvec, b, x0, precond, tol, maxiter):
    """Flexible preconditioned CG on every column of ``b`` (n, d) at once (one operator).

    The Polak–Ribière form of β keeps it convergent when ``precond`` is itself an inexact
    iterative solve (a slightly non-linear map).

    Each step preconditions the residual it was given and then moves, so the preconditioner
    appears once in the compiled loop (not also before it) and the last residual is never
    preconditioned for nothing. The first step starts from ``p = 0``, where β is irrelevant:
    the iterates are those of the textbook order.
    """
    bnorm = jnp.sqrt(jnp.sum(b * b, axis=0))
    bnorm = jnp.where(bnorm > 0, bnorm, 1.0)
    r0 = b - matvec(x0)
    state0 = (x0, r0, jnp.zeros_like(r0), jnp.zeros_like(r0), jnp.ones_like(bnorm), jnp.int32(0))

    def relres(r):
        return jnp.max(jnp.sqrt(jnp.sum(r * r, axis=0)) / bnorm)

    def cond(s):
        return (s[5] < maxiter) & (relres(s[1]) > tol)

    def body(s):
        x, r, z, p, rz, k = s
        z_new = precond(r)
        rz_new = jnp.sum(r * z_new, axis=0)
        beta = jnp.maximum(_safe_div(jnp.sum(r * (z_new - z), axis=0), rz), 0.0)
        p = z_new + jnp.where(k > 0, beta, 0.0) * p
        ap = matvec(p)
        alpha = _safe_div(rz_new, jnp.sum(p * ap, axis=0))
        return x + alpha * p, r - alpha * ap, z_new, p, rz_new, k + 1

    x, r, _, _, _, k = jax.lax.while_loop(cond, body, state0)
    return x, SolveInfo(k, relres(r))


def fixed_pcg(matvec, b, precond, iterations: int):
    """``iterations`` steps of preconditioned CG from zero: an approximate inverse of an SPD
    operator, used as a preconditioner. ``b`` (n, d); ``precond`` either the (n,) inverse
    diagonal (Jacobi) or a callable ``(n, d) -> (n, d)`` approximating the inverse (SPD)."""
    pc = precond if callable(precond) else (lambda r: precond[:, None] * r)

    def body(_, s):
        x, r, p, rz = s
        ap = matvec(p)
        alpha = _safe_div(rz, jnp.sum(p * ap, axis=0))
        x = x + alpha * p
        r = r - alpha * ap
        z = pc(r)
        rz_new = jnp.sum(r * z, axis=0)
        p = z + _safe_div(rz_new, rz) * p
        return x, r, p, rz_new

    z = pc(b)
    s0 = (jnp.zeros_like(b), b, z, jnp.sum(b * z, axis=0))
    return jax.lax.fori_loop(0, iterations, body, s0)[0]


def spd_solve(matvec, b, x0, precond, *, tol: float, maxiter: int):
    """Solve ``A x = b`` for a symmetric positive definite ``A`` given as ``matvec``.

    Parameters
    ----------
    matvec : callable
        ``(n, d) -> (n, d)``; may close over differentiable arrays.
    b : (n, d) float
        Right-hand sides sharing the operator (x, y, z for the contraction).
    x0 : (n, d) float
        Warm start.
    precond : callable
        ``(n, d) -> (n, d)``, an approximation of ``A⁻¹`` (SPD).
    tol, maxiter : float, int
        Stop when every column's relative residual ‖b − Ax‖/‖b‖ is below ``tol`` or after
        ``maxiter`` steps.

    Returns
    -------
    x : (n, d) float
    info : SolveInfo

    Notes
    -----
    Gradients flow by implicit differentiation (``jax.lax.custom_linear_solve``): the backward
    pass is one more CG solve with the same operator, not an unrolled loop.
    """

    def pc(r):
        return jax.lax.stop_gradient(precond(r))

    def solve(mv, rhs):
        return _pcg(mv, rhs, x0, pc, tol, maxiter)

    def transpose_solve(mv, rhs):
        return _pcg(mv, rhs, jnp.zeros_like(rhs), pc, tol, maxiter)

    return jax.lax.custom_linear_solve(
        matvec, b, solve, transpose_solve=transpose_solve, symmetric=True, has_aux=True
    )
