"""What is compared, how an error is measured, and the tolerance each quantity passes at.

Every quantity is a function of an engine and a sampled state, returning an array in the
project's convention. Tolerances are *relative* to the larger magnitude of the two results
(poses: absolute, metres and radians). They are set for what two correct double-precision
implementations of the same rigid-body model can reach, not to make any engine pass:

- ``exact`` (1e-9): M, bias, gravity, inverse dynamics, energies, centre of mass, Jacobians,
  link positions. O(n) recursions in double precision agree to ~1e-14 relative; 1e-9 leaves room
  for the rounding growth on deep trees (talos: ~1e-13) and is far below any modelling difference
  (a wrong mass, axis or frame shows up at 1e-3 or more).
- forward dynamics is compared in force space, ``M_ref (q̈_a - q̈_b)`` relative to ``M_ref q̈``
  (the backward error: which torque error would explain the acceleration difference), at ``exact``:
  the accelerations themselves differ by up to cond(M) × 1e-16, and cond(M) reaches 1e9 on robots
  with point-mass links (icub), which says nothing about the engines.
- orientation (1e-9 rad): the angle of ``R_a R_bᵀ``; q and -q give the same matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EXACT, POSE = 1e-9, 1e-9


@dataclass(frozen=True)
class Quantity:
    name: str
    tolerance: float
    reason: str
    unit: str = "relative"


QUANTITIES = {q.name: q for q in [
    Quantity("link_position", POSE, "forward kinematics in double precision", "m"),
    Quantity("link_orientation", POSE, "forward kinematics in double precision; angle of R_a R_bᵀ", "rad"),
    Quantity("jacobian", EXACT, "world-aligned frame Jacobians of the leaf links"),
    Quantity("mass_matrix", EXACT, "CRBA-class algorithms in double precision"),
    Quantity("bias", EXACT, "RNEA with q̈ = 0"),
    Quantity("gravity", EXACT, "RNEA with q̇ = q̈ = 0"),
    Quantity("inverse_dynamics", EXACT, "RNEA"),
    Quantity("forward_dynamics", EXACT, "compared as M_ref Δq̈ (backward error): cond(M) would amplify Δq̈"),
    Quantity("kinetic_energy", EXACT, "½ q̇ᵀ M q̇ or a sum over bodies"),
    Quantity("potential_energy", EXACT, "Σ m g h over the moving bodies"),
    Quantity("center_of_mass", EXACT, "mass-weighted body centres, metres relative to the robot's size"),
]}


def leaf_links(model) -> list[str]:
    """The links of the leaf bodies (end effectors, feet, fingertips: where Jacobians matter)."""
    parents = set(model.parents.tolist())
    return [j.child_link for i, j in enumerate(model.joints) if i not in parents]


def evaluate(engine, name: str, state: dict, links: list[str]) -> np.ndarray:
    """One quantity of one engine at one state ``{"q", "v", "a", "tau"}`` (project convention)."""
    q, v = state["q"], state["v"]
    if name in ("link_position", "link_orientation"):
        poses = engine.link_poses(q)
        T = np.array([poses[link] for link in engine.link_names])
        return T[:, :3, 3] if name == "link_position" else T[:, :3, :3]
    if name == "jacobian":
        return np.array([engine.jacobian(q, link, "world") for link in links])
    if name == "mass_matrix":
        return engine.mass_matrix(q)
    if name == "bias":
        return engine.bias(q, v)
    if name == "gravity":
        return engine.gravity(q)
    if name == "inverse_dynamics":
        return engine.inverse_dynamics(q, v, state["a"])
    if name == "forward_dynamics":
        return engine.forward_dynamics(q, v, state["tau"])
    if name == "kinetic_energy":
        return np.array(engine.kinetic_energy(q, v))
    if name == "potential_energy":
        return np.array(engine.potential_energy(q))
    if name == "center_of_mass":
        return engine.center_of_mass(q)
    raise ValueError(f"unknown quantity {name!r}; valid: {', '.join(QUANTITIES)}")


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``Ra Rbᵀ`` for stacks of rotations, accurate for small angles."""
    dR = Ra @ np.swapaxes(Rb, -1, -2)
    skew = 0.5 * np.stack([dR[..., 2, 1] - dR[..., 1, 2], dR[..., 0, 2] - dR[..., 2, 0],
                           dR[..., 1, 0] - dR[..., 0, 1]], axis=-1)
    cos = 0.5 * (np.trace(dR, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(skew, axis=-1), cos)


def errors(name: str, a: np.ndarray, b: np.ndarray, mass_matrix: np.ndarray | None = None):
    """Per sample (first axis): ``(max absolute error, error relative to the larger magnitude)``.

    Poses are absolute (m, rad) and their "relative" error is the same number. Forward dynamics is
    compared as ``M q̈`` when the reference's ``mass_matrix`` samples are given.
    """
    n = a.shape[0]
    if name == "forward_dynamics" and mass_matrix is not None:
        a, b = np.einsum("nij,nj->ni", mass_matrix, a), np.einsum("nij,nj->ni", mass_matrix, b)
    if name == "link_orientation":
        err = rotation_angle(a, b).reshape(n, -1).max(axis=1)
        return err, err
    if name == "link_position":
        err = np.abs(a - b).reshape(n, -1).max(axis=1)
        return err, err
    diff = np.abs(a - b).reshape(n, -1).max(axis=1)
    scale = np.maximum(np.abs(a).reshape(n, -1).max(axis=1), np.abs(b).reshape(n, -1).max(axis=1))
    return diff, diff / np.maximum(scale, 1e-300)
