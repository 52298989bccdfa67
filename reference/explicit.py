"""The explicit-constraint form of the dynamics (seed slides 7-8): ``M = Jᵀ D J``, ``c = Jᵀ D J̇ q̇``.

Here the "Cartesian" coordinates x are the spatial velocities of all bodies (world frame, about the
world origin, angular first), ``J_i`` the spatial Jacobian of body i and ``D = diag(D_i)`` the bodies'
6×6 spatial inertias (the seed's formula, :func:`reference.spatial.spatial_inertia`). For rigid
bodies the velocity-product term gains the gyroscopic ``ẋ_i ×* D_i ẋ_i`` (Newton-Euler, slide 4),
and gravity is ``Jᵀ D ẍ_0``. A direct, dense cross-check of CRBA and RNEA: the same numbers from a
formulation that shares no recursion with them.
"""

from __future__ import annotations

import numpy as np

from .batch import batched
from .dynamics import tree_state
from .model import Model
from .spatial import cross_force, cross_motion, parallel_axis, spatial_inertia


def _jacobians_and_inertias(model: Model, q: np.ndarray):
    """``s (B, nv, 6)``; ``J (B, n, 6, nv)``: column c of J_i is ``s_c`` when c moves body i
    (``supports[i, c]``); ``D (B, n, 6, 6)``."""
    s, D = tree_state(model, q)
    s = np.moveaxis(s, -1, 0)
    J = np.swapaxes(s, 1, 2)[:, None] * model.tree.supports()[None, :, None, :]
    com = np.moveaxis(D.h, -1, 0) / np.where(D.mass > 0, D.mass, 1.0)[:, None]
    # I_O back to the inertia about the com, then the seed's 6×6 spatial inertia
    I_C = np.moveaxis(D.I_O, -1, 0) - parallel_axis(D.mass, com)
    return s, J, spatial_inertia(D.mass, com, I_C)


@batched
def mass_matrix_explicit(model: Model, q: np.ndarray) -> np.ndarray:
    """``M = Σ_i J_iᵀ D_i J_i`` (slide 8: kinetic energy is coordinate-independent)."""
    _, J, D = _jacobians_and_inertias(model, q)
    return np.einsum("bnxc,bnxy,bnyd->bcd", J, D, J, optimize=True)


@batched
def bias_explicit(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``b = Σ_i J_iᵀ (D_i (J̇_i q̇ + ẍ_0) + ẋ_i ×* D_i ẋ_i)``, ``J̇_i q̇ = Σ_c ṡ_c q̇_c``, ``ẍ_0 = -g``."""
    s, J, D = _jacobians_and_inertias(model, q)
    xd = np.einsum("bnxc,bc->bnx", J, qd)  # ẋ_i = J_i q̇
    s_dot = cross_motion(xd[:, model.tree.dof_body], s)  # ṡ_c = ẋ_body(c) × s_c
    Jd_qd = np.einsum("nc,bcx,bc->bnx", model.tree.supports().astype(float), s_dot, qd)
    a0 = np.concatenate([np.zeros(3), -model.gravity])
    f = np.einsum("bnxy,bny->bnx", D, Jd_qd + a0) + cross_force(xd, np.einsum("bnxy,bny->bnx", D, xd))
    return np.einsum("bnxc,bnx->bc", J, f)  # τ = Jᵀ f (slide 8: power is coordinate-independent)
