"""Adapters that fail on purpose, to test that the runner survives engines that crash or hang.

They wrap the reference (no real engine is imitated): one aborts the process like a segfaulting
C++ engine, one never returns, one raises on a single quantity, one writes a flood of warnings
(as DART does for every massless link) but is otherwise correct. Registered for the worker
processes through ``RBD_HARNESS_ENGINES``.
"""

from __future__ import annotations

import os
import time

from harness.engines.reference import ReferenceEngine


class CrashingEngine(ReferenceEngine):
    name = "crashing"

    def mass_matrix(self, q):
        os.abort()


class HangingEngine(ReferenceEngine):
    name = "hanging"

    def __init__(self, *args, **kwargs):
        time.sleep(3600)


class NoisyEngine(ReferenceEngine):
    name = "noisy"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        os.write(2, b"warning: a link has zero mass\n" * 20000)  # 600 kB, more than any pipe buffer


class OffsetEngine(ReferenceEngine):
    """Correct but for a constant torque added to the bias (and so to inverse dynamics): no importer
    behaviour makes that, so the diagnosis must leave it unexplained."""

    name = "offset"

    def bias(self, q, v):
        return super().bias(q, v) + 1e-3

    def inverse_dynamics(self, q, v, a):
        return super().inverse_dynamics(q, v, a) + 1e-3


class BiasedEngine(ReferenceEngine):
    """Correct but for a constant added to the bias: the comparison must flag it."""

    name = "biased"

    def bias(self, q, v):
        return super().bias(q, v) + 1e-3

    def gravity(self, q):
        raise RuntimeError("gravity exploded")




# ------------------------------------------------------------------------------ seeded importer bugs
#
# One adapter per kind of diagnosis finding (harness.diagnosis.KINDS): Pinocchio reading a copy of the
# URDF with one realistic importer bug seeded into it, or returning its results with one convention
# slip. Each says what it seeded in ``seeded`` (kind, link or joint, value), for the tests to check.

import hashlib  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from lxml import etree  # noqa: E402

from harness.engines.pinocchio import PinocchioEngine, pin  # noqa: E402


def _xyz(v) -> str:
    return " ".join(repr(float(x)) for x in v)


class SeededEngine(PinocchioEngine):
    """Pinocchio on a URDF rewritten by :meth:`seed` (an lxml root, changed in place)."""

    name = "seeded"
    body = 3  # the project's body (joint) index the fault is seeded on
    seeded: dict = {}

    def __init__(self, *args, **kwargs):
        self.seeded = {}
        super().__init__(*args, **kwargs)

    def target_link(self) -> str:
        return self.model.joints[self.body].child_link

    def target_joint(self) -> str:
        return self.model.joints[self.body].name

    def prepared_urdf(self, **aligned):
        path = Path(super().prepared_urdf(**aligned))
        root = etree.parse(str(path)).getroot()
        if not self.seed(root):
            return path
        data = etree.tostring(root)
        out = Path(tempfile.gettempdir()) / "rbd-harness-seeded" / hashlib.sha1(data).hexdigest()[:16] / path.name
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
        return out

    def seed(self, root) -> bool:
        return False

    def _link(self, root, name):
        return next(el for el in root.iter("link") if el.get("name") == name)

    def _joint(self, root, name):
        return next(el for el in root.iter("joint") if el.get("name") == name)


class MassFault(SeededEngine):
    name, factor = "fault_mass", 1.01

    def seed(self, root):
        mass = self._link(root, self.target_link()).find("inertial/mass")
        value = float(mass.get("value")) * self.factor
        mass.set("value", repr(value))
        self.seeded = {"kind": "mass", "link": self.target_link(), "value": value}
        return True


class ComFault(SeededEngine):
    name, offset = "fault_com", np.array([0.002, 0.0, 0.0])

    def seed(self, root):
        inertial = self._link(root, self.target_link()).find("inertial")
        origin = inertial.find("origin")
        if origin is None:
            origin = etree.SubElement(inertial, "origin")
        xyz = np.array(origin.get("xyz", "0 0 0").split(), float)
        rpy = np.array(origin.get("rpy", "0 0 0").split(), float)
        origin.set("xyz", _xyz(xyz + self.offset))
        self.seeded = {"kind": "com", "link": self.target_link(), "value": self.offset, "rpy": rpy}
        return True


