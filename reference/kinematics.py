"""Forward kinematics by the seed's forward recursion, with quaternions (seed slide 3).

``T_world_n = T_world_parent(n) · T_parent(n)_n(q_(n))``, composed as (quaternion, position)
pairs: ``quat_w_n = quat_w_p ⊗ quat_p_n``, ``p_w_n = p_w_p + quat_w_p ⊗ p_p_n``. The recursion runs
over the tree's depth levels, every body of one level at once, and over the batch axis.
Quaternions are (x, y, z, w); spatial vectors angular first (CONVENTIONS.md).

Internal arrays are **body-major**: ``(n_bodies or nv, B, ...)``, so that gathering parents and
summing over the tree are contiguous operations; the public functions take and return ``(B, ...)``.
"""

from __future__ import annotations

import numpy as np

from .batch import batched
from .model import Model
from .spatial import (cross, quat_exp, quat_from_axis_angle, quat_log, quat_multiply, quat_rotate,
                      quat_to_matrix)


def joint_placements(model: Model, q: np.ndarray):
    """Pose of every body in its parent body's frame: ``(quat_p_b (n, B, 4), p_p_b (n, B, 3))``.

    ``T_parent_body = T_parent_joint · T_joint(q)``: a rotation about the axis (revolute), a
    translation along it (prismatic) or the free joint's (p, quaternion) taken from q directly.
    """
    B, n = q.shape[0], model.n_bodies
    qT = q.T  # (nq, B): one coordinate per row
    quat_j = np.zeros((n, B, 4))
    quat_j[..., 3] = 1.0
    p_j = np.zeros((n, B, 3))
    idx, qi = model.revolute
    if idx.size:
        quat_j[idx] = quat_from_axis_angle(model.axes[idx, None, :], qT[qi])
    idx, qi = model.prismatic
    if idx.size:
        p_j[idx] = qT[qi][..., None] * model.axes[idx, None, :]
    for body, q0 in zip(*model.floating):
        p_j[body] = q[:, q0:q0 + 3]
        quat = q[:, q0 + 3:q0 + 7]
        quat_j[body] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    quat_tree, p_tree = model.quat_parent_joint[:, None], model.T_parent_joint[:, None, :3, 3]
    p_pb = np.broadcast_to(p_tree, (n, B, 3)).copy()
    moved = np.concatenate([model.prismatic[0], model.floating[0]])  # revolute joints do not translate
    p_pb[moved] += quat_rotate(quat_tree[moved], p_j[moved])
    return quat_multiply(quat_tree, quat_j), p_pb


def body_poses(model: Model, q: np.ndarray):
    """World pose of every body, ``(quat_w_b (n, B, 4), p_w_b (n, B, 3))``, by the forward recursion."""
    quat_wb, p_wb = joint_placements(model, q)
    for level in model.levels[1:]:
        parent = model.parents[level]
        p_wb[level] = p_wb[parent] + quat_rotate(quat_wb[parent], p_wb[level])
        quat_wb[level] = quat_multiply(quat_wb[parent], quat_wb[level])
    return quat_wb, p_wb


def body_frames(model: Model, q: np.ndarray):
    """World rotation matrices and origins of every body: ``(R (n, B, 3, 3), p (n, B, 3))``."""
    quat_wb, p_wb = body_poses(model, q)
    return quat_to_matrix(quat_wb), p_wb


def _homogeneous(R, p):
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, p, 1.0
    return T


@batched
def link_poses(model: Model, q: np.ndarray) -> dict[str, np.ndarray]:
    """``{link: 4×4 world pose}`` for every URDF link (fused ones too): ``T_w_link = T_w_body T_body_link``."""
    R, p = body_frames(model, q)
    world = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
    T_wb = _homogeneous(R, p)
    return {name: (T_wb[body] if body >= 0 else world) @ T_bl for name, (body, T_bl) in model.links.items()}


