"""MuJoCo adapter (URDF through ``MjSpec.from_file``).

Quirks converted here (checked on mujoco 4.0): joint and dof order is MuJoCo's body order, so
coordinates are mapped by joint name; the importer creates no free joint (one is added to the root
body); a free joint's qpos quaternion is (w, x, y, z) and its qvel is [linear velocity in world,
angular velocity in the body frame], i.e. ``v_mj = T(q) v`` with ``T = diag(R, I)``, so
``M = Tᵀ M_mj T``, ``τ = Tᵀ τ_mj`` and ``a_mj = T a + Ṫ v`` (``Ṫ v = R (ω × v_lin)``); Jacobians
come as separate jacp/jacr blocks; ``mj_energyPos`` counts bodies welded to the world (the
convention does not). In aligned mode the importer's ``fusestatic`` is turned off (every URDF link
stays a body), inertia never comes from geometry, joint damping/armature/friction/stiffness are
zeroed and constraints (limits, contacts) disabled. MuJoCo refuses singular or non-physical link
inertias even where the links welded together form a valid body (HyQ's 1e-6 placeholders); then each
body's links' inertias are summed onto its first link, which leaves the dynamics unchanged (a note
says so). A moving body without mass or inertia is refused by MuJoCo; that is reported, not fixed.
As loaded, a ``<mimic>`` becomes a joint equality constraint (soft, acting in forward dynamics only;
aligned mode disables constraints). Gravity is set explicitly from :data:`~harness.engines.base.GRAVITY`.
A loop closure is a ``connect`` equality between the two links' bodies (the compiler puts body 2's
anchor where body 1's is at qpos0: reset to its origin), a soft constraint by design: solimp's
impedance is clamped to 0.9999 and solref's time constant to 2 dt, so even the stiffest setting
leaves ~1e-3 relative in a closed loop's q̈; constraints are enabled only in that model.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
from packaging.version import Version

from reference.integrators import record
from reference.spatial import fused_inertia

from .base import GRAVITY, Engine, Unsupported, one_line, urdf_rigid_bodies

import mujoco  # noqa: E402  (the adapter imports only its own engine)

# simulate()'s integrators: m.opt.integrator for mj_step
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "rk4": mujoco.mjtIntegrator.mjINT_RK4}
# the mass matrix: mj_crb, then mj_fullM(m, d, dst) from MuJoCo 3.10 on; before 3.10 mj_crb fills only
# the sparse d.M, mj_makeM (CRB, then the legacy d.qM) and mj_fullM(m, dst, d.qM) give the dense one
if Version(mujoco.__version__) < Version("3.10"):
    composite_rigid_body = mujoco.mj_makeM

    def full_mass_matrix(m, d, dst):
        mujoco.mj_fullM(m, dst, d.qM)
else:
    composite_rigid_body, full_mass_matrix = mujoco.mj_crb, mujoco.mj_fullM
# mj_step's checks: a bad qpos, qvel or qacc makes MuJoCo reset the state (and warn) instead of failing
BAD_STATE = {"position": mujoco.mjtWarning.mjWARN_BADQPOS, "velocity": mujoco.mjtWarning.mjWARN_BADQVEL,
             "acceleration": mujoco.mjtWarning.mjWARN_BADQACC}

# simulate_closed()'s connect equality: option -> (solref of the time step, solimp). MuJoCo's defaults,
# and the stiffest it allows: solimp's impedance is clamped to mjMAXIMP = 0.9999, and solref's time
# constant to 2 dt ("refsafe"); stiffer direct values, solref = (-1e6, -2e3), make mj_step diverge
# within 50 ms on both of harness.loops' loops
CLOSURE_SOFTNESS = {
    "default": (lambda dt: (0.02, 1.0), (0.9, 0.95, 0.001, 0.5, 2.0)),
    "stiff": (lambda dt: (2 * dt, 1.0), (0.9999, 0.9999, 0.001, 0.5, 2.0)),
}


def _rotation(quat_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, float))
    return R.reshape(3, 3)


def _body_pose(d, bid) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = d.xmat[bid].reshape(3, 3), d.xpos[bid]
    return T


def _spec_inertia(body):
    """A spec body's ``(mass, com, inertia about com in body axes)`` as the importer wrote it."""
    if body.mass == 0:  # no <inertial>: the spec leaves ipos/fullinertia as NaN sentinels
        return 0.0, np.zeros(3), np.zeros((3, 3))
    full = np.asarray(body.fullinertia)
    if np.isnan(full[0]):
        R = _rotation(body.iquat)
        return body.mass, np.array(body.ipos), R @ np.diag(body.inertia) @ R.T
    # fullinertia is in the body's axes and the compiler ignores iquat then (MuJoCo < 4's URDF importer
    # also writes the principal axes into iquat; 4.x leaves it the identity)
    ixx, iyy, izz, ixy, ixz, iyz = full
    return body.mass, np.array(body.ipos), np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _set_spec_inertia(body, mass, com, I):
    body.explicitinertial = True
    body.mass, body.ipos, body.iquat = mass, com, [1.0, 0.0, 0.0, 0.0]
    body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]] if mass > 0 else [np.nan] * 6
    body.inertia = np.zeros(3)


