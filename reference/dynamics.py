"""CRBA, RNEA, gravity and forward dynamics, as on the seed's slide 11.

All spatial quantities are in **world coordinates** (the seed's common frame), so the recursions
are sums over the tree: with ``s_c`` the motion subspace of velocity coordinate c (world, angular
first), ``D_i`` the spatial inertia of body i (world, about the world origin),

- velocities:   ``ẋ_i = ẋ_parent(i) + s_i q̇_i``             =  Σ_{c ∈ ancestors(i)} s_c q̇_c
- accelerations: ``ẍ_i = ẍ_parent(i) + ṡ_i q̇_i + s_i q̈_i``   (``ṡ_c = ẋ_body(c) × s_c``)
- forces:        ``f_i = D_i ẍ_i + ẋ_i ×* D_i ẋ_i + Σ_{children} f_j``,  ``τ_c = s_cᵀ f_body(c)``
- composite inertia: ``D_i^comp = D_i + Σ_{children} D_j^comp``,
  ``M_cd = s_cᵀ D^comp_body(d) s_d`` when body(d) is a descendant of body(c) (and symmetric).

The ancestor and subtree sums are matrix products with the model's tree tables, every body at
once, over a leading batch axis. Gravity enters as the fictitious base acceleration ``ẍ_0 = -g``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .batch import batched
from .kinematics import body_com_world, body_frames, motion_subspace_world
from .model import Model
from .spatial import inertia_parts, spatial_inertia


def _tree_sum(mask: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``out[:, i] = Σ_k mask[i, k] x[:, k]`` for x of shape (B, k, ...), as one matrix product."""
    B, k = x.shape[:2]
    flat = np.moveaxis(x, 1, 0).reshape(k, -1)
    return np.moveaxis((mask @ flat).reshape((mask.shape[0], B) + x.shape[2:]), 0, 1)