class _TensorFault(SeededEngine):
    """Replace the target link's inertia tensor (its inertial frame) by :meth:`tensor`."""

    kind = "inertia"

    def seed(self, root):
        el = self._link(root, self.target_link()).find("inertial/inertia")
        I = self._read(el)
        mass = float(self._link(root, self.target_link()).find("inertial/mass").get("value"))
        J = self.tensor(I, mass)
        for key, (i, j) in {"ixx": (0, 0), "iyy": (1, 1), "izz": (2, 2), "ixy": (0, 1), "ixz": (0, 2),
                            "iyz": (1, 2)}.items():
            el.set(key, repr(float(J[i, j])))
        self.seeded = {"kind": self.kind, "link": self.target_link(), "value": J, "urdf": I}
        return True

    @staticmethod
    def _read(el):
        g = {k: float(el.get(k, 0)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        return np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                         [g["ixz"], g["iyz"], g["izz"]]])


class InertiaFault(_TensorFault):
    name = "fault_inertia"

    def tensor(self, I, mass):
        """A product of inertia typed wrong: ixy changed by 10 % of the smaller moment it couples."""
        J = I.copy()
        J[0, 1] = J[1, 0] = I[0, 1] + 0.1 * min(I[0, 0], I[1, 1])
        return J


class InertiaZeroedFault(_TensorFault):
    name, kind = "fault_inertia_zeroed", "inertia_zeroed"

    def tensor(self, I, mass):
        return np.zeros((3, 3))


class InertiaDiagonalizedFault(_TensorFault):
    """The principal moments kept, the principal axes put onto the inertial frame's."""

    name, kind = "fault_inertia_diagonalized", "inertia_diagonalized"

    def tensor(self, I, mass):
        return np.diag(np.linalg.eigvalsh(I))


class InertiaReplacedFault(_TensorFault):
    """A solid sphere of the link's mass at 1000 kg/m³ (what Drake does without an inertia)."""

    name, kind = "fault_inertia_replaced", "inertia_replaced"

    def tensor(self, I, mass):
        r = (3 * mass / (4 * np.pi * 1000.0)) ** (1 / 3)
        return 0.4 * mass * r * r * np.eye(3)


class InertiaFromGeometryFault(_TensorFault):
    """A 0.1 × 0.2 × 0.3 m box's inertia about the inertial frame (a bounding box of the geometry)."""

    name, kind = "fault_inertia_from_geometry", "inertia_from_geometry"

    def tensor(self, I, mass):
        a, b, c = 0.1, 0.2, 0.3
        return mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


class RotatedInertiaFault(SeededEngine):
    """The inertial frame turned by 0.2 rad about its z axis (a wrong ``rpy``): same principal
    moments, other axes; a rotated tensor, not a diagonalized one."""

    name, angle = "fault_inertia_rotated", 0.2

    def seed(self, root):
        from harness.diagnosis.parameters import rpy_to_matrix, urdf_links

        inertial = self._link(root, self.target_link()).find("inertial")
        origin = inertial.find("origin")
        if origin is None:
            origin = etree.SubElement(inertial, "origin")
        rpy = np.array(origin.get("rpy", "0 0 0").split(), float)
        R_old = rpy_to_matrix(rpy)
        R_new = R_old @ rpy_to_matrix(np.array([0.0, 0.0, self.angle]))
        origin.set("rpy", _xyz(_matrix_rpy(R_new)))
        I = urdf_links(self.urdf_path)[self.target_link()]["inertia"]
        self.seeded = {"kind": "inertia", "link": self.target_link(),
                       "value": R_old.T @ R_new @ I @ R_new.T @ R_old}  # in the URDF's inertial axes
        return True


