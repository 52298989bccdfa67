"""PyBullet adapter.

Quirks converted here (each checked on pybullet 3.2.7):
- one DIRECT client per adapter, ``physicsClientId`` on every call; gravity is set explicitly
  (PyBullet's default is 0);
- aligned mode loads with ``URDF_USE_INERTIA_FROM_FILE`` (otherwise a link gets the inertia of the
  bounding box of its collision shapes, ``btCompoundShape::calculateLocalInertia``, about the URDF's
  inertial frame: the compound's 1 mm margin on each side, a 2 mm cube for a link without
  collision geometry; measured equal to the closed form on 62 such links) and explicit zero masses (otherwise a link without
  ``<inertial>`` gets 1 kg and unit inertia); ``URDF_MERGE_FIXED_LINKS`` is not used (it loses mass);
  as loaded, the default flags and ``URDF_IGNORE_VISUAL_SHAPES`` (:data:`AS_LOADED_FLAGS`);
- DoFs are the non-fixed joints in PyBullet's joint-index order: coordinates are mapped by joint name;
- PyBullet's bodies sit in the links' *inertial* frames (principal axes; the base's origin at its
  centre of mass). The base state is its inertial frame C's pose, so the free-flyer pose is composed
  with the base's local inertial frame ``(R_lc, r_lc)``;
- the dynamics calls (``calculateMassMatrix``, ``calculateInverseDynamics``, ``calculateJacobian``)
  use a tree whose root, C, is put at the world origin with identity orientation, for a fixed base
  too, so gravity is given in C's axes and Jacobians come in C's axes. A floating base has
  u = [ω_c, v_c] (angular velocity, velocity of the centre of mass, C's axes): u = T v with the constant
  ``T = [[0, R_lcᵀ], [R_lcᵀ, -R_lcᵀ r_lc~]]``, so ``M = Tᵀ M_pb T``, ``τ = Tᵀ τ_pb`` and
  ``u̇ = T v̇ + [0; R_lcᵀ ω × (v + ω × r_lc)]`` (the centre of mass's velocity turns with the base);
  inverse dynamics returns the base's generalized force linear-first, [f, n] (swapped back);
- floating-base ``calculateInverseDynamics`` composes the base rotation in the wrong order
  (``(R_x R_y R_z)ᵀ`` from ZYX Euler angles), so it gets an identity base orientation and gravity
  rotated into C (the dynamics are invariant under a global rotation of robot and gravity);
- ``calculateJacobian``'s ``localPosition`` is measured from the body's origin, in its inertial
  axes; a link's body origin is its joint pivot (the URDF link origin), the base's its centre of mass;
- no forward-dynamics call: ``M a = τ - b`` is solved here with M and b from PyBullet;
- a body without moving joints (one link, or every joint fixed; iris_simple and quadrotor_base float):
  ``calculateJacobian`` raises "[numDof] needs to be positive" (its count of DoF leaves out a floating
  base's six), so Jacobians are unsupported there; on a fixed base ``calculateInverseDynamics`` returns
  None, so the bias, gravity and inverse and forward dynamics are too (its mass matrix is still given:
  6 × 6 and regular on a floating one, empty on a fixed one);
- ``getLinkState``'s URDF link frame ([4], [5]) is composed on the client side in float32
  (``b3Transform``: the wheel defines ``BT_USE_DOUBLE_PRECISION`` but not
  ``B3_USE_DOUBLE_PRECISION``), errors ~1e-7; link frames are composed here in double from the
  inertial frame's world pose ([0], [1]) and the local inertial frame (``getDynamicsInfo``);
- the importer diagonalizes a full inertia tensor (``btMatrix3x3::diagonalize``: Jacobi rotations
  that stop once the off-diagonal terms are below 1e-6 × trace, dropping the rest: ≈1e-10 relative
  in M on panda); it zeroes an inertia that breaks the triangle inequality with only a warning
  (listed in ``notes``);
- PyBullet silently fixes a floating base whose root link is massless: aligned mode gives the root
  link the base body's inertia (its welded links none: the same rigid body), as_loaded mode refuses;
- no energies: ``kinetic_energy`` and ``potential_energy`` are unsupported; ``center_of_mass``
  uses PyBullet's own masses and centre-of-mass positions;
- a loop closure is ``createConstraint(JOINT_POINT2POINT)`` between the two links, pivots given in
  each link's inertial frame; its force is capped at 500 N by default (raised) and its PGS solver
  stops after 50 sweeps (raised: 50 leave 3e-3 relative in q̈); it imposes ``J v⁺ = 0`` by an impulse
  each step (no ``J̇q̇`` term), so forward dynamics with it is one step's ``(v⁺ - v) / dt``.
"""

