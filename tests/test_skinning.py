import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import jaxskel  # noqa: F401  (float64)
from jaxskel import skinning as sk

# A chain with a branch: 0 → 1 → 2 → 3, and 1 → 4.
PARENTS = (-1, 0, 1, 2, 1)
# Compiling dominates this file's time: the tests share one rig shape (N = 200, I = 3, J = 5)
# and always pass a root translation, so that they reuse each other's compiled kernels.
NO_TRANSLATION = np.zeros(3)


def _rig(rng, n=200, influences=3):
    rest = rng.normal(size=(len(PARENTS), 3))
    v = rng.normal(size=(n, 3))
    idx = rng.integers(0, len(PARENTS), size=(n, influences))
    w = rng.random((n, influences))
    w[:, -1] = 0.0  # a padding slot
    return v, idx, w / w.sum(1, keepdims=True), rest


def _same_rotation(q, ref, atol=1e-12):
    """Quaternions equal up to sign, row by row."""
    q, ref = np.asarray(q), np.asarray(ref)
    s = np.sign(np.sum(q * ref, axis=-1, keepdims=True))
    np.testing.assert_allclose(q * s, ref, atol=atol)


def test_quaternion_helpers_match_scipy():
    r = Rotation.random(200, random_state=0)
    r2 = Rotation.random(200, random_state=1)
    q, m = r.as_quat(), r.as_matrix()
    np.testing.assert_allclose(sk.quat_to_matrix(q), m, atol=1e-12)
    _same_rotation(sk.matrix_to_quat(m), q)
    _same_rotation(sk.quat_multiply(q, r2.as_quat()), (r * r2).as_quat())
    v = np.random.default_rng(2).normal(size=(200, 3))
    np.testing.assert_allclose(sk.quat_rotate(q, v), r.apply(v), atol=1e-12)
    rotvec = r.as_rotvec()
    _same_rotation(sk.quat_from_axis_angle(rotvec, np.linalg.norm(rotvec, axis=1)), q)
    # Non-unit quaternions give the rotation of q/|q|, as in scipy.
    np.testing.assert_allclose(sk.quat_to_matrix(3.0 * q), m, atol=1e-12)


def _awkward_rotations():
    """Half turns about the axes and random axes, the identity, and a 120° turn about (1, 1, 1)
    (where all four of Shepperd's diagonal terms tie)."""
    axes = np.concatenate([np.eye(3), np.random.default_rng(3).normal(size=(8, 3))])
    half = Rotation.from_rotvec(np.pi * axes / np.linalg.norm(axes, axis=1, keepdims=True))
    return Rotation.concatenate([half, Rotation.identity(),
                                 Rotation.from_matrix(np.roll(np.eye(3), 1, axis=0))])


def test_half_turns_and_their_gradients_are_finite():
    r = _awkward_rotations()
    m = r.as_matrix()
    q = sk.matrix_to_quat(m)
    assert np.all(np.isfinite(q))
    _same_rotation(q, r.as_quat())
    np.testing.assert_allclose(sk.quat_to_matrix(q), m, atol=1e-12)
    jac = jax.jit(jax.jacobian(sk.matrix_to_quat))(jnp.asarray(m))
    assert np.all(np.isfinite(jac))


@pytest.mark.parametrize("method", sk.METHODS)
def test_identity_pose_leaves_vertices_unchanged(method, rng):
    v, idx, w, rest = _rig(rng)
    J = len(PARENTS)
    for rot in (np.tile([0.0, 0, 0, 1], (J, 1)), np.tile(np.eye(3), (J, 1, 1))):
        out = sk.deform(v, idx, w, rest, PARENTS, rot, NO_TRANSLATION, method=method)
        np.testing.assert_allclose(out, v, atol=1e-12)


def _explicit_fk(rest, parents, rots: Rotation, t):
    """Reference forward kinematics with scipy, joint by joint."""
    world, pos = [], []
    for j, p in enumerate(parents):
        if p < 0:
            world.append(rots[j])
            pos.append(rest[j] + t)
        else:
            world.append(world[p] * rots[j])
            pos.append(pos[p] + world[p].apply(rest[j] - rest[p]))
    return world, np.array(pos)


