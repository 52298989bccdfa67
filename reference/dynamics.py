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

**Why the world frame.** In world coordinates every recursion is a plain sum over the tree
(``ẋ_i = ẋ_λ(i) + s_i q̇_i``, ``D^comp_λ(i) += D^comp_i``, ``f_λ(i) += f_i``): no transform inside a
recursion, and everything else (motion subspaces, inertias, Newton–Euler) is per body.

**Why loops compiled by numba.** Each pass is written as the book writes it, a loop over the bodies
(parents first, ``parent[i] < i``, or leaves first) and, innermost, over the states of a batch;
``@njit(cache=True)`` compiles it to machine code, and one body's vectors at one state are tuples
(:mod:`reference.spatial`, "one state, as tuples"), so the loop over states runs several states per
instruction. Arrays stay batch-last (``(n, 6, B)``). The same passes written as numpy operations over
whole arrays (the previous version of this module) were bound by memory traffic: every pass built
batch-sized temporaries. Measured by ``harness bench`` at B = 1024 (reference per state / one
Pinocchio call per state, interleaved rounds; numpy → numba): panda crba 1.02 → 0.43, rnea 1.00 → 0.32,
forward dynamics 0.86 → 0.26; talos_reduced 1.59 → 0.66, 1.60 → 0.49, 1.46 → 0.42; one state
(B = 1) costs 10–47 µs instead of 210–910 µs. The price: ``import numba`` (0.10–0.12 s of the CLI's
1.26 s of imports) and a one-time compilation of the loops (11–15 s, cached in ``__pycache__``;
``./dev`` does it when it builds the environment).

Forward dynamics never builds the dense M: CRBA's entries, packed column by column along the tree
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
from numba import njit

from .batch import batched
from .kinematics import body_com_world, body_frames, motion_subspaces
from .model import Model
from .spatial import add3, cross3, inertia_times3, inertia_times_bl, mat3, parallel_axis3, rotate3, rows3, vec3


class WorldInertia(NamedTuple):
    """The seed's ``D_i`` as parameters: ``mass (n,)``, ``h = m c (n, 3, B)``, ``I_O (n, 3, 3, B)``."""

    mass: np.ndarray
    h: np.ndarray
    I_O: np.ndarray

    def times(self, x: np.ndarray) -> np.ndarray:
        """``D_i x_i`` for motion vectors ``x (n, 6, B)``."""
        return inertia_times_bl(self.mass[:, None, None], self.h, self.I_O, x)


def body_inertias(model: Model, R: np.ndarray, p: np.ndarray) -> WorldInertia:
    """Each body's ``D_i`` about the world origin, world axes: ``I_O = R I_C Rᵀ + m (|c|² 1 - c cᵀ)``
    (parallel-axis theorem), ``h = m c``, c = p + R c_body the body's centre of mass in world."""
    return WorldInertia(model.body_mass, *_body_inertias_loop(model.body_mass, model.body_com, model.body_inertia_com, R, p))


@njit(cache=True, error_model="numpy")
def _body_inertias_loop(mass, com, I_C, R, p):
    n, B = mass.size, R.shape[-1]
    h, I_O = np.empty((n, 3, B)), np.empty((n, 3, 3, B))
    for i in range(n):
        m, com_i = mass[i], (com[i, 0], com[i, 1], com[i, 2])
        I_Ci = rows3(I_C[i])
        for b in range(B):
            R_i = mat3(R, i, b)
            c = add3(vec3(p, i, b), rotate3(R_i, com_i))
            shift = parallel_axis3(m, c)
            for r in range(3):
                h[i, r, b] = m * c[r]
                RI_r = rotate3(I_Ci, R_i[r])  # row r of R I_C (I_C is symmetric)
                for k in range(3):
                    I_O[i, r, k, b] = RI_r[0] * R_i[k][0] + RI_r[1] * R_i[k][1] + RI_r[2] * R_i[k][2] + shift[r][k]
    return h, I_O