def rotate(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R x`` over stacks of rotation matrices and vectors."""
    return np.einsum("...ij,...j->...i", R, x)


def motion_subspace_world(model: Model, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The seed's ``s_i`` of every velocity coordinate, in world coordinates: ``(nv, B, 6)``.

    ``s = X_world_body S``: the angular part rotates, ``ω_w = R S_ω``, and the linear part is the
    velocity of the point at the world origin, ``v_O = R S_v + p × ω_w`` (seed slide 4).
    """
    Rb, pb = R[model.col_body], p[model.col_body]
    w = rotate(Rb, model.S_cols[:, None, :3])
    return np.concatenate([w, rotate(Rb, model.S_cols[:, None, 3:]) + cross(pb, w)], axis=-1)


@batched
def jacobian(model: Model, q: np.ndarray, link: str, frame: str = "world") -> np.ndarray:
    """Frame Jacobian of a link (6 × nv, rows ``[ω; v]`` of the link origin; CONVENTIONS.md).

    ``J = Σ_{c moves the link} s_c``, shifted from the world origin to the link origin
    (``v_P = v_O + ω × (P - O)``); ``frame`` "world" keeps world axes (Pinocchio's
    LOCAL_WORLD_ALIGNED), "local" rotates into the link axes.
    """
    if frame not in ("world", "local"):
        raise ValueError(f"frame must be 'world' or 'local', not {frame!r}")
    body, T_bl = model.links[link]
    if body < 0:
        return np.zeros((q.shape[0], 6, model.nv))
    R, p = body_frames(model, q)
    R_wl = R[body] @ T_bl[:3, :3]
    p_wl = p[body] + rotate(R[body], T_bl[:3, 3])
    s = motion_subspace_world(model, R, p) * model.col_ancestor[body][:, None, None]
    w, v = s[..., :3], s[..., 3:] - cross(p_wl, s[..., :3])
    if frame == "local":
        Rt = np.swapaxes(R_wl, -1, -2)
        w, v = rotate(Rt, w), rotate(Rt, v)
    return np.concatenate([w, v], axis=-1).transpose(1, 2, 0)


def body_com_world(model: Model, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Centre of mass of every body in world, ``(n, B, 3)``."""
    return rotate(R, model.body_com[:, None]) + p


@batched
def center_of_mass(model: Model, q: np.ndarray) -> np.ndarray:
    """Whole-robot centre of mass in world, ``Σ m_i c_i / Σ m_i`` over the moving bodies."""
    R, p = body_frames(model, q)
    return np.einsum("i,ibj->bj", model.body_mass, body_com_world(model, R, p)) / max(model.mass, 1e-300)


# ------------------------------------------------------------------ configurations on the manifold


@batched
def integrate(model: Model, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q ⊕ v``: move q along the velocity v for unit time.

    One-coordinate joints add; a free joint moves its position by ``R v_lin`` and its orientation
    by ``quat ⊗ exp(ω)`` (both body-frame velocities, held constant in the body frame to first
    order: the same tangent as the convention's v, which is what finite differences need).
    """
    out = q.copy()
    out[:, model.scalar_q] += v[:, model.scalar_v]
    for q0, v0 in model.free_joints:
        quat = q[:, q0 + 3:q0 + 7]
        out[:, q0:q0 + 3] += quat_rotate(quat, v[:, v0:v0 + 3])
        new = quat_multiply(quat, quat_exp(v[:, v0 + 3:v0 + 6]))
        out[:, q0 + 3:q0 + 7] = new / np.linalg.norm(new, axis=-1, keepdims=True)
    return out


@batched
def difference(model: Model, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``q1 ⊖ q0``: the v with ``integrate(q0, v) == q1`` (inverse of :func:`integrate`)."""
    out = np.zeros((q0.shape[0], model.nv))
    out[:, model.scalar_v] = q1[:, model.scalar_q] - q0[:, model.scalar_q]
    for qs, vs in model.free_joints:
        quat0, quat1 = q0[:, qs + 3:qs + 7], q1[:, qs + 3:qs + 7]
        inv0 = quat0 * np.array([-1.0, -1.0, -1.0, 1.0])
        out[:, vs:vs + 3] = quat_rotate(inv0, q1[:, qs:qs + 3] - q0[:, qs:qs + 3])
        out[:, vs + 3:vs + 6] = quat_log(quat_multiply(inv0, quat1))
    return out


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
