"""CRBA, RNEA, gravity and forward dynamics, as on the seed's slide 11, pass by pass.

All spatial quantities are in **world coordinates** (the seed's common frame): ``s_c`` is the
motion subspace of velocity coordinate c (world, angular first, about the world origin) and ``D_i``
the spatial inertia of body i (world axes, about the world origin). Each pass is a function named
after its step; the algorithms are the passes in a row:

- :func:`rnea` = :func:`spatial_velocities` → :func:`spatial_accelerations` → :func:`newton_euler`
  → :func:`joint_forces` (Featherstone, *RBDA*, Table 5.1, here in the seed's world-frame form);
- :func:`crba` = :func:`composite_inertias` → :func:`mass_matrix` (*RBDA*, Table 6.2);
- :func:`forward_dynamics` = CRBA and RNEA (q̈ = 0) → Cholesky (slide 11: "once M and c are
  computed, q̈ = M⁻¹ (τ - c)"), the tree's sparse one (*RBDA* §6.5: :func:`ltl_factorization`).

**Why the world frame, why numpy.** In world coordinates every recursion is a plain sum over the
tree (``ẋ_i = ẋ_λ(i) + s_i q̇_i``, ``D^comp_λ(i) += D^comp_i``, ``f_λ(i) += f_i``): no transform
inside a loop, so each loop step is one numpy addition over all the bodies of one tree level and
the whole batch (:mod:`reference.tree`), and everything else (motion subspaces, inertias,
Newton–Euler) runs over every body at once. Arrays are batch-last (``(n, 6, B)``, see
:mod:`reference.spatial`), so each of those operations runs over B contiguous numbers; products are
einsums and matmuls (no broadcast temporaries), and freed memory is reused rather than faulted in
afresh (:func:`reference.spatial.keep_freed_memory`). numba (the issue's prototype of RNEA as plain
loops: 0.37× Pinocchio on panda) was not taken: it would be a second implementation of every pass,
and ``import numba`` alone costs what numpy and scipy together cost (0.16 s of CPU, measured here)
in every worker process of the CLI. Timings against Pinocchio, measured in rounds: ``harness bench``.
At B = 1024 the passes are bound by memory traffic, not by Python: every array of a batch is larger
than a core's L2 cache (talos_reduced: a rotation per body 2.4 MB, M 11.8 MB), so forward dynamics
never builds the dense M: CRBA's entries, packed column by column along the tree
(:attr:`reference.tree.Tree.packed`, 369 numbers a state on talos_reduced instead of 1444), are
factorized and solved in place.

``D_i`` is kept as its parameters (:class:`WorldInertia`: mass m, first moment h = m c, rotational
inertia I_O about the world origin), which is what the 6×6 product needs. Gravity enters as the
fictitious base acceleration ``ẍ_0 = -g`` (*RBDA* §5.3).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from .batch import batched
from .kinematics import body_com_world, body_frames, motion_subspaces
from .model import Model
from .spatial import cross_force_bl, cross_motion_bl, inertia_times_bl, parallel_axis


class WorldInertia(NamedTuple):
    """The seed's ``D_i`` as parameters: ``mass (n,)``, ``h = m c (n, 3, B)``, ``I_O (n, 3, 3, B)``."""

    mass: np.ndarray
    h: np.ndarray
    I_O: np.ndarray

    def times(self, x: np.ndarray) -> np.ndarray:
        """``D_i x_i`` for motion vectors ``x (n, 6, B)``."""
        return inertia_times_bl(self.mass[:, None, None], self.h, self.I_O, x)

    def take(self, index) -> WorldInertia:
        """The inertias of the bodies ``index`` (a slice or an index array)."""
        return WorldInertia(self.mass[index], self.h[index], self.I_O[index])


def body_inertias(model: Model, R: np.ndarray, p: np.ndarray) -> WorldInertia:
    """Each body's ``D_i`` about the world origin, world axes: ``I_O = R I_C Rᵀ + m (|c|² 1 - c cᵀ)``
    (parallel-axis theorem), ``h = m c``, c the body's centre of mass in world."""
    c = body_com_world(model, R, p)
    R_I = np.swapaxes(model.body_inertia_com, 1, 2)[:, None] @ R  # [n, i, l, b] = Σ_k R_ik I_kl (a matmul over k)
    I_O = np.einsum("nilb,njlb->nijb", R_I, R)  # (R I_C) Rᵀ
    I_O += parallel_axis(model.body_mass, c, batch_last=True)
    return WorldInertia(model.body_mass, model.body_mass[:, None, None] * c, I_O)


