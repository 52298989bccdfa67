"""DART adapter (dartpy).

Quirks converted here (checked on dartpy 6.20): ``DartLoader`` gives every URDF a floating root joint
unless its options say FIXED, makes a root link named ``world`` the world frame, and returns None on
failure (the reason only goes to stdout/stderr: captured here); a link without ``<inertial>`` gets
1 kg and unit inertia (aligned mode writes explicit zeros, which DART accepts with a warning);
damping and springs enter ``computeForwardDynamics`` and a MIMIC actuator drops the applied force
(zeroed, FORCE in aligned mode); DoFs are mapped by joint name; the free joint's coordinates are
[rotation vector, p] and its velocities [ω, v of the base origin] in *world* axes, so
v_dart = T(q) v with T orthogonal, τ = Tᵀ τ_dart, M = Tᵀ M_dart T and a_dart = T a + Ṫ v; fixed
joints become WeldJoints whose body nodes DART keeps apart (fused here for ``body_parameters``);
``computePotentialEnergy`` and ``getCOM`` count the bodies welded to the world (left out here).
Jacobians and spatial vectors are already angular-first. Gravity is set explicitly from
:data:`~harness.engines.base.GRAVITY`. A loop closure is a ``BallJointConstraint`` in a world's
constraint solver: it keeps each body's offset from the anchor as it is when created (so the state
must already close the loop) and imposes ``J v⁺ = 0`` by an impulse each step (no ``J̇q̇`` term),
correcting position errors by its ERP; forward dynamics with it is one step's ``(v⁺ - v) / dt``.
"""

from __future__ import annotations

import numpy as np
from lxml import etree

from reference.integrators import record
from reference.spatial import fused_inertia, matrix_to_quat

from .base import GRAVITY, CoordinateMap, Engine, Unsupported, cross3, free_flyer_split, native_output

import dartpy as dart  # noqa: E402  (the adapter imports only its own engine)

JOINT_TYPES = {"revolute": "RevoluteJoint", "prismatic": "PrismaticJoint", "floating": "FreeJoint"}


