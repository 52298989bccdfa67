"""The seed's worked example (slides 5-10): a planar 2-link arm of point masses, in implicit
Cartesian form (x, φ(x) = 0, the KKT system) and explicit form (x = h(q), M = JᵀDJ), plus the
constrained inertia and the Gauss principle. Gravity acts along -y of the arm's plane.

``x = (x1, x2, x3, x4)``: the elbow mass m1 at (x1, x2), the tip mass m2 at (x3, x4).
"""

from __future__ import annotations

import numpy as np

G = 9.81


def point_mass_matrix(m1: float, m2: float) -> np.ndarray:
    """``D = diag(m1, m1, m2, m2)`` (slide 10)."""
    return np.diag([m1, m1, m2, m2])


def gravity_force(m1: float, m2: float) -> np.ndarray:
    """``f = D (0, -g, 0, -g)``: the weights of the two point masses."""
    return np.array([0.0, -m1 * G, 0.0, -m2 * G])


# ------------------------------------------------------------------ explicit constraints, x = h(q)


def h(q, l1, l2) -> np.ndarray:
    """Forward kinematics ``x = h(q)`` (slide 10)."""
    q1, q12 = q[0], q[0] + q[1]
    return np.array([l1 * np.cos(q1), l1 * np.sin(q1),
                     l1 * np.cos(q1) + l2 * np.cos(q12), l1 * np.sin(q1) + l2 * np.sin(q12)])


def h_jacobian(q, l1, l2) -> np.ndarray:
    """``J_h = ∂h/∂q`` (slide 10)."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-l1 * s1, 0.0], [l1 * c1, 0.0],
                     [-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def h_jacobian_dot(q, qd, l1, l2) -> np.ndarray:
    """``J̇_h = Σ_i ∂J_h/∂q_i q̇_i``."""
    w1, w12 = qd[0], qd[0] + qd[1]
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-l1 * c1 * w1, 0.0], [-l1 * s1 * w1, 0.0],
                     [-l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12],
                     [-l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12]])


def explicit_dynamics(q, qd, tau, m1, m2, l1, l2, f=None):
    """``(M, c, q̈)`` with ``M = JᵀDJ``, ``c = JᵀDJ̇q̇``, ``τ_f = Jᵀ f`` (slide 7), ``M q̈ + c = τ + Jᵀf``."""
    D = point_mass_matrix(m1, m2)
    f = gravity_force(m1, m2) if f is None else f
    J, Jd = h_jacobian(q, l1, l2), h_jacobian_dot(q, qd, l1, l2)
    M, c = J.T @ D @ J, J.T @ D @ Jd @ qd
    return M, c, np.linalg.solve(M, tau + J.T @ f - c)


def explicit_kkt(q, qd, m1, m2, l1, l2, f=None):
    """Slide 7's linear system in (ẍ, f_c, q̈): ``[[D,-1,0],[1,0,-J],[0,Jᵀ,0]] (ẍ,f_c,q̈) = (f, J̇q̇, 0)``."""
    D = point_mass_matrix(m1, m2)
    f = gravity_force(m1, m2) if f is None else f
    J, Jd = h_jacobian(q, l1, l2), h_jacobian_dot(q, qd, l1, l2)
    I, Z = np.eye(4), np.zeros
    K = np.block([[D, -I, Z((4, 2))], [I, Z((4, 4)), -J], [Z((2, 4)), J.T, Z((2, 2))]])
    sol = np.linalg.solve(K, np.concatenate([f, Jd @ qd, np.zeros(2)]))
    return sol[:4], sol[4:8], sol[8:]


# ------------------------------------------------------------------ implicit constraints, φ(x) = 0


def phi(x, l1, l2) -> np.ndarray:
    """``φ(x) = (x1² + x2² - l1², (x3-x1)² + (x4-x2)² - l2²)`` (slide 10)."""
    return np.array([x[0] ** 2 + x[1] ** 2 - l1**2, (x[2] - x[0]) ** 2 + (x[3] - x[1]) ** 2 - l2**2])