@pytest.mark.parametrize("method", sk.METHODS)
def test_all_weight_on_one_joint_moves_rigidly(method, rng):
    v, _, _, rest = _rig(rng)
    rots = Rotation.random(len(PARENTS), random_state=4)
    t = np.array([0.3, -0.2, 0.5])
    world, pos = _explicit_fk(rest, PARENTS, rots, t)
    wq, pj = sk.forward_kinematics(rest, PARENTS, rots.as_quat(), t)
    np.testing.assert_allclose(pj, pos, atol=1e-12)
    _same_rotation(wq, np.array([r.as_quat() for r in world]))
    for k in range(len(PARENTS)):
        idx = np.tile([k, 0, 3], (len(v), 1))  # the other slots are padding
        w = np.tile([1.0, 0.0, 0.0], (len(v), 1))
        ref = world[k].apply(v - rest[k]) + pos[k]
        for rot in (rots.as_quat(), rots.as_matrix()):
            out = sk.deform(v, idx, w, rest, PARENTS, rot, t, method=method)
            np.testing.assert_allclose(out, ref, atol=1e-12)


def _qmul(a, b):
    """Hamilton product, scalar-last, in numpy."""
    (ax, ay, az), aw, (bx, by, bz), bw = a[:3], a[3], b[:3], b[3]
    return np.array([aw * bx + bw * ax + ay * bz - az * by, aw * by + bw * ay + az * bx - ax * bz,
                     aw * bz + bw * az + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz])


def _reference_blends(v, idx, w, rest, rots: Rotation, t):
    """LBS and DQS (Kavan et al. 2007) vertex by vertex in numpy, on scipy's forward kinematics."""
    world, pos = _explicit_fk(rest, PARENTS, rots, t)
    mats = [np.hstack([r.as_matrix(), (p - r.apply(c))[:, None]]) for r, p, c in
            zip(world, pos, rest, strict=True)]
    real = [r.as_quat() for r in world]
    dual = [0.5 * _qmul(np.append(m[:, 3], 0.0), q)
            for m, q in zip(mats, real, strict=True)]
    lbs, dqs = [], []
    for x, js, ws in zip(v, idx, w, strict=True):
        lbs.append(sum(wi * mats[j] for j, wi in zip(js, ws, strict=True)) @ np.append(x, 1.0))
        pivot = real[js[np.argmax(ws)]]
        s = [wi * np.sign(real[j] @ pivot) for j, wi in zip(js, ws, strict=True)]
        b0 = sum(si * real[j] for j, si in zip(js, s, strict=True))
        be = sum(si * dual[j] for j, si in zip(js, s, strict=True))
        b0, be = b0 / np.linalg.norm(b0), be / np.linalg.norm(b0)
        conj = b0 * [-1, -1, -1, 1]
        dqs.append(Rotation.from_quat(b0).apply(x) + 2.0 * _qmul(be, conj)[:3])
    return np.array(lbs), np.array(dqs)


def test_blends_match_a_per_vertex_reference(rng):
    v, idx, w, rest = _rig(rng)
    rots = Rotation.random(len(PARENTS), random_state=6)
    t = np.array([0.1, 0.2, -0.3])
    lbs, dqs = _reference_blends(v[:20], idx[:20], w[:20], rest, rots, t)
    for method, ref in (("lbs", lbs), ("dqs", dqs)):
        out = np.asarray(sk.deform(v, idx, w, rest, PARENTS, rots.as_quat(), t, method=method))
        np.testing.assert_allclose(out[:20], ref, atol=1e-12)
    # LBS's gather path, which rigs of more than LBS_DENSE_MAX_JOINTS joints take.
    wq, pj = sk.forward_kinematics(rest, PARENTS, rots.as_quat(), t)
    gather = jax.jit(lambda *a: sk._linear_blend(*a, dense=False))
    np.testing.assert_allclose(gather(v[:20], idx[:20], w[:20], wq, rest, pj), lbs, atol=1e-12)
    # The two differ where a vertex's joints turn differently.
    assert np.abs(lbs - dqs).max() > 1e-2


# Each case compiles a program of its own; the two cover both methods and both kinds of rotation.
CASES = [("lbs", "matrix"), ("dqs", "quaternion")]


def _pose(r: Rotation, kind: str) -> np.ndarray:
    return r.as_quat() if kind == "quaternion" else r.as_matrix()


