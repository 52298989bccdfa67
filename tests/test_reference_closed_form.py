"""The reference against closed forms: a pendulum, and the seed's planar 2-link arm (slide 10) in
its implicit, explicit and URDF forms against a textbook formula."""

from __future__ import annotations

import numpy as np
import pytest

import reference as rd
from models import synthetic
from reference import constraints, pointmass as pm

TOL = 1e-12  # closed forms of O(1) numbers: a few ulps of accumulated rounding
M1, M2, L1, L2 = 1.3, 0.7, 0.6, 0.4


def spong_two_link(q, qd, m1=M1, m2=M2, l1=L1, l2=L2, g=9.81):
    """Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control* (2006), §7.4.1, the planar elbow
    manipulator, with point masses at the link ends (l_c = l, I = 0): (M, c, gravity)."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M = np.array([[(m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2, m2 * l2**2 + m2 * l1 * l2 * c2],
                  [m2 * l2**2 + m2 * l1 * l2 * c2, m2 * l2**2]])
    hh = -m2 * l1 * l2 * s2
    c = np.array([hh * (2 * qd[0] * qd[1] + qd[1] ** 2), -hh * qd[0] ** 2])
    grav = np.array([(m1 + m2) * g * l1 * np.cos(q[0]) + m2 * g * l2 * np.cos(q[0] + q[1]),
                     m2 * g * l2 * np.cos(q[0] + q[1])])
    return M, c, grav


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    path = synthetic.write(synthetic.two_link_arm_urdf(M1, M2, L1, L2), tmp_path_factory.mktemp("arm") / "arm.urdf")
    return rd.load_urdf(path)


def test_pendulum(tmp_path, rng):
    m, l, ic = 2.0, 0.7, 0.03
    model = rd.load_urdf(synthetic.write(synthetic.pendulum_urdf(m, l, ic), tmp_path / "p.urdf"))
    for theta, omega in rng.uniform(-3, 3, (5, 2)):
        q, v = np.array([theta]), np.array([omega])
        assert rd.crba(model, q)[0, 0] == pytest.approx(ic + m * l**2, abs=TOL)
        assert rd.gravity(model, q)[0] == pytest.approx(m * 9.81 * l * np.cos(theta), abs=TOL)
        assert rd.bias(model, q, v)[0] == pytest.approx(m * 9.81 * l * np.cos(theta), abs=TOL)  # c = 0
        assert rd.kinetic_energy(model, q, v) == pytest.approx(0.5 * (ic + m * l**2) * omega**2, abs=TOL)


def test_two_link_arm_urdf_matches_textbook(arm, rng):
    for _ in range(10):
        q, qd = rng.uniform(-3, 3, 2), rng.normal(size=2)
        M, c, grav = spong_two_link(q, qd)
        np.testing.assert_allclose(rd.crba(arm, q), M, atol=TOL)
        np.testing.assert_allclose(rd.coriolis(arm, q, qd), c, atol=TOL)
        np.testing.assert_allclose(rd.gravity(arm, q), grav, atol=TOL)


def test_seed_explicit_and_implicit_forms_agree(arm, rng):
    """Slide 5 (implicit KKT and its solved form), slide 7 (explicit KKT and M = JᵀDJ), the URDF."""
    for _ in range(10):
        q, qd, tau = rng.uniform(-3, 3, 2), rng.normal(size=2), np.zeros(2)
        M, c, qdd = pm.explicit_dynamics(q, qd, tau, M1, M2, L1, L2)
        M_ref, c_ref, _ = spong_two_link(q, qd)
        np.testing.assert_allclose(M, M_ref, atol=TOL)
        np.testing.assert_allclose(c, c_ref, atol=TOL)
        np.testing.assert_allclose(rd.forward_dynamics(arm, q, qd, tau), qdd, atol=1e-10)
        xdd_kkt, f_c, qdd_kkt = pm.explicit_kkt(q, qd, M1, M2, L1, L2)
        np.testing.assert_allclose(qdd_kkt, qdd, atol=1e-10)
        x = pm.h(q, L1, L2)
        xd = pm.h_jacobian(q, L1, L2) @ qd
        xdd_expected = pm.h_jacobian(q, L1, L2) @ qdd + pm.h_jacobian_dot(q, qd, L1, L2) @ qd
        np.testing.assert_allclose(xdd_kkt, xdd_expected, atol=1e-10)
        xdd, _ = pm.implicit_dynamics(x, xd, M1, M2)
        np.testing.assert_allclose(xdd, xdd_expected, atol=1e-10)
        np.testing.assert_allclose(pm.implicit_dynamics_closed_form(x, xd, M1, M2), xdd, atol=1e-10)
        np.testing.assert_allclose(pm.phi(x, L1, L2), 0, atol=TOL)
        # the constraint force does no work along the manifold: J_hᵀ f_c = 0 (slide 7)
        np.testing.assert_allclose(pm.h_jacobian(q, L1, L2).T @ f_c, 0, atol=1e-10)


def test_constrained_inertia_and_gauss_principle(rng):
    D = pm.point_mass_matrix(M1, M2)
    x = pm.h(rng.uniform(-3, 3, 2), L1, L2)
    J = pm.phi_jacobian(x)
    A = pm.constrained_inertia_inverse(D, J)
    np.testing.assert_allclose(J @ A, 0, atol=TOL)  # no acceleration in the constrained directions
    assert np.linalg.matrix_rank(A, tol=1e-9) == 2  # rank(A) = dim(q)
    for eps in (1e4, 1e6, 1e8):  # (D + εJᵀJ)⁻¹ -> A with error O(1/ε)
        assert np.abs(pm.penalty_inertia_inverse(D, J, eps) - A).max() < 10 / eps
    # Gauss: minimize (a - ẍ0)ᵀ D (a - ẍ0) s.t. J a = -J̇ẋ gives the constrained dynamics (slide 6)
    xd = pm.h_jacobian(np.zeros(2), L1, L2) @ rng.normal(size=2) * 0  # stationary: ẋ = 0
    f = pm.gravity_force(M1, M2) + rng.normal(size=4)
    a = pm.gauss_principle(D, np.linalg.solve(D, f), J, -pm.phi_jacobian(xd) @ xd)
    np.testing.assert_allclose(a, A @ f, atol=1e-10)
    xd = rng.normal(size=4)
    xd -= np.linalg.pinv(J) @ (J @ xd)  # a velocity tangent to the constraint manifold
    a = pm.gauss_principle(D, np.linalg.solve(D, f), J, -pm.phi_jacobian(xd) @ xd)
    np.testing.assert_allclose(a, pm.implicit_dynamics(x, xd, M1, M2, f)[0], atol=1e-10)


def test_inverse_kinematics_picks_the_closest_solution(arm, rng):
    for _ in range(5):
        q_true, q_pref = rng.uniform(-2.5, 2.5, 2), rng.uniform(-2.5, 2.5, 2)
        tip = pm.h(q_true, L1, L2)[2:]
        q_closed = pm.inverse_kinematics(tip, q_pref, L1, L2)
        np.testing.assert_allclose(pm.h(q_closed, L1, L2)[2:], tip, atol=1e-12)
        target = np.array([tip[0], 0.0, tip[1]])  # the URDF arm moves in the world x-z plane
        q_opt = constraints.inverse_kinematics(arm, "tip", target, q_pref, q_start=q_closed + 0.05, axes=(0, 2))
        np.testing.assert_allclose(rd.link_poses(arm, q_opt)["tip"][:3, 3], target, atol=1e-8)
        assert np.linalg.norm(q_opt - q_pref) <= np.linalg.norm(q_closed - q_pref) + 1e-6