def tree_state(model: Model, q: np.ndarray):
    """What CRBA and RNEA share at q ``(B, nq)``: world ``s (nv, 6, B)`` and inertias ``D``."""
    R, p = body_frames(model, q)
    return motion_subspaces(model, R, p), body_inertias(model, R, p)


def _per_body(model: Model, x: np.ndarray) -> np.ndarray:
    """``Σ_{c of body i} x_c`` for every body: a free joint's six coordinates summed, ``(n, ...)``."""
    if model.nv == model.n_bodies:  # one coordinate per body
        return x
    out = np.zeros((model.n_bodies,) + x.shape[1:])
    for bodies, coords in model.tree.columns:
        out[bodies] += x[coords]
    return out


# ------------------------------------------------------------------ RNEA, pass by pass
# states batch-last here: q̇, q̈ and τ are (nv, B)


def joint_velocities(model: Model, s: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``v_J,i = s_i q̇_i``: each body's velocity relative to its parent, ``(n, 6, B)``."""
    return _per_body(model, s * qd[:, None, :])


def spatial_velocities(model: Model, s: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Forward pass (1a): ``ẋ_i = ẋ_λ(i) + s_i q̇_i`` (seed slide 11), ``ẋ (n, 6, B)``."""
    return model.tree.sum_over_supports(joint_velocities(model, s, qd))


def spatial_accelerations(model: Model, s: np.ndarray, xd: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                          gravity: np.ndarray) -> np.ndarray:
    """Forward pass (1b): ``ẍ_i = ẍ_λ(i) + ṡ_i q̇_i + s_i q̈_i`` (slide 11) with ``ṡ_i = ẋ_i × s_i``,
    so ``ṡ_i q̇_i = ẋ_i × v_J,i``, and ``ẍ_0 = -g`` (gravity as a base acceleration), ``ẍ (n, 6, B)``;
    ``qdd`` None: q̈ = 0 (the bias)."""
    xdd = cross_motion_bl(xd, joint_velocities(model, s, qd))
    if qdd is not None:
        xdd += _per_body(model, s * qdd[:, None, :])
    if model.n_bodies:
        xdd[model.tree.levels[0].bodies, 3:] -= np.asarray(gravity, float)[:, None]
    return model.tree.sum_over_supports(xdd)


def newton_euler(D: WorldInertia, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
    """Each body's own force (2a): ``f_i = D_i ẍ_i + ẋ_i ×* D_i ẋ_i`` (slide 11; Newton–Euler, slide 4)."""
    return D.times(xdd) + cross_force_bl(xd, D.times(xd))


def joint_forces(model: Model, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Backward pass (2b) and (3): ``f_i += Σ_{j ∈ children(i)} f_j`` (leaves first), then
    ``τ_c = s_cᵀ f_body(c)`` (slide 11), ``τ (nv, B)``. Sums into ``f``."""
    f = model.tree.sum_over_subtrees(f)
    tau = np.empty((model.nv, f.shape[-1]))
    for bodies, coords in model.tree.columns:
        tau[coords] = np.einsum("cxb,cxb->cb", s[coords], f[bodies])
    return tau


def rnea_passes(model: Model, s, D: WorldInertia, qd, qdd, gravity) -> np.ndarray:
    """The four passes of RNEA in a row on a tree state ``(s, D)`` (:func:`tree_state`), states
    ``(B, nv)`` in and out; ``qdd`` None: q̈ = 0."""
    qd = np.ascontiguousarray(qd.T)
    qdd = None if qdd is None else np.ascontiguousarray(qdd.T)
    xd = spatial_velocities(model, s, qd)
    xdd = spatial_accelerations(model, s, xd, qd, qdd, gravity)
    return joint_forces(model, s, newton_euler(D, xd, xdd)).T


@batched
def rnea(model: Model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Inverse dynamics τ = M(q) q̈ + b(q, q̇) by the recursive Newton-Euler algorithm (slide 11):
    :func:`spatial_velocities`, :func:`spatial_accelerations`, :func:`newton_euler`, :func:`joint_forces`.

    With ``qdd = 0`` it returns the bias ``b = c + gravity`` (the seed's ``-c``, sign as in
    CONVENTIONS.md: ``M q̈ + b = τ``).
    """
    s, D = tree_state(model, q)
    return rnea_passes(model, s, D, qd, qdd, model.gravity)


@batched
def bias(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``b(q, q̇) = c(q, q̇) + gravity(q)``: RNEA with q̈ = 0."""
    s, D = tree_state(model, q)
    return rnea_passes(model, s, D, qd, None, model.gravity)


@batched
def coriolis(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``c(q, q̇)`` alone (Coriolis and centrifugal): RNEA with q̈ = 0 and no gravity."""
    s, D = tree_state(model, q)
    return rnea_passes(model, s, D, qd, None, np.zeros(3))


@batched
def gravity(model: Model, q: np.ndarray) -> np.ndarray:
    """``gravity(q) = ∂P/∂q``: RNEA with q̇ = q̈ = 0 (the negative of the seed's g(q))."""
    s, D = tree_state(model, q)
    return rnea_passes(model, s, D, np.zeros((q.shape[0], model.nv)), None, model.gravity)


# ------------------------------------------------------------------ CRBA, pass by pass


def composite_inertias(model: Model, D: WorldInertia) -> WorldInertia:
    """Backward pass (1): ``D^comp_i = D_i + Σ_{j ∈ children(i)} D^comp_j`` (slide 11), leaves first."""
    tree = model.tree
    return WorldInertia(tree.sum_over_subtrees(D.mass.copy()), tree.sum_over_subtrees(D.h.copy()),
                        tree.sum_over_subtrees(D.I_O.copy()))


def mass_matrix_packed(model: Model, s: np.ndarray, D_comp: WorldInertia) -> np.ndarray:
    """(2): ``M_cd = s_cᵀ D^comp_body(d) s_d`` for every coordinate c in κ(d) (slide 11), the entries
    of M's sparsity pattern packed column by column (``tree.packed``), ``(entries, B)``.

    *RBDA* Table 6.2's inner loop: ``F_d = D^comp_body(d) s_d``, then walk from d towards the root
    along ``dof_parent`` — here every coordinate's walk at once, one step per loop iteration (world
    coordinates: F needs no transform on the way); step t writes entry ``start[d] + t``."""
    tree = model.tree
    start = tree.packed[0]
    F = np.empty_like(s)
    for bodies, coords in tree.columns:
        F[coords] = D_comp.take(bodies).times(s[coords])
    P = np.empty((tree.packed[1].size, s.shape[-1]))
    d = np.arange(model.nv)
    P[start] = np.einsum("dxb,dxb->db", s, F)
    c, t = tree.dof_parent, 1
    while True:
        d, c = d[c >= 0], c[c >= 0]
        if not d.size:
            break
        P[start[d] + t] = np.einsum("dxb,dxb->db", s[c], F[d])
        c, t = tree.dof_parent[c], t + 1
    return P


def mass_matrix(model: Model, s: np.ndarray, D_comp: WorldInertia) -> np.ndarray:
    """M full and symmetric, ``(B, nv, nv)``: :func:`mass_matrix_packed` with ``M_dc = M_cd``, zero
    where neither coordinate supports the other."""
    _, row, col = model.tree.packed
    P = mass_matrix_packed(model, s, D_comp)
    M = np.zeros((model.nv, model.nv, s.shape[-1]))
    M[row, col] = M[col, row] = P
    return np.moveaxis(M, -1, 0)


def crba_passes(model: Model, s, D: WorldInertia) -> np.ndarray:
    """The two passes of CRBA in a row on a tree state ``(s, D)``: ``M (B, nv, nv)``."""
    return mass_matrix(model, s, composite_inertias(model, D))


@batched
def crba(model: Model, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia M(q), full and symmetric, by the composite-rigid-body algorithm (slide 11):
    :func:`composite_inertias`, then :func:`mass_matrix`."""
    return crba_passes(model, *tree_state(model, q))


def ltl_factorization(model: Model, H: np.ndarray) -> np.ndarray:
    """``M = Lᵀ L`` with L lower triangular and as sparse as M (*RBDA* Table 6.3, the LTL
    factorization: a Cholesky factorization in reverse order, which creates no fill-in on a tree):
    for k from the last coordinate up, ``L_kk = √H_kk``, ``L_ki = H_ki / L_kk`` and
    ``H_ij -= L_ki L_kj`` for i, j in ``dof_ancestors[k]`` (``tree.ltl_updates``). ``H`` is M packed
    (:func:`mass_matrix_packed`), ``(entries, B)``, and becomes L in place: column k of the packed
    pattern holds ``L_kk`` then row k of L, ``L_k,λ(k)``, ``L_k,λ(λ(k))``, ….
    Raises LinAlgError, naming the joint, if M is not positive definite."""
    start = model.tree.packed[0]
    with np.errstate(invalid="ignore", divide="ignore"):  # a non-positive pivot: found below, named
        for k in reversed(range(model.nv)):
            H[start[k]] = pivot = np.sqrt(H[start[k]])
            x, y, entry = model.tree.ltl_updates[k]
            if entry.size:
                row = H[start[k] + 1:start[k] + 1 + model.tree.dof_ancestors[k].size]
                row /= pivot
                H[entry] -= row[x] * row[y]
    bad = np.flatnonzero(~np.all(H[start] > 0, axis=-1))  # the factorization's first failure: the last
    if bad.size:
        joint = model.joints[model.tree.dof_body[bad[-1]]].name
        raise np.linalg.LinAlgError(f"M(q) is not positive definite (joint {joint!r} moves no inertia)")
    return H


def ltl_solve(model: Model, L: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``M⁻¹ y`` from :func:`ltl_factorization`'s packed ``L (entries, B)`` (*RBDA* Table 6.4):
    ``x = L⁻ᵀ y`` from the last coordinate up, then ``x = L⁻¹ x`` from the root down. ``y (B, nv)``."""
    x = np.array(y, dtype=float).T
    start, ancestors = model.tree.packed[0], model.tree.dof_ancestors
    rows = [L[start[i] + 1:start[i] + 1 + ancestors[i].size] for i in range(model.nv)]  # row i of L, views
    for i in reversed(range(model.nv)):
        x[i] /= L[start[i]]
        x[ancestors[i]] -= rows[i] * x[i]
    for i in range(model.nv):
        x[i] -= np.einsum("jb,jb->b", rows[i], x[ancestors[i]])
        x[i] /= L[start[i]]
    return x.T


# below this many states LAPACK's dense Cholesky, state by state, beats the sparse one's Python loop
# over coordinates. Measured, forward dynamics, sparse against dense: talos_reduced 1.46 against
# 0.79 ms at B = 1, 1.99 against 1.54 ms at B = 32; panda 0.47 against 0.34 ms at B = 1, 0.60
# against 0.70 ms at B = 32. At B = 1024 the sparse one takes half the time of numpy's batched
# dense Cholesky alone.
SPARSE_CHOLESKY_MIN_BATCH = 64


def spd_solve(model: Model, M: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``M⁻¹ y`` for ``M (B, nv, nv)`` positive definite, ``y (B, nv)``, by a Cholesky factorization:
    the tree's sparse ``M = Lᵀ L`` for a batch (:func:`ltl_factorization`), LAPACK's dense ``L Lᵀ``
    for a few states (:data:`SPARSE_CHOLESKY_MIN_BATCH`). Raises LinAlgError naming the joint whose
    pivot is not positive."""
    _, row, col = model.tree.packed
    if len(M) >= SPARSE_CHOLESKY_MIN_BATCH:
        return ltl_solve(model, ltl_factorization(model, np.moveaxis(M, 0, -1)[row, col]), y)
    try:
        return np.array([scipy.linalg.cho_solve(scipy.linalg.cho_factor(Mi, lower=True, check_finite=False), yi,
                                                check_finite=False) for Mi, yi in zip(M, y)]).reshape(y.shape)
    except np.linalg.LinAlgError:
        ltl_factorization(model, np.moveaxis(M, 0, -1)[row, col])  # names the joint
        raise


@batched
def mass_and_bias(model: Model, q: np.ndarray, qd: np.ndarray):
    """``(M(q), b(q, q̇))`` from one set of body frames (what forward dynamics needs)."""
    s, D = tree_state(model, q)
    return crba_passes(model, s, D), rnea_passes(model, s, D, qd, None, model.gravity)


@batched
def forward_dynamics(model: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``q̈ = M⁻¹ (τ - b)`` (slide 11: "once M and c are computed"), by Cholesky (:func:`spd_solve`;
    for a batch the sparse factorization runs on M as CRBA packs it, never a dense M)."""
    s, D = tree_state(model, q)
    b = rnea_passes(model, s, D, qd, None, model.gravity)
    if len(q) < SPARSE_CHOLESKY_MIN_BATCH:
        return spd_solve(model, crba_passes(model, s, D), tau - b)
    L = ltl_factorization(model, mass_matrix_packed(model, s, composite_inertias(model, D)))
    return ltl_solve(model, L, tau - b)


@batched
def kinetic_energy(model: Model, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``K = ½ q̇ᵀ M q̇``, computed as the sum of the bodies' ``½ ẋ_iᵀ D_i ẋ_i``."""
    s, D = tree_state(model, q)
    xd = spatial_velocities(model, s, np.ascontiguousarray(qd.T))
    return 0.5 * np.einsum("nxb,nxb->b", xd, D.times(xd))


@batched
def potential_energy(model: Model, q: np.ndarray) -> np.ndarray:
    """``P = -Σ m_n gᵀ c_n`` (= Σ 9.81 m_n h_n, seed slide 12) over the moving bodies (0 for none)."""
    R, p = body_frames(model, q)
    return -np.einsum("n,njb,j->b", model.body_mass, body_com_world(model, R, p), model.gravity)