class MujocoEngine(Engine):
    name = "mujoco"
    known_traits = {"damping": "as loaded, the URDF's damping (in forward dynamics, not in the bias)", "friction": "as loaded, the URDF's friction loss (in forward dynamics, not in the bias)", "armature": "as loaded, armature from the URDF (in forward dynamics)", "mimic_constraint": "as loaded, a <mimic> is a joint equality constraint (in forward dynamics)", "friction_constraint": "as loaded, the URDF's friction is a frictionloss: a dry-friction constraint force within ±friction, solved in forward dynamics"}
    integrators = tuple(INTEGRATORS)
    # the versions this adapter is tested on (harness.envs refuses others; benchmarks/version_matrix.py)
    supported_versions = ">=3.3.7,<4.2"

    @staticmethod
    def version() -> str:
        return mujoco.__version__

    converts = (
        "Joints and dofs mapped by name from MuJoCo's body order.",
        "A free joint's quaternion from (w, x, y, z) to (x, y, z, w).",
        "A free joint's velocity from [v in world, ω in body] to both in the base frame (M = Tᵀ M_mj T).",
        "The base's turning (Ṫv) added to accelerations in inverse and forward dynamics.",
        "Separate jacp/jacr Jacobian blocks stacked angular-first.",
        "Bodies welded to the world left out of mj_energyPos.",
        "Aligned mode: damping, armature, friction and stiffness zeroed, contacts and limits disabled, "
        "no inertia from geometry, every link a body (fusestatic off).",
    )

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        self.mm = self._compile(self._spec())
        self.md = mujoco.MjData(self.mm)
        self._map_joints()
        self._map_links()
        if mode == "as_loaded":
            self._note_as_loaded()
        self._M = np.zeros((self.mm.nv, self.mm.nv))
        self._M_perm = np.ix_(self.v_perm, self.v_perm)
        self._res = np.zeros(self.mm.nv)
        self._closures = {}  # (link_a, link_b, option, dt) -> (MjModel, MjData), see _closed

    # -- building the model
    def _refuse_too_deep(self):
        """MuJoCo's compiler refuses a tree deeper than its limit ("depth limit exceeded in signature
        computation", at the 1024th body on mujoco 4.0.1) only after minutes of compiling a deep chain (measured:
        3 s at 1000 links, 23 s at 2000, over 2 min at 5000); a chain of bare bodies as deep as this robot's
        bodies compiles in under a second (0.6 s at 5000) and gets the same refusal from the engine."""
        # moving bodies on the deepest path, and a fixed base's root link: MuJoCo makes it a body of its own
        depth = (int(self.model.tree.depth.max()) + 1 if self.model.tree.n else 0) + (not self.floating_base)
        probe = mujoco.MjSpec()
        probe.compiler.fusestatic = False
        body = probe.worldbody
        for i in range(depth):
            body = body.add_body(name=f"depth{i + 1}", mass=1.0, inertia=[1.0, 1.0, 1.0])
        try:
            probe.compile()
        except Exception as exc:  # noqa: BLE001 - MuJoCo raises ValueError with the compiler's text
            raise self.error(f"cannot load: the robot's kinematic tree is {depth} bodies deep, deeper than MuJoCo's "
                             f"compiler takes ({one_line(exc)}; asked with a chain of {depth} bare bodies)") from exc

    def _spec(self):
        aligned = self.mode == "aligned"
        self._refuse_too_deep()
        path = self.prepared_urdf()
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except Exception as exc:  # MuJoCo raises ValueError with the parser's text
            raise self.error(f"cannot load: {one_line(exc)}") from exc
        if self.floating_base:
            root = spec.body(self.model.root_link)
            if root is None or root == spec.worldbody:
                raise self.error(f"cannot load: the root link {self.model.root_link!r} is MuJoCo's world body")
            root.add_freejoint()
        if aligned:
            spec.compiler.fusestatic = False
            spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
            spec.option.gravity = GRAVITY
            spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
            for joint in spec.joints:
                joint.damping = joint.stiffness = np.zeros_like(joint.damping)
                joint.armature = joint.frictionloss = 0.0
        return spec

    def _compile(self, spec):
        try:
            return spec.compile()
        except Exception as exc:
            if self.mode != "aligned":
                raise self.error(f"cannot load: {one_line(exc)}") from exc
            refused = one_line(exc)
        self._fuse_link_inertias(spec)
        try:
            model = spec.compile()
        except Exception as exc:
            raise self.error(f"cannot load: {one_line(exc)}") from exc
        self.notes.append(f"MuJoCo refused the link inertias as written ({refused}); each body's links' "
                          "inertias were summed onto its first link (the reference's fused body: "
                          "dynamics unchanged, links welded to the world made massless)")
        return model

    def _fuse_link_inertias(self, spec):
        """Give each body's first link the total inertia of the links welded into it (read from the
        URDF: :func:`~harness.engines.base.urdf_rigid_bodies`), the others none; links welded to the
        world (a fixed base's root group) none."""
        groups: dict[str, list] = {}
        for link, (head, T_head_link, _) in urdf_rigid_bodies(self.prepared_urdf(), self.model.root_link).items():
            if spec.body(link) != spec.worldbody:
                groups.setdefault(head, []).append((link, T_head_link))
        for head, links in groups.items():
            total = fused_inertia([(T, *_spec_inertia(spec.body(link))) for link, T in links])
            for link, _ in links:
                _set_spec_inertia(spec.body(link), 0.0, np.zeros(3), np.zeros((3, 3)))
            if head != self.model.root_link or self.floating_base:
                _set_spec_inertia(spec.body(head), *total)

    def _map_joints(self):
        m = self.mm
        self.v_perm = np.zeros(self.nv, dtype=int)  # project column c -> MuJoCo dof index
        q_src, q_dst = [], []  # qpos[q_dst] = q[q_src]
        for j in self.model.joints:
            if j.type == "floating":
                body = m.body(self.model.root_link).id
                jid = m.body_jntadr[body]
                order = [0, 1, 2, 6, 3, 4, 5]  # (p, x, y, z, w) -> (p, w, x, y, z)
            else:
                jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name)
                order = [0]
            if jid < 0:
                raise self.error(f"joint {j.name!r} is missing from MuJoCo's model")
            self.v_perm[j.v_index:j.v_index + j.nv] = m.jnt_dofadr[jid] + np.arange(j.nv)
            q_src += [j.q_index + k for k in order]
            q_dst += list(m.jnt_qposadr[jid] + np.arange(j.nq))
        self.q_src, self.q_dst = np.array(q_src, dtype=int), np.array(q_dst, dtype=int)
        if m.nv != self.nv:
            raise self.error(f"MuJoCo has nv = {m.nv}, the URDF {self.nv}")
        self._quat = slice(self.q_dst[3], self.q_dst[3] + 4) if self.floating_base else None

    def _map_links(self):
        """link -> (MuJoCo body, T_body_link): the link's own body, or (fusestatic on) the body it was
        fused into, composed with the URDF's fixed transform."""
        m = self.mm
        ids = {link: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, link) for link in self.link_names}
        self.own_body = {link: bid for link, bid in ids.items() if bid >= 0}
        self.link_body = {}
        for link, (head, T_head_link, _) in urdf_rigid_bodies(self.prepared_urdf(), self.model.root_link).items():
            if link in self.own_body:
                self.link_body[link] = (self.own_body[link], np.eye(4))
            else:  # a fixed base's root group is welded to the world, whose frame is the root link's
                world = head == self.model.root_link and not self.floating_base
                self.link_body[link] = (0 if world else self.own_body[head], T_head_link)
        moving = m.body_weldid != 0
        # bodies welded to the world: their (constant) share of mj_energyPos is not the convention's
        mujoco.mj_kinematics(m, self.md)
        self._static_energy = -float(m.body_mass[~moving] @ self.md.xipos[~moving] @ m.opt.gravity)
        self._moving_roots = np.flatnonzero(moving & ~moving[m.body_parentid])

    def _note_as_loaded(self):
        m = self.mm
        fused = len(self.link_names) - len(self.own_body)
        if fused:
            self.notes.append(f"fusestatic (the importer's default) merged {fused} link(s) into their parent "
                              "bodies; their poses are the parent's composed with the URDF's fixed transform")
        for what, values in (("damping", m.dof_damping), ("friction loss", m.dof_frictionloss),
                             ("armature", m.dof_armature)):
            if np.any(values):
                self.notes.append(f"{what} from the URDF on {np.count_nonzero(values)} dofs (in forward "
                                  "dynamics, not in the bias)")
        if self.model.mimic:
            joint_eq = int(np.count_nonzero(m.eq_type == mujoco.mjtEq.mjEQ_JOINT))
            self.notes.append(f"MuJoCo imports the {len(self.model.mimic)} <mimic> coupling(s) as {joint_eq} joint "
                              "equality constraint(s): soft (solref/solimp), in forward dynamics only")

    # -- conversions at the boundary (T = diag(R, I): a rotation, so T⁻ᵀ = T)
    def _to_mj(self, x, R):
        """Project motion -> MuJoCo dofs (``T x``); also a project force -> MuJoCo's (``T⁻ᵀ τ``)."""
        x = np.array(x, float)
        if R is not None:
            x[:3] = R @ x[:3]
        out = np.zeros(self.mm.nv)
        out[self.v_perm] = x
        return out

    def _from_mj(self, y, R):
        """MuJoCo generalized force -> project's (``Tᵀ y``); also MuJoCo motion -> project's (``T⁻¹ y``)."""
        x = np.array(y, float)[self.v_perm]
        if R is not None:
            x[:3] = R.T @ x[:3]
        return x

    def _shift(self, v):
        """``s`` with ``Ṫ v = T s``: ``[ω × v_lin, 0, ...]`` (zero for a fixed base)."""
        s = np.zeros(self.nv)
        if self.floating_base:
            v = np.ascontiguousarray(v, float)
            mujoco.mju_cross(s[:3], v[3:6], v[:3])  # (np.cross costs 15 µs)
        return s

    def _set(self, q, v=None):
        """Write qpos (and qvel = T v) and return the base rotation R (None for a fixed base)."""
        d = self.md
        d.qpos[self.q_dst] = np.asarray(q, float)[self.q_src]
        R = None
        if self._quat is not None:
            d.qpos[self._quat] /= np.linalg.norm(d.qpos[self._quat])
            R = _rotation(d.qpos[self._quat])
        d.qvel[:] = 0.0 if v is None else self._to_mj(v, R)
        return R

    def _positions(self, q):
        R = self._set(q)
        mujoco.mj_kinematics(self.mm, self.md)
        mujoco.mj_comPos(self.mm, self.md)
        return R

    def _rne(self, q, v, a):
        """``Tᵀ (M_mj (T a + Ṫ v) + b_mj)``: MuJoCo's recursive Newton-Euler in project coordinates."""
        m, d = self.mm, self.md
        R = self._set(q, v)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        d.qacc[:] = self._to_mj(np.asarray(a, float) + self._shift(v), R)
        mujoco.mj_rne(m, d, 1, self._res)
        return self._from_mj(self._res, R)

    # -- quantities
    def mass_matrix(self, q):
        R = self._positions(q)
        composite_rigid_body(self.mm, self.md)
        full_mass_matrix(self.mm, self.md, self._M)
        M = self._M[self._M_perm]
        if R is not None:
            M[:, :3] = M[:, :3] @ R
            M[:3, :] = R.T @ M[:3, :]
        return M

    def bias(self, q, v):
        return self._rne(q, v, np.zeros(self.nv))

    def gravity(self, q):
        return self._rne(q, np.zeros(self.nv), np.zeros(self.nv))

    def inverse_dynamics(self, q, v, a):
        return self._rne(q, v, a)

    def forward_dynamics(self, q, v, tau):
        R = self._set(q, v)
        self.md.qfrc_applied[:] = self._to_mj(tau, R)
        mujoco.mj_forward(self.mm, self.md)
        self.md.qfrc_applied[:] = 0.0
        return self._from_mj(self.md.qacc, R) - self._shift(v)

    def _link_pose(self, link):
        bid, T_body_link = self.link_body[link]
        return _body_pose(self.md, bid) @ T_body_link

    def link_poses(self, q):
        self._positions(q)
        return {link: self._link_pose(link) for link in self.link_names}

    def jacobian(self, q, link, frame="world"):
        if frame not in ("world", "local"):
            raise ValueError(f"frame must be 'world' or 'local', not {frame!r}")
        self.check_links(link)
        R = self._positions(q)
        T = self._link_pose(link)
        jacp, jacr = np.zeros((3, self.mm.nv)), np.zeros((3, self.mm.nv))
        mujoco.mj_jac(self.mm, self.md, jacp, jacr, T[:3, 3], self.link_body[link][0])
        J = np.vstack([jacr, jacp])[:, self.v_perm]  # angular first, project columns
        if R is not None:
            J[:, :3] = J[:, :3] @ R
        if frame == "local":
            J = np.vstack([T[:3, :3].T @ J[:3], T[:3, :3].T @ J[3:]])
        return J

    def native_calls(self, q, v, a, tau, link=None):
        """MuJoCo's qpos, qvel, qacc and qfrc_applied (converted once), written into mjData by each
        closure before the pipeline stages that mj_forward / mj_inverse run for the quantity (the
        adapter's; collision, constraint and sensor stages compute nothing here): mj_kinematics,
        mj_comPos, then mj_crb + mj_fullM (M) or mj_comVel + mj_rne (bias, gravity with qvel = 0,
        inverse dynamics); mj_forward and its qacc (forward dynamics); mj_kinematics and every link
        body's xpos, xmat (link poses); mj_jacBody (the Jacobian: no key if the link has no body of its
        own, fused by the importer)."""
        m, d = self.mm, self.md
        R = self._set(q, v)
        qpos, qvel, still = d.qpos.copy(), d.qvel.copy(), np.zeros(m.nv)
        qacc, qfrc = self._to_mj(np.asarray(a, float) + self._shift(v), R), self._to_mj(tau, R)
        M, res = np.zeros((m.nv, m.nv)), np.zeros(m.nv)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        bodies = np.array([self.link_body[name][0] for name in self.link_names])
        jacobian_body = self.own_body.get(self._native_link(link))

        def positions():
            d.qpos[:] = qpos
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)

        def mass_matrix():
            positions()
            composite_rigid_body(m, d)
            full_mass_matrix(m, d, M)
            return M

        def rne(velocities, accelerations=None):
            positions()
            d.qvel[:] = velocities
            mujoco.mj_comVel(m, d)
            if accelerations is not None:
                d.qacc[:] = accelerations
            mujoco.mj_rne(m, d, accelerations is not None, res)
            return res

        def forward_dynamics():
            d.qpos[:], d.qvel[:], d.qfrc_applied[:] = qpos, qvel, qfrc
            mujoco.mj_forward(m, d)
            return d.qacc

        def link_poses():
            d.qpos[:] = qpos
            mujoco.mj_kinematics(m, d)
            return d.xpos[bodies], d.xmat[bodies]

        def jacobian():
            positions()
            mujoco.mj_jacBody(m, d, jacp, jacr, jacobian_body)
            return jacp, jacr

        calls = {"mass_matrix": mass_matrix, "bias": lambda: rne(qvel), "gravity": lambda: rne(still),
                 "inverse_dynamics": lambda: rne(qvel, qacc), "forward_dynamics": forward_dynamics,
                 "link_poses": link_poses}
        return calls if jacobian_body is None else calls | {"jacobian": jacobian}

    def kinetic_energy(self, q, v):
        self._set(q, v)
        mujoco.mj_kinematics(self.mm, self.md)
        mujoco.mj_comPos(self.mm, self.md)
        composite_rigid_body(self.mm, self.md)
        mujoco.mj_energyVel(self.mm, self.md)
        return float(self.md.energy[1])

    def potential_energy(self, q):
        self._positions(q)
        mujoco.mj_energyPos(self.mm, self.md)
        return float(self.md.energy[0]) - self._static_energy

    def center_of_mass(self, q):
        self._positions(q)
        mass = self.mm.body_subtreemass[self._moving_roots]
        return mass @ self.md.subtree_com[self._moving_roots] / mass.sum()

    def _state(self):
        """The project's ``(q, v)`` of MuJoCo's current qpos, qvel (the inverse of :meth:`_set`)."""
        d = self.md
        q = np.empty(self.nq)
        q[self.q_src] = d.qpos[self.q_dst]
        R = None if self._quat is None else _rotation(d.qpos[self._quat])
        return q, self._from_mj(d.qvel, R)

    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """``mj_step`` with ``m.opt.timestep = dt`` and ``m.opt.integrator`` = ``integrator``: MuJoCo's
        "euler" (semi-implicit: qvel first, then qpos with the new qvel), "implicitfast" (implicit in
        the velocity-dependent forces, Coriolis omitted: with no damping nor actuators it has no such
        force left: it is the Euler step here) or "rk4". τ enters as ``qfrc_applied``, rotated into
        MuJoCo's free-joint frame (force in world axes) at the start of each step and held over RK4's
        four stages, so a free base's wrench is integrated to first order only (joint torques are
        exact). In aligned mode no damping, armature or constraint acts."""
        m, d = self.mm, self.md
        saved = m.opt.timestep, m.opt.integrator
        m.opt.timestep, m.opt.integrator = dt, INTEGRATORS[self._integrator(integrator)]
        mujoco.mj_resetData(m, d)
        self._set(q0, v0)
        tau = np.asarray(tau, float)

        def advance(*_):  # the state lives in MjData
            d.qfrc_applied[:] = self._to_mj(tau, None if self._quat is None else _rotation(d.qpos[self._quat]))
            mujoco.mj_step(m, d)
            return self._state()

        try:
            out = record(q0, v0, steps, advance)
            bad = [what for what, w in BAD_STATE.items() if d.warning[w].number]
        finally:
            m.opt.timestep, m.opt.integrator = saved
            d.qfrc_applied[:] = 0.0
        if bad:
            raise self.error(f"mj_step found a bad {' and '.join(bad)} (the motion diverged at dt = {dt:g} s) "
                             "and reset the state")
        return out

    # -- kinematic loops
    closure_options = {"default": "connect equality; MuJoCo's default solref/solimp",
                       "stiff": "connect equality; solref (2 dt, 1), solimp 0.9999: as stiff as MuJoCo allows"}

    @contextmanager
    def _closed(self, closure, option, dt):
        """The adapter's model and data swapped, inside the block, for the aligned model with constraints
        enabled, ``timestep = dt`` and a ``connect`` equality between the two links' bodies at their
        origins (compiled once per closure, option and dt; same joints and dofs: the maps hold)."""
        option = self._closure_option(option)
        key = (closure.link_a, closure.link_b, option, dt)
        if key not in self._closures:
            self.check_links(closure.link_a, closure.link_b)
            spec = self._spec()
            for link in (closure.link_a, closure.link_b):
                if spec.body(link) is None:
                    raise self.error(f"link {link!r} has no MuJoCo body of its own (fused by the importer)",
                                     Unsupported)
            spec.option.disableflags = int(spec.option.disableflags) & ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
            spec.option.timestep = dt = spec.option.timestep if dt is None else dt
            solref, solimp = CLOSURE_SOFTNESS[option]
            spec.add_equality(type=mujoco.mjtEq.mjEQ_CONNECT, objtype=mujoco.mjtObj.mjOBJ_BODY, name1=closure.link_a,
                              name2=closure.link_b, data=[0.0] * 12, solref=list(solref(dt)), solimp=list(solimp))
            model = self._compile(spec)
            model.eq_data[0, 3:6] = 0.0  # the compiler puts body 2's anchor where body 1's is at qpos0: its origin
            self._closures[key] = model, mujoco.MjData(model)
        saved = self.mm, self.md
        self.mm, self.md = self._closures[key]
        try:
            yield
        finally:
            self.mm, self.md = saved

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option=None, dt=None):
        """``mj_forward``'s qacc with the ``connect`` equality (:meth:`_closed`): a soft constraint by
        design, its softness the option's solref/solimp (no Baumgarte terms: Unsupported)."""
        self._refuse_baumgarte(baumgarte, "MuJoCo's constraints are soft (solref/solimp) instead")
        with self._closed(closure, option, dt):
            return self.forward_dynamics(q, v, tau)

    def simulate_closed(self, q0, v0, tau, dt, steps, closure, baumgarte=None, option=None, integrator=None):
        """:meth:`simulate` (``mj_step``) with the ``connect`` equality (:meth:`_closed`)."""
        self._refuse_baumgarte(baumgarte, "MuJoCo's constraints are soft (solref/solimp) instead")
        with self._closed(closure, option, dt):
            return self.simulate(q0, v0, tau, dt, steps, integrator)

    def body_parameters(self):
        m = self.mm
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        out = {}
        for i, head in enumerate(self.model.body_names):
            T_head_world = np.linalg.inv(_body_pose(d, self.own_body[head]))
            parts = []
            for link, (body, _) in self.model.links.items():
                if body == i and link in self.own_body:
                    b = self.own_body[link]
                    R = _rotation(m.body_iquat[b])
                    parts.append((T_head_world @ _body_pose(d, b), m.body_mass[b], m.body_ipos[b],
                                  R @ np.diag(m.body_inertia[b]) @ R.T))
            mass, com, inertia = fused_inertia(parts)
            out[head] = {"mass": mass, "com": com, "inertia": inertia}
        return out
