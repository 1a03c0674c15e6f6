"""JIT skinning deformation (seed §3.1.2): forward kinematics of a joint hierarchy, then linear
blend skinning (LBS) or dual quaternion skinning (DQS, Kavan et al. 2007) of a mesh's vertices.

All kernels are pure functions of arrays, jitted, and vmappable over a batch of poses; values and
gradients stay finite at the identity pose and at 180° rotations.

Conventions (other modules rely on them):

- Quaternions are scalar-last ``(x, y, z, w)``, as in glTF and
  ``scipy.spatial.transform.Rotation.as_quat()``; ``quat_multiply(a, b)`` is the Hamilton
  product, so ``quat_to_matrix(a ⊗ b) = quat_to_matrix(a) @ quat_to_matrix(b)``.
- A rig is ``rest (J, 3)``, the joint positions of the bind pose, and ``parents (J,)``, with -1
  for a root and ``parents[j] < j`` for every other joint (topological order).
- A pose is one LOCAL rotation per joint, ``(J, 4)`` unit quaternions or ``(J, 3, 3)`` matrices:
  ``R_j`` turns joint j's subtree about joint j, in its parent's posed frame; optionally a root
  translation ``(3,)``.
- Forward kinematics: ``Q_j = Q_parent(j) R_j`` (root: ``Q_root = R_root``) and
  ``p_j = p_parent + Q_parent (rest_j − rest_parent)`` (root: ``p_root = rest_root + t``). Joint
  j's skinning transform maps a rest point x to ``Q_j (x − rest_j) + p_j``; the bind pose has
  identity rotations, so no separate inverse bind matrices are needed.
- Influences: ``joint_index (N, I)`` int and ``weight (N, I)`` float, non-negative, rows summing
  to 1; padding entries have weight 0 and any valid index.

Lengths are in the units of ``rest`` and the vertices (the same); angles are in radians.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import constants as C
from .errors import InputError

#: Values of ``deform(method=...)``.
METHODS = ("lbs", "dqs")
#: Squared norms below this count as zero when a quaternion is normalised: such a quaternion is
#: returned as it is instead of divided by ~0, which keeps values and gradients finite.
NORM_SQ_FLOOR = C.TINY
#: :func:`linear_blend` blends by one dense ``(N, J) @ (J, 12)`` product up to this many joints and
#: gathers each vertex's I matrices above. Measured (CPU, 2 cores, N = 50k, I = 4; one pose / a
#: vmapped batch of 16): J = 30, product 6.4 / 79 ms, gather 8.4 / 233 ms; J = 100, 22 / 120 ms
#: against 9.2 / 230 ms; J = 300, 52 / 237 ms against 8.7 / 226 ms.
LBS_DENSE_MAX_JOINTS = 64


# --- quaternions ---------------------------------------------------------------------------------
# Written component by component: per vertex (DQS applies one blended quaternion to each vertex)
# these fuse into single elementwise loops. Contractions with small constant tables, tried as an
# alternative, trace to smaller programs but ran DQS 2.5× slower on CPU (50k vertices).


def _safe_normalise(q: jax.Array) -> jax.Array:
    """``q / ‖q‖`` over the last axis; ``q`` itself where ``‖q‖² ≤ NORM_SQ_FLOOR``."""
    sq = jnp.sum(q * q, axis=-1, keepdims=True)
    big = sq > NORM_SQ_FLOOR
    return q / jnp.where(big, jnp.sqrt(jnp.where(big, sq, 1.0)), 1.0)


def _cross(a: jax.Array, b: jax.Array) -> jax.Array:
    """(..., 3) ``a × b``; leading axes broadcast."""
    return jnp.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                      a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                      a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@functools.partial(jax.jit, inline=True)
def quat_multiply(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product ``a ⊗ b`` (first ``b``, then ``a``).

    Parameters
    ----------
    a, b : (..., 4) float
        Scalar-last quaternions; leading axes broadcast.

    Returns
    -------
    (..., 4) float
        ``(a_w b_u + b_w a_u + a_u × b_u, a_w b_w − a_u · b_u)``.
    """
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack([aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw,
                      aw * bw - ax * bx - ay * by - az * bz], axis=-1)


