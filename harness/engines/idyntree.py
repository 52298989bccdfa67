"""iDynTree adapter: iDynTree's free-function algorithms on its model, body-fixed, without ``KinDynComputations``.

What it calls, and why: ``KinDynComputations`` allocates three (6 + n)² double matrices on loading a
model whatever is asked (its mass matrix, Coriolis matrix and mass-matrix derivative buffers: 574 MB
at n = 5000) and keeps its own copy of the model (117 MB there): its worker peaked at 1313 MB on the
5000-link chain (``benchmarks/deep_chain.py``), 726-740 MB with this adapter (measured in one process:
imports 125 MB, the reference's reading of the URDF 96 MB, iDynTree's model and buffers 163 MB, then
382 MB more while the mass matrix is asked, iDynTree's buffer and its numpy copy, as much for forward
dynamics, M and its factor, 209 MB for the centre of mass, the CRBA's buffer, under 1 MB for the rest).
The adapter calls the algorithms KinDynComputations itself runs, on buffers sized O(n) (a mass matrix
only while one is asked): ``ForwardPositionKinematics``
(link poses), ``ForwardVelAccKinematics`` then ``RNEADynamicPhase`` (bias, gravity at zero velocity,
inverse dynamics; gravity enters as the base's proper acceleration, ``a_base − [ᴮR_W g; 0]``, as in
KinDynComputations), ``CompositeRigidBodyAlgorithm`` (the mass matrix; the centre of mass from its
base composite inertia, as ``getCenterOfMassPosition`` takes it), all on a ``Traversal`` rooted at the
base link. Their base velocity and wrench are body-fixed, [v, ω] linear-first in the base link frame,
as in the convention (KinDynComputations' BODY_FIXED representation: no conversion). The bindings
expose no free Jacobian function: the frame Jacobian is ``FreeFloatingJacobianUsingLinkPos``'s loop
(iDynTree's ``Jacobians.cpp``) written here over iDynTree's own objects: the adjoint of iDynTree's link
poses times each joint's ``getMotionSubspaceVector``. Every model
is free-floating: a fixed base is the joint block of the free-floating quantities at zero base
velocity and acceleration, the base placed where the URDF root frame is the world. Joint
coordinates are mapped by name (each joint's DOF offset). iDynTree's URDF parser turns a link
without mass that hangs off a fixed joint (a leaf, or a massless root such as a link named
``world``) into an *additional frame* of the link it is welded to, and drops its rotational
inertia; the floating base is the link that holds the URDF root frame, and its pose and twist are
moved there by the constant transform between them (twists by the adjoint, forces by its
transpose). Jacobians come linear-first, of the link frame in its own axes or world-aligned: rows
swapped to [ω; v]. The base composite inertia counts the links welded to the world (taken out of
the centre of mass here). iDynTree's forward dynamics, ``ArticulatedBodyAlgorithm``, moves the base
of every model (a fixed base too), and iDynTree has no kinetic or potential energy and no time
stepping: forward dynamics solves iDynTree's M v̇ = τ − b (Cholesky), ``simulate`` runs the
project's integrators on it, energies are unsupported. Its dynamics have no joint damping,
friction or mimic coupling, whatever the URDF says.

Import behaviour (``as_loaded`` reports it per body in ``notes``): a link with zero mass but
non-zero rotational inertia (bolt's feet) becomes a frame, its inertia dropped. ``aligned`` writes
the URDF's inertias, fused per body (read with yourdfpy; on the iDynTree link that holds the body's
first link frame, zero on the links welded to it) into the model before any algorithm runs on it,
which brings such an inertia back.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

import reference as rd
from reference import integrators as schemes  # not to be confused with Engine.integrators
from reference.spatial import fused_inertia, inertia_parts, motion_transform, quat_to_matrix, skew, spatial_inertia

from .base import GRAVITY, CoordinateMap, Engine, free_flyer_split, native_output, urdf_rigid_bodies

import idyntree.bindings as idt  # noqa: E402  (the adapter imports only its own engine)



class IdyntreeEngine(Engine):
    name = "idyntree"
    # iDynTree has no time stepping: the project's explicit schemes on iDynTree's forward dynamics
    integrators = ("semi_implicit_euler", "explicit_euler", "rk4")
    converts = (
        "iDynTree's free functions take and give the base twist and wrench body-fixed, [v, ω] in the base "
        "link frame, as in the convention (KinDynComputations' default, MIXED, is not used).",
        "Joint coordinates are mapped by name (each joint's DOF offset).",
        "A fixed base is the joint block of iDynTree's free-floating quantities at rest, the URDF root frame "
        "placed at the world.",
        "Links iDynTree's parser makes additional frames (massless links on fixed joints) are read through "
        "the link that holds them; a floating base is moved there by a constant adjoint.",
        "Jacobians: linear-first, swapped to angular-first.",
        "Forward dynamics solves iDynTree's M v̇ = τ − b (its ArticulatedBodyAlgorithm moves every base).",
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
        self.traversal = idt.Traversal()
        if not self.idm.computeFullTreeTraversal(self.traversal, self.idm.getLinkIndex(self.base_link)):
            raise self.error(f"iDynTree cannot build a traversal of its model from {self.base_link!r}")
        self._map_joints()
        self.n = self.idm.getNrOfDOFs()
        m = self.idm  # the algorithms' buffers, each O(n)
        self._pos, self._vel, self._acc = idt.FreeFloatingPos(m), idt.FreeFloatingVel(m), idt.FreeFloatingAcc(m)
        self._link_pos, self._link_vel, self._link_acc = idt.LinkPositions(m), idt.LinkVelArray(m), idt.LinkAccArray(m)
        self._wrenches, self._internal = idt.LinkWrenches(m), idt.LinkWrenches(m)
        self._wrenches.zero()  # no external wrench
        self._crb = idt.LinkInertias(m)
        self._paths = {}  # link index -> its path to the base (_path)
        self._out = idt.FreeFloatingGeneralizedTorques(m)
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
        """iDynTree's state objects: base link pose, joint positions, body-fixed base twist, joint velocities,
        and the proper acceleration of gravity in the base link frame, ``[−ᴮR_W g; 0]`` (what the base's
        acceleration is offset by: iDynTree's RNEA takes no gravity)."""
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
        world_T_base = world_T_root @ self.root_T_base
        pose = idt.Transform()
        pose.fromHomogeneousTransform(idt.Matrix4x4(world_T_base))
        gravity = np.r_[-world_T_base[:3, :3].T @ GRAVITY, np.zeros(3)]
        return (pose, idt.JointPosDoubleArray.FromPython(s), idt.Twist.FromPython(twist),
                idt.JointDOFsDoubleArray.FromPython(ds), gravity)

    def _set(self, q, v=None):
        """Writes the state into iDynTree's position and velocity objects; returns gravity's proper acceleration."""
        pose, s, twist, ds, gravity = self._state(q, v)
        self._pos.worldBasePos, self._pos.jointPos, self._vel.baseVel, self._vel.jointVel = pose, s, twist, ds
        return gravity

    def _accelerations(self, a, gravity):
        """iDynTree's proper accelerations: the base link's, body-fixed, offset by ``gravity``
        (:meth:`_state`), and the joints'."""
        base_acc, dds = gravity.copy(), np.zeros(self.n)
        if a is not None:
            a = np.asarray(a, float)
            dds[self.dof] = a[self.v_scalar]
            if self.free is not None:
                c = self.free[1]
                base_acc += self.Ad @ a[c:c + 6]  # a constant transform: no velocity-product term
        return idt.SpatialAcc.FromPython(base_acc), idt.JointDOFsDoubleArray.FromPython(dds)

    def _rnea(self, base_acc, dds):
        """iDynTree's inverse dynamics at the state set: ``ForwardVelAccKinematics`` (link twists and
        proper accelerations), ``RNEADynamicPhase`` (no external wrench) into ``self._out``."""
        self._acc.baseAcc, self._acc.jointAcc = base_acc, dds
        idt.ForwardVelAccKinematics(self.idm, self.traversal, self._pos, self._vel, self._acc, self._link_vel,
                                    self._link_acc)
        idt.RNEADynamicPhase(self.idm, self.traversal, self._pos.jointPos, self._link_vel, self._link_acc,
                             self._wrenches, self._internal, self._out)
        return self._out

    def _crba(self):
        """iDynTree's ``CompositeRigidBodyAlgorithm`` at the position set: its (6 + n)² mass matrix, made
        here and not kept (200 MB at n = 5000), and each link's composite inertia in ``self._crb``."""
        M = idt.FreeFloatingMassMatrix(self.idm)
        idt.CompositeRigidBodyAlgorithm(self.idm, self.traversal, self._pos.jointPos, self._crb, M)
        return M

    def _generalized(self, out):
        """The convention's generalized force from iDynTree's base wrench (base link) and joint torques
        (the base's: the dual of v_b = Ad v_r)."""
        return self.C.force(np.r_[out.baseWrench().toNumPy(), out.jointTorques().toNumPy()])

    # -- quantities
    def mass_matrix(self, q):
        self._set(q)
        return self.C.congruence(self._crba().toNumPy())  # iDynTree's buffer freed on return

    def bias(self, q, v):
        return self.inverse_dynamics(q, v, None)

    def gravity(self, q):
        return self.inverse_dynamics(q, None, None)  # at zero velocity

    def inverse_dynamics(self, q, v, a):
        return self._generalized(self._rnea(*self._accelerations(a, self._set(q, v))))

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

    def _link_poses(self):
        """iDynTree's ``ForwardPositionKinematics`` at the position set into ``self._link_pos``."""
        idt.ForwardPositionKinematics(self.idm, self.traversal, self._pos, self._link_pos)
        return self._link_pos

    def _world_T(self, link):
        """The URDF ``link``'s world pose (4 × 4) from iDynTree's pose of the link that holds its frame."""
        k, link_T_frame = self.holder[link]
        return self._link_pos(k).asHomogeneousTransform().toNumPy() @ link_T_frame

    def link_poses(self, q):
        self._set(q)
        self._link_poses()
        return {name: self._world_T(name) for name in self.link_names}

    def _path(self, k):
        """``[(link, its parent joint's first column, the joint's motion subspace vectors)]`` from link
        ``k`` up to the base, in iDynTree's traversal (kept per link: a third of the Jacobian's time on panda)."""
        if k not in self._paths:
            traversal, path, link = self.traversal, [], k
            while link != traversal.getBaseLink().getIndex():
                parent = traversal.getParentLinkFromLinkIndex(link).getIndex()
                joint = traversal.getParentJointFromLinkIndex(link)
                path.append((link, 6 + joint.getDOFsOffset(),
                             [joint.getMotionSubspaceVector(i, link, parent) for i in range(joint.getNrOfDOFs())]))
                link = parent
            self._paths[k] = path
        return self._paths[k]

    def _jacobian(self, k, jac_X_world):
        """iDynTree's ``FreeFloatingJacobianUsingLinkPos`` (``Jacobians.cpp``; the Python bindings do not
        expose it), at the link poses computed, of a frame on link ``k`` seen from ``jac_X_world`` (an
        iDynTree Transform): the base columns the adjoint of ``jac_X_world · world_H_base`` (a body-fixed
        base twist), each joint's on the path to the base ``jac_X_world · world_H_child`` applied to the
        joint's ``getMotionSubspaceVector``; linear-first, over iDynTree's 6 + n coordinates."""
        poses = self._link_pos
        J = np.zeros((6, 6 + self.n))
        J[:, :6] = (jac_X_world * poses(self.traversal.getBaseLink().getIndex())).asAdjointTransform().toNumPy()
        for link, column, subspace in self._path(k):
            X = jac_X_world * poses(link)
            for i, S in enumerate(subspace):
                J[:, column + i] = (X * S).toNumPy()
        return J

    def _frame_jacobian(self, link, frame):
        """:meth:`_jacobian` of the URDF ``link``'s frame at the position set, in the frame's own axes
        (``frame="local"``) or in world axes at its origin (``"world"``)."""
        self._link_poses()
        world_T_frame = self._world_T(link)
        jac_T_world = np.eye(4)
        if frame == "world":
            jac_T_world[:3, 3] = -world_T_frame[:3, 3]
        else:
            jac_T_world = np.linalg.inv(world_T_frame)
        X = idt.Transform()
        X.fromHomogeneousTransform(idt.Matrix4x4(jac_T_world))
        return self._jacobian(self.holder[link][0], X)

    def jacobian(self, q, link, frame="world"):
        if link not in self.holder:
            raise self.error(f"link {link!r} has no iDynTree frame")
        self._set(q)
        J = self.C.columns(self._frame_jacobian(link, frame))
        return np.vstack([J[3:], J[:3]])  # linear-first -> angular-first

    def center_of_mass(self, q):
        """iDynTree's centre of mass of all links (the base link's composite inertia from
        ``CompositeRigidBodyAlgorithm``, as KinDynComputations' ``getCenterOfMassPosition`` takes it),
        with the links welded to the world taken out."""
        self._set(q)
        self._crba()
        X = self._pos.worldBasePos.asHomogeneousTransform().toNumPy()
        base = self._crb(self.traversal.getBaseLink().getIndex())
        m_welded, first_moment = self._welded
        com = X[:3, :3] @ base.getCenterOfMass().toNumPy() + X[:3, 3]
        return (base.getMass() * com - first_moment) / (base.getMass() - m_welded)

    def _welded_to_world(self):
        """``(mass, Σ m c)`` of the iDynTree links holding links welded to the world (fixed base only), at
        the state set."""
        links = {self.holder[name][0] for name, (b, _) in self.model.links.items() if b < 0}
        poses, m, first = self._link_poses(), 0.0, np.zeros(3)
        for k in links:
            inertia = self.idm.getLink(k).getInertia()
            X = poses(k).asHomogeneousTransform().toNumPy()
            mass = inertia.getMass()
            m, first = m + mass, first + mass * (X[:3, :3] @ inertia.getCenterOfMass().toNumPy() + X[:3, 3])
        return m, first

    def native_calls(self, q, v, a, tau, link=None):
        """iDynTree's algorithms as the adapter calls them, on iDynTree's state objects converted once
        (base pose, joint positions, body-fixed base twist, joint velocities; each closure writes them
        into iDynTree's position and velocity objects): ``CompositeRigidBodyAlgorithm`` (a new (6 + n)²
        mass matrix each call, as the adapter makes it), ``ForwardVelAccKinematics`` and
        ``RNEADynamicPhase`` (bias, gravity at zero velocity, inverse dynamics),
        ``ForwardPositionKinematics`` and every link's pose; each returns the iDynTree object it filled.
        The Jacobian: ``KinDynComputations.getFrameFreeFloatingJacobian`` (body-fixed), iDynTree's one call
        for it (the bindings have no free function; the adapter's, :meth:`_jacobian`, is a Python loop over
        iDynTree's transforms, not iDynTree's cost), on a KinDynComputations built here, for the timings
        only: the adapter itself never holds one (its three (6 + n)² buffers). No forward dynamics:
        iDynTree's moves every base."""
        pos, vel = self._pos, self._vel
        moving, at_rest = self._state(q, v), self._state(q)
        gravity = moving[-1]
        frames = [(self.holder[name][0], self.idm.getFrameTransform(self.idm.getFrameIndex(name)))
                  for name in self.link_names]

        def at(state):
            pos.worldBasePos, pos.jointPos, vel.baseVel, vel.jointVel = state[:4]

        def mass_matrix():
            at(moving)
            return self._crba()

        def rnea(state, accelerations):
            def call():
                at(state)
                return self._rnea(*accelerations)
            return call

        def link_poses():
            at(moving)
            poses = self._link_poses()
            return [poses(j) * X for j, X in frames]

        kd = idt.KinDynComputations()
        if not kd.loadRobotModel(self.idm) or not kd.setFloatingBase(self.base_link):
            raise self.error("KinDynComputations cannot load iDynTree's model")
        kd.setFrameVelocityRepresentation(idt.BODY_FIXED_REPRESENTATION)
        J, frame = idt.MatrixDynSize(6, 6 + self.n), self._native_link(link)
        world_gravity = idt.Vector3.FromPython(GRAVITY)

        def jacobian():
            kd.setRobotState(*moving[:4], world_gravity)
            kd.getFrameFreeFloatingJacobian(frame, J)
            return J

        return {"mass_matrix": mass_matrix, "bias": rnea(moving, self._accelerations(None, gravity)),
                "gravity": rnea(at_rest, self._accelerations(None, gravity)),
                "inverse_dynamics": rnea(moving, self._accelerations(a, gravity)), "link_poses": link_poses,
                "jacobian": jacobian}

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
