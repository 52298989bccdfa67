"""Spatial algebra (seed slide 4, Featherstone ch. 2): the vector forms against the 6×6 matrices,
transforms against the velocity-shift rule, quaternions against rotation matrices."""

from __future__ import annotations

import resource

import numpy as np
import pytest

from reference import spatial as sp

TOL = 1e-12


def test_cross_products_and_their_matrices(rng):
    a, b = rng.normal(size=(2, 5, 6))
    np.testing.assert_allclose(sp.cross(a[:, :3], b[:, :3]), np.cross(a[:, :3], b[:, :3]), atol=TOL)
    np.testing.assert_allclose(sp.skew(a[:, :3]) @ b[:, :3, None], np.cross(a[:, :3], b[:, :3])[..., None], atol=TOL)
    np.testing.assert_allclose(sp.cross_motion(a, b), (sp.motion_cross(a) @ b[..., None])[..., 0], atol=TOL)
    np.testing.assert_allclose(sp.cross_force(a, b), (sp.force_cross(a) @ b[..., None])[..., 0], atol=TOL)
    # crf = -crmᵀ: power is invariant, (a × m) · f + m · (a ×* f) = 0
    m = rng.normal(size=(5, 6))
    np.testing.assert_allclose(np.sum(sp.cross_motion(a, m) * b, -1) + np.sum(m * sp.cross_force(a, b), -1), 0, atol=TOL)