def tree_state(model: Model, q: np.ndarray):
    """What CRBA and RNEA share at q ``(B, nq)``: world ``s (nv, 6, B)`` and inertias ``D``."""
    R, p = body_frames(model, q)
    return motion_subspaces(model, R, p), body_inertias(model, R, p)


# ------------------------------------------------------------------ RNEA, pass by pass
# states batch-last here: q̇, q̈ and τ are (nv, B). Each pass is a loop over the bodies (parents
# before children: ``parent[i] < i``) and, innermost, over the states.


def spatial_velocities(model: Model, s: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Forward pass (1a): ``ẋ_i = ẋ_λ(i) + s_i q̇_i`` (seed slide 11), ``ẋ (n, 6, B)``."""
    tree = model.tree
    return _spatial_velocities_loop(tree.parent, tree.dof_start, tree.dofs, s, qd)


@njit(cache=True, error_model="numpy")
def _spatial_velocities_loop(parent, dof_start, dofs, s, qd):
    n, B = parent.size, qd.shape[1]
    xd = np.zeros((n, 6, B))
    for i in range(n):
        if parent[i] >= 0:
            xd[i] = xd[parent[i]]
        for c in range(dof_start[i], dof_start[i] + dofs[i]):
            for x in range(6):
                for b in range(B):
                    xd[i, x, b] += s[c, x, b] * qd[c, b]
    return xd


def spatial_accelerations(model: Model, s: np.ndarray, xd: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                          gravity: np.ndarray) -> np.ndarray:
    """Forward pass (1b): ``ẍ_i = ẍ_λ(i) + ṡ_i q̇_i + s_i q̈_i`` (slide 11) with ``ṡ_i = ẋ_i × s_i``,
    so ``ṡ_i q̇_i = ẋ_i × (s_i q̇_i)``, and ``ẍ_0 = -g`` (gravity as a base acceleration), ``ẍ (n, 6, B)``;
    ``qdd`` None: q̈ = 0 (the bias)."""
    tree = model.tree
    qdd = np.zeros_like(qd) if qdd is None else qdd
    return _spatial_accelerations_loop(tree.parent, tree.dof_start, tree.dofs, s, xd, qd, qdd,
                                       np.asarray(gravity, dtype=float))


@njit(cache=True, error_model="numpy")
def _spatial_accelerations_loop(parent, dof_start, dofs, s, xd, qd, qdd, gravity):
    n, B = parent.size, qd.shape[1]
    xdd = np.empty((n, 6, B))
    v_J = np.empty((6, B))  # s_i q̇_i, the body's velocity relative to its parent
    for i in range(n):
        if parent[i] >= 0:
            xdd[i] = xdd[parent[i]]
        else:
            for x in range(6):
                xdd[i, x] = 0.0 if x < 3 else -gravity[x - 3]
        v_J[:] = 0.0
        for c in range(dof_start[i], dof_start[i] + dofs[i]):
            for x in range(6):
                for b in range(B):
                    v_J[x, b] += s[c, x, b] * qd[c, b]
                    xdd[i, x, b] += s[c, x, b] * qdd[c, b]
        for b in range(B):  # ẋ_i × v_J = [ω × ω_J; v × ω_J + ω × v_J]
            w, v, w_J, v_J_lin = vec3(xd, i, b), vec3(xd, i, b, 3), (v_J[0, b], v_J[1, b], v_J[2, b]), \
                (v_J[3, b], v_J[4, b], v_J[5, b])
            angular, linear = cross3(w, w_J), add3(cross3(v, w_J), cross3(w, v_J_lin))
            for r in range(3):
                xdd[i, r, b] += angular[r]
                xdd[i, 3 + r, b] += linear[r]
    return xdd


def newton_euler(D: WorldInertia, xd: np.ndarray, xdd: np.ndarray) -> np.ndarray:
    """Each body's own force (2a): ``f_i = D_i ẍ_i + ẋ_i ×* D_i ẋ_i`` (slide 11; Newton–Euler, slide 4),
    with ``D x = [I_O ω + h × v; m v - h × ω]`` and ``x ×* y = [ω × n + v × f; ω × f]``."""
    return _newton_euler_loop(D.mass, D.h, D.I_O, xd, xdd)


@njit(cache=True, error_model="numpy")
def _newton_euler_loop(mass, h, I_O, xd, xdd):
    n, B = mass.size, xd.shape[-1]
    f = np.empty((n, 6, B))
    for i in range(n):
        for b in range(B):
            m, h_i, I_i = mass[i], vec3(h, i, b), mat3(I_O, i, b)
            w, v = vec3(xd, i, b), vec3(xd, i, b, 3)
            n_, f_ = inertia_times3(m, h_i, I_i, w, v)  # D ẋ
            a_n, a_f = inertia_times3(m, h_i, I_i, vec3(xdd, i, b), vec3(xdd, i, b, 3))  # D ẍ
            wn, vf, wf = cross3(w, n_), cross3(v, f_), cross3(w, f_)  # ẋ ×* D ẋ = [ω × n + v × f; ω × f]
            for r in range(3):
                f[i, r, b] = a_n[r] + wn[r] + vf[r]
                f[i, 3 + r, b] = a_f[r] + wf[r]
    return f


def joint_forces(model: Model, s: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Backward pass (2b) and (3): ``f_i += Σ_{j ∈ children(i)} f_j`` (leaves first), then
    ``τ_c = s_cᵀ f_body(c)`` (slide 11), ``τ (nv, B)``. Sums into ``f``."""
    return _joint_forces_loop(model.tree.parent, model.tree.dof_body, s, f)


@njit(cache=True, error_model="numpy")
def _joint_forces_loop(parent, dof_body, s, f):
    for i in range(parent.size - 1, -1, -1):
        if parent[i] >= 0:
            f[parent[i]] += f[i]
    tau = np.zeros((dof_body.size, f.shape[-1]))
    for c in range(dof_body.size):
        for x in range(6):
            for b in range(f.shape[-1]):
                tau[c, b] += s[c, x, b] * f[dof_body[c], x, b]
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
    return WorldInertia(*_composite_inertias_loop(model.tree.parent, D.mass.copy(), D.h.copy(), D.I_O.copy()))


@njit(cache=True, error_model="numpy")
def _composite_inertias_loop(parent, mass, h, I_O):
    for i in range(parent.size - 1, -1, -1):
        k = parent[i]
        if k >= 0:
            mass[k] += mass[i]
            h[k] += h[i]
            I_O[k] += I_O[i]
    return mass, h, I_O


def mass_matrix_packed(model: Model, s: np.ndarray, D_comp: WorldInertia) -> np.ndarray:
    """(2): ``M_cd = s_cᵀ D^comp_body(d) s_d`` for every coordinate c in κ(d) (slide 11), the entries
    of M's sparsity pattern packed column by column (``tree.packed``), ``(entries, B)``.

    *RBDA* Table 6.2's inner loop: ``F_d = D^comp_body(d) s_d``, then walk from d towards the root
    along ``dof_parent`` (world coordinates: F needs no transform on the way); step t writes entry
    ``start[d] + t``."""
    tree = model.tree
    return _mass_matrix_packed_loop(tree.dof_body, tree.dof_parent, tree.packed_start, tree.packed_entries,
                                    s, D_comp.mass, D_comp.h, D_comp.I_O)


@njit(cache=True, error_model="numpy")
def _mass_matrix_packed_loop(dof_body, dof_parent, start, entries, s, mass, h, I_O):
    nv, B = dof_body.size, s.shape[-1]
    P, F = np.empty((entries, B)), np.empty((6, B))
    for d in range(nv):
        i = dof_body[d]
        for b in range(B):  # F_d = D^comp_i s_d
            n_, f_ = inertia_times3(mass[i], vec3(h, i, b), mat3(I_O, i, b), vec3(s, d, b), vec3(s, d, b, 3))
            for r in range(3):
                F[r, b], F[3 + r, b] = n_[r], f_[r]
        c, e = d, start[d]
        while c >= 0:  # M_cd = s_cᵀ F_d for c = d, λ(d), λ(λ(d)), …
            for b in range(B):
                P[e, b] = (s[c, 0, b] * F[0, b] + s[c, 1, b] * F[1, b] + s[c, 2, b] * F[2, b]
                           + s[c, 3, b] * F[3, b] + s[c, 4, b] * F[4, b] + s[c, 5, b] * F[5, b])
            c, e = dof_parent[c], e + 1
    return P


def mass_matrix(model: Model, s: np.ndarray, D_comp: WorldInertia) -> np.ndarray:
    """M full and symmetric, ``(B, nv, nv)``: :func:`mass_matrix_packed` with ``M_dc = M_cd``, zero
    where neither coordinate supports the other."""
    tree = model.tree
    return _unpacked(tree.dof_parent, tree.packed_start, mass_matrix_packed(model, s, D_comp))


@njit(cache=True, error_model="numpy")
def _unpacked(dof_parent, start, P, block=8):
    """The dense ``(B, nv, nv)`` M of the packed P, ``block`` states at a time (one cache line of P's
    rows, and those states' M still in cache while they are filled), walking each column's entries
    towards the root as :func:`mass_matrix_packed` wrote them (no table of every entry's row and column:
    100 MB at nv = 5000)."""
    nv, B = dof_parent.size, P.shape[1]
    M = np.empty((B, nv, nv))
    for b0 in range(0, B, block):
        b1 = min(b0 + block, B)
        M[b0:b1] = 0.0
        for d in range(nv):
            c, e = d, start[d]
            while c >= 0:
                for b in range(b0, b1):
                    M[b, c, d] = M[b, d, c] = P[e, b]
                c, e = dof_parent[c], e + 1
    return M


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
    ``H_ij -= L_ki L_kj`` for i, j on the path above k. ``H`` is M packed
    (:func:`mass_matrix_packed`), ``(entries, B)``, and becomes L in place: column k of the packed
    pattern holds ``L_kk`` then row k of L, ``L_k,λ(k)``, ``L_k,λ(λ(k))``, ….
    Raises LinAlgError, naming the joint, if M is not positive definite."""
    tree = model.tree
    start = tree.packed[0]
    _ltl_factorization_loop(start, tree.packed[1], tree.packed_sizes, H)
    bad = np.flatnonzero(~np.all(H[start] > 0, axis=-1))  # the factorization's first failure: the last
    if bad.size:
        joint = model.joints[tree.dof_body[bad[-1]]].name
        raise np.linalg.LinAlgError(f"M(q) is not positive definite (joint {joint!r} moves no inertia)")
    return H


@njit(cache=True, error_model="numpy")
def _ltl_factorization_loop(start, row, sizes, H):
    B = H.shape[1]
    for k in range(start.size - 1, -1, -1):
        e, above = start[k], sizes[k] - 1  # H_kk, then the coordinates above k: row[e + 1 + x], x < above
        for b in range(B):
            H[e, b] = np.sqrt(H[e, b])  # L_kk (NaN where not positive: named by the caller)
        for x in range(1, above + 1):
            for b in range(B):
                H[e + x, b] /= H[e, b]  # L_ki
        for x in range(above):  # H_ij -= L_ki L_kj, j = the x-th coordinate above k, i the y-th (y ≥ x)
            column_j = start[row[e + 1 + x]]
            for y in range(x, above):
                for b in range(B):
                    H[column_j + y - x, b] -= H[e + 1 + x, b] * H[e + 1 + y, b]
    return H


def ltl_solve(model: Model, L: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``M⁻¹ y`` from :func:`ltl_factorization`'s packed ``L (entries, B)`` (*RBDA* Table 6.4):
    ``x = L⁻ᵀ y`` from the last coordinate up, then ``x = L⁻¹ x`` from the root down. ``y (B, nv)``."""
    tree = model.tree
    return _ltl_solve_loop(tree.packed[0], tree.packed[1], tree.packed_sizes, L, np.array(y, dtype=float).T.copy()).T


@njit(cache=True, error_model="numpy")
def _ltl_solve_loop(start, row, sizes, L, x):
    nv, B = x.shape
    for i in range(nv - 1, -1, -1):  # x = L⁻ᵀ x: x_i /= L_ii, then x_j -= L_ij x_i for j above i
        e = start[i]
        for b in range(B):
            x[i, b] /= L[e, b]
        for t in range(1, sizes[i]):
            for b in range(B):
                x[row[e + t], b] -= L[e + t, b] * x[i, b]
    for i in range(nv):  # x = L⁻¹ x: x_i -= Σ_j L_ij x_j over j above i, then x_i /= L_ii
        e = start[i]
        for t in range(1, sizes[i]):
            for b in range(B):
                x[i, b] -= L[e + t, b] * x[row[e + t], b]
        for b in range(B):
            x[i, b] /= L[e, b]
    return x


# A tree whose M is mostly filled (a long chain) factorizes faster dense, by LAPACK, state by state.
# Measured on serial chains, ms for one state / 16 states, sparse against dense: nv = 64: 0.19 / 0.45
# against 0.06 / 0.64; nv = 128: 1.2 / 2.7 against 0.14 / 1.9; nv = 256: 8.6 / 23 against 0.5 / 7.4
# (nv = 5000: 63 s against 5.8 s a state). talos_reduced (nv = 38, half of M's triangle zero) and
# every smaller tree: sparse.
DENSE_CHOLESKY_MIN_NV = 64


def dense_cholesky_is_faster(model: Model) -> bool:
    """At least :data:`DENSE_CHOLESKY_MIN_NV` coordinates and M's pattern more than half full."""
    nv = model.nv
    return nv >= DENSE_CHOLESKY_MIN_NV and model.tree.packed_entries > nv * (nv + 1) / 4


def _dense_solve(model: Model, s, D: WorldInertia, y: np.ndarray) -> np.ndarray:
    """``M⁻¹ y`` state by state by LAPACK's Cholesky factorization, M (CRBA on the tree state ``(s, D)``)
    factorized in place (no copy: 200 MB a state at nv = 5000); a pivot that is not positive is named
    by :func:`ltl_factorization` (the same joint the sparse factorization would stop at)."""
    M = crba_passes(model, s, D)
    try:  # M is symmetric: its transpose is the same matrix, in the column order LAPACK factorizes in place
        return np.array([scipy.linalg.cho_solve(scipy.linalg.cho_factor(Mi.T, lower=True, overwrite_a=True,
                                                                        check_finite=False), yi, check_finite=False)
                         for Mi, yi in zip(M, y)]).reshape(y.shape)
    except np.linalg.LinAlgError:
        del M
        ltl_factorization(model, mass_matrix_packed(model, s, composite_inertias(model, D)))
        raise


@batched
def mass_and_bias(model: Model, q: np.ndarray, qd: np.ndarray):
    """``(M(q), b(q, q̇))`` from one set of body frames (what forward dynamics needs)."""
    s, D = tree_state(model, q)
    return crba_passes(model, s, D), rnea_passes(model, s, D, qd, None, model.gravity)


@batched
def forward_dynamics(model: Model, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``q̈ = M⁻¹ (τ - b)`` (slide 11: "once M and c are computed"), by the tree's sparse Cholesky
    factorization of M as CRBA packs it (:func:`ltl_factorization`, :func:`ltl_solve`; no dense M), or
    by LAPACK's dense one where M is mostly filled (:func:`dense_cholesky_is_faster`). Raises
    LinAlgError naming the joint whose pivot is not positive."""
    s, D = tree_state(model, q)
    b = rnea_passes(model, s, D, qd, None, model.gravity)
    if dense_cholesky_is_faster(model):
        return _dense_solve(model, s, D, tau - b)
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