@functools.partial(jax.jit, inline=True)
def quat_to_matrix(q: jax.Array) -> jax.Array:
    """Rotation matrices of quaternions.

    Parameters
    ----------
    q : (..., 4) float
        Scalar-last quaternions. Need not be unit: the result is the rotation of ``q / ‖q‖``
        (the factor ``2 / ‖q‖²`` below), as in scipy. A zero quaternion
        (``‖q‖² ≤ NORM_SQ_FLOOR``) gives the identity.

    Returns
    -------
    (..., 3, 3) float
        ``R`` with ``R v = q v q*``.
    """
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    sq = jnp.sum(q * q, axis=-1)
    s = 2.0 / jnp.where(sq > NORM_SQ_FLOOR, sq, 1.0)
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return jnp.stack([
        jnp.stack([1.0 - yy - zz, xy - wz, xz + wy], axis=-1),
        jnp.stack([xy + wz, 1.0 - xx - zz, yz - wx], axis=-1),
        jnp.stack([xz - wy, yz + wx, 1.0 - xx - yy], axis=-1),
    ], axis=-2)


@functools.partial(jax.jit, inline=True)
def matrix_to_quat(m: jax.Array) -> jax.Array:
    """Unit quaternions of rotation matrices, by Shepperd's method (1978).

    Parameters
    ----------
    m : (..., 3, 3) float
        Rotation matrices. Slightly non-orthonormal input is tolerated (the result is
        normalised).

    Returns
    -------
    (..., 4) float
        Scalar-last unit quaternions. The sign is not canonical (``q`` and ``−q`` are the same
        rotation): the component of largest magnitude is positive.

    Notes
    -----
    The symmetric matrix ``A(m)`` below is affine in ``m`` and equals ``4 q qᵀ`` for the rotation
    of a unit ``q``; its diagonal is ``4q²`` (``1 + 2m₀₀ − tr``, ..., ``1 + tr``) and sums to 4.
    Shepperd takes the column ``k`` of the largest diagonal entry, ``A[:, k] = 4 q_k q``, with
    ``q_k = √A_kk / 2``. Here that column is normalised instead: as ``A_kk ≥ 1`` it has length
    ``4|q_k| ≥ 2``, so no rotation divides by a small number (180° turns, ``w = 0``, included)
    and the gradient is finite everywhere (the choice of ``k`` is piecewise constant). The
    column is picked by a one-hot product rather than by branching, so that it vectorises.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    a = jnp.stack([  # A(m), order (x, y, z, w)
        jnp.stack([1.0 + m00 - m11 - m22, m01 + m10, m02 + m20, m21 - m12], axis=-1),
        jnp.stack([m01 + m10, 1.0 - m00 + m11 - m22, m12 + m21, m02 - m20], axis=-1),
        jnp.stack([m02 + m20, m12 + m21, 1.0 - m00 - m11 + m22, m10 - m01], axis=-1),
        jnp.stack([m21 - m12, m02 - m20, m10 - m01, 1.0 + m00 + m11 + m22], axis=-1),
    ], axis=-2)
    diag = jnp.diagonal(a, axis1=-2, axis2=-1)
    pick = jax.nn.one_hot(jnp.argmax(diag, axis=-1), 4, dtype=a.dtype)
    return _safe_normalise(jnp.sum(a * pick[..., None, :], axis=-1))


@functools.partial(jax.jit, inline=True)
def quat_from_axis_angle(axis: jax.Array, angle: jax.Array) -> jax.Array:
    """Quaternions of turns by ``angle`` about ``axis`` (right-handed).

    Parameters
    ----------
    axis : (..., 3) float
        Rotation axes, any non-zero length (normalised here).
    angle : (...) float
        Angles in radians; broadcasts against ``axis[..., 0]``.

    Returns
    -------
    (..., 4) float
        ``(sin(θ/2) â, cos(θ/2))``.
    """
    axis = _safe_normalise(jnp.asarray(axis))
    half = 0.5 * jnp.asarray(angle)[..., None]
    lead = jnp.broadcast_shapes(axis.shape[:-1], half.shape[:-1])
    return jnp.concatenate([jnp.broadcast_to(jnp.sin(half) * axis, (*lead, 3)),
                            jnp.broadcast_to(jnp.cos(half), (*lead, 1))], axis=-1)


@functools.partial(jax.jit, inline=True)
def quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """``q v q*``: vectors rotated by unit quaternions.

    Parameters
    ----------
    q : (..., 4) float
        Unit scalar-last quaternions (not normalised here).
    v : (..., 3) float
        Vectors; leading axes broadcast against ``q``'s.

    Returns
    -------
    (..., 3) float
        ``v + 2w (u × v) + 2 u × (u × v)`` with ``u = q.xyz``.
    """
    u, w = q[..., :3], q[..., 3:]
    uv = _cross(u, v)
    return v + 2.0 * (w * uv + _cross(u, uv))


# --- rig -----------------------------------------------------------------------------------------


def check_parents(parents, n_joints: int | None = None) -> tuple[int, ...]:
    """Host: validate a hierarchy and return it as a tuple (hashable, for a static argument).

    Parameters
    ----------
    parents : (J,) int, concrete (a tuple, list or numpy array; not a tracer)
        -1 for a root, ``0 ≤ parents[j] < j`` otherwise. Several roots (a forest) are allowed;
        all of them are moved by the root translation.
    n_joints : int, optional
        ``J`` expected from the other arrays of the rig.

    Raises
    ------
    InputError (a ValueError)
        If ``parents`` is traced, not 1-D, of the wrong length, or not in topological order.
    """
    if isinstance(parents, jax.core.Tracer):
        raise InputError("skinning: parents is traced; pass it as a concrete tuple or numpy "
                         "array (close over it, or mark it static) so that it can be checked "
                         "and the hierarchy unrolled at trace time.")
    p = np.asarray(parents)
    if p.ndim != 1 or (p.size and not np.issubdtype(p.dtype, np.integer)):
        raise InputError(f"skinning: parents must be a 1-D integer array, got shape {p.shape} "
                         f"and dtype {p.dtype}.")
    if n_joints is not None and p.shape[0] != n_joints:
        raise InputError(f"skinning: parents has {p.shape[0]} joints but rest/rotations have "
                         f"{n_joints}; give one parent per joint.")
    bad = np.nonzero((p < -1) | (p >= np.arange(p.shape[0])))[0]
    if bad.size:
        j = int(bad[0])
        raise InputError(f"skinning: parents is not in topological order: parents[{j}] = "
                         f"{int(p[j])}, but every joint needs -1 (a root) or a parent with a "
                         f"smaller index; reorder the joints so that parents come first.")
    return tuple(int(v) for v in p)


def _levels(parents: tuple[int, ...]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Host: the joints grouped by depth, as one-hot selectors ``(of the level's joints, of their
    parents)``, each ``(n_d, J)`` float; roots have no parent (level 0's second one is empty)."""
    J = len(parents)
    depth = np.zeros(J, int)
    for j, pj in enumerate(parents):
        depth[j] = 0 if pj < 0 else depth[pj] + 1
    eye = np.eye(J)
    par = np.asarray(parents, int)
    return [(eye[depth == d], eye[par[depth == d]] if d else np.zeros((0, J)))
            for d in range(depth.max(initial=-1) + 1)]