def _matrix_rpy(R) -> np.ndarray:
    """URDF roll, pitch, yaw of ``R = R_z(y) R_y(p) R_x(r)``."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1, 1)), np.arctan2(R[1, 0], R[0, 0])])


class LostLinkFault(SeededEngine):
    """The first fixed-joint child link with mass loses its ``<inertial>``."""

    name = "fault_lost_link"

    def seed(self, root):
        from harness.diagnosis.parameters import fused_links, urdf_links

        links = urdf_links(self.urdf_path)
        child = next(c for b in range(self.model.n_bodies) for c in fused_links(self.model, b)
                     if links[c]["mass"] > 0)
        link = self._link(root, child)
        link.remove(link.find("inertial"))
        self.seeded = {"kind": "lost_link", "link": child, "value": links[child]["mass"]}
        return True


class DefaultInertiaFault(SeededEngine):
    """The first massless link gets 1 kg and a unit inertia (PyBullet's and DART's default)."""

    name = "fault_default_inertia"

    def seed(self, root):
        from harness.diagnosis.parameters import urdf_links

        links = urdf_links(self.urdf_path)
        name = next(k for k, v in links.items() if v["mass"] == 0 and self.model.links[k][0] >= 0)
        link = self._link(root, name)
        for el in link.findall("inertial"):
            link.remove(el)
        link.append(etree.fromstring('<inertial><mass value="1"/>'
                                     '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'))
        self.seeded = {"kind": "default_inertia", "link": name, "value": 1.0}
        return True


class AxisFault(SeededEngine):
    name = "fault_joint_axis"

    def seed(self, root):
        axis = self._joint(root, self.target_joint()).find("axis")
        value = -np.array(axis.get("xyz").split(), float)
        axis.set("xyz", _xyz(value))
        self.seeded = {"kind": "joint_axis", "joint": self.target_joint(), "value": value}
        return True


class OriginFault(SeededEngine):
    name, offset = "fault_joint_origin", np.array([0.001, 0.0, 0.0])

    def seed(self, root):
        origin = self._joint(root, self.target_joint()).find("origin")
        xyz = np.array(origin.get("xyz", "0 0 0").split(), float)
        origin.set("xyz", _xyz(xyz + self.offset))
        self.seeded = {"kind": "joint_origin", "joint": self.target_joint(), "value": self.offset}
        return True


class GravityFault(SeededEngine):
    name, g = "fault_gravity", -9.80665

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pm.gravity.linear = np.array([0.0, 0.0, self.g])
        self.seeded = {"kind": "gravity", "value": np.array([0.0, 0.0, self.g])}


class _JointTermFault(SeededEngine):
    """A term on one joint that rigid-body dynamics does not have, added to Pinocchio's results."""

    value = 0.01

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.k = self.model.joint(self.target_joint()).v_index
        self.seeded = {"kind": self.kind, "joint": self.target_joint(), "value": self.value}

    def term(self, v):
        return np.zeros(self.nv)

    def bias(self, q, v):
        return super().bias(q, v) + self.term(v)

    def inverse_dynamics(self, q, v, a):
        return super().inverse_dynamics(q, v, a) + self.term(v)

    def forward_dynamics(self, q, v, tau):
        return super().forward_dynamics(q, v, np.asarray(tau) - self.term(v))


class ArmatureFault(_JointTermFault):
    name, kind = "fault_armature", "armature"

    def mass_matrix(self, q):
        M = super().mass_matrix(q)
        M[self.k, self.k] += self.value
        return M

    def inverse_dynamics(self, q, v, a):
        tau = super().inverse_dynamics(q, v, a)
        tau[self.k] += self.value * a[self.k]
        return tau

    def forward_dynamics(self, q, v, tau):
        return np.linalg.solve(self.mass_matrix(q), np.asarray(tau) - self.bias(q, v))


class DampingFault(_JointTermFault):
    name, kind, value = "fault_damping", "damping", 0.5

    def term(self, v):
        out = np.zeros(self.nv)
        out[self.k] = self.value * v[self.k]
        return out


class ForwardDampingFault(DampingFault):
    """Damping in forward dynamics only, not in the bias (MuJoCo's and DART's as-loaded URDF damping)."""

    name = "fault_forward_damping"

    def bias(self, q, v):
        return PinocchioEngine.bias(self, q, v)

    def inverse_dynamics(self, q, v, a):
        return PinocchioEngine.inverse_dynamics(self, q, v, a)


class FrictionFault(_JointTermFault):
    name, kind, value = "fault_friction", "friction", 0.3

    def term(self, v):
        out = np.zeros(self.nv)
        out[self.k] = self.value * np.sign(v[self.k])
        return out


