"""Forward kinematics by the seed's forward recursion (seed slide 3), Jacobians, centre of mass.

``T_world_n = T_world_parent(n) · T_parent(n)_n(q_(n))``: each joint's placement in its parent, then
its world pose from its parent's, root first (:func:`body_frames`). A revolute joint about the unit
axis ``a`` (in the joint frame) rotates by Rodrigues' formula,
``R_parent_body = R_parent_joint (1 + sin θ a~ + (1 - cos θ) a~²)``, the three constant products
precomputed; a free joint's quaternion (x, y, z, w) is turned into its matrix.
Spatial vectors angular first (CONVENTIONS.md).

Internal arrays are **body-major and batch-last** (:mod:`reference.spatial`, "batch-last arrays"):
rotations ``(n, 3, 3, B)``, origins ``(n, 3, B)``, motion subspaces ``(nv, 6, B)``; the public
functions take and return ``(B, ...)``.
"""

from __future__ import annotations

import numpy as np

from numba import njit

from .batch import batched
from .model import PRISMATIC, REVOLUTE, Model
from .spatial import (add3, cross3, cross_bl, mat3, matmul_bl, quat_exp3, quat_multiply3, quat_rotate3,
                      quat_to_matrix3, rotate3, rotate_bl, rows3, vec3)


def body_frames(model: Model, q: np.ndarray):
    """World rotation and origin of every body, ``(R (n, 3, 3, B), p (n, 3, B))``, by the forward
    recursion ``R_w_b = R_w_λ R_λ_b``, ``p_w_b = p_w_λ + R_w_λ p_λ_b``, root first
    (:func:`_body_frames_loop`)."""
    return _body_frames_loop(model.parents, model.joint_kind, model.q_start, model.T_parent_joint,
                             model.rodrigues_terms, model.axes, np.ascontiguousarray(q.T))