from __future__ import annotations

from importlib.metadata import version as _dist_version

import numpy as np
from lxml import etree

from reference.integrators import record
from reference.spatial import fused_inertia, quat_multiply, quat_rotate, quat_to_matrix, skew

from ..urdf_prep import prepare_urdf, store
from .base import GRAVITY, Engine, Unsupported, cross3, free_flyer_split, native_output, urdf_rigid_bodies


with native_output():  # its C code prints its build time on stdout (noise in ``harness check``)
    import pybullet as p  # noqa: E402  (the adapter imports only its own engine)

BASE = -1  # PyBullet's link index of the base; row 0 of the per-link arrays below
# as loaded: the default flags but for the visual meshes, which never enter the dynamics (M and every link's
# getDynamicsInfo bitwise the same with and without, tests/test_engine_pybullet.py) and cost most of the
# load: go1's 2.75 -> 0.02 s, z1's 0.74 -> 0.13 s
AS_LOADED_FLAGS = p.URDF_IGNORE_VISUAL_SHAPES
CLOSURE_SOLVER_ITERATIONS = 10_000  # PGS sweeps a step with a loop closure (simulate_closed)
CLOSURE_MAX_FORCE = 1e12  # N, a loop closure's force cap (PyBullet's default 500 N holds no robot arm)


