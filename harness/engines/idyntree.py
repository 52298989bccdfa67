"""iDynTree adapter (``KinDynComputations``, body-fixed velocity representation).

Quirks converted here: ``KinDynComputations`` defaults to the MIXED velocity representation (base
velocity of the base origin in world axes, angular velocity in world axes); with
``BODY_FIXED_REPRESENTATION``, set here, the base twist is [v, ω] in the base frame, linear-first,
as in the convention, and its generalized forces are [force, torque] in the base frame. Every model
is free-floating: a fixed base is the joint block of the free-floating quantities at zero base
velocity and acceleration, the base placed where the URDF root frame is the world. Joint
coordinates are mapped by name (each joint's DOF offset). iDynTree's URDF parser turns a link
without mass that hangs off a fixed joint (a leaf, or a massless root such as a link named
``world``) into an *additional frame* of the link it is welded to, and drops its rotational
inertia; the floating base is the link that holds the URDF root frame, and its pose and twist are
moved there by the constant transform between them (twists by the adjoint, forces by its
transpose). Jacobians come body-fixed and linear-first: rows swapped to [ω; v] and, for the world
frame, rotated by the link's orientation. ``getCenterOfMassPosition`` counts the links welded to the
world (taken out here). KinDynComputations has no forward dynamics (iDynTree's lower-level
``ArticulatedBodyAlgorithm`` takes a free-floating state and no gravity), no kinetic or potential
energy and no time stepping: forward dynamics solves iDynTree's M v̇ = τ − b (Cholesky), ``simulate`` runs the
project's integrators on it, energies are unsupported. Its dynamics have no joint damping,
friction or mimic coupling, whatever the URDF says.

Import behaviour (``as_loaded`` reports it per body in ``notes``): a link with zero mass but
non-zero rotational inertia (bolt's feet) becomes a frame, its inertia dropped. ``aligned`` writes
the URDF's inertias, fused per body (read with yourdfpy; on the iDynTree link that holds the body's
first link frame, zero on the links welded to it) into the model before ``KinDynComputations`` loads
it, which brings such an inertia back.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

import reference as rd
from reference import integrators as schemes  # not to be confused with Engine.integrators
from reference.spatial import fused_inertia, inertia_parts, motion_transform, quat_to_matrix, skew, spatial_inertia

from .base import GRAVITY, CoordinateMap, Engine, free_flyer_split, native_output, urdf_rigid_bodies

import idyntree.bindings as idt  # noqa: E402  (the adapter imports only its own engine)

BODY_FIXED = idt.BODY_FIXED_REPRESENTATION


class IdyntreeEngine(Engine):
    name = "idyntree"
    # iDynTree has no time stepping: the project's explicit schemes on iDynTree's forward dynamics
    integrators = ("semi_implicit_euler", "explicit_euler", "rk4")
    converts = (
        "Velocity representation set to BODY_FIXED (iDynTree's default is MIXED): base twist [v, ω] in the "
        "base frame, as in the convention.",
        "Joint coordinates are mapped by name (each joint's DOF offset).",
        "A fixed base is the joint block of iDynTree's free-floating quantities at rest, the URDF root frame "
        "placed at the world.",
        "Links iDynTree's parser makes additional frames (massless links on fixed joints) are read through "
        "the link that holds them; a floating base is moved there by a constant adjoint.",
        "Jacobians: body-fixed and linear-first, swapped to angular-first and rotated into world axes.",
        "Forward dynamics solves iDynTree's M v̇ = τ − b (KinDynComputations has none).",
    )
    known_traits = {
        "inertia_zeroed": "iDynTree's parser turns a link with zero mass on a fixed joint into a frame and "
                          "drops its rotational inertia (as loaded)",
    }

    @staticmethod
    def version() -> str:
        from importlib.metadata import version

        return version("idyntree")  # the bindings have no __version__

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        path = self.prepared_urdf()
        loader, said = idt.ModelLoader(), []
        with native_output(said):  # iDynTree prints its parser's refusals and warnings on stderr
            loaded = loader.loadModelFromFile(str(path)) and loader.isValid()
        if not loaded:
            reason = "; ".join(line.replace(str(path), self.urdf_path) for line in said) or "no reason given"
            raise self.error(f"cannot load: iDynTree's ModelLoader refused it: {reason}")
        self.notes += [f"iDynTree's ModelLoader: {line}" for line in dict.fromkeys(said)]  # what it skipped, if any
        self.idm = loader.model().copy()  # model() is a reference into the loader, which goes away
        self._map_frames()
        if mode == "aligned":
            self._put_back_inertias()
        self.kd = idt.KinDynComputations()
        if not self.kd.loadRobotModel(self.idm) or not self.kd.setFloatingBase(self.base_link):
            raise self.error("KinDynComputations cannot load iDynTree's model")
        self.kd.setFrameVelocityRepresentation(BODY_FIXED)
        self._map_joints()
        self.n = self.idm.getNrOfDOFs()
        self._bias = idt.FreeFloatingGeneralizedTorques(self.idm)
        self._wrenches = idt.LinkWrenches(self.idm)
        self._wrenches.zero()
        self._J = idt.MatrixDynSize(6, 6 + self.n)
        self._gravity = idt.Vector3.FromPython(GRAVITY)
        self._set(rd.neutral_configuration(self.model))
        self._welded = self._welded_to_world()
        if mode == "as_loaded":
            self._note_as_loaded()

    # -- the model: links, frames, joints
    def _map_frames(self):
        """For every URDF link: ``(iDynTree link index, link_T_frame)`` of the link that holds its frame."""
        m, self.holder = self.idm, {}
        for name in self.link_names:
            k = m.getFrameIndex(name)
            if k < 0:
                raise self.error(f"link {name!r} is neither a link nor a frame in iDynTree's model")
            if k < m.getNrOfLinks():
                self.holder[name] = (k, np.eye(4))
            else:
                self.holder[name] = (m.getFrameLink(k), m.getFrameTransform(k).asHomogeneousTransform().toNumPy())
        root_link, self.base_T_root = self.holder[self.model.root_link]
        self.base_link = m.getLinkName(root_link)
        self.root_T_base = np.linalg.inv(self.base_T_root)
        R, p = self.base_T_root[:3, :3], self.base_T_root[:3, 3]
        # body twist [v; ω] of the base from the root's: v_b = R v_r + p × (R ω_r), ω_b = R ω_r
        self.Ad = np.block([[R, skew(p) @ R], [np.zeros((3, 3)), R]])

    def _urdf_bodies(self) -> dict[str, tuple[list[str], tuple]]:
        """Per body, from the URDF (:func:`~harness.engines.base.urdf_rigid_bodies`), not the reference:
        ``{first link: (its links, (mass, com, inertia about the com) fused in its frame)}``; links welded
        to the world (a fixed base's root group) left out."""
        groups: dict[str, list] = {}
        bodies = urdf_rigid_bodies(self.prepared_urdf(), self.model.root_link)
        for link, (head, T_head_link, inertial) in bodies.items():
            if head != self.model.root_link or self.floating_base:
                groups.setdefault(head, []).append((link, (T_head_link, *inertial)))
        return {head: ([link for link, _ in parts], fused_inertia([part for _, part in parts]))
                for head, parts in groups.items()}

    def _put_back_inertias(self):
        """Each body's URDF inertia (:meth:`_urdf_bodies`) onto the iDynTree link holding its first link,
        moved into that link's frame; zero on every other link (their share is in a body's inertia)."""
        parts: dict[int, list] = {k: [] for k in range(self.idm.getNrOfLinks())}
        for head, (_, body) in self._urdf_bodies().items():
            k, link_T_frame = self.holder[head]
            parts[k].append((link_T_frame, *body))
        for k, body in parts.items():
            mass, com, I_c = fused_inertia(body)
            rotational = I_c + mass * (com @ com * np.eye(3) - np.outer(com, com))  # about the link origin
            self.idm.getLink(k).setInertia(idt.SpatialInertia(mass, idt.Position(*com),
                                                              idt.RotationalInertia(rotational)))

    def _map_joints(self):
        self.q_scalar, self.dof = [], []  # project q index, iDynTree DOF index of one-coordinate joints
        self.v_scalar = []
        self.free = None  # (project q index, project v index) of the free joint
        for j in self.model.joints:
            if j.type == "floating":
                self.free = (j.q_index, j.v_index)
                continue
            k = self.idm.getJointIndex(j.name)
            if k < 0 or self.idm.getJoint(k).getNrOfDOFs() != 1:
                raise self.error(f"joint {j.name!r} is not a one-DOF joint of iDynTree's model")
            self.q_scalar.append(j.q_index)
            self.v_scalar.append(j.v_index)
            self.dof.append(self.idm.getJoint(k).getDOFsOffset())
        if self.idm.getNrOfDOFs() != len(self.dof):
            raise self.error(f"iDynTree has {self.idm.getNrOfDOFs()} DOFs, the URDF {len(self.dof)} joints")
        # project v index -> iDynTree free-floating index (base first: [v; ω] of the base link): v_iDynTree = C v
        cols = np.empty(self.nv, dtype=int)
        cols[self.v_scalar] = 6 + np.asarray(self.dof, dtype=int)
        if self.free is not None:
            cols[self.free[1]:self.free[1] + 6] = np.arange(6)
        free = None if self.free is None else (self.free[1], 0)
        self.C = CoordinateMap(cols, 6 + self.idm.getNrOfDOFs(), free, None if free is None else self.Ad)

    # -- conversions at the boundary
    def _state(self, q, v=None):
        """``setRobotState``'s arguments as iDynTree objects (from numpy arrays the bindings take ~20 µs
        more a call): base pose, joint positions, body-fixed base twist, joint velocities, gravity."""
        q = np.asarray(q, float)
        v = np.zeros(self.nv) if v is None else np.asarray(v, float)
        s, ds = np.zeros(self.n), np.zeros(self.n)
        s[self.dof], ds[self.dof] = q[self.q_scalar], v[self.v_scalar]
        world_T_root, twist = np.eye(4), np.zeros(6)
        if self.free is not None:
            i, c = self.free
            p, (x, y, z, w), v_base, omega = free_flyer_split(q[i:i + 7], v[c:c + 6])
            world_T_root[:3, :3], world_T_root[:3, 3] = quat_to_matrix(np.array([x, y, z, w])), p
            twist = self.Ad @ np.r_[v_base, omega]
        world_T_base = idt.Transform()
        world_T_base.fromHomogeneousTransform(idt.Matrix4x4(world_T_root @ self.root_T_base))
        return (world_T_base, idt.VectorDynSize.FromPython(s), idt.Twist.FromPython(twist),
                idt.VectorDynSize.FromPython(ds), self._gravity)

    def _set(self, q, v=None):
        self.kd.setRobotState(*self._state(q, v))

    def _accelerations(self, a):
        """``inverseDynamics``'s base acceleration (body-fixed) and joint accelerations."""
        a = np.asarray(a, float)
        base_acc, dds = np.zeros(6), np.zeros(self.n)
        dds[self.dof] = a[self.v_scalar]
        if self.free is not None:
            c = self.free[1]
            base_acc = self.Ad @ a[c:c + 6]  # a constant transform: no velocity-product term
        return idt.Vector6.FromPython(base_acc), idt.VectorDynSize.FromPython(dds)

    def _generalized(self, base, joints):
        """The convention's generalized force from iDynTree's base wrench (base link) and joint torques
        (the base's: the dual of v_b = Ad v_r)."""
        return self.C.force(np.r_[base, joints])

    # -- quantities
    def mass_matrix(self, q):
        self._set(q)
        M = idt.MatrixDynSize(6 + self.n, 6 + self.n)  # not kept: (6 + n)² doubles, 200 MB at n = 5000
        self.kd.getFreeFloatingMassMatrix(M)
        return self.C.congruence(M.toNumPy())

    def bias(self, q, v):
        self._set(q, v)
        self.kd.generalizedBiasForces(self._bias)
        return self._generalized(self._bias.baseWrench().toNumPy(), self._bias.jointTorques().toNumPy())

    def gravity(self, q):
        self._set(q)
        self.kd.generalizedGravityForces(self._bias)
        return self._generalized(self._bias.baseWrench().toNumPy(), self._bias.jointTorques().toNumPy())

    def inverse_dynamics(self, q, v, a):
        self._set(q, v)
        out = idt.FreeFloatingGeneralizedTorques(self.idm)
        self.kd.inverseDynamics(*self._accelerations(a), self._wrenches, out)
        return self._generalized(out.baseWrench().toNumPy(), out.jointTorques().toNumPy())

    def forward_dynamics(self, q, v, tau):
        """iDynTree's M v̇ = τ − b solved by Cholesky, M factorized in place (one copy of it: 200 MB at nv = 5000)."""
        rhs = np.asarray(tau, float) - self.bias(q, v)
        M = np.array(self.mass_matrix(q), order="F")
        try:
            return scipy.linalg.cho_solve(scipy.linalg.cho_factor(M, overwrite_a=True, check_finite=False), rhs,
                                          check_finite=False)
        except np.linalg.LinAlgError as exc:  # e.g. a joint that moves no mass
            raise self.error(f"forward dynamics: iDynTree's mass matrix cannot be solved ({exc})") from exc

    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """The project's integrators (:mod:`reference.integrators`) on :meth:`forward_dynamics`."""
        system = schemes.System(self.model, self.forward_dynamics, np.asarray(tau, float))
        return schemes.simulate(system, q0, v0, dt, steps, self._integrator(integrator))

    def link_poses(self, q):
        self._set(q)
        return {name: self.kd.getWorldTransform(name).asHomogeneousTransform().toNumPy() for name in self.link_names}

    def jacobian(self, q, link, frame="world"):
        self._set(q)
        if not self.kd.getFrameFreeFloatingJacobian(link, self._J):
            raise self.error(f"link {link!r} has no iDynTree frame")
        J = self.C.columns(self._J.toNumPy())
        J = np.vstack([J[3:], J[:3]])  # linear-first -> angular-first, both in the link's axes
        if frame == "world":
            R = self.kd.getWorldTransform(link).getRotation().toNumPy()
            J = np.vstack([R @ J[:3], R @ J[3:]])
        return J

    def center_of_mass(self, q):
        """iDynTree's centre of mass of all links, with the links welded to the world taken out."""
        self._set(q)
        m_welded, first_moment = self._welded
        m = self.idm.getTotalMass()
        return (m * self.kd.getCenterOfMassPosition().toNumPy() - first_moment) / (m - m_welded)

    def _welded_to_world(self):
        """``(mass, Σ m c)`` of the iDynTree links holding links welded to the world (fixed base only)."""
        links = {self.holder[name][0] for name, (b, _) in self.model.links.items() if b < 0}
        m, first = 0.0, np.zeros(3)
        for k in links:
            inertia = self.idm.getLink(k).getInertia()
            X = self.kd.getWorldTransform(k).asHomogeneousTransform().toNumPy()
            mass = inertia.getMass()
            m, first = m + mass, first + mass * (X[:3, :3] @ inertia.getCenterOfMass().toNumPy() + X[:3, 3])
        return m, first

    def native_calls(self, q, v, a, tau, link=None):
        """iDynTree's KinDynComputations on its own state (``setRobotState`` with the base pose, joint
        positions, body-fixed base twist, joint velocities and gravity, converted once into iDynTree's
        types; each closure sets it): ``getFreeFloatingMassMatrix``, ``generalizedBiasForces``,
        ``generalizedGravityForces``, ``inverseDynamics``, every link's ``getWorldTransform``,
        ``getFrameFreeFloatingJacobian`` (body-fixed); each returns the iDynTree object it filled. No
        forward dynamics: KinDynComputations has none."""
        kd, J, bias, wrenches = self.kd, self._J, self._bias, self._wrenches
        M = idt.MatrixDynSize(6 + self.n, 6 + self.n)
        state, (base_acc, dds) = self._state(q, v), self._accelerations(a)
        out = idt.FreeFloatingGeneralizedTorques(self.idm)
        names, link = list(self.link_names), self._native_link(link)

        def at():
            kd.setRobotState(*state)

        def mass_matrix():
            at()
            kd.getFreeFloatingMassMatrix(M)
            return M

        def bias_forces():
            at()
            kd.generalizedBiasForces(bias)
            return bias

        def gravity_forces():
            at()
            kd.generalizedGravityForces(bias)
            return bias

        def inverse_dynamics():
            at()
            kd.inverseDynamics(base_acc, dds, wrenches, out)
            return out

        def link_poses():
            at()
            return [kd.getWorldTransform(name) for name in names]

        def jacobian():
            at()
            kd.getFrameFreeFloatingJacobian(link, J)
            return J

        return {"mass_matrix": mass_matrix, "bias": bias_forces, "gravity": gravity_forces,
                "inverse_dynamics": inverse_dynamics, "link_poses": link_poses, "jacobian": jacobian}

    def body_parameters(self):
        """Per reference body, the iDynTree links holding its links, fused: Σ Xᵀ I X of each holder's
        spatial inertia moved to the body origin (a holder counted once), split into m, c, I_c."""
        total = {name: np.zeros((6, 6)) for name in self.model.body_names}
        names, seen = self.model.body_names, set()
        for link, (b, T_body_link) in self.model.links.items():
            k, link_T_frame = self.holder[link]
            if b < 0 or k in seen:
                continue
            seen.add(k)
            inertia = self.idm.getLink(k).getInertia()
            I = spatial_inertia(inertia.getMass(), inertia.getCenterOfMass().toNumPy(),
                                inertia.getRotationalInertiaWrtCenterOfMass().toNumPy())
            T_body_holder = T_body_link @ np.linalg.inv(link_T_frame)
            X = motion_transform(T_body_holder[:3, :3], T_body_holder[:3, 3])
            total[names[b]] += X.T @ I @ X
        out = {}
        for name, I in total.items():
            m, c, I_c = inertia_parts(I)
            out[name] = {"mass": float(m), "com": c, "inertia": I_c}
        return out

    def _note_as_loaded(self):
        """Per body whose imported inertia is not the URDF's: the links iDynTree made frames."""
        mine = self.body_parameters()
        for name, (links, (mass, _, inertia)) in self._urdf_bodies().items():
            got = mine[name]
            if np.allclose(got["inertia"], inertia, rtol=1e-9, atol=1e-15) and abs(got["mass"] - mass) <= 1e-12:
                continue
            frames = [link for link in links if self.idm.getFrameIndex(link) >= self.idm.getNrOfLinks()]
            self.notes.append(f"body {name!r}: iDynTree made link(s) {', '.join(map(repr, frames)) or 'none'} "
                              f"frames and dropped their inertia: mass {got['mass']:.6g} kg (URDF {mass:.6g}), "
                              f"rotational inertia off by {np.abs(got['inertia'] - inertia).max():.3g} kg m²")