def _local_quats(rotations: jax.Array) -> jax.Array:
    """(J, 4) unit quaternions from ``(J, 4)`` quaternions or ``(J, 3, 3)`` matrices."""
    if rotations.ndim == 3 and rotations.shape[-2:] == (3, 3):
        return matrix_to_quat(rotations)
    if rotations.ndim == 2 and rotations.shape[-1] == 4:
        # Renormalised so that a slightly non-unit input still gives rigid transforms; at a unit
        # quaternion this changes nothing, and its gradient is the tangent projection.
        return _safe_normalise(rotations)
    raise InputError(f"skinning: rotations must be (J, 4) quaternions or (J, 3, 3) matrices "
                     f"(one pose; vmap for a batch), got shape {rotations.shape}.")


@functools.partial(jax.jit, static_argnames=("parents",), inline=True)
def _forward_kinematics(rest, parents, rotations, root_translation):
    local = _local_quats(rotations)
    # One vectorised step per depth level (a chain has J levels, a star 2), unrolled at trace
    # time from the static hierarchy, instead of a scan over joints one by one. Rows are picked
    # and placed by products with constant one-hot matrices rather than gathers and scatters:
    # exact (each sum has one non-zero term), as fast at these sizes, and the gradients are
    # products too, which keeps the traced program small.
    world = jnp.zeros_like(local)
    posed = jnp.zeros_like(rest)
    for d, (sel, par) in enumerate(_levels(parents)):
        sel, par = jnp.asarray(sel, rest.dtype), jnp.asarray(par, rest.dtype)
        if d == 0:
            q = sel @ local
            p = sel @ rest if root_translation is None else sel @ rest + root_translation
        else:
            qp = par @ world
            q = quat_multiply(qp, sel @ local)
            p = par @ posed + quat_rotate(qp, (sel - par) @ rest)
        # Each joint is placed once, into rows that are still zero.
        world = world + sel.T @ q
        posed = posed + sel.T @ p
    return world, posed


