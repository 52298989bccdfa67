"""Kinematics: the first body from the root whose pose differs while its parent's agrees names the joint
between; its origin offset (parent body frame) or its axis (joint frame) is solved from the poses.

With the parent's pose agreeing, the engine's child pose gives ``X(q) = T_w_parent⁻¹ T_w_child``,
which should be ``T_parent_joint · J(axis, q)``. An offset origin makes ``X J⁻¹`` constant over the
states (the engine's origin); another axis makes ``T_parent_joint⁻¹ X`` a rotation (translation, for
a prismatic joint) by q about the engine's axis.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from harness.quantities import QUANTITIES, rotation_angle
from reference.spatial import axis_angle_matrix, quat_log, matrix_to_quat

from .findings import Finding, vector
from .prove import Cause, _q_permuted, predict

POSE = QUANTITIES["link_position"].tolerance  # m: a link whose pose differs by more has moved


def _poses(pos, rot):
    T = np.zeros(pos.shape[:-1] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = rot, pos, 1.0
    return T


def _joint_motion(joint, q):
    """``J(axis, q)`` of a revolute or prismatic joint, (B, 4, 4)."""
    J = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    if joint.type == "revolute":
        J[:, :3, :3] = axis_angle_matrix(joint.axis, q)
    else:
        J[:, :3, 3] = q[:, None] * joint.axis
    return J


def _set_joint(i: int, **changes):
    """A cause's change: joint ``i`` of its model with ``changes`` (its axis or origin)."""
    def apply(cause: Cause) -> Cause:
        joints = [replace(j, **changes) if k == i else j for k, j in enumerate(cause.model.joints)]
        return cause.with_(model=replace(cause.model, joints=joints))
    return apply


def localize(cause: Cause, states, eng: dict, leaf_links):
    """``(cause, findings)``: every joint whose origin or axis differs, found root first and applied."""
    if "link_position" not in eng or "link_orientation" not in eng:
        return cause, []
    findings = []
    for _ in range(len(cause.model.joints)):
        model = cause.model
        pred = predict(cause, states, ["link_position", "link_orientation"], leaf_links)
        index = {name: i for i, name in enumerate(model.link_names)}
        own = [index[j.child_link] for j in model.joints]
        err = np.maximum(np.abs(pred["link_position"] - eng["link_position"]).max(axis=(0, 2)),
                         rotation_angle(pred["link_orientation"], np.asarray(eng["link_orientation"])).max(axis=0))
        bad = [i for i, j in enumerate(model.joints) if err[own[i]] > POSE and j.type != "floating"
               and (j.parent < 0 or err[own[j.parent]] <= POSE)]
        if not bad:
            break
        i = bad[0]
        finding = _solve(cause, i, states, eng, own)
        if finding is None:
            break
        findings.append(finding)
        cause = finding.apply(cause)
    return cause, findings


def _solve(cause: Cause, i: int, states, eng, own):
    model = cause.model
    joint = model.joints[i]
    T_eng = _poses(np.asarray(eng["link_position"]), np.asarray(eng["link_orientation"]))
    child = T_eng[:, own[i]]
    parent = np.broadcast_to(np.eye(4), child.shape) if joint.parent < 0 else T_eng[:, own[joint.parent]]
    if joint.parent < 0 and model.links[model.root_link][0] < 0:
        parent = np.broadcast_to(np.eye(4), child.shape)
    q = np.asarray(states["q"], float)
    if cause.perm is not None:  # the engine's coordinate of this joint
        q = _q_permuted(model, q, cause.perm)
    qi = q[:, joint.q_index]
    X = np.linalg.inv(parent) @ child
    J = _joint_motion(joint, qi)
    origins = X @ np.linalg.inv(J)
    T0 = origins.mean(axis=0)
    spread = np.abs(origins - T0).max()
    parent_link = model.root_link if joint.parent < 0 else model.joints[joint.parent].child_link
    if spread <= 1e-9:
        d = T0[:3, 3] - joint.T_parent_joint[:3, 3]
        angle = float(rotation_angle(T0[None, :3, :3], joint.T_parent_joint[None, :3, :3])[0])
        R = T0[:3, :3]
        U, _, Vt = np.linalg.svd(R)
        T_new = joint.T_parent_joint.copy()
        T_new[:3, :3], T_new[:3, 3] = U @ Vt, T0[:3, 3]
        rot = f", rotated by {angle:.3g} rad" if angle > 1e-12 else ""
        return Finding("joint_origin", f"joint {joint.name!r}: origin offset by {vector(d, 4)} m "
                       f"({np.linalg.norm(d) * 1e3:.4g} mm, in the frame of its parent body {parent_link!r}){rot}",
                       joint=joint.name, link=joint.child_link, parameter="origin", engine_value=T_new[:3, 3],
                       reference_value=joint.T_parent_joint[:3, 3], apply=_set_joint(i, T_parent_joint=T_new))
    motion = np.linalg.inv(joint.T_parent_joint) @ X
    if joint.type == "revolute":
        w = quat_log(matrix_to_quat(motion[:, :3, :3]))  # q * axis, for |q| < π
        ok = (np.abs(qi) > 1e-3) & (np.abs(qi) < 3.0)
        if not ok.any():
            return None
        axis = np.mean(w[ok] / qi[ok, None], axis=0)
    else:
        ok = np.abs(qi) > 1e-3
        if not ok.any():
            return None
        axis = np.mean(motion[ok, :3, 3] / qi[ok, None], axis=0)
    norm = np.linalg.norm(axis)
    if norm < 1e-9:
        return None
    axis = axis / norm
    check = predict(_set_joint(i, axis=axis)(cause), states, ["link_position"], [])["link_position"]
    if np.abs(check - np.asarray(eng["link_position"])).max() > 1e3 * POSE:
        return None
    turn = float(np.degrees(np.arccos(np.clip(axis @ joint.axis, -1, 1))))
    how = "flipped" if axis @ joint.axis < -1 + 1e-9 else f"turned by {turn:.4g}°"
    return Finding("joint_axis", f"joint {joint.name!r}: axis {vector(axis, 4)} vs URDF {vector(joint.axis, 4)} "
                   f"({how}, joint frame)", joint=joint.name, link=joint.child_link, parameter="axis",
                   engine_value=axis, reference_value=joint.axis, apply=_set_joint(i, axis=axis))