@njit(cache=True, error_model="numpy")
def _body_frames_loop(parent, kind, q_start, T_parent_joint, rodrigues, axes, q):
    """:func:`body_frames` as loops over bodies (root first) and states, ``q (nq, B)``.

    The pose of body i in its parent, ``T_λ_i = T_λ_joint · T_joint(q_i)``: a revolute joint about
    the unit axis a rotates by Rodrigues' formula, ``R_λ_i = R_λ_joint (1 + sin θ a~ + (1 - cos θ) a~²)``
    (the three constant products precomputed: ``rodrigues[i, 3 r + c]``); a prismatic one moves
    ``p_λ_i = p_λ_joint + R_λ_joint a q_i``; a free joint's (p, quaternion x, y, z, w) come from q."""
    n, B = parent.size, q.shape[1]
    R, p = np.empty((n, 3, 3, B)), np.empty((n, 3, B))
    R_l, p_l = np.empty((3, 3, B)), np.empty((3, B))  # T_λ_i of the body at hand
    for i in range(n):
        k, q0 = parent[i], q_start[i]
        for r in range(3):
            for b in range(B):
                p_l[r, b] = T_parent_joint[i, r, 3]
        if kind[i] == REVOLUTE:
            for b in range(B):
                theta = q[q0, b]
                sin, one_minus_cos = np.sin(theta), 1.0 - np.cos(theta)
                for e in range(9):
                    R_l[e // 3, e % 3, b] = rodrigues[i, e, 0] + rodrigues[i, e, 1] * sin + rodrigues[i, e, 2] * one_minus_cos
        elif kind[i] == PRISMATIC:
            a = rotate3(rows3(T_parent_joint[i]), (axes[i, 0], axes[i, 1], axes[i, 2]))  # R_λ_joint a
            for r in range(3):
                for b in range(B):
                    p_l[r, b] += a[r] * q[q0, b]
                for c in range(3):
                    for b in range(B):
                        R_l[r, c, b] = T_parent_joint[i, r, c]
        else:  # the free joint: R_λ_joint · R(quaternion), p_λ_joint + R_λ_joint p
            R_pj = rows3(T_parent_joint[i])
            for b in range(B):
                x, y, z, w = q[q0 + 3, b], q[q0 + 4, b], q[q0 + 5, b], q[q0 + 6, b]
                norm = np.sqrt(x * x + y * y + z * z + w * w)
                R_j = quat_to_matrix3((x / norm, y / norm, z / norm, w / norm))
                shift = rotate3(R_pj, (q[q0, b], q[q0 + 1, b], q[q0 + 2, b]))
                for r in range(3):
                    p_l[r, b] += shift[r]
                    for c in range(3):
                        R_l[r, c, b] = R_pj[r][0] * R_j[0][c] + R_pj[r][1] * R_j[1][c] + R_pj[r][2] * R_j[2][c]
        if k < 0:
            R[i], p[i] = R_l, p_l
            continue
        for r in range(3):  # R_w_i = R_w_λ R_λ_i, p_w_i = p_w_λ + R_w_λ p_λ_i
            for b in range(B):
                p[i, r, b] = p[k, r, b] + R[k, r, 0, b] * p_l[0, b] + R[k, r, 1, b] * p_l[1, b] + R[k, r, 2, b] * p_l[2, b]
            for c in range(3):
                for b in range(B):
                    R[i, r, c, b] = R[k, r, 0, b] * R_l[0, c, b] + R[k, r, 1, b] * R_l[1, c, b] + R[k, r, 2, b] * R_l[2, c, b]
    return R, p


def _homogeneous(R, p):
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, p, 1.0
    return T


@batched
def link_poses(model: Model, q: np.ndarray) -> dict[str, np.ndarray]:
    """``{link: 4×4 world pose}`` for every URDF link (fused ones too): ``T_w_link = T_w_body T_body_link``."""
    R, p = body_frames(model, q)
    world = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
    T_wb = _homogeneous(np.moveaxis(R, -1, 1), np.moveaxis(p, -1, 1))  # (n, B, 4, 4)
    return {name: (T_wb[body] if body >= 0 else world) @ T_bl for name, (body, T_bl) in model.links.items()}


def rotate(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x`` over stacks of rotation matrices and vectors (batch first)."""
    return np.einsum("...ij,...j->...i", R, x)


def motion_subspaces(model: Model, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The seed's ``s_c`` of every velocity coordinate, in world coordinates: ``(nv, 6, B)``.

    ``s = X_world_body S``: the angular part rotates, ``ω_w = R S_ω``, and the linear part is the
    velocity of the point at the world origin, ``v_O = R S_v + p × ω_w`` (seed slide 4).
    """
    return _motion_subspaces_loop(model.tree.dof_body, model.S_body, R, p)


@njit(cache=True, error_model="numpy")
def _motion_subspaces_loop(dof_body, S_body, R, p):
    nv, B = dof_body.size, R.shape[-1]
    s = np.empty((nv, 6, B))
    for c in range(nv):
        i, S_w, S_v = dof_body[c], (S_body[c, 0], S_body[c, 1], S_body[c, 2]), (S_body[c, 3], S_body[c, 4], S_body[c, 5])
        for b in range(B):
            R_i = mat3(R, i, b)
            w = rotate3(R_i, S_w)
            v = add3(rotate3(R_i, S_v), cross3(vec3(p, i, b), w))
            for r in range(3):
                s[c, r, b], s[c, 3 + r, b] = w[r], v[r]
    return s


@batched
def jacobian(model: Model, q: np.ndarray, link: str, frame: str = "world") -> np.ndarray:
    """Frame Jacobian of a link (6 × nv, rows ``[ω; v]`` of the link origin; CONVENTIONS.md).

    ``J = Σ_{c ∈ κ(link)} s_c``, shifted from the world origin to the link origin
    (``v_P = v_O + ω × (P - O)``); ``frame`` "world" keeps world axes (Pinocchio's
    LOCAL_WORLD_ALIGNED), "local" rotates into the link axes.
    """
    if frame not in ("world", "local"):
        raise ValueError(f"frame must be 'world' or 'local', not {frame!r}")
    body, T_bl = model.links[link]
    J = np.zeros((6, model.nv, q.shape[0]))
    if body >= 0:
        R, p = body_frames(model, q)
        support = model.tree.support(body)
        s = motion_subspaces(model, R, p)[support]
        p_wl = p[body] + rotate_bl(R[body], T_bl[:3, 3, None])
        w, v = s[:, :3], s[:, 3:] - cross_bl(p_wl, s[:, :3])
        if frame == "local":
            R_lw = np.swapaxes(matmul_bl(R[body], T_bl[:3, :3, None]), 0, 1)
            w, v = rotate_bl(R_lw, w), rotate_bl(R_lw, v)
        J[:3, support], J[3:, support] = np.swapaxes(w, 0, 1), np.swapaxes(v, 0, 1)
    return np.moveaxis(J, -1, 0)


def body_com_world(model: Model, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Centre of mass of every body in world, ``(n, 3, B)``: ``c_i = p_i + R_i com_i``."""
    return p + rotate_bl(R, model.body_com[:, :, None])


@batched
def center_of_mass(model: Model, q: np.ndarray) -> np.ndarray:
    """Whole-robot centre of mass in world, ``Σ m_i c_i / Σ m_i`` over the moving bodies (the world
    origin for a robot with no moving mass: nothing moves, nothing to weigh)."""
    R, p = body_frames(model, q)
    weighted = np.einsum("i,ijb->bj", model.body_mass, body_com_world(model, R, p))
    return weighted / model.mass if model.mass > 0 else weighted


# ------------------------------------------------------------------ configurations on the manifold


@batched
def integrate(model: Model, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊕ v``: move q along the velocity v for unit time.

    One-coordinate joints add; a free joint moves its position by ``R v_lin`` and its orientation
    by ``quat ⊗ exp(ω)`` (both body-frame velocities, held constant in the body frame to first
    order: the same tangent as the convention's v, which is what finite differences need;
    :func:`_integrate_free_loop`).
    """
    out = q.copy()
    out[:, model.scalar_q] += v[:, model.scalar_v]
    if model.free_joints:
        _integrate_free_loop(np.asarray(model.free_joints), np.ascontiguousarray(q), np.ascontiguousarray(v), out)
    return out


@njit(cache=True, error_model="numpy")
def _integrate_free_loop(free, q, v, out):
    """The free joints of :func:`integrate` (``free``: their (q index, v index) rows), state by state,
    into ``out``: ``p += quat_rotate(quat, v_lin)``, ``quat = normalize(quat ⊗ quat_exp(ω))``. One state's
    numpy calls took 150 µs on a free base (solo12), the Störmer–Verlet iteration's largest part."""
    for b in range(q.shape[0]):
        for f in range(free.shape[0]):
            i, c = free[f, 0], free[f, 1]
            u, w = (q[b, i + 3], q[b, i + 4], q[b, i + 5]), q[b, i + 6]
            moved = quat_rotate3(u, w, (v[b, c], v[b, c + 1], v[b, c + 2]))
            for k in range(3):
                out[b, i + k] += moved[k]
            e, e_w = quat_exp3((v[b, c + 3], v[b, c + 4], v[b, c + 5]))
            n, n_w = quat_multiply3(u, w, e, e_w)
            norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n_w * n_w)
            for k in range(3):
                out[b, i + 3 + k] = n[k] / norm
            out[b, i + 6] = n_w / norm


@batched
def difference(model: Model, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``q1 ⊖ q0``: the v with ``integrate(q0, v) == q1`` (inverse of :func:`integrate`;
    :func:`_difference_free_loop`)."""
    out = np.zeros((q0.shape[0], model.nv))
    out[:, model.scalar_v] = q1[:, model.scalar_q] - q0[:, model.scalar_q]
    if model.free_joints:
        _difference_free_loop(np.asarray(model.free_joints), np.ascontiguousarray(q0), np.ascontiguousarray(q1), out)
    return out


@njit(cache=True, error_model="numpy")
def _difference_free_loop(free, q0, q1, out):
    """The free joints of :func:`difference`, state by state, into ``out``: with ``inv0`` the inverse of
    quat0, ``v_lin = quat_rotate(inv0, p1 - p0)`` and ``ω = quat_log(inv0 ⊗ quat1)`` (the shorter of
    ±q: angle ``2 atan2(|u|, w)``)."""
    for b in range(q0.shape[0]):
        for f in range(free.shape[0]):
            i, c = free[f, 0], free[f, 1]
            u0, w0 = (-q0[b, i + 3], -q0[b, i + 4], -q0[b, i + 5]), q0[b, i + 6]
            d = (q1[b, i] - q0[b, i], q1[b, i + 1] - q0[b, i + 1], q1[b, i + 2] - q0[b, i + 2])
            lin = quat_rotate3(u0, w0, d)
            u, w = quat_multiply3(u0, w0, (q1[b, i + 3], q1[b, i + 4], q1[b, i + 5]), q1[b, i + 6])
            if w < 0:
                u, w = (-u[0], -u[1], -u[2]), -w
            s = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            k = 2.0 * np.arctan2(s, w) / s if s > 1e-12 else 2.0
            for j in range(3):
                out[b, c + j] = lin[j]
                out[b, c + 3 + j] = k * u[j]


def neutral_configuration(model: Model) -> np.ndarray:
    """q with every joint at 0 and the base at the world origin, identity orientation."""
    q = np.zeros(model.nq)
    for q0, _ in model.free_joints:
        q[q0 + 6] = 1.0
    return q


def random_configuration(model: Model, rng: np.random.Generator, batch: int | None = None) -> np.ndarray:
    """A valid random q: joints uniform within their limits (an infinite bound, or lower == upper,
    becomes ±π or ±1 m), a free base at a random point of the unit cube with a uniformly random
    unit quaternion."""
    B = 1 if batch is None else batch
    q = np.zeros((B, model.nq))
    for j in model.joints:
        if j.type == "floating":
            q[:, j.q_index:j.q_index + 3] = rng.uniform(-1, 1, (B, 3))
            quat = rng.normal(size=(B, 4))
            q[:, j.q_index + 3:j.q_index + 7] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        else:
            span = np.pi if j.type == "revolute" else 1.0
            lo = j.lower if np.isfinite(j.lower) else -span
            hi = j.upper if np.isfinite(j.upper) else span
            if j.lower == j.upper:  # URDFs write 0 0 for "no limit" (double_pendulum)
                lo, hi = -span, span
            q[:, j.q_index] = rng.uniform(lo, hi, B)
    return q[0] if batch is None else q


def random_velocity(model: Model, rng: np.random.Generator, batch: int | None = None, scale=1.0) -> np.ndarray:
    """A random v (or q̈, or τ): standard normal entries times ``scale``."""
    return scale * rng.normal(size=(model.nv,) if batch is None else (batch, model.nv))