def phi_jacobian(x) -> np.ndarray:
    """``J_φ = ∂φ/∂x`` (slide 10)."""
    d1, d2 = x[0] - x[2], x[1] - x[3]
    return 2 * np.array([[x[0], x[1], 0.0, 0.0], [d1, d2, -d1, -d2]])


def implicit_dynamics(x, xd, m1, m2, f=None):
    """``(ẍ, λ)`` from slide 5's system ``[[D, -Jᵀ], [-J, 0]] (ẍ, λ) = (f, J̇ẋ)``."""
    D = point_mass_matrix(m1, m2)
    f = gravity_force(m1, m2) if f is None else f
    J, Jd = phi_jacobian(x), phi_jacobian(xd)  # φ is quadratic: J̇ = J_φ(ẋ)
    K = np.block([[D, -J.T], [-J, np.zeros((2, 2))]])
    sol = np.linalg.solve(K, np.concatenate([f, Jd @ xd]))
    return sol[:4], sol[4:]


def implicit_dynamics_closed_form(x, xd, m1, m2, f=None):
    """``ẍ = D⁻¹ (f - Jᵀ (J D⁻¹ Jᵀ)⁻¹ (J̇ẋ + J D⁻¹ f))`` (slide 5, the solved form)."""
    D = point_mass_matrix(m1, m2)
    f = gravity_force(m1, m2) if f is None else f
    J, Jd = phi_jacobian(x), phi_jacobian(xd)
    Di = np.linalg.inv(D)
    lam = np.linalg.solve(J @ Di @ J.T, Jd @ xd + J @ Di @ f)
    return Di @ (f - J.T @ lam)


def constrained_inertia_inverse(D, J) -> np.ndarray:
    """``A = D⁻¹ - D⁻¹Jᵀ (J D⁻¹ Jᵀ)⁻¹ J D⁻¹`` (slide 6): ẍ = A f for a stationary system."""
    Di = np.linalg.inv(D)
    return Di - Di @ J.T @ np.linalg.solve(J @ Di @ J.T, J @ Di)


def penalty_inertia_inverse(D, J, eps: float) -> np.ndarray:
    """``(D + ε JᵀJ)⁻¹``, which tends to A as ε -> ∞ (slide 6, the matrix inversion lemma)."""
    return np.linalg.inv(D + eps * J.T @ J)


def gauss_principle(D, a0, J, b) -> np.ndarray:
    """``argmin_a (a - a0)ᵀ D (a - a0)  s.t.  J a = b`` (slide 6), by the null-space method:
    ``a = a_p + N z`` with ``J a_p = b``, ``JN = 0``, then an unconstrained least-squares in z."""
    a_p = np.linalg.lstsq(J, b, rcond=None)[0]
    _, sv, Vt = np.linalg.svd(J)
    N = Vt[np.sum(sv > 1e-12 * sv.max()):].T
    L = np.linalg.cholesky(D)  # (a - a0)ᵀ D (a - a0) = ‖Lᵀ (a_p + N z - a0)‖²
    z = np.linalg.lstsq(L.T @ N, L.T @ (a0 - a_p), rcond=None)[0]
    return a_p + N @ z


def inverse_kinematics(tip, q_preferred, l1, l2) -> np.ndarray:
    """Slide 2 for the 2-link arm: of the two closed-form solutions reaching ``tip``
    (elbow up/down), the one closest to ``q*``."""
    r2 = tip[0] ** 2 + tip[1] ** 2
    c2 = np.clip((r2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    candidates = []
    for q2 in (np.arccos(c2), -np.arccos(c2)):
        q1 = np.arctan2(tip[1], tip[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
        candidates.append(np.array([q1, q2]))
    return min(candidates, key=lambda q: np.linalg.norm(q - q_preferred))