def _pose_arguments(call, rest, parents, rotations, root_translation):
    """Host: check a rig and a pose; returns them as arrays (``parents`` as a static tuple)."""
    rest = jnp.asarray(rest)
    parents = check_parents(parents, rest.shape[0])
    rotations = jnp.asarray(rotations)
    if rotations.shape[0] != rest.shape[0]:
        raise InputError(f"{call}: rotations has {rotations.shape[0]} joints but rest has "
                         f"{rest.shape[0]}.")
    if root_translation is not None:
        root_translation = jnp.asarray(root_translation)
    return rest, parents, rotations, root_translation


def forward_kinematics(rest, parents, rotations, root_translation=None):
    """World rotations and posed positions of the joints.

    Parameters
    ----------
    rest : (J, 3) float
        Joint positions in the bind pose.
    parents : (J,) int, concrete
        See :func:`check_parents`; static (each hierarchy compiles once).
    rotations : (J, 4) or (J, 3, 3) float
        Local rotations ``R_j`` (quaternions are renormalised).
    root_translation : (3,) float, optional
        Added to every root's position (same units as ``rest``).

    Returns
    -------
    world_quats : (J, 4) float
        ``Q_j = Q_parent(j) ⊗ R_j``, unit, scalar-last.
    posed_joints : (J, 3) float
        ``p_j = p_parent + Q_parent (rest_j − rest_parent)``; roots ``rest_j + root_translation``.
    """
    rest, parents, rotations, root_translation = _pose_arguments(
        "forward_kinematics", rest, parents, rotations, root_translation)
    return _forward_kinematics(rest, parents, rotations, root_translation)


# --- blending ------------------------------------------------------------------------------------


def _translations(world_quats, rest, posed_joints):
    """(J, 3) ``t_j = p_j − Q_j rest_j``: each skinning transform is ``x ↦ Q_j x + t_j``."""
    return posed_joints - quat_rotate(world_quats, rest)


def _dense_weights(joint_index, weight, n_joints: int) -> jax.Array:
    """(N, J) the influences as a dense matrix (repeated indices add up; padding adds 0)."""
    rows = jnp.arange(joint_index.shape[0])[:, None]
    return jnp.zeros((joint_index.shape[0], n_joints), weight.dtype).at[rows, joint_index].add(
        weight)


@functools.partial(jax.jit, inline=True)
def linear_blend(vertices, joint_index, weight, world_quats, rest, posed_joints):
    """Linear blend skinning: each vertex moved by the weighted mean of its joints' 3×4 matrices.

    Parameters
    ----------
    vertices : (N, 3) float
        Rest-pose positions.
    joint_index : (N, I) int
    weight : (N, I) float
        Non-negative, rows summing to 1 (not renormalised here).
    world_quats : (J, 4) float
        World rotations, from :func:`forward_kinematics`.
    rest, posed_joints : (J, 3) float
        Bind-pose and posed joint positions.

    Returns
    -------
    (N, 3) float
        ``(Σ_i w_i [Q_i | t_i]) [x; 1]`` with ``t_i = p_i − Q_i rest_i``.

    Notes
    -----
    Up to ``LBS_DENSE_MAX_JOINTS`` joints the blend is one product ``W (N, J) @ M (J, 12)`` with
    the influences scattered into a dense ``W``, which does not depend on the pose; above, the
    ``(N, I)`` joints' matrices are gathered per vertex. Same result. The product costs
    ``O(N J)`` but, under vmap, the batch of poses becomes its columns, where the gather copies
    ``N·I·12`` numbers per pose: at J = 30 it is 3× faster for a batch of 16 poses and 1.3×
    for one.
    """
    return _linear_blend(vertices, joint_index, weight, world_quats, rest, posed_joints,
                         dense=world_quats.shape[0] <= LBS_DENSE_MAX_JOINTS)


def _linear_blend(vertices, joint_index, weight, world_quats, rest, posed_joints, dense: bool):
    """:func:`linear_blend` by the dense product (``dense``) or by the gather."""
    J = world_quats.shape[0]
    mats = jnp.concatenate([quat_to_matrix(world_quats),
                            _translations(world_quats, rest, posed_joints)[:, :, None]], axis=-1)
    if dense:
        blended = (_dense_weights(joint_index, weight, J) @ mats.reshape(J, 12)).reshape(-1, 3, 4)
    else:
        blended = jnp.einsum("ni,nikl->nkl", weight, mats[joint_index])
    return jnp.einsum("nkl,nl->nk", blended[:, :, :3], vertices) + blended[:, :, 3]