def test_spatial_inertia_and_its_parts(rng):
    mass, com = 2.5, rng.normal(size=3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    I_c = Q @ np.diag([0.1, 0.2, 0.25]) @ Q.T
    I = sp.spatial_inertia(mass, com, I_c)
    np.testing.assert_allclose(I, I.T, atol=TOL)
    m_back, c_back, I_back = sp.inertia_parts(I)
    assert m_back == mass
    np.testing.assert_allclose(c_back, com, atol=TOL)
    np.testing.assert_allclose(I_back, I_c, atol=TOL)
    x = rng.normal(size=6)
    I_O = I_c - mass * sp.skew(com) @ sp.skew(com)
    np.testing.assert_allclose(sp.inertia_times(mass, mass * com, I_O, x), I @ x, atol=TOL)


def test_motion_transform_is_the_velocity_shift(rng):
    """``X_b_a`` moves the reference point (v_b = v_a + ω × (o_b - o_a), o_b - o_a = p) and rotates into b's axes."""
    R = sp.axis_angle_matrix(np.array([0.0, 0.6, 0.8]), 0.7)
    p = rng.normal(size=3)
    w, v = rng.normal(size=(2, 3))
    out = sp.motion_transform(R, p) @ np.concatenate([w, v])
    np.testing.assert_allclose(out[:3], R.T @ w, atol=TOL)
    np.testing.assert_allclose(out[3:], R.T @ (v + np.cross(w, p)), atol=TOL)


def test_quaternions(rng):
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    R = sp.quat_to_matrix(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=TOL)
    back = sp.matrix_to_quat(R)
    np.testing.assert_allclose(np.abs(np.sum(back * q, -1)), 1, atol=TOL)  # q or -q
    r = rng.normal(size=(20, 3))
    np.testing.assert_allclose(sp.quat_rotate(q, r), (R @ r[..., None])[..., 0], atol=TOL)
    q2 = np.roll(q, 1, axis=0)
    np.testing.assert_allclose(sp.quat_to_matrix(sp.quat_multiply(q, q2)), R @ sp.quat_to_matrix(q2), atol=TOL)
    w = rng.normal(size=(20, 3))
    np.testing.assert_allclose(sp.quat_log(sp.quat_exp(w * 0.5)), w * 0.5, atol=1e-10)


def test_freed_arrays_are_reused_without_page_faults():
    """After :func:`reference.spatial.keep_freed_memory` (called when the reference is imported) an
    array of a batch's size, freed, is allocated again from the same pages: no page is faulted in
    (glibc's default would mmap it afresh each time: about 600 faults for 2.4 MB)."""
    if not sp.keep_freed_memory():
        pytest.skip("not glibc: mallopt is not available")
    np.ones(300_000)  # 2.4 MB, a talos_reduced rotation per body at B = 1024
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        np.ones(300_000)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before < 100


def test_the_loops_one_state_algebra_is_the_array_algebra(rng):
    """The compiled loops' tuple forms (one state) against the array functions they repeat."""
    m, c, w, v, h = rng.uniform(0.5, 2.0), *rng.normal(size=(4, 3))
    I_O = sp.spatial_inertia(m, h / m, np.diag([0.1, 0.2, 0.3]))
    rows = lambda A: tuple(tuple(r) for r in A)  # noqa: E731
    np.testing.assert_allclose(np.array(sp.parallel_axis3(m, tuple(c))), sp.parallel_axis(m, c), atol=TOL)
    T = np.eye(4)
    T[:3, :3] = I_O[:3, :3]
    assert np.array(sp.rows3(T)).tolist() == I_O[:3, :3].tolist()
    np.testing.assert_allclose(np.array(sp.cross3(tuple(w), tuple(v))), np.cross(w, v), atol=TOL)
    np.testing.assert_allclose(np.array(sp.rotate3(rows(I_O[:3, :3]), tuple(w))), I_O[:3, :3] @ w, atol=TOL)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    np.testing.assert_allclose(np.array(sp.quat_to_matrix3(tuple(quat))), sp.quat_to_matrix(quat), atol=TOL)
    n, f = sp.inertia_times3(m, tuple(h), rows(I_O[:3, :3]), tuple(w), tuple(v))
    np.testing.assert_allclose(np.concatenate([n, f]), I_O @ np.concatenate([w, v]), atol=TOL)


def test_a_free_joints_integrate_and_difference_loops_are_the_quaternion_algebra(rng):
    """``q ⊕ v`` and ``q1 ⊖ q0`` of a free joint (numba loops over the states, one state's quaternions as
    tuples) against the batched algebra above: ``p + quat_rotate(quat, v_lin)``, ``quat ⊗ quat_exp(ω)``
    normalized; ``quat_rotate(quat0⁻¹, p1 - p0)``, ``quat_log(quat0⁻¹ ⊗ quat1)``. Rotation vectors from 1e-9
    (the Taylor branch) to 3 rad (``quat0⁻¹ ⊗ quat1`` with a negative scalar: the shorter of ±q)."""
    import reference as rd
    from models import catalog

    robot = catalog.get("solo12")
    model = rd.load_urdf(robot.path, robot.floating_base)
    q = rd.random_configuration(model, rng, 60)
    v = rng.normal(size=(60, model.nv)) * np.repeat([1e-9, 1e-3, 1.0, 3.0], 15)[:, None]
    quat, w = q[:, 3:7], v[:, 3:6]
    moved = sp.quat_multiply(quat, sp.quat_exp(w))
    q1 = rd.integrate(model, q, v)
    np.testing.assert_array_equal(q1[:, :3], q[:, :3] + sp.quat_rotate(quat, v[:, :3]))
    np.testing.assert_array_equal(q1[:, 3:7], moved / np.linalg.norm(moved, axis=-1, keepdims=True))
    np.testing.assert_array_equal(q1[:, 7:], q[:, 7:] + v[:, 6:])
    inverse = quat * [-1.0, -1.0, -1.0, 1.0]
    back = rd.difference(model, q, q1)
    assert np.any(sp.quat_multiply(inverse, q1[:, 3:7])[:, 3] < 0)  # the shorter-of-±q branch is taken
    np.testing.assert_allclose(back[:, :3], sp.quat_rotate(inverse, q1[:, :3] - q[:, :3]), rtol=0, atol=4e-15)
    np.testing.assert_allclose(back[:, 3:6], sp.quat_log(sp.quat_multiply(inverse, q1[:, 3:7])), rtol=0, atol=4e-15)
    np.testing.assert_allclose(rd.difference(model, q[0], q1[0]), back[0], rtol=0, atol=0)  # one state: the same