class DartEngine(Engine):
    name = "dart"
    known_traits = {"default_inertia": "as loaded, DartLoader gives a link without <inertial> 1 kg and unit inertia", "damping": "as loaded, DoFs keep the URDF's damping (in forward dynamics, implicit with the skeleton's time step: -D (q̇ + dt q̈))", "friction": "as loaded, DoFs keep the URDF's friction (in forward dynamics)", "ignored_force": "as loaded, DartLoader gives a <mimic> joint a MIMIC actuator: forward dynamics ignores the force applied to it"}
    integrators = ("step",)
    # the versions this adapter is tested on (harness.envs refuses others)
    supported_versions = ">=6.20,<6.21"

    @staticmethod
    def version() -> str:
        return dart.__version__

    converts = (
        "Root joint set to FIXED for a fixed base (DartLoader's default is FLOATING).",
        "DoFs mapped by joint name.",
        "Free-joint coordinates from [rotation vector, p] to (p, quaternion xyzw).",
        "Free-joint velocities from world axes to the base frame (M = Tᵀ M_dart T, plus Ṫv).",
        "Bodies welded to the world left out of potential energy and centre of mass.",
        "Aligned mode: explicit zero inertia for links without <inertial> (DART would give 1 kg), "
        "damping, springs and friction zeroed, every actuator FORCE.",
    )

    # DartLoader.parseSkeleton on serial chains (2-core VM): 1.7 s and 0.36 GB at 1000 links, 6.7 s and
    # 0.96 GB at 2000, 183 s and 1.8 GB at 3000, unfinished after 4 min at 5000 (2.6 GB): refused deeper
    MAX_DEPTH = 2000

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        depth = int(self.model.tree.depth.max()) + 1 if self.model.tree.n else 0
        if depth > self.MAX_DEPTH:
            raise self.error(f"cannot load: the kinematic tree is {depth} bodies deep; DART's URDF loader was measured "
                             f"at 6.7 s and 1 GB for a 2000-link chain, 183 s and 1.8 GB for 3000 (refused beyond "
                             f"{self.MAX_DEPTH})")
        path = self.prepared_urdf(explicit_massless=True)
        self.sk = self._parse(path)
        self.sk.setGravity(GRAVITY)
        if mode == "aligned":
            self._make_rigid()
        self._map_joints()
        self.nodes = {name: self._node(name) for name in self.link_names}
        self.bodies = [n for n in self.nodes.values() if isinstance(n, dart.dynamics.BodyNode)]
        # bodies welded to the world have no dependent DoFs: the convention's P and com leave them out
        self.moving = [n for n in self.bodies if n.getNumDependentDofs() > 0]
        if mode == "as_loaded":
            self._note_as_loaded(path)

    def _parse(self, path):
        loader = dart.utils.DartLoader()
        root = dart.utils.DartLoaderRootJointType.FLOATING if self.floating_base else \
            dart.utils.DartLoaderRootJointType.FIXED
        loader.setOptions(dart.utils.DartLoaderOptions(defaultRootJointType=root))
        messages: list[str] = []
        with native_output(messages):
            sk = loader.parseSkeleton(str(path))
        if sk is None:  # DartLoader does not raise: the reason is in what urdfdom and DART printed
            errors = [m.removeprefix("Error:").strip() for m in messages if m.startswith("Error:")]
            reason = (errors or messages or ["DartLoader returned no skeleton"])[0]
            raise self.error(f"cannot load: {reason} ({self.urdf_path})")
        zero_mass = [m for m in messages if "zero mass" in m]
        if zero_mass:
            self.notes.append(f"DART warns that {len(zero_mass)} link(s) have zero mass (accepted)")
        return sk

    def _make_rigid(self):
        """Pure rigid body: no damping, springs or friction; every DoF driven by its force."""
        for joint in self.sk.getJoints():
            joint.setActuatorType(dart.dynamics.ActuatorType.FORCE)
        for dof in self.sk.getDofs():
            dof.setDampingCoefficient(0.0)
            dof.setSpringStiffness(0.0)
            dof.setCoulombFriction(0.0)

    def _note_as_loaded(self, path):
        """What DartLoader's defaults change: default inertias, joint dynamics, mimic actuators."""
        if not self.floating_base:
            self.notes.append("root joint set to FIXED (DartLoader's default root joint is FLOATING)")
        robot = etree.parse(str(path)).getroot()
        defaulted = [link.get("name") for link in robot.iter("link")
                     if link.find("inertial") is None and self.sk.getBodyNode(link.get("name")) is not None]
        self._note(defaulted, "link(s) without <inertial> get DART's default 1 kg and unit inertia")
        dofs = [dof for dof in self.sk.getDofs() if dof.getDampingCoefficient() or dof.getSpringStiffness()]
        self._note([dof.getName() for dof in dofs],
                   "DoF(s) keep the URDF's damping or spring: forward dynamics includes its force")
        mimic = [j.getName() for j in self.sk.getJoints()
                 if j.getNumDofs() and j.getActuatorType() == dart.dynamics.ActuatorType.MIMIC]
        self._note(mimic, "joint(s) have a MIMIC actuator: forward dynamics ignores the force applied to "
                          "them (and does not enforce the coupling)")

    def _note(self, names, what):
        if names:
            self.notes.append(f"{len(names)} {what}: {', '.join(names)}")

    def _map_joints(self):
        index = np.empty(self.nv, dtype=int)  # project v index -> DART DoF index (v_dart = T v)
        self.dTv_fixed = np.zeros(self.nv)  # Ṫv without a free joint (read only)
        self.q_scalar, self.d_scalar = [], []  # project q index, DART DoF index of one-coordinate joints
        self.free = None  # (project q index, project v index, DART DoF index) of the free joint
        for j in self.model.joints:
            joint = self.sk.getRootJoint() if j.type == "floating" else self.sk.getJoint(j.name)
            if joint is None or joint.getType() != JOINT_TYPES[j.type]:
                found = "nothing" if joint is None else joint.getType()
                why = " (DartLoader makes a root link named 'world' the world)" if j.type == "floating" \
                    and self.model.root_link == "world" else ""
                raise self.error(f"joint {j.name!r} ({j.type}) is {found} in DART's skeleton{why}")
            k = joint.getIndexInSkeleton(0)
            index[j.v_index:j.v_index + j.nv] = k + np.arange(j.nv)
            if j.type == "floating":
                self.free = (j.q_index, j.v_index, k)
            else:
                self.q_scalar.append(j.q_index)
                self.d_scalar.append(k)
        if self.sk.getNumDofs() != self.nv:
            raise self.error(f"DART has {self.sk.getNumDofs()} DoFs, the URDF {self.nv}")
        # the free joint's block (ω and v in world axes from the base frame's) is set per state
        self.T_const = CoordinateMap(index, self.nv, None if self.free is None else self.free[1:])

    def _node(self, link):
        node = self.sk.getBodyNode(link)
        if node is None and link == "world" == self.model.root_link:
            return dart.dynamics.Frame.World()  # DartLoader makes a root link named "world" the world
        if node is None:
            raise self.error(f"link {link!r} has no DART body node")
        return node

    # -- conversions at the boundary
    def _set(self, q, v=None):
        """Set DART's state from the convention's; returns ``(T, Ṫ v)`` with v_dart = T(q) v."""
        q = np.asarray(q, float)
        v = np.zeros(self.nv) if v is None else np.asarray(v, float)
        q_dart, T, dTv = np.empty(self.nv), self.T_const, self.dTv_fixed
        q_dart[self.d_scalar] = q[self.q_scalar]
        if self.free is not None:
            i, c, k = self.free
            p, (x, y, z, w), v_base, omega = free_flyer_split(q[i:i + 7], v[c:c + 6])
            R = dart.math.Quaternion(w, x, y, z).to_rotation_matrix()
            q_dart[k:k + 6] = dart.dynamics.FreeJoint.convertToPositions(dart.math.Isometry3(R, p))
            T, dTv = self._velocity_map(R), np.zeros(self.nv)
            # Ṫv: d/dt (R v_base) = R v̇_base + R (ω × v_base); d/dt (R ω) = R ω̇ as ω × ω = 0
            dTv[k + 3:k + 6] = R @ cross3(omega, v_base)
        self.sk.setPositions(q_dart)
        self.sk.setVelocities(T.velocity(v))
        return T, dTv

    def _velocity_map(self, R):
        """T with ``v_dart = T v`` for a free base at orientation R (fixed base: the constant permutation)."""
        if self.free is None:
            return self.T_const
        block = np.zeros((6, 6))
        block[:3, 3:] = R  # ω_world = R ω_base
        block[3:, :3] = R  # v_world = R v_base
        return self.T_const.with_block(block)

    def _base_rotation(self):
        """The free base's orientation from DART's current positions (None for a fixed base)."""
        if self.free is None:
            return None
        k = self.free[2]
        return dart.dynamics.FreeJoint.convertToTransform(self.sk.getPositions()[k:k + 6]).rotation()

    def _state(self):
        """The convention's ``(q, v)`` of the skeleton's current state (the inverse of :meth:`_set`)."""
        q_dart = self.sk.getPositions()
        q, R = np.empty(self.nq), None
        q[self.q_scalar] = q_dart[self.d_scalar]
        if self.free is not None:
            i, _, k = self.free
            X = dart.dynamics.FreeJoint.convertToTransform(q_dart[k:k + 6])
            R = X.rotation()
            q[i:i + 3], q[i + 3:i + 7] = X.translation(), matrix_to_quat(R)
        return q, self._velocity_map(R).force(self.sk.getVelocities())

    # -- time stepping
    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """``World.step`` in a world of this skeleton alone, gravity the convention's, ``setTimeStep(dt)``:
        forward dynamics, velocities, constraints (none: no collision shapes, joint limits not
        enforced), then positions with the new velocities: semi-implicit Euler. τ is set before each
        step (the step resets the commands), through the current base orientation."""
        return self._step_world(q0, v0, tau, dt, steps, integrator)

    def _step_world(self, q0, v0, tau, dt, steps, integrator, closure=None):
        """:meth:`simulate`, with ``closure``'s BallJointConstraint in the world's constraint solver."""
        self._integrator(integrator)
        world = dart.simulation.World()
        world.setGravity(GRAVITY)
        world.setTimeStep(dt)
        for joint in self.sk.getJoints():
            joint.setLimitEnforcement(False)  # DartLoader leaves them off; stepping must not meet one
        world.addSkeleton(self.sk)
        tau = np.asarray(tau, float)
        self._set(q0, v0)
        if closure is not None:  # it keeps each body's offset from the anchor as it is now, at q0
            body_a, body_b = self._body_node(closure.link_a), self._body_node(closure.link_b)
            constraint = dart.constraint.BallJointConstraint(body_a, body_b, body_a.getWorldTransform().translation())
            world.getConstraintSolver().addConstraint(constraint)

        def advance(*_):  # the state lives in the skeleton
            if np.any(tau):
                self.sk.setForces(self._velocity_map(self._base_rotation()).velocity(tau))
            world.step()
            return self._state()

        try:
            return record(q0, v0, steps, advance)
        finally:
            world.removeSkeleton(self.sk)

    def _body_node(self, link):
        self.check_links(link)
        node = self.nodes[link]
        if not isinstance(node, dart.dynamics.BodyNode):
            raise self.error(f"link {link!r} is DART's world frame: no constraint can hold it", Unsupported)
        return node

    # -- kinematic loops
    closure_options = {"default": "BallJointConstraint in the world's constraint solver"}

    def closure_note(self, closure, option=None):
        return (f"{super().closure_note(closure, option)} (velocity-level impulses: J v⁺ = 0, no J̇q̇ term; ERP "
                f"{dart.constraint.BallJointConstraint.getErrorReductionParameter():g}, CFM "
                f"{dart.constraint.BallJointConstraint.getConstraintForceMixing():g}); q̈ = (v⁺ - v)/dt of one step")

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option=None, dt=None):
        """``(v⁺ - v) / dt`` of one :meth:`simulate_closed` step (``dt`` default: DART's 1 ms): DART
        constrains velocities once per step."""
        dt = dart.simulation.World().getTimeStep() if dt is None else dt
        _, V = self.simulate_closed(q, v, tau, dt, 1, closure, baumgarte, option)
        return (V[1] - V[0]) / dt

    def simulate_closed(self, q0, v0, tau, dt, steps, closure, baumgarte=None, option=None, integrator=None):
        """:meth:`simulate` with a ``BallJointConstraint`` between the two links, anchored at link a's
        origin at ``q0`` (its error correction is DART's ERP/CFM, no Baumgarte terms: Unsupported)."""
        self._closure_option(option)
        self._refuse_baumgarte(baumgarte, "DART's joint constraints correct errors by their ERP instead")
        return self._step_world(q0, v0, tau, dt, steps, integrator, closure)

    # -- quantities (T is orthogonal: T⁻ᵀ = T)
    def mass_matrix(self, q):
        T, _ = self._set(q)
        return T.congruence(self.sk.getMassMatrix())

    def bias(self, q, v):
        T, dTv = self._set(q, v)
        b = self.sk.getCoriolisAndGravityForces()
        if self.free is not None:  # T moves with the base: M Ṫv joins the bias
            b = b + self.sk.getMassMatrix() @ dTv
        return T.force(b)

    def gravity(self, q):
        T, _ = self._set(q)
        return T.force(self.sk.getGravityForces())

    def inverse_dynamics(self, q, v, a):
        T, dTv = self._set(q, v)
        self.sk.setAccelerations(T.velocity(np.asarray(a, float)) + dTv)
        self.sk.computeInverseDynamics(False, False, False)  # no external, damping or spring forces
        return T.force(self.sk.getForces())

    def forward_dynamics(self, q, v, tau):
        T, dTv = self._set(q, v)
        self.sk.setForces(T.velocity(np.asarray(tau, float)))
        self.sk.computeForwardDynamics()
        return T.force(self.sk.getAccelerations() - dTv)

    def link_poses(self, q):
        self._set(q)
        return {name: node.getWorldTransform().matrix() for name, node in self.nodes.items()}

    def jacobian(self, q, link, frame="world"):
        T, _ = self._set(q)
        node = self.nodes.get(link) or self._node(link)
        if not isinstance(node, dart.dynamics.BodyNode):  # the world frame does not move
            return np.zeros((6, self.nv))
        J = {"world": self.sk.getWorldJacobian, "local": self.sk.getJacobian}[frame](node)
        return T.columns(J)

    def native_calls(self, q, v, a, tau, link=None):
        """DART's skeleton calls on its own positions, velocities, accelerations and forces (converted
        once; each closure sets the positions, and the velocities where they matter, which marks DART's
        cached dynamics dirty): ``getMassMatrix``, ``getCoriolisAndGravityForces``, ``getGravityForces``,
        ``setAccelerations`` + ``computeInverseDynamics`` + ``getForces``, ``setForces`` +
        ``computeForwardDynamics`` + ``getAccelerations``, every link's ``getWorldTransform``,
        ``getWorldJacobian`` (no key for a link that is DART's world frame)."""
        sk = self.sk
        T, dTv = self._set(q, v)
        positions, velocities = sk.getPositions(), sk.getVelocities()
        accelerations, forces = T.velocity(np.asarray(a, float)) + dTv, T.velocity(np.asarray(tau, float))
        frames, link = list(self.nodes.values()), self._native_link(link)
        node = self.nodes.get(link) or self._node(link)

        def at(moving):  # the state: positions, and velocities if the quantity depends on them
            sk.setPositions(positions)
            if moving:
                sk.setVelocities(velocities)

        def mass_matrix():
            at(False)
            return sk.getMassMatrix()

        def bias():
            at(True)
            return sk.getCoriolisAndGravityForces()

        def gravity():
            at(False)
            return sk.getGravityForces()

        def inverse_dynamics():
            at(True)
            sk.setAccelerations(accelerations)
            sk.computeInverseDynamics(False, False, False)
            return sk.getForces()

        def forward_dynamics():
            at(True)
            sk.setForces(forces)
            sk.computeForwardDynamics()
            return sk.getAccelerations()

        def link_poses():
            at(False)
            return [frame.getWorldTransform() for frame in frames]

        def jacobian():
            at(False)
            return sk.getWorldJacobian(node)

        calls = {"mass_matrix": mass_matrix, "bias": bias, "gravity": gravity, "inverse_dynamics": inverse_dynamics,
                 "forward_dynamics": forward_dynamics, "link_poses": link_poses}
        return calls | {"jacobian": jacobian} if isinstance(node, dart.dynamics.BodyNode) else calls

    def kinetic_energy(self, q, v):
        self._set(q, v)
        return float(self.sk.computeKineticEnergy())

    def potential_energy(self, q):
        self._set(q)
        return float(sum(n.computePotentialEnergy(GRAVITY) for n in self.moving))

    def center_of_mass(self, q):
        self._set(q)
        m = np.array([n.getMass() for n in self.moving])
        return m @ np.array([n.getCOM() for n in self.moving]) / max(m.sum(), 1e-300)

    def body_parameters(self):
        return {name: self._fused(self.nodes[name]) for name in self.model.body_names}

    def _fused(self, body):
        """Mass, com and inertia about the com (body axes) of ``body`` and the nodes welded to it."""
        parts = [(n.getTransform(body).matrix(), n.getMass(), n.getLocalCOM(), n.getInertia().getMoment())
                 for n in self.bodies if self._body_of(n).getName() == body.getName()]
        mass, com, inertia = fused_inertia(parts)
        return {"mass": mass, "com": com, "inertia": inertia}

    @staticmethod
    def _body_of(node):
        """The node at the start of the chain of WeldJoints that ends in ``node``."""
        while node.getParentJoint().getNumDofs() == 0 and node.getParentBodyNode() is not None:
            node = node.getParentBodyNode()
        return node
