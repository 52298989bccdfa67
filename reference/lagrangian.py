"""The same dynamics from the Lagrangian and the Hamiltonian (seed slides 12-16), as cross-checks.

``M(q) q̈ + c(q, q̇) + ∂P/∂q = τ`` with ``c_k = Σ_ij Γ_ij,k q̇_i q̇_j`` and the Christoffel symbols
``Γ_ij,k = ½ (∂M_ik/∂q_j + ∂M_jk/∂q_i - ∂M_ij/∂q_k)``; ``H = ½ pᵀ M⁻¹ p + P`` with ``p = M q̇``,
``q̇ = ∂H/∂p``, ``ṗ = -∂H/∂q + τ``, ``dH/dt = q̇ᵀ τ``.

Derivatives are central finite differences of M and P, all 2·nv perturbed states in one batched
call: by default the reference's own (``crba``, ``potential_energy``), or any batched callables
``mass_matrix(qs)``: (k, nq) -> (k, nv, nv) and ``potential(qs)``: (k, nq) -> (k,), such as an
engine's (``harness.identities`` checks each engine against its own M and P). They need true
coordinates, and a free joint's v is not the time derivative of any coordinates: around q0 the
functions here use the **chart** ``q(ξ) = (p0 + R0 ξ_p, quat0 ⊗ exp(ξ_ω))`` for each free joint
(ordinary joints: ``q0 + ξ``), in which ``v = T(ξ) ξ̇`` with ``T(0) = 1``,
``T = diag(exp(ξ_ω)ᵀ, J_r(ξ_ω))`` for the base block (``J_r`` the right Jacobian of SO(3)).
Results are at ξ = 0, converted back to v where they differ. For a fixed-base model the chart is
the identity and these are the seed's formulas verbatim.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from .dynamics import crba, potential_energy
from .kinematics import integrate
from .model import Model
from .spatial import axis_angle_matrix, skew

FD_STEP = 1e-5  # central differences: truncation ~h² ‖∂³M‖, rounding ~ε‖M‖/h; both ≲1e-9 relative here

Batched = Callable[[np.ndarray], np.ndarray] | None  # (k, nq) -> (k, ...); None: the reference's own


def _mass_matrix(model: Model, mass_matrix: Batched) -> Callable[[np.ndarray], np.ndarray]:
    return mass_matrix or partial(crba, model)


def _potential(model: Model, potential: Batched) -> Callable[[np.ndarray], np.ndarray]:
    return potential or partial(potential_energy, model)


def _at(batched: Callable[[np.ndarray], np.ndarray], q: np.ndarray) -> np.ndarray:
    """A batched callable at one state."""
    return batched(np.asarray(q, float)[None])[0]


def _right_jacobian(phi: np.ndarray) -> np.ndarray:
    """``J_r(φ) = 1 - (1-cos θ)/θ² φ~ + (θ - sin θ)/θ³ φ~²``: body angular velocity = J_r(φ) φ̇.

    ``1 - cos θ`` is computed as ``2 sin²(θ/2)``: at the finite-difference step θ = 1e-5 the direct
    form loses 6 digits, an error odd in φ that central differences do not cancel."""
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    small = theta < 1e-6
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24, 2 * np.sin(t / 2) ** 2 / t**2)
    b = np.where(small, 1 / 6 - theta**2 / 120, (t - np.sin(t)) / t**3)
    P = skew(phi)
    return np.eye(3) - a * P + b * (P @ P)


def chart_tangent(model: Model, xi: np.ndarray) -> np.ndarray:
    """``T(ξ)`` with ``v = T(ξ) ξ̇`` (batch, nv, nv): identity but for free-joint blocks."""
    T = np.broadcast_to(np.eye(model.nv), xi.shape[:-1] + (model.nv, model.nv)).copy()
    for _, v0 in model.free_joints:
        phi = xi[..., v0 + 3:v0 + 6]
        angle = np.linalg.norm(phi, axis=-1)
        axis = phi / np.where(angle > 0, angle, 1.0)[..., None]
        T[..., v0:v0 + 3, v0:v0 + 3] = np.swapaxes(axis_angle_matrix(axis, angle), -1, -2)
        T[..., v0 + 3:v0 + 6, v0 + 3:v0 + 6] = _right_jacobian(phi)
    return T


def _stencil(model: Model, q: np.ndarray, h: float):
    """The 2·nv chart points ``q(±h e_k)`` and their ξ (row k: +h e_k, row nv + k: -h e_k)."""
    xi = np.concatenate([np.eye(model.nv), -np.eye(model.nv)]) * h
    q0 = np.broadcast_to(np.asarray(q, float), (len(xi), model.nq))
    return integrate(model, q0, xi), xi  # integrate(q0, ξ) is exactly the chart


def _chart_mass_matrices(model: Model, q: np.ndarray, h: float, mass_matrix: Batched):
    """``M_ξ = Tᵀ M(q(ξ)) T`` at the stencil points (2·nv, nv, nv), and the points."""
    qs, xi = _stencil(model, q, h)
    T = chart_tangent(model, xi)
    return np.swapaxes(T, -1, -2) @ _mass_matrix(model, mass_matrix)(qs) @ T, qs


def mass_matrix_derivatives(model: Model, q: np.ndarray, h: float = FD_STEP, mass_matrix: Batched = None) -> np.ndarray:
    """``dM[k] = ∂M_ξ/∂ξ_k`` at ξ = 0 (nv, nv, nv), ``M_ξ = Tᵀ M(q(ξ)) T``."""
    M, _ = _chart_mass_matrices(model, q, h, mass_matrix)
    return (M[:model.nv] - M[model.nv:]) / (2 * h)


def christoffel_symbols(model: Model, q: np.ndarray, h: float = FD_STEP, mass_matrix: Batched = None) -> np.ndarray:
    """``Γ[i, j, k] = Γ_ij,k = ½ (∂_j M_ik + ∂_i M_jk - ∂_k M_ij)`` (seed slide 12)."""
    dM = mass_matrix_derivatives(model, q, h, mass_matrix)  # dM[k, a, b] = ∂M_ab/∂ξ_k
    d_j_Mik = np.transpose(dM, (1, 0, 2))  # [i, j, k] <- dM[j, i, k]
    d_i_Mjk = dM  # [i, j, k] <- dM[i, j, k]
    d_k_Mij = np.transpose(dM, (1, 2, 0))  # [i, j, k] <- dM[k, i, j]
    return 0.5 * (d_j_Mik + d_i_Mjk - d_k_Mij)


def _chart_drift(model: Model, v: np.ndarray) -> np.ndarray:
    """``Ṫ(0) ξ̇`` for ``ξ̇ = v``: ``-ω × v_lin`` in each free joint's linear block, zero elsewhere."""
    out = np.zeros(model.nv)
    for _, v0 in model.free_joints:
        out[v0:v0 + 3] = -np.cross(v[v0 + 3:v0 + 6], v[v0:v0 + 3])
    return out