@pytest.mark.parametrize(("method", "kind"), CASES)
def test_vmap_over_poses_equals_a_loop(method, kind, rng):
    v, idx, w, rest = _rig(rng)
    rots = _pose(Rotation.random(5 * len(PARENTS), random_state=5), kind)
    batch = rots.reshape(5, len(PARENTS), *rots.shape[1:])  # (5, J, 4) or (5, J, 3, 3)
    f = jax.vmap(lambda r: sk.deform(v, idx, w, rest, PARENTS, r, NO_TRANSLATION, method=method))
    got = np.asarray(f(jnp.asarray(batch)))
    ref = np.stack([sk.deform(v, idx, w, rest, PARENTS, r, NO_TRANSLATION, method=method)
                    for r in batch])
    assert got.shape == (5, len(v), 3)
    np.testing.assert_allclose(got, ref, atol=1e-12)


def _ringed_cylinder(radius=0.2, height=2.0, sections=32, rings=81):
    """A closed cylinder along z with ``rings`` rings of vertices on its side (trimesh's own
    cylinder has only the two end rings, which skinning cannot bend)."""
    half = height / 2
    z = np.linspace(-half, half, rings)
    profile = [[0.0, -half]] + [[radius, zz] for zz in z] + [[0.0, half]]
    return trimesh.creation.revolve(np.array(profile), sections=sections)


def test_a_90_degree_bend_loses_less_volume_with_dqs(capsys):
    mesh = _ringed_cylinder()
    assert mesh.is_watertight and mesh.is_winding_consistent
    v = np.asarray(mesh.vertices)
    rest = np.array([[0.0, 0, -1], [0, 0, 0], [0, 0, 1]])
    parents = (-1, 0, 1)
    # The upper half follows the middle joint, the lower half the root, blended by a logistic
    # of z over a width of 0.3 about the middle joint.
    s = 1.0 / (1.0 + np.exp(-v[:, 2] / 0.3))
    idx = np.tile([0, 1], (len(v), 1))
    w = np.stack([1.0 - s, s], axis=1)
    rot = np.stack([[0.0, 0, 0, 1], Rotation.from_euler("x", 90, degrees=True).as_quat(),
                    [0, 0, 0, 1]])
    v0 = mesh.volume
    loss = {}
    for method in sk.METHODS:
        out = np.asarray(sk.deform(v, idx, w, rest, parents, rot, method=method))
        assert np.all(np.isfinite(out))
        loss[method] = 100.0 * (v0 - trimesh.Trimesh(out, mesh.faces, process=False).volume) / v0
    with capsys.disabled():
        print(f"\n90° bend of a cylinder (r 0.2, h 2, 32 sections, 81 rings, logistic width "  # noqa: T201
              f"0.3): volume loss LBS {loss['lbs']:.2f}%, DQS {loss['dqs']:.2f}%")
    assert loss["lbs"] > 1.0  # LBS collapses at the elbow ...
    assert abs(loss["dqs"]) < loss["lbs"]  # ... and DQS much less, gaining or losing


@pytest.mark.parametrize(("method", "kind"), CASES[::-1])
def test_gradient_at_the_identity_pose_is_finite(method, kind, rng):
    v, idx, w, rest = _rig(rng)
    c = rng.normal(size=v.shape)
    identity = jnp.asarray(_pose(Rotation.identity(len(PARENTS)), kind))
    g = jax.jit(jax.grad(lambda r: jnp.sum(c * sk.deform(v, idx, w, rest, PARENTS, r,
                                                         NO_TRANSLATION, method=method))))
    g = np.asarray(g(identity))
    assert np.all(np.isfinite(g)) and np.any(g != 0)


# Out of topological order (the first three), an index below -1, and the wrong length.
@pytest.mark.parametrize("parents", [(-1, 2, 0), (0, -1, 1), (-1, 0, 3), (-1, -2, 1), (-1, 0)])
def test_bad_parents_raise(parents):
    rest = np.zeros((3, 3))
    rot = np.tile([0.0, 0, 0, 1], (3, 1))
    with pytest.raises(ValueError):
        sk.forward_kinematics(rest, parents, rot)
    with pytest.raises(ValueError):
        sk.deform(np.zeros((1, 3)), np.zeros((1, 1), int), np.ones((1, 1)), rest, parents, rot)


def test_a_forest_moves_every_root():
    rest = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    _, p = sk.forward_kinematics(rest, np.array([-1, 0, -1]), np.tile([0.0, 0, 0, 1], (3, 1)),
                                 np.array([0.0, 0, 2]))
    np.testing.assert_allclose(p, rest + [0, 0, 2], atol=1e-15)