class SwapFault(SeededEngine):
    """The adapter's joint map has two joints' columns swapped (the 2nd and 3rd one-coordinate joints)."""

    name = "fault_joint_order"

    def _map_joints(self):
        super()._map_joints()
        scalar = [i for i, j in enumerate(self.model.joints) if j.type != "floating"]
        a, b = self.model.joints[scalar[1]], self.model.joints[scalar[2]]
        self.v_perm[[a.v_index, b.v_index]] = self.v_perm[[b.v_index, a.v_index]]
        qa, qb = scalar[1], scalar[2]
        self.q_map[qa], self.q_map[qb] = ((self.q_map[qa][0], self.q_map[qb][1], self.q_map[qb][2]),
                                          (self.q_map[qb][0], self.q_map[qa][1], self.q_map[qa][2]))
        self.seeded = {"kind": "joint_order", "joint": f"{a.name}, {b.name}", "value": [b.name, a.name]}


class WorldVelocityFault(SeededEngine):
    """A free-flyer adapter that passes the base's linear velocity (and acceleration, and force) on as
    if it were in world axes: the engine's coordinates are ``v_w = [R v_lin; ω]``."""

    name = "fault_velocity_frame"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seeded = {"kind": "velocity_frame", "joint": self.model.joints[0].name, "value": "world"}

    def _R(self, q):
        return pin.Quaternion(np.asarray(q[3:7], float) / np.linalg.norm(q[3:7])).toRotationMatrix()

    def _T(self, q):
        T = np.eye(self.nv)
        T[:3, :3] = self._R(q).T
        return T

    def _body(self, q, v, a=None):
        """The body-frame velocity (and acceleration) of the engine's world-frame ones."""
        R = self._R(q)
        vb = np.array(v, float)
        vb[:3] = R.T @ v[:3]
        if a is None:
            return vb
        ab = np.array(a, float)
        ab[:3] = R.T @ a[:3] - np.cross(vb[3:6], vb[:3])
        return vb, ab

    def mass_matrix(self, q):
        T = self._T(q)
        return T.T @ super().mass_matrix(q) @ T

    def inverse_dynamics(self, q, v, a):
        vb, ab = self._body(q, v, a)
        return self._T(q).T @ super().inverse_dynamics(q, vb, ab)

    def bias(self, q, v):
        return self.inverse_dynamics(q, v, np.zeros(self.nv))

    def gravity(self, q):
        return self._T(q).T @ super().gravity(q)

    def forward_dynamics(self, q, v, tau):
        T = self._T(q)
        vb = self._body(q, v)
        ab = super().forward_dynamics(q, vb, np.linalg.solve(T.T, tau))
        out = np.array(ab)
        out[:3] = self._R(q) @ (ab[:3] + np.cross(vb[3:6], vb[:3]))
        return out

    def kinetic_energy(self, q, v):
        return super().kinetic_energy(q, self._body(q, v))

    def jacobian(self, q, link, frame="world"):
        return super().jacobian(q, link, frame) @ self._T(q)


class DroppedCoriolisFault(SeededEngine):
    """Bias without its velocity-product terms (Coriolis and centrifugal): b = gravity."""

    name = "fault_missing_velocity_terms"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seeded = {"kind": "missing_velocity_terms"}

    def bias(self, q, v):
        return self.gravity(q)

    def inverse_dynamics(self, q, v, a):
        return self.mass_matrix(q) @ a + self.gravity(q)

    def forward_dynamics(self, q, v, tau):
        return np.linalg.solve(self.mass_matrix(q), np.asarray(tau) - self.gravity(q))


class KnownMassFault(MassFault):
    """The mass fault, declared a known trait of the engine (as PyBullet declares its diagonalized inertias)."""

    name = "fault_mass_known"
    known_traits = {"mass": "this test engine scales one body's mass by 1.01 on purpose"}


SEEDED = (MassFault, ComFault, InertiaFault, RotatedInertiaFault, InertiaZeroedFault, InertiaDiagonalizedFault,
          InertiaReplacedFault,
          InertiaFromGeometryFault, LostLinkFault, DefaultInertiaFault, AxisFault, OriginFault, GravityFault,
          ArmatureFault, DampingFault, ForwardDampingFault, FrictionFault, SwapFault, WorldVelocityFault, DroppedCoriolisFault)
PLUGINS = ",".join(f"{c.name}=tests.fault_engines:{c.__name__}" for c in
                   (CrashingEngine, HangingEngine, NoisyEngine, OffsetEngine, BiasedEngine, KnownMassFault) + SEEDED)