def coriolis_from_christoffel(model: Model, q: np.ndarray, v: np.ndarray, h: float = FD_STEP,
                              mass_matrix: Batched = None) -> np.ndarray:
    """``c_k = Σ_ij Γ_ij,k q̇_i q̇_j`` (in the chart), minus ``M Ṫ ξ̇`` to express it for v."""
    v = np.asarray(v, float)
    c_chart = np.einsum("ijk,i,j->k", christoffel_symbols(model, q, h, mass_matrix), v, v)
    return c_chart - _at(_mass_matrix(model, mass_matrix), q) @ _chart_drift(model, v)


def coriolis_matrix(model: Model, q: np.ndarray, v: np.ndarray, h: float = FD_STEP,
                    mass_matrix: Batched = None) -> np.ndarray:
    """``C_kj = Σ_i Γ_ij,k q̇_i`` (chart coordinates at ξ = 0), so that ``C q̇`` is the chart's c."""
    return np.einsum("ijk,i->kj", christoffel_symbols(model, q, h, mass_matrix), np.asarray(v, float))


def mass_matrix_rate(model: Model, q: np.ndarray, v: np.ndarray, h: float = FD_STEP,
                     mass_matrix: Batched = None) -> np.ndarray:
    """``Ṁ = Σ_k ∂M/∂ξ_k ξ̇_k`` along ``ξ̇ = v`` (chart coordinates at ξ = 0)."""
    return np.einsum("kab,k->ab", mass_matrix_derivatives(model, q, h, mass_matrix), np.asarray(v, float))


def gravity_from_potential(model: Model, q: np.ndarray, h: float = FD_STEP, potential: Batched = None) -> np.ndarray:
    """``∂P/∂q`` by central differences of P (slide 12: g = -∂P/∂q)."""
    qs, _ = _stencil(model, q, h)
    P = _potential(model, potential)(qs)
    return (P[:model.nv] - P[model.nv:]) / (2 * h)


def hamiltonian(model: Model, q: np.ndarray, p: np.ndarray, mass_matrix: Batched = None,
                potential: Batched = None) -> float:
    """``H(q, p) = ½ pᵀ M(q)⁻¹ p + P(q)`` (slide 13)."""
    M, P = _at(_mass_matrix(model, mass_matrix), q), _at(_potential(model, potential), q)
    return float(0.5 * p @ np.linalg.solve(M, p) + P)


def hamilton_equations(model: Model, q: np.ndarray, p: np.ndarray, tau: np.ndarray, h: float = FD_STEP,
                       mass_matrix: Batched = None, potential: Batched = None):
    """``(q̇, ṗ) = (∂H/∂p, -∂H/∂q + τ)`` (slide 13), ∂H/∂q at fixed p by central differences.

    For a free joint both are in the chart at ξ = 0: q̇ is v, and ṗ is ``d/dt (T(ξ)ᵀ p)``.
    """
    qd = np.linalg.solve(_at(_mass_matrix(model, mass_matrix), q), p)
    # H in the chart at fixed chart momentum p_ξ = p: K = ½ pᵀ M_ξ⁻¹ p
    M_xi, qs = _chart_mass_matrices(model, q, h, mass_matrix)
    P = np.broadcast_to(np.asarray(p, float), (len(qs), model.nv))
    H = 0.5 * np.einsum("bi,bi->b", P, np.linalg.solve(M_xi, P[..., None])[..., 0]) + _potential(model, potential)(qs)
    dH_dq = (H[:model.nv] - H[model.nv:]) / (2 * h)
    return qd, -dH_dq + np.asarray(tau, float)