def _cross_motion(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` for motion vectors (``crm(a) b``): ``[ω_a × ω_b; v_a × ω_b + ω_a × v_b]``."""
    wa, va, wb, vb = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([np.cross(wa, wb), np.cross(va, wb) + np.cross(wa, vb)], axis=-1)


def _cross_force(a: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``a ×* f`` for a motion a and a force f (``crf(a) f``): ``[ω × n + v × f; ω × f]``."""
    wa, va, n, fl = a[..., :3], a[..., 3:], f[..., :3], f[..., 3:]
    return np.concatenate([np.cross(wa, n) + np.cross(va, fl), np.cross(wa, fl)], axis=-1)


def body_inertia_world(model: Model, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The seed's ``D_i``: each body's spatial inertia about the world origin, world axes (B, n, 6, 6)."""
    mass, _, inertia_com = inertia_parts(model.body_inertia)
    return spatial_inertia(mass, body_com_world(model, R, p), R @ inertia_com @ np.swapaxes(R, -1, -2))


def _apply(D: np.ndarray, x: np.ndarray) -> np.ndarray:
    return (D @ x[..., None])[..., 0]


def tree_state(model: Model, q: np.ndarray):
    """What CRBA and RNEA share: body frames, world motion subspaces ``s`` and inertias ``D``."""
    R, p = body_frames(model, q)
    return motion_subspace_world(model, R, p), body_inertia_world(model, R, p)


def _crba(model: Model, s, D) -> np.ndarray:
    D_comp = _tree_sum(model.subtree, D)  # (1) backward recursion, as a subtree sum
    F = _apply(D_comp[:, model.col_body], s)  # D^comp_body(d) s_d
    K = s @ np.swapaxes(F, -1, -2)  # K[c, d] = s_cᵀ D^comp_body(d) s_d
    # (2) keep the entry computed with the deeper body's composite inertia, mirror it, 0 off the tree
    M = np.where(model.col_support, K, np.where(model.col_support.T, np.swapaxes(K, -1, -2), 0.0))
    return 0.5 * (M + np.swapaxes(M, -1, -2))  # exact symmetry inside a multi-dof joint's block


@batched
def crba(model: Model, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia M(q), full and symmetric, by the composite-rigid-body algorithm (slide 11)."""
    return _crba(model, *tree_state(model, q))


def _rnea(model: Model, s, D, qd, qdd, gravity) -> np.ndarray:
    B = qd.shape[0]
    v = _tree_sum(model.col_ancestor, s * qd[..., None])  # (1) ẋ_i
    s_dot = _cross_motion(v[:, model.col_body], s)  # ṡ_c = ẋ_body(c) × s_c
    a0 = np.zeros((B, 1, 6))
    a0[..., 3:] = -np.asarray(gravity)
    a = a0 + _tree_sum(model.col_ancestor, s_dot * qd[..., None] + s * qdd[..., None])  # ẍ_i
    f = _apply(D, a) + _cross_force(v, _apply(D, v))  # (2) Newton-Euler per body
    f_comp = _tree_sum(model.subtree, f)  # ... plus the children's forces
    return np.sum(s * f_comp[:, model.col_body], axis=-1)  # (3) τ_c = s_cᵀ f_body(c)


@batched
def rnea(model: Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Inverse dynamics τ = M(q) q̈ + b(q, q̇) by the recursive Newton-Euler algorithm (slide 11).

    With ``qdd = 0`` it returns the bias ``b = c + gravity`` (the seed's ``-c``, sign as in
    CONVENTIONS.md: ``M q̈ + b = τ``).
    """
    s, D = tree_state(model, q)
    return _rnea(model, s, D, qd, qdd, model.gravity)


@batched
def bias(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``b(q, q̇) = c(q, q̇) + gravity(q)``: RNEA with q̈ = 0."""
    return rnea(model, q, qd, np.zeros_like(qd))


@batched
def coriolis(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``c(q, q̇)`` alone (Coriolis and centrifugal): RNEA with q̈ = 0 and no gravity."""
    s, D = tree_state(model, q)
    return _rnea(model, s, D, qd, np.zeros_like(qd), np.zeros(3))


@batched
def gravity(model: Model, q: np.ndarray) -> np.ndarray:
    """``gravity(q) = ∂P/∂q``: RNEA with q̇ = q̈ = 0 (the negative of the seed's g(q))."""
    s, D = tree_state(model, q)
    zero = np.zeros((q.shape[0], model.nv))
    return _rnea(model, s, D, zero, zero, model.gravity)


def cholesky_solve(M: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``M⁻¹ y`` for a batch of s.p.d. M by Cholesky (raises LinAlgError if M is not s.p.d.)."""
    L = np.linalg.cholesky(M)
    return scipy.linalg.cho_solve((L, True), y[..., None], check_finite=False)[..., 0]


@batched
def mass_and_bias(model: Model, q: np.ndarray, qd: np.ndarray):
    """``(M(q), b(q, q̇))`` from one set of body frames (what forward dynamics needs)."""
    s, D = tree_state(model, q)
    M = _crba(model, s, D)
    return M, _rnea(model, s, D, qd, np.zeros_like(qd), model.gravity)


@batched
def forward_dynamics(model: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``q̈ = M⁻¹ (τ - b)`` (slide 11: "once M and c are computed"), by Cholesky of M."""
    M, b = mass_and_bias(model, q, qd)
    return cholesky_solve(M, tau - b)


@batched
def kinetic_energy(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``K = ½ q̇ᵀ M q̇``, computed as the sum of the bodies' ``½ ẋ_iᵀ D_i ẋ_i``."""
    s, D = tree_state(model, q)
    v = _tree_sum(model.col_ancestor, s * qd[..., None])
    return 0.5 * np.einsum("bix,bix->b", v, _apply(D, v))


@batched
def potential_energy(model: Model, q: np.ndarray) -> np.ndarray:
    """``P = -Σ m_n gᵀ c_n`` (= Σ 9.81 m_n h_n, seed slide 12) over the moving bodies."""
    R, p = body_frames(model, q)
    m = model.body_inertia[:, 5, 5]
    return -np.einsum("i,bij,j->b", m, body_com_world(model, R, p), model.gravity)
