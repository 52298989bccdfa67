"""The explicit-constraint form of the dynamics (seed slides 7-8): ``M = Jᵀ D J``, ``c = Jᵀ D J̇ q̇``.

Here the "Cartesian" coordinates x are the spatial velocities of all bodies (world frame, about the
world origin, angular first), ``J_i`` the spatial Jacobian of body i and ``D = diag(D_i)`` the bodies'
spatial inertias. For rigid bodies the velocity-product term gains the gyroscopic ``ẋ_i ×* D_i ẋ_i``
(Newton-Euler, slide 4), and gravity is ``Jᵀ D ẍ_0``. A direct, O(n²)-per-body cross-check of CRBA
and RNEA: the same numbers from a formulation that shares no recursion with them.
"""

from __future__ import annotations

import numpy as np

from .batch import batched
from .dynamics import _cross_force, _cross_motion, tree_state
from .model import Model


def body_jacobians(model: Model, s: np.ndarray) -> np.ndarray:
    """``J_i`` (B, n, 6, nv): column c is ``s_c`` when coordinate c moves body i, else 0."""
    return np.swapaxes(s, -1, -2)[:, None] * model.col_ancestor[None, :, None, :]


@batched
def mass_matrix_explicit(model: Model, q: np.ndarray) -> np.ndarray:
    """``M = Σ_i J_iᵀ D_i J_i`` (slide 8: kinetic energy is coordinate-independent)."""
    s, D = tree_state(model, q)
    J = body_jacobians(model, s)
    return np.einsum("bnxc,bnxy,bnyd->bcd", J, D, J, optimize=True)


@batched
def bias_explicit(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``b = Σ_i J_iᵀ (D_i (J̇_i q̇ + ẍ_0) + ẋ_i ×* D_i ẋ_i)``, ``J̇_i q̇ = Σ_c ṡ_c q̇_c``, ``ẍ_0 = -g``."""
    s, D = tree_state(model, q)
    J = body_jacobians(model, s)
    xd = np.einsum("bnxc,bc->bnx", J, qd)  # ẋ_i = J_i q̇
    s_dot = _cross_motion(xd[:, model.col_body], s)  # ṡ_c = ẋ_body(c) × s_c
    Jd_qd = np.einsum("nc,bcx,bc->bnx", model.col_ancestor, s_dot, qd)
    a0 = np.concatenate([np.zeros(3), -model.gravity])
    Dx = np.einsum("bnxy,bny->bnx", D, xd)
    f = np.einsum("bnxy,bny->bnx", D, Jd_qd + a0) + _cross_force(xd, Dx)
    return np.einsum("bnxc,bnx->bc", J, f)  # τ = Jᵀ f (slide 8: power is coordinate-independent)
