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

from .dynamics import mass_and_bias
from .kinematics import integrate, jacobian, link_poses
from .model import Model


def kkt_dynamics(M, b, tau, J, drift, rhs_stab=None):
    """Solve ``[[M, -Jᵀ], [-J, 0]] [q̈; λ] = [τ - b; J̇q̇ + stab]`` (slide 9, the seed's sign layout)."""
    nv, m = M.shape[0], J.shape[0]
    K = np.block([[M, -J.T], [-J, np.zeros((m, m))]])
    rhs = np.concatenate([tau - b, drift + (0.0 if rhs_stab is None else rhs_stab)])
    sol = np.linalg.solve(K, rhs)
    return sol[:nv], sol[nv:]


@dataclass(frozen=True)
class LoopClosure:
    """``φ(q) = p_a(q) - p_b(q) = 0``: the origins of links a and b coincide (a ball joint),
    e.g. two arms holding hands or the coupler pin of a four-bar linkage."""

    link_a: str
    link_b: str

    def residual(self, model: Model, q) -> np.ndarray:
        poses = link_poses(model, q)
        return poses[self.link_a][:3, 3] - poses[self.link_b][:3, 3]

    def jacobian(self, model: Model, q) -> np.ndarray:
        """``∂φ/∂v`` (3 × nv): difference of the links' world linear Jacobians."""
        return jacobian(model, q, self.link_a)[3:] - jacobian(model, q, self.link_b)[3:]

    def drift(self, model: Model, q, v) -> np.ndarray:
        """``J̇ q̇``: the classical acceleration of ``p_a - p_b`` at q̈ = 0 (central differences in time)."""
        h = 1e-6
        qp, qm = integrate(model, q, v * h), integrate(model, q, -v * h)
        return (self.jacobian(model, qp) - self.jacobian(model, qm)) @ v / (2 * h)


def constrained_dynamics(model: Model, q, v, tau, constraint: LoopClosure, alpha=0.0, beta=0.0):
    """``(q̈, λ)`` under the constraint (slide 9), with Baumgarte terms ``2α φ̇ + β² φ``."""
    M, b = mass_and_bias(model, q, v)
    J = constraint.jacobian(model, q)
    stab = 2 * alpha * (J @ v) + beta**2 * constraint.residual(model, q)
    return kkt_dynamics(M, b, np.asarray(tau, float), J, constraint.drift(model, q, v), stab)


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


__all__ = ["LoopClosure", "constrained_dynamics", "inverse_kinematics", "kkt_dynamics"]
