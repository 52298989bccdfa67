"""CRBA, RNEA, gravity and forward dynamics, as on the seed's slide 11.

All spatial quantities are in **world coordinates** (the seed's common frame), so the recursions
are sums over the tree: with ``s_c`` the motion subspace of velocity coordinate c (world, angular
first) and ``D_i`` the spatial inertia of body i (world axes, about the world origin),

- velocities:    ``ẋ_i = ẋ_parent(i) + s_i q̇_i``            =  Σ_{c ∈ ancestors(i)} s_c q̇_c
- accelerations: ``ẍ_i = ẍ_parent(i) + ṡ_i q̇_i + s_i q̈_i``  (``ṡ_c = ẋ_body(c) × s_c``)
- forces:        ``f_i = D_i ẍ_i + ẋ_i ×* D_i ẋ_i + Σ_{children} f_j``,  ``τ_c = s_cᵀ f_body(c)``
- composite inertia: ``D_i^comp = D_i + Σ_{children} D_j^comp``,
  ``M_cd = s_cᵀ D^comp_body(d) s_d`` when body(d) is a descendant of body(c) (and symmetric).

The ancestor and subtree sums are matrix products with the model's tree tables, every body at
once, over a batch of states. ``D_i`` is kept as its parameters (mass m, first moment h = m c,
rotational inertia I_O about the world origin), which is what the 6×6 product needs
(:func:`reference.spatial.inertia_times`). Gravity enters as the fictitious base acceleration
``ẍ_0 = -g``. Internal arrays are body-major, ``(n, B, ...)`` (see :mod:`reference.kinematics`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from .batch import batched
from .kinematics import body_com_world, body_frames, motion_subspace_world
from .model import Model
from .spatial import cross_force, cross_motion, inertia_times


class WorldInertia(NamedTuple):
    """The seed's ``D_i`` as parameters: ``mass (n,)``, ``h = m c (n, B, 3)``, ``I_O (n, B, 3, 3)``."""

    mass: np.ndarray
    h: np.ndarray
    I_O: np.ndarray

    def times(self, x: np.ndarray) -> np.ndarray:
        return inertia_times(self.mass[:, None], self.h, self.I_O, x)


def tree_sum(mask: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``out[i] = Σ_k mask[i, k] x[k]`` over the leading (body or coordinate) axis, one matrix product."""
    return (mask @ x.reshape(x.shape[0], -1)).reshape(mask.shape[:1] + x.shape[1:])


def body_inertia_world(model: Model, R: np.ndarray, p: np.ndarray) -> WorldInertia:
    """Each body's spatial inertia about the world origin, world axes (parallel-axis theorem):
    ``I_O = R I_C Rᵀ + m (|c|² 1 - c cᵀ)``, ``h = m c`` with c the body's com in world."""
    m = model.body_mass[:, None, None]
    c = body_com_world(model, R, p)
    I_C = np.einsum("nbij,njk,nblk->nbil", R, model.body_inertia_com, R, optimize=True)
    cc = np.einsum("...i,...j->...ij", c, c)
    I_O = I_C + m[..., None] * (np.einsum("...ii", cc)[..., None, None] * np.eye(3) - cc)
    return WorldInertia(model.body_mass, m * c, I_O)


def tree_state(model: Model, q: np.ndarray):
    """What CRBA and RNEA share: world motion subspaces ``s (nv, B, 6)`` and inertias ``D``."""
    R, p = body_frames(model, q)
    return motion_subspace_world(model, R, p), body_inertia_world(model, R, p)


def _crba(model: Model, s: np.ndarray, D: WorldInertia) -> np.ndarray:
    # (1) backward recursion D_comp_i = D_i + Σ_children D_comp_j, as a sum over each subtree
    D_comp = WorldInertia(model.subtree @ D.mass, tree_sum(model.subtree, D.h), tree_sum(model.subtree, D.I_O))
    cb = model.col_body
    F = WorldInertia(D_comp.mass[cb], D_comp.h[cb], D_comp.I_O[cb]).times(s)  # D^comp_body(d) s_d
    # (2) M_cd = s_cᵀ D^comp_body(d) s_d where body(d) is in the subtree of body(c), else M_dc; zero
    # off the tree (inside one multi-dof joint's block the upper triangle is mirrored: exact symmetry)
    K = np.swapaxes(s, 0, 1) @ np.moveaxis(F, 0, -1)  # (B, nv, nv): K[c, d] = s_c · F_d
    M = np.where(model.col_from_K, K, np.swapaxes(K, -1, -2))
    M *= model.col_on_tree
    return M


@batched
def crba(model: Model, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia M(q), full and symmetric, by the composite-rigid-body algorithm (slide 11)."""
    return _crba(model, *tree_state(model, q))


def _rnea(model: Model, s, D: WorldInertia, qd, qdd, gravity) -> np.ndarray:
    qd, qdd = qd.T[..., None], qdd.T[..., None]  # (nv, B, 1)
    v = tree_sum(model.col_ancestor, s * qd)  # (1) ẋ_i
    s_dot = cross_motion(v[model.col_body], s)  # ṡ_c = ẋ_body(c) × s_c
    a = tree_sum(model.col_ancestor, s_dot * qd + s * qdd)  # ẍ_i - ẍ_0
    a[..., 3:] -= gravity
    f = D.times(a) + cross_force(v, D.times(v))  # (2) Newton-Euler per body ...
    f_comp = tree_sum(model.subtree, f)  # ... plus the children's forces
    return np.sum(s * f_comp[model.col_body], axis=-1).T  # (3) τ_c = s_cᵀ f_body(c)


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
    return _crba(model, s, D), _rnea(model, s, D, qd, np.zeros_like(qd), model.gravity)


@batched
def forward_dynamics(model: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``q̈ = M⁻¹ (τ - b)`` (slide 11: "once M and c are computed"), by Cholesky of M."""
    M, b = mass_and_bias(model, q, qd)
    return cholesky_solve(M, tau - b)


@batched
def kinetic_energy(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``K = ½ q̇ᵀ M q̇``, computed as the sum of the bodies' ``½ ẋ_iᵀ D_i ẋ_i``."""
    s, D = tree_state(model, q)
    v = tree_sum(model.col_ancestor, s * qd.T[..., None])
    return 0.5 * np.einsum("nbx,nbx->b", v, D.times(v))


@batched
def potential_energy(model: Model, q: np.ndarray) -> np.ndarray:
    """``P = -Σ m_n gᵀ c_n`` (= Σ 9.81 m_n h_n, seed slide 12) over the moving bodies."""
    R, p = body_frames(model, q)
    return -np.einsum("n,nbj,j->b", model.body_mass, body_com_world(model, R, p), model.gravity)

