"""Equality constraints in generalized coordinates (seed slide 9), kinematic loops, and inverse
kinematics by optimization (slide 2).

Constrained dynamics solve the linear system in (q̈, λ)::

    M(q) q̈ + b(q, q̇) = τ + J(q)ᵀ λ
    J(q) q̈ + J̇(q) q̇ = -2α J q̇ - β² φ(q)      (Baumgarte stabilization; α = β = 0: the seed's form)

with φ(q) = 0 the constraints and J = ∂φ/∂q (on the manifold: ∂φ/∂v).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .batch import batched
from .dynamics import mass_and_bias, spatial_accelerations, spatial_velocities
from .kinematics import body_frames, integrate, jacobian, link_poses, motion_subspaces
from .model import Model
from .spatial import cross_bl, rotate_bl


def kkt_dynamics(M, b, tau, J, drift, rhs_stab=None):
    """Solve ``[[M, -Jᵀ], [-J, 0]] [q̈; λ] = [τ - b; J̇q̇ + stab]`` (slide 9, the seed's sign layout),
    one system or a batch of them (leading axes)."""
    nv, m = M.shape[-1], J.shape[-2]
    K = np.zeros(M.shape[:-2] + (nv + m, nv + m))
    K[..., :nv, :nv], K[..., :nv, nv:], K[..., nv:, :nv] = M, -np.swapaxes(J, -1, -2), -J
    rhs = np.concatenate([tau - b, drift + (0.0 if rhs_stab is None else rhs_stab)], axis=-1)
    sol = np.linalg.solve(K, rhs[..., None])[..., 0]
    return sol[..., :nv], sol[..., nv:]


@batched
def link_bias_acceleration(model: Model, q: np.ndarray, v: np.ndarray, link: str) -> np.ndarray:
    """``J̇ q̇`` of the link origin's linear Jacobian: its classical acceleration at q̈ = 0, no gravity.

    The forward pass of RNEA (slide 11) with q̈ = 0 gives the body's spatial acceleration at the
    world origin, ``ẍ = Σ ṡ_c q̇_c`` (``ṡ_c = ẋ_body(c) × s_c``); the origin P of the link then has
    ``a_P = a_O + ω̇ × p + ω × v_P`` with ``v_P = v_O + ω × p`` (slide 4, differentiated in time)."""
    body, T_bl = model.links[link]
    if body < 0:
        return np.zeros((q.shape[0], 3))
    R, p = body_frames(model, q)
    s = motion_subspaces(model, R, p)
    qd = np.ascontiguousarray(v.T)
    xd = spatial_velocities(model, s, qd)  # ẋ_i of every body
    xdd = spatial_accelerations(model, s, xd, qd, np.zeros_like(qd), np.zeros(3))[body]
    w, point = xd[body, :3], p[body] + rotate_bl(R[body], T_bl[:3, 3, None])
    v_point = xd[body, 3:] + cross_bl(w, point)
    return (xdd[3:] + cross_bl(xdd[:3], point) + cross_bl(w, v_point)).T


@batched
def link_origin(model: Model, q: np.ndarray, link: str) -> np.ndarray:
    """The world position of a link's origin, ``p_body + R_body p_body_link``: its body's frame and the
    link's fixed offset only. The loop residual from every link's pose
    (:func:`~reference.kinematics.link_poses`) took 135-142 µs a state on the default loops, from the two
    origins 59-73 µs (the same numbers), at each of their 16000 KKT solves."""
    body, T_bl = model.links[link]
    if body < 0:
        return np.broadcast_to(T_bl[:3, 3], (q.shape[0], 3))
    R, p = body_frames(model, q)
    return (p[body] + rotate_bl(R[body], T_bl[:3, 3, None])).T


@dataclass(frozen=True)
class LoopClosure:
    """``φ(q) = p_a(q) - p_b(q) = 0``: the origins of links a and b coincide (a ball joint),
    e.g. two arms holding hands or the coupler pin of a four-bar linkage. Each method takes one
    state or a batch.

    ``axes`` picks the world components constrained: a planar loop keeps only its two in-plane
    rows (the third row of J is identically zero and would make the KKT matrix singular)."""

    link_a: str
    link_b: str
    axes: tuple[int, ...] = (0, 1, 2)

    def residual(self, model: Model, q) -> np.ndarray:
        """``φ(q)``, for one q or a batch (a trajectory), from the two links' origins (:func:`link_origin`)."""
        return (link_origin(model, q, self.link_a) - link_origin(model, q, self.link_b))[..., list(self.axes)]

    def jacobian(self, model: Model, q) -> np.ndarray:
        """``∂φ/∂v`` (len(axes) × nv): difference of the links' world linear Jacobians."""
        J = jacobian(model, q, self.link_a)[..., 3:, :] - jacobian(model, q, self.link_b)[..., 3:, :]
        return J[..., list(self.axes), :]

    def drift(self, model: Model, q, v) -> np.ndarray:
        """``J̇ q̇``: the classical acceleration of ``p_a - p_b`` at q̈ = 0 (slide 9's ``J̇(q) q̇``)."""
        a = link_bias_acceleration(model, q, v, self.link_a) - link_bias_acceleration(model, q, v, self.link_b)
        return a[..., list(self.axes)]


def constrained_dynamics(model: Model, q, v, tau, constraint: LoopClosure, alpha=0.0, beta=0.0):
    """``(q̈, λ)`` under the constraint (slide 9), with Baumgarte terms ``2α φ̇ + β² φ``.

    One state or a batch; ``alpha`` and ``beta`` may be one per state of the batch."""
    q, v = np.asarray(q, float), np.asarray(v, float)
    M, b = mass_and_bias(model, q, v)
    J = constraint.jacobian(model, q)
    alpha, beta = np.asarray(alpha, float)[..., None], np.asarray(beta, float)[..., None]
    stab = 2 * alpha * np.einsum("...ij,...j->...i", J, v) + beta**2 * constraint.residual(model, q)
    return kkt_dynamics(M, b, np.asarray(tau, float), J, constraint.drift(model, q, v), stab)


def project_configuration(model: Model, constraint: LoopClosure, q, tol: float = 1e-14, max_iter: int = 50):
    """A q on the constraint manifold φ(q) = 0 near ``q``: Newton steps ``q ← q ⊕ (-J⁺ φ)`` (the
    minimum-norm step of the linearized constraint), until ``‖φ‖∞ ≤ tol``."""
    q = np.asarray(q, float)
    for _ in range(max_iter):
        phi = constraint.residual(model, q)
        if np.abs(phi).max() <= tol:
            return q
        q = integrate(model, q, -np.linalg.lstsq(constraint.jacobian(model, q), phi, rcond=None)[0])
    raise RuntimeError(f"no configuration with φ = 0 found near q (‖φ‖ = {np.abs(phi).max():.1e})")


def project_velocity(model: Model, constraint: LoopClosure, q, v) -> np.ndarray:
    """The velocity closest to ``v`` (Euclidean) that the constraint allows: ``(I - J⁺J) v``, so φ̇ = J v = 0."""
    J = constraint.jacobian(model, q)
    return v - np.linalg.lstsq(J, J @ v, rcond=None)[0]


def inverse_kinematics(model: Model, link: str, target: np.ndarray, q_preferred: np.ndarray,
                       q_start: np.ndarray | None = None, axes=(0, 1, 2), tol: float = 1e-10) -> np.ndarray:
    """``q = argmin_{q̂ : x = h(q̂)} ‖q̂ - q*‖`` (slide 2): of all configurations that put the link
    origin at ``target``, the one closest to the preferred ``q*`` (SLSQP, analytic Jacobians).
    ``axes`` picks the world components constrained (a planar arm reaches only two). Fixed-base
    models (q is a vector space)."""
    if model.floating_base:
        raise ValueError("inverse_kinematics works in a vector space of q: use a fixed-base model")
    q_pref, axes = np.asarray(q_preferred, float), list(axes)

    def h(q):
        return (link_poses(model, q)[link][:3, 3] - target)[axes]

    result = scipy.optimize.minimize(
        lambda q: 0.5 * np.sum((q - q_pref) ** 2), q_pref if q_start is None else q_start,
        jac=lambda q: q - q_pref, method="SLSQP",
        constraints=[{"type": "eq", "fun": h, "jac": lambda q: jacobian(model, q, link)[3:][axes]}],
        options={"ftol": tol, "maxiter": 500},
    )
    if not result.success or np.linalg.norm(h(result.x)) > 1e-6:
        raise RuntimeError(f"inverse kinematics for {link!r} did not converge: {result.message}")
    return result.x


__all__ = ["LoopClosure", "constrained_dynamics", "inverse_kinematics", "kkt_dynamics", "link_bias_acceleration",
           "project_configuration", "project_velocity"]
