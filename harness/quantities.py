"""What is compared, how an error is measured, and the tolerance each quantity passes at.

Every quantity is a function of an engine and a sampled state, returning an array in the
project's convention. Tolerances are *relative* to the larger magnitude of the two results
(poses: absolute, metres and radians). They are set for what two correct double-precision
implementations of the same rigid-body model can reach, not to make any engine pass:

- ``DOUBLE_PRECISION`` (1e-9): M, bias, gravity, inverse dynamics, energies, centre of mass, Jacobians,
  link positions. O(n) recursions in double precision agree to ~1e-14 relative; 1e-9 leaves room
  for the rounding growth on deep trees (talos: ~1e-13) and is far below any modelling difference
  (a wrong mass, axis or frame shows up at 1e-3 or more).
- forward dynamics is compared by the normwise backward error (Rigal & Gaches; Higham, *Accuracy and
  Stability of Numerical Algorithms*, Thm 7.1), ``‖M_ref Δq̈‖ / (‖M_ref‖ ‖q̈‖ + ‖M_ref q̈‖)`` in the max
  norm, at ``DOUBLE_PRECISION`` (:class:`BackwardError`): the accelerations themselves differ by up to
  cond(M) × 1e-16, and so does ``M_ref Δq̈`` relative to ``‖M_ref q̈‖`` where q̈ lies along M's stiff
  direction (icub as loaded, cond(M) 9.1e9), which says nothing about the engines.
- orientation (1e-9 rad): the angle of ``R_a R_bᵀ``; q and -q give the same matrix.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import abs_max, abs_max_difference, max_row_sum, relative_error

# two correct double-precision implementations of one rigid-body model agree to this, relative
# (or in metres and radians for poses)
DOUBLE_PRECISION = 1e-9


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``Ra Rbᵀ`` for stacks of rotations, accurate for small angles."""
    dR = Ra @ np.swapaxes(Rb, -1, -2)
    skew = 0.5 * np.stack([dR[..., 2, 1] - dR[..., 1, 2], dR[..., 0, 2] - dR[..., 2, 0],
                           dR[..., 1, 0] - dR[..., 0, 1]], axis=-1)
    cos = 0.5 * (np.trace(dR, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(skew, axis=-1), cos)


def _poses(engine, q) -> np.ndarray:
    poses = engine.link_poses(q)
    return np.array([poses[link] for link in engine.link_names])


@dataclass(frozen=True)
class Quantity:
    """One compared quantity: what it is, how it is computed from an engine and a
    :class:`~harness.sampling.State`, how two engines' samples of it are compared, and the tolerance
    that comparison passes at, with the reason for it."""

    name: str
    tolerance: float
    reason: str
    unit: str = "relative"
    compute: Callable = field(default=None, repr=False, compare=False)  # (engine, state, leaf links) -> array

    # what the reference must also compute for this quantity's comparison
    needs_from_reference: tuple[str, ...] = ()
    # what the model must have for the quantity to be defined at all (:func:`undefined_on`)
    needs: tuple[str, ...] = ()

    def of(self, engine, state, links: list[str]) -> np.ndarray:
        """This quantity of ``engine`` at ``state`` (project convention); ``links``: the leaf links."""
        return np.asarray(self.compute(engine, state, links))

    def undefined_on(self, model) -> str | None:
        """Why this quantity is not defined on ``model`` (a :class:`reference.model.Model`) whatever the
        engine, in words naming the URDF; None where it is. Every engine, the reference included, is then
        refused it with this reason instead of being asked (an answer would be arbitrary)."""
        return next((why for why in (NEEDS[need](model) for need in self.needs) if why), None)

    def errors(self, a: np.ndarray, b: np.ndarray, reference: dict | None = None):
        """Per sample (first axis): ``(max absolute error, error relative to the larger magnitude)``."""
        per_sample = tuple(range(1, np.ndim(a)))  # not reshaped: an engine's F-ordered M would be copied
        difference = abs_max_difference(a, b, per_sample)
        return difference, relative_error(a, b, per_sample, difference)


@dataclass(frozen=True)
class Absolute(Quantity):
    """Compared absolutely (metres): the "relative" error is the same number."""

    def errors(self, a, b, reference=None):
        err = np.abs(a - b).reshape(a.shape[0], -1).max(axis=1)
        return err, err


@dataclass(frozen=True)
class Orientation(Quantity):
    """Rotation matrices, compared by the angle of ``R_a R_bᵀ`` (q and -q give the same matrix)."""

    def errors(self, a, b, reference=None):
        err = rotation_angle(a, b).reshape(a.shape[0], -1).max(axis=1)
        return err, err


@dataclass(frozen=True)
class BackwardError(Quantity):
    """Accelerations compared by the normwise backward error of solving ``M q̈ = τ - b`` (Rigal &
    Gaches 1967; Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., Thm 7.1), with the
    reference's mass-matrix samples ``M``, per sample, in the max norm (``‖M‖∞`` the largest row sum):
    ``‖M q̈_a - M q̈_b‖ / (‖M‖ max(‖q̈_a‖, ‖q̈_b‖) + max(‖M q̈_a‖, ‖M q̈_b‖))``. Two backward-stable
    solutions x_a, x_b with backward errors η_a, η_b satisfy ``‖M (x_a - x_b)‖ ≤ (η_a + η_b)(‖M‖ ‖x‖ + ‖b‖)``,
    so this stays at the solvers' rounding whatever cond(M); dividing by ``‖M q̈‖`` alone does not where
    q̈ lies along M's stiff direction. Measured (20 states): icub as loaded (cond(M) 9.1e9, its URDF damping
    driving q̈ to 3.1e8 rad/s²), Drake against the reference given that damping, 1.45e-8 by
    ``‖M Δq̈‖ / ‖M q̈‖`` (Drake's own residual 1.2e-8 of ‖τ - b‖, Pinocchio's ABA 9.0e-9, the reference's
    1.1e-9) and 1.4e-17 by this measure. A model difference ΔM shows at ``‖ΔM q̈‖ / (‖M‖ ‖q̈‖)``, at most
    ``‖ΔM‖ / ‖M‖``, the scale of the mass matrix's own comparison (less at a state whose q̈ lies along M's
    stiff direction: on M = diag(1, 1e-10) a 1e-3 error in the 1 measures 5e-4 at q̈ = (1, 1), 1e-13 at
    q̈ = (1, 1e10); the mass matrix's comparison sees it at every state); the seeded faults of
    tests/fault_engines.py on panda and solo12 measure 1.2e-6 to 0.41 here (7.7e-6 to 1.5 by ``‖M q̈‖``
    alone), diagnosed the same. Without ``M``: the accelerations' relative error."""

    needs_from_reference: tuple[str, ...] = ("mass_matrix",)

    def errors(self, a, b, reference=None):
        M = (reference or {}).get("mass_matrix")
        if M is None:
            return Quantity.errors(self, a, b)
        a, b = np.asarray(a, float), np.asarray(b, float)
        Ma, Mb = np.einsum("nij,nj->ni", M, a), np.einsum("nij,nj->ni", M, b)
        difference = abs_max_difference(Ma, Mb, (1,))
        scale = (max_row_sum(M) * np.maximum(abs_max(a, 1), abs_max(b, 1))
                 + np.maximum(abs_max(Ma, 1), abs_max(Mb, 1)))
        return difference, difference / np.maximum(scale, 1e-300)


def _singular_mass_matrix(model) -> str | None:
    """M(q) singular at every q: joints whose subtree has no inertia along them
    (:meth:`reference.model.Model.joints_moving_no_inertia`), the first three named."""
    joints = model.joints_moving_no_inertia()
    if not joints:
        return None
    named = ", ".join(map(repr, joints[:3])) + (f" and {len(joints) - 3} more" if len(joints) > 3 else "")
    return (f"not defined for {Path(model.path).name}: M(q) is singular at every q, {len(joints)} joint"
            f"{'s' if len(joints) > 1 else ''} moving no inertia ({named}: their columns of M are zero, their links "
            "having no mass, or none about the joint)")


def _no_moving_mass(model) -> str | None:
    """No mass moves: the moving links' centre of mass is 0 / 0."""
    if model.mass > 0:
        return None
    return (f"not defined for {Path(model.path).name}: no moving link has mass (links welded to the world are "
            "left out), so the centre of mass is 0/0")


# what a quantity can need of the model (Quantity.needs) -> why it is not defined without it, or None
NEEDS: dict[str, Callable] = {"regular_mass_matrix": _singular_mass_matrix, "moving_mass": _no_moving_mass}


QUANTITIES = {q.name: q for q in [
    Absolute("link_position", DOUBLE_PRECISION, "forward kinematics in double precision", "m",
             lambda e, s, links: _poses(e, s.q)[:, :3, 3]),
    Orientation("link_orientation", DOUBLE_PRECISION, "forward kinematics in double precision; angle of R_a R_bᵀ",
                "rad", lambda e, s, links: _poses(e, s.q)[:, :3, :3]),
    Quantity("jacobian", DOUBLE_PRECISION, "world-aligned frame Jacobians of the leaf links", "relative",
             lambda e, s, links: np.array([e.jacobian(s.q, link, "world") for link in links])),
    Quantity("mass_matrix", DOUBLE_PRECISION, "CRBA-class algorithms in double precision", "relative",
             lambda e, s, links: e.mass_matrix(s.q)),
    Quantity("bias", DOUBLE_PRECISION, "RNEA with q̈ = 0", "relative", lambda e, s, links: e.bias(s.q, s.v)),
    Quantity("gravity", DOUBLE_PRECISION, "RNEA with q̇ = q̈ = 0", "relative", lambda e, s, links: e.gravity(s.q)),
    Quantity("inverse_dynamics", DOUBLE_PRECISION, "RNEA", "relative",
             lambda e, s, links: e.inverse_dynamics(s.q, s.v, s.a)),
    BackwardError("forward_dynamics", DOUBLE_PRECISION,
                  "normwise backward error ‖M_ref Δq̈‖ / (‖M_ref‖ ‖q̈‖ + ‖M_ref q̈‖): cond(M) would amplify Δq̈",
                  "relative",
                  lambda e, s, links: e.forward_dynamics(s.q, s.v, s.tau), needs=("regular_mass_matrix",)),
    Quantity("kinetic_energy", DOUBLE_PRECISION, "½ q̇ᵀ M q̇ or a sum over bodies", "relative",
             lambda e, s, links: e.kinetic_energy(s.q, s.v)),
    Quantity("potential_energy", DOUBLE_PRECISION, "Σ m g h over the moving bodies", "relative",
             lambda e, s, links: e.potential_energy(s.q)),
    Quantity("center_of_mass", DOUBLE_PRECISION, "mass-weighted body centres, metres relative to the robot's size",
             "relative", lambda e, s, links: e.center_of_mass(s.q), needs=("moving_mass",)),
]}


def quantity(name: str) -> Quantity:
    """The quantity called ``name``; a ValueError listing the valid names otherwise."""
    if name not in QUANTITIES:
        raise ValueError(f"unknown quantity {name!r}; valid: {', '.join(QUANTITIES)}")
    return QUANTITIES[name]


def evaluate(engine, name: str, state, links: list[str]) -> np.ndarray:
    """One quantity of one engine at one :class:`~harness.sampling.State` (project convention)."""
    return quantity(name).of(engine, state, links)


def errors(name: str, a: np.ndarray, b: np.ndarray, mass_matrix: np.ndarray | None = None):
    """:meth:`Quantity.errors` of the quantity ``name``; ``mass_matrix``: the reference's samples."""
    return quantity(name).errors(a, b, {"mass_matrix": mass_matrix})


# Where an adapter, in aligned mode, cannot reach a quantity's tolerance on a robot for a measured
# reason: ``{(engine, robot, quantity): (tolerance, why)}``. The conformance suite
# (tests/test_conformance.py) and the report's tolerance table read it; the report's comparison keeps
# the quantity's own tolerance (a larger error there is a finding, with its cause).
_HYQ_PYBULLET = ("PyBullet zeroes an inertia that breaks the triangle inequality; hyq_no_sensors states a "
                 "singular 1e-6 kg·m² tensor (eigenvalues 0, 0, 3e-6) for base_link and the feet, so those bodies "
                 "lose entries of 1e-6 kg·m² (measured, 3 states: M 7.4e-8, bias 2.3e-8, τ 1.8e-8, forward dynamics' "
                 "backward error 6.3e-8)")
ADAPTER_TOLERANCES: dict[tuple[str, str, str], tuple[float, str]] = {
    ("pybullet", "hyq_no_sensors", "mass_matrix"): (3e-7, _HYQ_PYBULLET),
    ("pybullet", "hyq_no_sensors", "bias"): (3e-7, _HYQ_PYBULLET),
    ("pybullet", "hyq_no_sensors", "inverse_dynamics"): (3e-7, _HYQ_PYBULLET),
    ("pybullet", "hyq_no_sensors", "forward_dynamics"): (3e-7, _HYQ_PYBULLET),
}


def tolerance(name: str, engine: str, robot: str) -> tuple[float, str]:
    """``(tolerance, why)`` of quantity ``name`` for ``engine`` on ``robot``: the adapter's own where
    :data:`ADAPTER_TOLERANCES` has one, else the quantity's."""
    q = quantity(name)
    return ADAPTER_TOLERANCES.get((engine, robot, name), (q.tolerance, q.reason))