@functools.partial(jax.jit, inline=True)
def dual_quaternion_blend(vertices, joint_index, weight, world_quats, rest, posed_joints):
    """Dual quaternion skinning (Kavan, Collins, Žára and O'Sullivan 2007, DLB).

    Same parameters and result shape as :func:`linear_blend`.

    Notes
    -----
    Joint j's transform is the unit dual quaternion ``q̂_j = Q_j + ε ½ (t_j, 0) ⊗ Q_j``. Per
    vertex, every influence's ``q̂`` is flipped to the hemisphere of the largest-weight influence
    (``Q_i · Q_pivot ≥ 0``; the pivot is the argmax of the weights, so rows need not be sorted),
    then ``b̂ = Σ w_i ± q̂_i`` is divided by ``‖b₀‖`` and applied as ``x ↦ c₀ x c₀* + t`` with
    ``t = 2 (w₀ r_ε − w_ε r₀ + r₀ × r_ε)`` (``c₀ = (r₀, w₀)``, ``c_ε = (r_ε, w_ε)``), which is
    ``2 vec(c_ε c₀*)`` with the non-rigid part of ``c_ε`` projected out, as in Kavan et al.
    ``‖b₀‖ ≥ w_pivot > 0`` after the flips; the floor in the normalisation only guards rows
    whose weights are all zero. The flips read the signs of the ``(J, J)`` products
    ``Q_i · Q_j`` rather than dotting gathered quaternions per vertex (2.5× faster on CPU).
    """
    q0 = world_quats
    t = _translations(world_quats, rest, posed_joints)
    qe = 0.5 * quat_multiply(jnp.concatenate([t, jnp.zeros_like(t[:, :1])], axis=-1), q0)
    pivot = jnp.take_along_axis(joint_index, jnp.argmax(weight, axis=1)[:, None], axis=1)
    # The sign has zero derivative almost everywhere; it only decides the hemisphere.
    flip = (q0 @ q0.T)[pivot, joint_index] < 0.0
    ws = jnp.where(flip, -weight, weight)
    b = jnp.einsum("ni,nik->nk", ws, jnp.concatenate([q0, qe], axis=-1)[joint_index])
    b0, be = b[:, :4], b[:, 4:]
    sq = jnp.sum(b0 * b0, axis=-1, keepdims=True)
    big = sq > NORM_SQ_FLOOR
    inv = jnp.where(big, 1.0 / jnp.sqrt(jnp.where(big, sq, 1.0)), 1.0)
    c0, ce = b0 * inv, be * inv
    r0, w0 = c0[:, :3], c0[:, 3:]
    re, we = ce[:, :3], ce[:, 3:]
    return quat_rotate(c0, vertices) + 2.0 * (w0 * re - we * r0 + _cross(r0, re))


# --- convenience ---------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("parents", "method"))
def _deform(vertices, joint_index, weight, rest, parents, rotations, root_translation, method):
    world, posed = _forward_kinematics(rest, parents, rotations, root_translation)
    blend = linear_blend if method == "lbs" else dual_quaternion_blend
    return blend(vertices, joint_index, weight, world, rest, posed)


def deform(vertices, joint_index, weight, rest, parents, rotations, root_translation=None,
           method: str = "lbs"):
    """Skin a mesh: :func:`forward_kinematics`, then :func:`linear_blend` (``"lbs"``) or
    :func:`dual_quaternion_blend` (``"dqs"``).

    Parameters
    ----------
    vertices : (N, 3) float
    joint_index : (N, I) int
    weight : (N, I) float
    rest : (J, 3) float
    parents : (J,) int, concrete
        Static: checked on the host, then each hierarchy compiles once.
    rotations : (J, 4) or (J, 3, 3) float
        One pose. For a batch, ``jax.vmap(lambda r: deform(..., r))(rotations)`` with
        ``rotations`` of shape ``(B, J, 4)`` or ``(B, J, 3, 3)``.
    root_translation : (3,) float, optional
    method : {"lbs", "dqs"}

    Returns
    -------
    (N, 3) float
        Posed vertices.
    """
    if method not in METHODS:
        raise InputError(f"deform: method must be one of {METHODS}, got {method!r}.")
    rest, parents, rotations, root_translation = _pose_arguments(
        "deform", rest, parents, rotations, root_translation)
    return _deform(jnp.asarray(vertices), jnp.asarray(joint_index), jnp.asarray(weight), rest,
                   parents, rotations, root_translation, method)
