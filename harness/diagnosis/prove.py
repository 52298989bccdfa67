"""Prove a cause: apply it to the reference and run the reference again, batched over the states.

A :class:`Cause` is the reference model with every named difference applied: its own parameters
(inertias, joint axes and origins, gravity: a changed :class:`reference.Model`), the joint terms that
rigid-body dynamics does not have (armature, viscous damping, Coulomb friction, added on top of the
reference's results), and the coordinate conventions an engine can read its input in (joint columns
permuted, the free-flyer's linear velocity in world axes, the velocity-product terms dropped).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

import reference as rd
from harness.quantities import QUANTITIES, errors
from reference.kinematics import body_frames
from reference.spatial import cross

from .findings import KINEMATICS


@dataclass(frozen=True)
class Cause:
    model: rd.Model
    armature: np.ndarray | None = None  # (nv,) added to the diagonal of M
    damping: np.ndarray | None = None  # (nv,) bias += D q̇
    friction: np.ndarray | None = None  # (nv,) bias += F sign(q̇)
    perm: tuple | None = None  # engine column c (a scalar joint, in project order) moves joint perm[c]
    world_velocity: bool = False  # the free flyer's linear velocity (and its dual force) in world axes
    no_velocity_terms: bool = False  # bias = gravity: Coriolis and centrifugal terms dropped
    forward_only: tuple = ()  # ((kind, k, value), ...): damping, friction, armature or a share of the
    # applied force ignored ("ignored_force": DART's MIMIC actuator) or a constraint's force ("force",
    # value: one per state) in forward dynamics alone

    def with_(self, **changes) -> "Cause":
        return replace(self, **changes)

    def forward_term(self, kind: str, k: int, value: float) -> "Cause":
        """This cause with ``damping``/``friction``/``armature`` of coordinate ``k`` in forward dynamics
        only (MuJoCo's and DART's as-loaded URDF damping: not in the bias or inverse dynamics; DART's
        implicit damping D is damping D with armature dt·D; ``force``: a value per state, added to
        the forces already on ``k``: several constraints may act on one joint)."""
        rest = tuple(t for t in self.forward_only if t[:2] != (kind, k) or kind == "force")  # forces add up
        return replace(self, forward_only=rest + ((kind, k, value),))

    def joint_term(self, name: str, k: int, value: float) -> "Cause":
        """This cause with ``armature``/``damping``/``friction`` of velocity coordinate ``k`` set."""
        x = np.zeros(self.model.nv) if getattr(self, name) is None else getattr(self, name).copy()
        x[k] = value
        return replace(self, **{name: x})


def v_permutation(model: rd.Model, perm) -> np.ndarray:
    """The permutation of velocity coordinates ``P`` with ``v_reference[P] = v_engine``."""
    P = np.arange(model.nv)
    if perm is not None:
        P[model.scalar_v] = model.scalar_v[np.asarray(perm)]
    return P


def _q_permuted(model, q, perm):
    if perm is None:
        return q
    out = q.copy()
    out[:, model.scalar_q[np.asarray(perm)]] = q[:, model.scalar_q]
    return out


def _base_frame(model, q, v):
    """``(R (B, 3, 3), ω (B, 3))`` of the free-flying base: rotation in world, body angular velocity."""
    R, _ = body_frames(model, q)
    return np.moveaxis(R[0], -1, 0), v[:, 3:6]  # body_frames is batch-last: (n, 3, 3, B)


def same_kinematics(a: Cause, b: Cause) -> bool:
    """The two causes' link poses and Jacobians are one computation: the same joints and links (the
    objects: a changed origin or axis is a new list of joints, a changed inertia or gravity shares them),
    joint order and free-flyer velocity frame."""
    return (a.model.joints is b.model.joints and a.model.links is b.model.links and a.perm == b.perm
            and a.world_velocity == b.world_velocity)


def predict(cause: Cause, states: dict, names, leaf_links, like=None) -> dict[str, np.ndarray]:
    """The quantities ``names`` an engine with ``cause`` would return at ``states`` (worker layout).
    ``like``: ``(cause, its predict at these states and leaf links)``, whose link poses and Jacobians
    are taken as they are when the kinematics are the same (:func:`same_kinematics`: they would be
    computed again bit for bit; the proof's 456 causes without one finding, in a default report, all
    had their final cause's)."""
    m = cause.model
    reused = {k: like[1][k] for k in KINEMATICS if k in names and k in like[1]} \
        if like is not None and same_kinematics(cause, like[0]) else {}
    q, v, a, tau = (np.asarray(states[k], float) for k in ("q", "v", "a", "tau"))
    P = v_permutation(m, cause.perm)
    qe = _q_permuted(m, q, cause.perm)  # the state the engine in fact computes at (reference layout)
    ve, ae, te = (np.empty_like(x) for x in (v, a, tau))
    ve[:, P], ae[:, P], te[:, P] = v, a, tau
    T = None
    if cause.world_velocity and m.floating_base:
        R, w = _base_frame(m, qe, ve)
        Rt = np.swapaxes(R, -1, -2)
        lin = np.einsum("bij,bj->bi", Rt, ve[:, :3])
        ae[:, :3] = np.einsum("bij,bj->bi", Rt, ae[:, :3]) - cross(w, lin)
        ve[:, :3] = lin
        te[:, :3] = np.einsum("bij,bj->bi", Rt, te[:, :3])  # the engine's force is the world one
        T = np.broadcast_to(np.eye(m.nv), (len(q), m.nv, m.nv)).copy()  # v_body = T v_engine
        T[:, :3, :3] = Rt
    need = set(names)
    out: dict[str, np.ndarray] = {}
    M = b = g = poses = None
    if need & {"mass_matrix", "inverse_dynamics", "forward_dynamics", "kinetic_energy"} or (T is not None and "bias" in need):
        M = rd.crba(m, qe)
    if need & {"gravity", "bias", "inverse_dynamics", "forward_dynamics"}:
        g = rd.gravity(m, qe)
    if need & {"bias", "inverse_dynamics", "forward_dynamics"}:
        b = g.copy() if cause.no_velocity_terms else rd.bias(m, qe, ve)
        if cause.damping is not None:
            b = b + cause.damping * ve
        if cause.friction is not None:
            b = b + cause.friction * np.sign(ve)
    Ma = M if cause.armature is None or M is None else M + np.einsum("i,ij->ij", cause.armature, np.eye(m.nv))

    def back(y):  # a generalized force, from the reference's layout to the engine's
        if T is not None:
            y = np.einsum("bji,bj->bi", T, y)
        return y[:, P]

    for name in names:
        if name in reused:
            out[name] = reused[name]
        elif name == "mass_matrix":
            y = Ma if T is None else np.swapaxes(T, -1, -2) @ Ma @ T
            out[name] = y[:, P][:, :, P]
        elif name == "gravity":
            out[name] = back(g)
        elif name == "bias":
            bb = b
            if T is not None:  # q̈_engine = 0 is the body acceleration Ṫ v = (-ω × v_lin, 0)
                a0 = np.zeros_like(ve)
                a0[:, :3] = -cross(ve[:, 3:6], ve[:, :3])
                bb = b + np.einsum("bij,bj->bi", Ma, a0)
            out[name] = back(bb)
        elif name == "inverse_dynamics":
            out[name] = back(np.einsum("bij,bj->bi", Ma, ae) + b)
        elif name == "forward_dynamics":
            f, Mf = te - b, Ma.copy()
            for kind, k, value in cause.forward_only:
                if kind == "armature":
                    Mf[:, k, k] += value
                elif kind == "force":  # a constraint's force, one value per state
                    f[:, k] += value
                else:
                    f[:, k] -= value * {"damping": ve, "friction": np.sign(ve), "ignored_force": te}[kind][:, k]
            acc = np.linalg.solve(Mf, f[..., None])[..., 0]  # a cause left out may make M indefinite
            if T is not None:
                R, w = _base_frame(m, qe, ve)
                acc = acc.copy()
                acc[:, :3] = np.einsum("bij,bj->bi", R, acc[:, :3] + cross(w, ve[:, :3]))
            out[name] = acc[:, P]
        elif name == "kinetic_energy":
            out[name] = 0.5 * np.einsum("bi,bij,bj->b", ve, M, ve)
        elif name == "potential_energy":
            out[name] = rd.potential_energy(m, qe)
        elif name == "center_of_mass":
            out[name] = rd.center_of_mass(m, qe)
        elif name in ("link_position", "link_orientation"):
            if poses is None:  # both from one forward kinematics
                poses = rd.link_poses(m, qe)
                poses = np.stack([poses[k] for k in m.link_names], axis=1)
            out[name] = poses[..., :3, 3] if name == "link_position" else poses[..., :3, :3]
        elif name == "jacobian":
            J = np.stack([rd.jacobian(m, qe, link, frame="world") for link in leaf_links], axis=1)
            if T is not None:
                J = J @ T[:, None]
            # in sample-major memory (np.stack of the reference's batch-last arrays puts the links fastest, then
            # the samples: the per-sample maxima of its comparison walked it in runs of one link count, 2.2 ms
            # for talos_reduced's (100, 5, 6, 38) against 0.23 ms; a default report's diagnosis 1.68 -> 0.14 s)
            out[name] = np.ascontiguousarray(J[..., P])
        else:
            raise ValueError(f"unknown quantity {name!r}")
    return out


def quantity_errors(pred: dict, eng: dict, mass_matrix=None) -> dict[str, float]:
    """Largest relative error (absolute for poses) over the states, per quantity both have."""
    out = {}
    for name, y in pred.items():
        if name in eng and np.shape(eng[name]) == np.shape(y):
            out[name] = float(errors(name, y, np.asarray(eng[name]), mass_matrix)[1].max())
    return out


def within(errs: dict[str, float]) -> bool:
    return all(e <= QUANTITIES[k].tolerance for k, e in errs.items())