class PybulletEngine(Engine):
    name = "pybullet"
    known_traits = {"inertia_diagonalized": "the importer diagonalizes a full inertia tensor (btMatrix3x3::diagonalize, Jacobi rotations stopped at 1e-6 × trace)", "inertia_zeroed": "the importer zeroes an inertia breaking the triangle inequality, with only a warning, and gives a massless link no tensor", "default_inertia": "as loaded, a link without <inertial> gets 1 kg and unit inertia", "inertia_from_geometry": "as loaded (default flags), a link with collision geometry gets its shapes' bounding-box inertia", "inertia_without_geometry": "as loaded (default flags), a link without collision geometry gets the bounding-box inertia of an empty compound shape: a 2 mm cube (Bullet's 1 mm collision margin on each side)"}
    integrators = ("step",)
    # the versions this adapter is tested on (harness.envs refuses others)
    supported_versions = ">=3.2.7,<3.3"

    @staticmethod
    def version() -> str:
        return _dist_version("pybullet")

    converts = (
        "Joints mapped by name from PyBullet's joint-index order.",
        "The base pose and velocity from its centre-of-mass frame C to the base link frame (u = P v).",
        "Gravity and Jacobians from C's axes, where its dynamics calls root the tree, to world.",
        "A floating base's inverse dynamics at identity orientation with gravity rotated (its base "
        "rotation is composed in the wrong order).",
        "Inverse dynamics' base force from linear-first to [torque, force].",
        "Link frames composed in double from the inertial frames (getLinkState's are float32).",
        "Forward dynamics solved from its M and bias (no such call).",
        "Aligned mode: inertia from the file, explicit zero masses, a massless floating root given its "
        "base body's inertia (read from the URDF).",
    )

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        self.client = p.connect(p.DIRECT)
        try:
            path = self._load()
            self._read_links(path)
            self._map_coordinates()
        except BaseException:
            self.close()
            raise
        self._set_dynamics_gravity()

    def _load(self):
        if self.mode == "aligned":
            path, flags = prepare_urdf(self.urdf_path, explicit_massless=True), p.URDF_USE_INERTIA_FROM_FILE
            if self.floating_base:
                path = self._weld_onto_massless_root(path)
        else:  # the documentation's plain call; geometry kept (it sets the inertias), meshes found
            path, flags = prepare_urdf(self.urdf_path, strip_geometry=False, strip_joint_dynamics=False,
                                       strip_mimic=False), AS_LOADED_FLAGS
            self.notes += ["default flags: a link with collision geometry gets the inertia of its shapes' "
                           "bounding box (about the URDF's inertial frame) instead of the URDF's, a link "
                           "without the inertia of a 2 mm cube (the compound shape's collision margin)",
                           "a link without <inertial> gets 1 kg and unit inertia", "<mimic> is ignored"]
        try:
            self.body = p.loadURDF(str(path), useFixedBase=not self.floating_base, flags=flags,
                                   physicsClientId=self.client)
        except p.error as exc:  # its only message is "Cannot load URDF file."; the importer's is printed
            raise self.error(f"cannot load: PyBullet's importer refused {self.urdf_path} ({exc})") from exc
        try:  # a body of 128 joints or more loads, but PyBullet cannot report its state (a chain of 127: it can)
            self._call(p.getBasePositionAndOrientation)
        except p.error as exc:
            n = self._call(p.getNumJoints)
            raise self.error(f"cannot load: PyBullet loads its {n} joints but cannot report the body's state "
                             f"(getBasePositionAndOrientation: {exc})") from exc
        return path

    def _weld_onto_massless_root(self, path):
        """PyBullet fixes a massless base to the world: if the root link is massless, a copy of the URDF
        whose root link carries the whole base body (the links welded to it, which become massless)."""
        tree = etree.parse(str(path))
        links = {link.get("name"): link for link in tree.getroot().iter("link")}
        mass = links[self.model.root_link].find("inertial/mass")
        if mass is None or float(mass.get("value", "nan")) != 0:  # a malformed one is PyBullet's to refuse
            return path
        base_group = {name: (T, *inertial) for name, (head, T, inertial)
                      in urdf_rigid_bodies(path, self.model.root_link).items() if head == self.model.root_link}
        total, none = fused_inertia(base_group.values()), (0.0, np.zeros(3), np.zeros((3, 3)))  # the URDF's
        for name in base_group:
            link = links[name]
            link.remove(link.find("inertial"))
            link.append(_inertial_element(*(total if name == self.model.root_link else none)))
        welded = store(etree.tostring(tree, xml_declaration=True, encoding="utf-8"),
                       f"{path.stem}.pybullet-base{path.suffix}")  # verified like every prepared copy
        self.notes.append(f"root link {self.model.root_link!r} is massless (PyBullet would fix the base to "
                          "the world): it is given the inertia of the base body, its welded links none")
        return welded

    def _call(self, fn, *args, **kwargs):
        return fn(self.body, *args, **kwargs, physicsClientId=self.client)

    def _read_links(self, path):
        """Link names, indices and local inertial frames; refuse or note what PyBullet changed."""
        n = self._call(p.getNumJoints)
        self.joint_info = [self._call(p.getJointInfo, i) for i in range(n)]
        base_name = self._call(p.getBodyInfo)[0].decode()
        self.link_index = {base_name: BASE} | {info[12].decode(): info[0] for info in self.joint_info}
        missing = set(self.link_names) - set(self.link_index)
        if missing:
            raise self.error(f"links {sorted(missing)} are missing from PyBullet's model")
        self.dyn = [self._call(p.getDynamicsInfo, i) for i in range(BASE, n)]  # base first
        self.mass = np.array([d[0] for d in self.dyn])
        self.r_lc = np.array([d[3] for d in self.dyn])  # inertial frame's origin in the link frame
        self.quat_lc = np.array([d[4] for d in self.dyn])
        self.R_lc = quat_to_matrix(self.quat_lc)
        if self.floating_base and self.mass[0] == 0:
            raise self.error(f"cannot load: root link {base_name!r} is massless and PyBullet silently "
                             "fixes a massless base to the world")
        stated = _links_with_inertia(path)
        zeroed = [name for name, i in self.link_index.items()
                  if name in stated and self.mass[i + 1] > 0 and not any(self.dyn[i + 1][2])]
        if zeroed:
            self.notes.append(f"PyBullet zeroed the rotational inertia of {zeroed} (its importer does so, with "
                              "only a warning, when the principal moments break the triangle inequality)")

    def _map_coordinates(self):
        """P, PyBullet's u from the project's v (u = P v): the free flyer's T and joints by name."""
        dof = [info for info in self.joint_info if info[2] != p.JOINT_FIXED]
        self.dof_joints = [info[0] for info in dof]
        column = {info[1].decode(): k for k, info in enumerate(dof)}
        kinds = {p.JOINT_REVOLUTE: "revolute", p.JOINT_PRISMATIC: "prismatic"}
        nb = 6 if self.floating_base else 0
        self.n_pb = nb + len(dof)
        if self.n_pb != self.nv:
            raise self.error(f"PyBullet has {self.n_pb} velocity coordinates, the URDF {self.nv}")
        self.P = np.zeros((self.n_pb, self.nv))
        self.q_cols = np.zeros(len(dof), dtype=int)  # PyBullet's joint k -> the project's q index
        for j in self.model.joints:
            s = j.v_index
            if j.type == "floating":
                Rt = self.R_lc[0].T
                self.P[0:3, s + 3:s + 6] = Rt  # ω_c = R_lcᵀ ω
                self.P[3:6, s:s + 3] = Rt  # v_c = R_lcᵀ (v + ω × r_lc)
                self.P[3:6, s + 3:s + 6] = -Rt @ skew(self.r_lc[0])
                continue
            k = column.get(j.name)
            if k is None or kinds.get(dof[k][2]) != j.type:
                raise self.error(f"joint {j.name!r} ({j.type}) is missing from PyBullet's model or has another type")
            self.P[nb + k, s] = 1.0
            self.q_cols[k] = j.q_index
        # inverse dynamics returns a free flyer's force linear-first: back to u's [n, f] order
        self.id_order = np.r_[np.array([3, 4, 5, 0, 1, 2])[:nb], nb:self.n_pb].astype(int)

    def close(self):
        """Disconnect this adapter's DIRECT client (also done when it is garbage-collected)."""
        if getattr(self, "client", None) is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __del__(self):
        try:
            self.close()
        except (AttributeError, TypeError):  # at interpreter exit the module's globals may be gone
            pass

    # -- conversions at the boundary
    def _joint_q(self, q) -> list:
        """PyBullet's joint positions (the base excluded) from the project's q."""
        return np.asarray(q, float)[self.q_cols].tolist()

    def _R_wc(self, q) -> np.ndarray:
        """Orientation in world of the base's inertial frame C, the dynamics tree's root."""
        if not self.floating_base:  # the base link frame is the world frame
            return self.R_lc[0]
        _, quat = free_flyer_split(q)
        return quat_to_matrix(quat) @ self.R_lc[0]

    def _set_gravity(self, g):
        p.setGravity(*g, physicsClientId=self.client)

    def _set_dynamics_gravity(self):
        """Gravity in C's axes for the dynamics calls (C is fixed; a floating base's gravity is rotated
        into C at every call)."""
        if not self.floating_base:
            self._set_gravity(self._R_wc(None).T @ GRAVITY)

    def _u_dot(self, v, a):
        """u̇ = P a, plus the turning of the centre of mass's velocity for a floating base."""
        u_dot = self.P @ np.asarray(a, float)
        if self.floating_base:
            v_lin, w = np.asarray(v[:3], float), np.asarray(v[3:6], float)
            u_dot[3:6] += self.R_lc[0].T @ cross3(w, v_lin + cross3(w, self.r_lc[0]))
        return u_dot

    def _u(self, v) -> list:
        """PyBullet's velocities u = P v."""
        return (self.P @ np.asarray(v, float)).tolist()

    def _tau_u(self, tau) -> np.ndarray:
        """PyBullet's generalized force τ_u, dual to u = P v: τ = Pᵀ τ_u."""
        return np.linalg.solve(self.P.T, np.asarray(tau, float))

    def _id_positions(self, q) -> tuple[list | None, list]:
        """``(gravity, positions)`` for ``calculateInverseDynamics``: a floating base at identity
        orientation with gravity rotated into C (gravity None for a fixed base: set once)."""
        if not self.floating_base:
            return None, self._joint_q(q)
        return (self._R_wc(q).T @ GRAVITY).tolist(), [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] + self._joint_q(q)

    def _id(self, gravity, positions, u, u_dot) -> list:
        """PyBullet's inverse dynamics in its own coordinates (a free base's force linear-first)."""
        if gravity is not None:
            self._set_gravity(gravity)
        tau = self._call(p.calculateInverseDynamics, positions, u, u_dot)
        if tau is None:  # a fixed body without moving joints: PyBullet answers None, raising nothing
            raise self.error("calculateInverseDynamics returns None on a fixed body without moving joints",
                             Unsupported)
        return tau

    def _jacobian_inputs(self, q, link) -> tuple:
        """``calculateJacobian``'s link index, point (the link origin: measured from the body's origin,
        in its inertial axes), positions, zero velocities and accelerations."""
        i = self.link_index[link]
        point = -self.R_lc[0].T @ self.r_lc[0] if i == BASE else np.zeros(3)
        qj = self._joint_q(q)
        zero = [0.0] * len(qj)
        return i, point.tolist(), qj, zero, zero

    # -- quantities
    def inverse_dynamics(self, q, v, a):
        """PyBullet's inverse dynamics, a floating base at identity orientation with gravity in C."""
        tau = self._id(*self._id_positions(q), self._u(v), self._u_dot(v, a).tolist())
        return self.P.T @ np.asarray(tau)[self.id_order]

    def mass_matrix(self, q):
        M = np.asarray(self._call(p.calculateMassMatrix, self._joint_q(q)))
        return self.P.T @ M @ self.P

    def bias(self, q, v):
        return self.inverse_dynamics(q, v, np.zeros(self.nv))

    def gravity(self, q):
        zero = np.zeros(self.nv)
        return self.inverse_dynamics(q, zero, zero)

    def forward_dynamics(self, q, v, tau):
        return np.linalg.solve(self.mass_matrix(q), np.asarray(tau, float) - self.bias(q, v))

    def _base_pose(self, q) -> tuple[list, list]:
        """World pose ``(position, quaternion xyzw)`` of a floating base's inertial frame C, where the
        convention's base pose puts it."""
        pos, quat = free_flyer_split(q)
        return (pos + quat_rotate(quat, self.r_lc[0])).tolist(), quat_multiply(quat, self.quat_lc[0]).tolist()

    def _reset_base(self, q):
        """Put a floating base's inertial frame C where the convention's base pose puts it."""
        self._call(p.resetBasePositionAndOrientation, *self._base_pose(q))

    def _fk_inputs(self, q) -> tuple:
        """:meth:`_fk`'s base pose (None for a fixed base) and joint positions from the project's q."""
        return self._base_pose(q) if self.floating_base else None, [[x] for x in self._joint_q(q)]

    def _fk(self, base_pose, joint_positions) -> list:
        """PyBullet's forward kinematics: set the positions, then read every link's inertial frame's
        world pose (``getLinkStates`` computing forward kinematics; base first)."""
        if base_pose is not None:
            self._call(p.resetBasePositionAndOrientation, *base_pose)
        if self.dof_joints:
            self._call(p.resetJointStatesMultiDof, self.dof_joints, joint_positions)
        states = [self._call(p.getBasePositionAndOrientation)]
        if self.joint_info:
            states += self._call(p.getLinkStates, list(range(len(self.joint_info))), computeForwardKinematics=1)
        return states

    def _inertial_poses(self, q):
        """World poses ``(R, p)`` of every link's inertial frame (base first), after setting q."""
        states = self._fk(*self._fk_inputs(q))
        return quat_to_matrix(np.array([s[1] for s in states])), np.array([s[0] for s in states])

    def link_poses(self, q):
        R_wc, p_wc = self._inertial_poses(q)
        T = np.tile(np.eye(4), (len(R_wc), 1, 1))
        T[:, :3, :3] = R_wc @ np.swapaxes(self.R_lc, -1, -2)  # T_w_link = T_w_c (T_link_c)⁻¹
        T[:, :3, 3] = p_wc - np.einsum("nij,nj->ni", T[:, :3, :3], self.r_lc)
        return {name: T[self.link_index[name] + 1] for name in self.link_names}

    def jacobian(self, q, link, frame="world"):
        if frame not in ("world", "local"):
            raise ValueError(f"frame must be 'world' or 'local', not {frame!r}")
        self.check_links(link)
        if not self.dof_joints:
            raise self.error("calculateJacobian refuses a body without moving joints (\"[numDof] needs to be "
                             "positive\": its count of DoF leaves out a floating base's six)", Unsupported)
        lin, ang = self._call(p.calculateJacobian, *self._jacobian_inputs(q, link))
        R = self._R_wc(q)  # C's axes -> world
        if frame == "local":
            R = self.link_poses(q)[link][:3, :3].T @ R
        return np.vstack([R @ np.asarray(ang), R @ np.asarray(lin)]) @ self.P

    def native_calls(self, q, v, a, tau, link=None):
        """PyBullet's calls on its own coordinates (u = P v; converted once, as Python lists, which
        PyBullet needs): ``calculateMassMatrix``; ``calculateInverseDynamics`` with u̇ = 0 (bias), u = u̇ = 0
        (gravity), u̇ = P q̈ + the base's turning (inverse dynamics), each after ``setGravity`` for a
        floating base (gravity rotated into C: the adapter's workaround of PyBullet's base rotation);
        forward dynamics, which PyBullet lacks: its M and bias, then ``numpy.linalg.solve``; link poses:
        the ``reset*`` calls setting the positions, then ``getLinkStates`` computing forward kinematics;
        ``calculateJacobian`` (C's axes)."""
        gravity, positions = self._id_positions(q)
        u, still = self._u(v), [0.0] * self.n_pb
        u_dot = self._u_dot(v, a).tolist()
        qj, tau_u = self._joint_q(q), self._tau_u(tau)
        fk_inputs, jacobian_inputs = self._fk_inputs(q), self._jacobian_inputs(q, self._native_link(link))

        def mass_matrix():
            return self._call(p.calculateMassMatrix, qj)

        def bias():
            return self._id(gravity, positions, u, still)

        def forward_dynamics():
            b = np.asarray(bias())[self.id_order]  # back to u's [n, f] order for a free base
            return np.linalg.solve(np.asarray(mass_matrix()), tau_u - b)

        return {"mass_matrix": mass_matrix, "bias": bias,
                "gravity": lambda: self._id(gravity, positions, still, still),
                "inverse_dynamics": lambda: self._id(gravity, positions, u, u_dot),
                "forward_dynamics": forward_dynamics, "link_poses": lambda: self._fk(*fk_inputs),
                "jacobian": lambda: self._call(p.calculateJacobian, *jacobian_inputs)}

    def center_of_mass(self, q):
        _, p_wc = self._inertial_poses(q)
        rows = [self.link_index[name] + 1 for name, (body, _) in self.model.links.items() if body >= 0]
        return self.mass[rows] @ p_wc[rows] / self.mass[rows].sum()

    # -- time stepping
    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """``stepSimulation`` after ``setTimeStep(dt)`` (PyBullet's default step is 1/240 s; its 50 solver
        iterations act on constraints and contacts only, and there are none). btMultiBody steps the
        velocities, then the positions with the new velocities: semi-implicit Euler (measured equal to
        ``reference.integrators.semi_implicit_euler`` to 1e-15 on double_pendulum). See
        :meth:`_prepare_stepping` for what is switched off; the aligned URDF has no collision shapes."""
        return self._step_many(q0, v0, tau, dt, steps, integrator)

    def _step_many(self, q0, v0, tau, dt, steps, integrator, closure=None):
        """:meth:`simulate`, with ``closure`` held by a JOINT_POINT2POINT constraint (:meth:`simulate_closed`)."""
        self._integrator(integrator)
        self._prepare_stepping(dt)
        cid = None if closure is None else self._point_to_point(closure)
        P_inv, tau_u = np.linalg.inv(self.P), self._tau_u(tau)
        self._set_state(q0, v0)
        try:
            return record(q0, v0, steps, lambda *_: self._step(tau_u, P_inv))
        finally:
            if cid is not None:
                p.removeConstraint(cid, physicsClientId=self.client)
            self._set_dynamics_gravity()

    # -- kinematic loops
    closure_options = {"default": f"JOINT_POINT2POINT (maxForce raised from 500 N to {CLOSURE_MAX_FORCE:g} N, "
                                  f"{CLOSURE_SOLVER_ITERATIONS} PGS iterations)"}

    def closure_note(self, closure, option=None):
        return (f"{super().closure_note(closure, option)}; velocity-level impulses, no J̇q̇ term; damping and "
                "motors off; q̈ = (v⁺ - v)/dt of one step")

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option=None, dt=None):
        """``(v⁺ - v) / dt`` of one :meth:`simulate_closed` step (``dt`` default: PyBullet's 1/240 s):
        PyBullet constrains velocities once per step."""
        dt = 1 / 240 if dt is None else dt
        _, V = self.simulate_closed(q, v, tau, dt, 1, closure, baumgarte, option)
        return (V[1] - V[0]) / dt

    def simulate_closed(self, q0, v0, tau, dt, steps, closure, baumgarte=None, option=None, integrator=None):
        """:meth:`simulate` with ``createConstraint(JOINT_POINT2POINT)`` between the two links' origins
        (pivots in each link's inertial frame, where PyBullet wants them), its force cap
        (``maxForce``, 500 N by default) raised, ``CLOSURE_SOLVER_ITERATIONS`` PGS sweeps a step
        (PyBullet's default 50 leaves 3e-3 relative in q̈) and no early exit; the constraint is removed
        afterwards (the solver settings stay: they act on constraints only). PyBullet's constraint
        correction is its own (no Baumgarte terms: Unsupported)."""
        self._closure_option(option)
        self._refuse_baumgarte(baumgarte, "PyBullet's constraint solver corrects errors its own way")
        self.check_links(closure.link_a, closure.link_b)
        return self._step_many(q0, v0, tau, dt, steps, integrator, closure)

    def _point_to_point(self, closure) -> int:
        """A JOINT_POINT2POINT constraint between the two links' origins (pivots in each link's inertial
        frame, where PyBullet wants them), and the solver settings it needs; its id."""

        def pivot(link):
            k = self.link_index[link] + 1
            return (-self.R_lc[k].T @ self.r_lc[k]).tolist()

        p.setPhysicsEngineParameter(numSolverIterations=CLOSURE_SOLVER_ITERATIONS, solverResidualThreshold=0.0,
                                    physicsClientId=self.client)
        a, b = closure.link_a, closure.link_b
        cid = p.createConstraint(self.body, self.link_index[a], self.body, self.link_index[b], p.JOINT_POINT2POINT,
                                 [0, 0, 0], pivot(a), pivot(b), physicsClientId=self.client)
        p.changeConstraint(cid, maxForce=CLOSURE_MAX_FORCE, physicsClientId=self.client)
        return cid

    def _prepare_stepping(self, dt):
        """World gravity and the time step; per link, one ``changeDynamics`` setting a call (pybullet
        3.2.7 drops ``jointLimitForce`` when the damping comes in the same call: measured): linear and
        angular damping zero (0.04 by default), the URDF's joint limits off (``jointLimitForce`` 0:
        PyBullet enforces them when stepping; double_pendulum's [0, 0] would lock its joints), the
        velocity clamp (100 rad/s by default) out of reach; then the default velocity motors, which
        hold every joint still, given zero force."""
        self._set_gravity(GRAVITY)
        p.setTimeStep(dt, physicsClientId=self.client)
        for link in range(BASE, len(self.joint_info)):
            for setting in ({"linearDamping": 0.0}, {"angularDamping": 0.0}, {"jointLimitForce": 0.0},
                            {"maxJointVelocity": 1e30}):
                self._call(p.changeDynamics, link, **setting)
        if self.dof_joints:
            self._call(p.setJointMotorControlArray, self.dof_joints, p.VELOCITY_CONTROL,
                       forces=[0.0] * len(self.dof_joints))

    def _set_state(self, q, v):
        """PyBullet's base and joint state from the convention's (u = P v; the base's in world axes)."""
        u, nb = self.P @ np.asarray(v, float), self.n_pb - len(self.dof_joints)
        if self.floating_base:
            self._reset_base(q)
            R_wc = self._R_wc(q)
            self._call(p.resetBaseVelocity, (R_wc @ u[3:6]).tolist(), (R_wc @ u[:3]).tolist())
        if self.dof_joints:
            self._call(p.resetJointStatesMultiDof, self.dof_joints, [[x] for x in self._joint_q(q)],
                       targetVelocities=[[x] for x in u[nb:]])

    def _get_state(self, P_inv):
        """The convention's ``(q, v)`` of PyBullet's current state (the inverse of :meth:`_set_state`)."""
        q, u, nb = np.zeros(self.nq), np.zeros(self.n_pb), self.n_pb - len(self.dof_joints)
        if self.dof_joints:
            states = self._call(p.getJointStates, self.dof_joints)
            q[self.q_cols] = [s[0] for s in states]
            u[nb:] = [s[1] for s in states]
        if self.floating_base:
            pos_c, quat_c = (np.array(x) for x in self._call(p.getBasePositionAndOrientation))
            quat = quat_multiply(quat_c, self.quat_lc[0] * [-1.0, -1.0, -1.0, 1.0])
            q[:3], q[3:7] = pos_c - quat_rotate(quat, self.r_lc[0]), quat
            lin, ang = (np.array(x) for x in self._call(p.getBaseVelocity))
            R_cw = quat_to_matrix(quat_c).T
            u[:3], u[3:6] = R_cw @ ang, R_cw @ lin
        return q, P_inv @ u

    def _step(self, tau_u, P_inv):
        """One ``stepSimulation`` under the generalized force ``tau_u`` (joint torques as motor torques,
        a free base's as an external wrench at its centre of mass, world axes; both last one step)."""
        nb = self.n_pb - len(self.dof_joints)
        if np.any(tau_u[nb:]):
            self._call(p.setJointMotorControlArray, self.dof_joints, p.TORQUE_CONTROL, forces=tau_u[nb:].tolist())
        if np.any(tau_u[:nb]):
            pos_c, quat_c = self._call(p.getBasePositionAndOrientation)
            R_wc = quat_to_matrix(np.array(quat_c))
            self._call(p.applyExternalTorque, BASE, (R_wc @ tau_u[:3]).tolist(), p.WORLD_FRAME)
            self._call(p.applyExternalForce, BASE, (R_wc @ tau_u[3:6]).tolist(), pos_c, p.WORLD_FRAME)
        p.stepSimulation(physicsClientId=self.client)
        return self._get_state(P_inv)

    def body_parameters(self):
        """PyBullet's imported links (mass, centre of mass, principal inertia) fused into bodies as the
        reference fuses them; links welded to the world are left out. A fixed joint's child is a link of
        its own in PyBullet's multibody (``setupFixed``), with its own tensor: each body also lists its
        links' (``link_names``, ``link_mass``, ``link_com`` in the link frame, ``link_inertia`` about it
        in link axes), which the diagnosis compares link by link."""
        groups: dict[str, list] = {}
        names: dict[str, list] = {}
        for name, (head, T_head_link, _) in urdf_rigid_bodies(self.urdf_path, self.model.root_link).items():
            k = self.link_index[name] + 1
            groups.setdefault(head, []).append((T_head_link, self.mass[k], self.r_lc[k],
                                                self.R_lc[k] @ np.diag(self.dyn[k][2]) @ self.R_lc[k].T))
            names.setdefault(head, []).append(name)
        out = {}
        for head in self.model.body_names:
            mass, com, inertia = fused_inertia(groups[head])
            out[head] = {"mass": mass, "com": com, "inertia": inertia, "link_names": names[head],
                         "link_mass": np.array([m for _, m, _, _ in groups[head]]),
                         "link_com": np.array([c for _, _, c, _ in groups[head]]),
                         "link_inertia": np.array([I for _, _, _, I in groups[head]])}
        return out


def _links_with_inertia(path) -> set[str]:
    """Links of a URDF whose ``<inertia>`` has a nonzero entry."""
    root = etree.parse(str(path)).getroot()
    return {link.get("name") for link in root.iter("link")
            if (el := link.find("inertial/inertia")) is not None and any(float(x) for x in el.attrib.values())}


def _inertial_element(mass, com, inertia) -> etree._Element:
    """A URDF ``<inertial>`` (full digits) for a mass, its centre of mass and inertia about it."""
    el = etree.Element("inertial")
    etree.SubElement(el, "origin", xyz=" ".join(repr(float(x)) for x in com), rpy="0 0 0")
    etree.SubElement(el, "mass", value=repr(float(mass)))
    etree.SubElement(el, "inertia", **{f"i{'xyz'[a]}{'xyz'[b]}": repr(float(inertia[a, b]))
                                       for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))})
    return el


