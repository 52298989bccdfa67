"""Drake adapter (pydrake's ``MultibodyPlant``, continuous time).

Quirks converted here: a URDF link named ``world`` is Drake's world body itself (ur5, ur10, z1,
xarm7), so it is neither welded nor given a free joint; any other fixed-base root link is welded to
the world before ``Finalize``, and a floating root becomes a quaternion free body whose coordinates
are q = [qw, qx, qy, qz, x, y, z] (the base pose in world) and v = [ω, v of the base origin], both
in *world* axes, so v_drake = T(q) v with T = diag(R, R) permuted (R the base orientation),
τ = Tᵀ τ_drake, M = Tᵀ M_drake T and v̇_drake = T a + Ṫ v with Ṫ v = [0; R (ω × v)] (ω, v of the
base in its own frame); coordinates are mapped by joint name (``position_start``/``velocity_start``).
``CalcGravityGeneralizedForces`` is the generalized force *of* gravity, the negative of the
convention's gravity vector, and ``CalcBiasTerm`` is C(q, v) v alone; inverse dynamics takes gravity
(and joint damping, when the plant has any) from ``CalcForceElementsContribution``, and so does the
bias of a plant with damping (inverse dynamics at q̈ = 0: ``M q̈ + b = τ`` holds with the plant's own
forces, as the convention states it); forward
dynamics applies τ on the generalized-force input port and reads v̇ from ``EvalTimeDerivatives``.
Fixed joints become weld joints and every URDF link stays a body of its own (fused back per
reference body for ``body_parameters``). ``CalcPotentialEnergy`` and the centre of mass count the
bodies welded to the world (their constant share is taken out). Jacobians and spatial velocities
are angular-first. Time stepping is Drake's ``Simulator`` with its fixed-step explicit or
semi-explicit Euler integrator; on a free body these integrate the quaternion's four coordinates.

Import behaviour (``as_loaded`` reports it per link in ``notes``): Drake's URDF parser replaces a
rotational inertia it finds physically invalid (triangle inequality broken, rank-deficient tensors)
by a solid sphere of the link's mass at 1000 kg/m³ about the URDF centre of mass, gives a link with
zero mass but non-zero rotational inertia 1 kg (and that sphere), keeps ``<dynamics damping>``,
ignores ``friction``, refuses some ``<mimic>`` tags (a 0-DOF joint mimicking a 1-DOF one, a mimic
of a missing joint: an :class:`EngineError` carrying Drake's message) and turns the others into
coupler constraints, which its continuous-time forward dynamics refuses (again Drake's message).
``aligned`` reads the URDF without damping or mimic, then writes the URDF's inertias, fused per body
(on each body's first link, zero on the links welded to it; read with yourdfpy) into the
plant's context with ``SetSpatialInertiaInBodyFrame`` and an unchecked ``SpatialInertia``: this also
carries a zero-mass link's rotational inertia, which a Drake body cannot hold (its inertia is
mass × unit inertia), over to the body it is welded to.
"""

from __future__ import annotations

import logging
import re

import numpy as np
from lxml import etree

from harness.memory import status_mb
from reference.integrators import record
from reference.spatial import fused_inertia, inertia_parts, motion_transform, spatial_inertia

from .base import GRAVITY, CoordinateMap, Engine, cross3, free_flyer_split, one_line, urdf_rigid_bodies

from pydrake.common.eigen_geometry import Quaternion  # noqa: E402  (the adapter imports only its own engine)
from pydrake.multibody.parsing import Parser  # noqa: E402
from pydrake.multibody.plant import MultibodyPlant  # noqa: E402
from pydrake.multibody.tree import JacobianWrtVariable, MultibodyForces, SpatialInertia, UnitInertia  # noqa: E402
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator  # noqa: E402

# a declared "system Jacobian" cache entry this large is said in Engine.memory
LARGE_BYTES = 256 * 2**20
# Drake's URDF diagnostics: "<file>:<line>: warning: <text>"
DIAGNOSTIC = re.compile(r"^(?P<file>.*?):(?P<line>\d+): (?P<level>warning|error): (?P<text>.*)$", re.S)
DENSITY = 1000.0  # kg/m³, the density of the sphere Drake's parser substitutes for an invalid inertia


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def drake_inertia(mass: float, com, inertia_com) -> SpatialInertia:
    """Drake's spatial inertia about the body origin from (m, c, I about c), without Drake's physical
    validity check (the URDF's values, as they are). Drake stores m, c and the unit inertia
    G = I_origin / m, I_origin = I_c + m (|c|² 1 − c cᵀ); with m = 0 there is no G, so it is zero."""
    com = np.asarray(com, float)
    if mass > 0:
        G = (np.asarray(inertia_com, float) + mass * (com @ com * np.eye(3) - np.outer(com, com))) / mass
    else:
        G = np.zeros((3, 3))
    unit = UnitInertia(G[0, 0], G[1, 1], G[2, 2], G[0, 1], G[0, 2], G[1, 2])
    return SpatialInertia(mass, com, unit, skip_validity_check=True)


class DrakeEngine(Engine):
    name = "drake"
    # the project's name -> Drake's integration scheme (fixed step): the same two first-order schemes
    integrators = ("semi_implicit_euler", "explicit_euler")
    SCHEMES = {"semi_implicit_euler": "semi_explicit_euler", "explicit_euler": "explicit_euler"}
    converts = (
        "Joint coordinates are mapped by name (Drake's position and velocity starts).",
        "A URDF link named 'world' is Drake's world body; any other fixed-base root is welded to the world.",
        "Free body: q [qw, qx, qy, qz, x, y, z] and v [ω, v] in world axes, converted to [p, xyzw] and "
        "[v, ω] in the base frame (τ = Tᵀ τ_drake, M = Tᵀ M T, v̇ = T a + Ṫ v).",
        "Gravity is minus CalcGravityGeneralizedForces; CalcBiasTerm is C v only, so the bias adds gravity.",
        "Inverse dynamics takes gravity from CalcForceElementsContribution.",
        "Aligned mode writes the URDF's inertias into the plant's context, unchecked, fused per body.",
    )
    known_traits = {
        "inertia_replaced": "Drake's parser replaces a rotational inertia it finds physically invalid by a "
                            "solid sphere of the link's mass at 1000 kg/m³ about the URDF centre of mass "
                            "(as loaded)",
        "mass": "Drake's parser gives a link with zero mass but non-zero rotational inertia 1 kg (as loaded)",
        "damping": "Drake keeps the URDF's joint damping in the bias, inverse and forward dynamics (as loaded)",
    }

    @staticmethod
    def version() -> str:
        from importlib.metadata import version

        return version("drake")  # pydrake has no __version__

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        self._damped = False  # the plant has joint damping (as loaded, read below)
        path = self.prepared_urdf()
        self.plant = plant = MultibodyPlant(time_step=0.0)
        messages = self._parse(path)
        root = self.model.root_link
        if root == "world":
            if floating_base:
                raise self.error("the root link is named 'world', which Drake makes its world body: "
                                 "it cannot float")
        elif not floating_base:
            plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(root))
        plant.mutable_gravity_field().set_gravity_vector(GRAVITY)
        before = status_mb("VmRSS")
        plant.Finalize()
        self.context = plant.CreateDefaultContext()
        self._say_system_jacobian(before)
        self._map_joints()
        self.bodies = {link: self._body(link) for link in self.link_names}
        self._force_port = plant.get_applied_generalized_force_input_port()
        self._forces = MultibodyForces(plant)
        if mode == "aligned":
            self._put_back_inertias()
        else:
            self._note_as_loaded(path, messages)
        self._welded = self._welded_to_world()

    def _say_system_jacobian(self, before: float | None) -> None:
        """``memory``, where Drake's "system Jacobian" is large: ``MultibodyTreeSystem`` declares that cache
        entry in ``Finalize`` whatever is asked (``multibody/tree/multibody_tree_system.cc``, Drake 1.51.1
        and its master of August 2026 alike; no option of the plant leaves it out), one 6·bodies × nv
        block per tree of the forest, allocated and zeroed: the plant keeps it as the entry's model value
        and every context gets its own copy. On the 5000-link chain that is 6 × 5000 × 5000 doubles,
        1144 MB twice (Finalize's peak 2413 MB, with its copy being made; 2446 MB after the context,
        measured), of a worker's 2905 MB. Said with what Finalize and the context took of this process
        (its resident memory before and after, Linux), where the entry is over :data:`LARGE_BYTES`."""
        bodies, nv = self.plant.num_bodies() - 1, self.plant.num_velocities()  # not the world; at most one tree
        if 6 * bodies * nv * 8 <= LARGE_BYTES:
            return
        after = status_mb("VmRSS")
        took = "" if before is None or after is None else f"; Finalize and the context took {after - before:.0f} MB here"
        self.memory = (f"Drake's MultibodyPlant declares a 'system Jacobian' cache entry of up to 6 × {bodies} × {nv} "
                       f"doubles ({6 * bodies * nv * 8 / 2**20:.0f} MB) whatever is asked, held by the plant and "
                       f"again by its context (no option leaves it out){took}")

    def _parse(self, path) -> list[str]:
        """Parse ``path`` into the plant; Drake's diagnostics are collected (not printed) and returned.
        A refusal becomes an EngineError with Drake's own message."""
        logger, handler = logging.getLogger("drake"), _Collect()
        logger.addHandler(handler)
        propagate, logger.propagate = logger.propagate, False
        try:
            Parser(self.plant).AddModels(str(path))
        except Exception as exc:  # Drake raises RuntimeError with "<file>:<line>: error: <why>"
            reason = one_line(str(exc).replace(str(path), self.urdf_path))  # the user's file, not our copy
            raise self.error(f"cannot load: {reason}") from exc
        finally:
            logger.removeHandler(handler)
            logger.propagate = propagate
        return handler.messages

    def _body(self, link):
        if link == "world" == self.model.root_link:
            return self.plant.world_body()
        if not self.plant.HasBodyNamed(link):
            raise self.error(f"link {link!r} has no Drake body")
        return self.plant.GetBodyByName(link)

    def _map_joints(self):
        plant = self.plant
        index = np.empty(self.nv, dtype=int)  # project v index -> Drake v index (v_drake = T v)
        self.q_scalar, self.qd_scalar = [], []  # project q index, Drake q index of one-coordinate joints
        self.free = None  # (project q index, project v index, Drake q index, Drake v index) of the free body
        for j in self.model.joints:
            if j.type == "floating":
                body = plant.GetBodyByName(self.model.root_link)
                if not body.is_floating_base_body():
                    raise self.error(f"root link {body.name()!r} is not a free body in Drake's plant")
                self.free = (j.q_index, j.v_index, body.floating_positions_start(),
                             body.floating_velocities_start_in_v())
                index[j.v_index:j.v_index + 6] = np.arange(6) + self.free[3]
                continue
            if not plant.HasJointNamed(j.name):
                raise self.error(f"joint {j.name!r} is missing from Drake's plant")
            joint = plant.GetJointByName(j.name)
            if joint.num_velocities() != 1:
                raise self.error(f"joint {j.name!r} has {joint.num_velocities()} velocities in Drake's plant")
            self.q_scalar.append(j.q_index)
            self.qd_scalar.append(joint.position_start())
            index[j.v_index] = joint.velocity_start()
        if (plant.num_positions(), plant.num_velocities()) != (self.nq, self.nv):
            raise self.error(f"Drake has nq = {plant.num_positions()}, nv = {plant.num_velocities()}; "
                             f"the URDF {self.nq}, {self.nv}")
        # the free body's block (ω and v in world axes from the base frame's) is set per state
        self.T_const = CoordinateMap(index, self.nv, None if self.free is None else self.free[1::2])

    def _put_back_inertias(self):
        """The URDF's inertias (:func:`~harness.engines.base.urdf_rigid_bodies`), fused per body with
        :func:`~reference.spatial.fused_inertia` about each body's first link, into the context; zero on
        the other links of a body (their share is in the first's) and on links welded to the world."""
        groups: dict[str, list] = {}
        for head, T_head_link, inertial in urdf_rigid_bodies(self.prepared_urdf(), self.model.root_link).values():
            if head != self.model.root_link or self.floating_base:  # else welded to the world
                groups.setdefault(head, []).append((T_head_link, *inertial))
        fused = {head: fused_inertia(parts) for head, parts in groups.items()}
        zero = (0.0, np.zeros(3), np.zeros((3, 3)))
        lost = [name for name, (m, _, I) in fused.items() if m <= 0 and np.any(I)]
        if lost:  # a Drake body's rotational inertia is m G: none without mass
            self.notes.append(f"{len(lost)} body(ies) with zero mass but a rotational inertia, which a Drake body "
                              f"cannot hold (inertia dropped): {', '.join(lost)}")
        for link, body in self.bodies.items():
            if body.index() != self.plant.world_body().index():
                body.SetSpatialInertiaInBodyFrame(self.context, drake_inertia(*fused.get(link, zero)))

    # -- import behaviour, named
    def _note_as_loaded(self, path, messages):
        """Per link, what Drake's parser did to the URDF's dynamics, from its diagnostics and the plant."""
        tree = etree.parse(str(path))
        link_at = {}  # source line -> link name, for every line inside a <link>
        for link in tree.getroot().iter("link"):
            for el in link.iter():
                link_at[el.sourceline] = link.get("name")
        other: dict[str, int] = {}  # diagnostics about no link: text -> how often
        for message in messages:
            m = DIAGNOSTIC.match(message)
            text = re.sub(r"Failure at \S+ in ", "", " ".join((m["text"] if m else message).split()))
            link = link_at.get(int(m["line"])) if m else None
            if link is not None and self.plant.HasBodyNamed(link):
                self.notes.append(f"link {link!r}: {self._imported(link, text)}")
            elif "friction" not in text:  # friction: counted below
                other[text] = other.get(text, 0) + 1
        self.notes += [f"Drake ({n}×): {text}" if n > 1 else f"Drake: {text}" for text, n in other.items()]
        if self.plant.num_constraints():
            self.notes.append(f"Drake turns <mimic> into {self.plant.num_constraints()} coupler constraint(s), "
                              "which its continuous-time forward dynamics refuses")
        friction = sum("friction" in message for message in messages)
        if friction:
            self.notes.append(f"{friction} joint(s) have URDF friction, which Drake ignores")
        damped = [j.name for j in self.model.joints if j.type != "floating"
                  and self.plant.GetJointByName(j.name).default_damping()]
        self._damped = bool(damped)
        if damped:
            self.notes.append(f"{len(damped)} joint(s) keep the URDF's damping (the bias, inverse and forward "
                              f"dynamics include it): {', '.join(damped)}")

    def _imported(self, link, text):
        """What Drake made of a link it warned about (``text``, its words): its imported mass, com and
        rotational inertia, and whether that is the solid sphere I = 2/5 m r², r = (3m / (4π ρ))^(1/3)."""
        body = self.plant.GetBodyByName(link)
        M = body.CalcSpatialInertiaInBodyFrame(self.context)
        m, c = M.get_mass(), M.get_com()
        I = M.Shift(c).CalcRotationalInertia().CopyToFullMatrix3()
        what = "found its rotational inertia invalid" if "inertia matrix" in text else \
            "could not use its rotational inertia without mass"
        values = f"mass {m:.6g} kg, com {np.array2string(c, precision=6)}, I about the com "
        r = np.cbrt(3 * m / (4 * np.pi * DENSITY))
        if np.allclose(I, 0.4 * m * r * r * np.eye(3), rtol=1e-9, atol=0):
            values += f"{I[0, 0]:.6g} · 1: a solid sphere of radius {r:.4g} m at {DENSITY:g} kg/m³"
        else:
            values += np.array2string(I, precision=6)
        return f"Drake {what} ({text}) and replaced it; imported: {values}"

    # -- conversions at the boundary
    def _set(self, q, v=None):
        """Write the state into the context; returns ``(T, Ṫ v)`` with v_drake = T(q) v."""
        q = np.asarray(q, float)
        v = np.zeros(self.nv) if v is None else np.asarray(v, float)
        qd, T, dTv = np.empty(self.nq), self.T_const, None
        qd[self.qd_scalar] = q[self.q_scalar]
        if self.free is not None:
            i, c, k, kv = self.free
            p, (x, y, z, w), v_base, omega = free_flyer_split(q[i:i + 7], v[c:c + 6])
            qd[k:k + 4], qd[k + 4:k + 7] = (w, x, y, z), p
            R = Quaternion(w, x, y, z).rotation()
            T = self._velocity_map(R)
            dTv = np.zeros(self.nv)
            # d/dt (R v_base) = R v̇_base + R (ω × v_base); d/dt (R ω) = R ω̇ as ω × ω = 0
            dTv[kv + 3:kv + 6] = R @ cross3(omega, v_base)
        self.plant.SetPositions(self.context, qd)
        self.plant.SetVelocities(self.context, T.velocity(v))
        return T, dTv

    def _velocity_map(self, R):
        block = np.zeros((6, 6))
        block[:3, 3:] = R  # ω_world = R ω_base
        block[3:, :3] = R  # v_world = R v_base
        return self.T_const.with_block(block)

    def _vdot(self, T, dTv, a):
        vdot = T.velocity(np.asarray(a, float))
        return vdot if dTv is None else vdot + dTv

    def _state(self):
        """The convention's ``(q, v)`` of the context's state (the inverse of :meth:`_set`); the free
        body's quaternion, integrated by Drake as four coordinates, is read back normalized."""
        qd, vd = self.plant.GetPositions(self.context), self.plant.GetVelocities(self.context)
        q = np.empty(self.nq)
        q[self.q_scalar] = qd[self.qd_scalar]
        T = self.T_const
        if self.free is not None:
            i, _, k, _ = self.free
            w, x, y, z = qd[k:k + 4] / np.linalg.norm(qd[k:k + 4])
            q[i:i + 3], q[i + 3:i + 7] = qd[k + 4:k + 7], (x, y, z, w)
            T = self._velocity_map(Quaternion(w, x, y, z).rotation())
        return q, T.force(vd)

    # -- time stepping
    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """Drake's ``Simulator`` on the plant, its integrator ``semi_explicit_euler`` (v, then q from the
        new v: semi-implicit Euler) or ``explicit_euler``, fixed step ``dt``, advanced one step at a time;
        τ goes on the applied generalized force port before each step, through the current base
        orientation (constant in the base frame, as the convention's τ is)."""
        scheme = self.SCHEMES[self._integrator(integrator)]
        self._set(q0, v0)
        self.context.SetTime(0.0)
        simulator = Simulator(self.plant, self.context)
        ResetIntegratorFromFlags(simulator, scheme, dt).set_fixed_step_mode(True)
        simulator.Initialize()
        tau = np.asarray(tau, float)

        def advance(*_):  # the state lives in the context
            T = self.T_const if self.free is None else self._velocity_map(self._base_rotation())
            self._force_port.FixValue(self.context, T.velocity(tau))
            simulator.AdvanceTo(self.context.get_time() + dt)
            return self._state()

        return record(q0, v0, steps, advance)

    def _base_rotation(self):
        return self.plant.EvalBodyPoseInWorld(self.context, self.bodies[self.model.root_link]).rotation().matrix()

    # -- quantities
    def mass_matrix(self, q):
        T, _ = self._set(q)
        return T.congruence(self.plant.CalcMassMatrix(self.context))

    def bias(self, q, v):
        """Tᵀ (C v − τ_gravity + M Ṫ v): Drake's C v and force of gravity; M Ṫ v where T moves with a free
        base. A plant with joint damping: inverse dynamics at q̈ = 0 (its force elements: gravity and
        the damping)."""
        if self._damped:
            return self.inverse_dynamics(q, v, np.zeros(self.model.nv))
        T, dTv = self._set(q, v)
        b = self.plant.CalcBiasTerm(self.context) - self.plant.CalcGravityGeneralizedForces(self.context)
        if dTv is not None:
            b = b + self.plant.CalcMassMatrix(self.context) @ dTv
        return T.force(b)

    def gravity(self, q):
        T, _ = self._set(q)
        return -T.force(self.plant.CalcGravityGeneralizedForces(self.context))

    def inverse_dynamics(self, q, v, a):
        T, dTv = self._set(q, v)
        self.plant.CalcForceElementsContribution(self.context, self._forces)
        return T.force(self.plant.CalcInverseDynamics(self.context, self._vdot(T, dTv, a), self._forces))

    def forward_dynamics(self, q, v, tau):
        T, dTv = self._set(q, v)
        self._force_port.FixValue(self.context, T.velocity(np.asarray(tau, float)))
        try:
            vdot = self.plant.EvalTimeDerivatives(self.context).get_generalized_velocity().CopyToVector()
        except RuntimeError as exc:  # e.g. a <mimic> coupler constraint, which continuous time refuses
            if self.plant.num_constraints():  # Drake computes no forward dynamics for this plant: not a failure
                raise self.unsupported(f"forward dynamics with {self.plant.num_constraints()} coupler "
                                       f"constraint(s) (from <mimic>; Drake: {one_line(exc)})") from exc
            raise self.error(f"forward dynamics: {one_line(exc)}") from exc
        return T.force(vdot if dTv is None else vdot - dTv)  # T orthogonal: T⁻¹ = Tᵀ

    def link_poses(self, q):
        self._set(q)
        return {name: self.plant.EvalBodyPoseInWorld(self.context, body).GetAsMatrix4()
                for name, body in self.bodies.items()}

    def jacobian(self, q, link, frame="world"):
        T, _ = self._set(q)
        body = self.bodies.get(link) or self._body(link)
        expressed = {"world": self.plant.world_frame(), "local": body.body_frame()}[frame]
        J = self.plant.CalcJacobianSpatialVelocity(self.context, JacobianWrtVariable.kV, body.body_frame(),
                                                   np.zeros(3), self.plant.world_frame(), expressed)
        return T.columns(J)

    def kinetic_energy(self, q, v):
        self._set(q, v)
        return float(self.plant.CalcKineticEnergy(self.context))

    def potential_energy(self, q):
        """Drake's P less the constant share of the bodies welded to the world (the convention leaves them out)."""
        self._set(q)
        return float(self.plant.CalcPotentialEnergy(self.context)) - self._welded[2]

    def center_of_mass(self, q):
        """Drake's centre of mass of all bodies, with the bodies welded to the world taken out."""
        self._set(q)
        m_welded, first_moment, _ = self._welded
        m = self.plant.CalcTotalMass(self.context)
        return (m * self.plant.CalcCenterOfMassPositionInWorld(self.context) - first_moment) / (m - m_welded)

    def _welded_to_world(self):
        """``(mass, Σ m c, P)`` of the bodies welded to the world, from Drake's own parameters and poses."""
        m, first, P = 0.0, np.zeros(3), 0.0
        for link, (b, _) in self.model.links.items():
            body = self.bodies[link]
            if b >= 0 or body.index() == self.plant.world_body().index():
                continue
            mass = body.CalcSpatialInertiaInBodyFrame(self.context).get_mass()
            X = self.plant.EvalBodyPoseInWorld(self.context, body)
            c = X.multiply(body.CalcCenterOfMassInBodyFrame(self.context))
            m, first, P = m + mass, first + mass * c, P - mass * GRAVITY @ c
        return m, first, P

    def native_calls(self, q, v, a, tau, link=None):
        """Drake's plant calls on its own q, v (written into the context by each closure, which marks
        Drake's caches stale): ``CalcMassMatrix``, ``CalcBiasTerm`` + ``CalcGravityGeneralizedForces``
        (C v and the force of gravity, the two calls the bias takes), ``CalcGravityGeneralizedForces``,
        ``CalcForceElementsContribution`` + ``CalcInverseDynamics``, the applied generalized force
        port's ``FixValue`` + ``EvalTimeDerivatives``, every link's ``EvalBodyPoseInWorld``,
        ``CalcJacobianSpatialVelocity`` (world frame, angular-first; no key for the world body)."""
        plant, ctx, forces, port = self.plant, self.context, self._forces, self._force_port
        T, dTv = self._set(q, v)
        qd, vd = plant.GetPositions(ctx), plant.GetVelocities(ctx)
        vdot, tau_d = self._vdot(T, dTv, a), T.velocity(np.asarray(tau, float))
        bodies, world = list(self.bodies.values()), plant.world_frame()
        body = self.bodies.get(self._native_link(link)) or self._body(self._native_link(link))

        def at(moving):
            plant.SetPositions(ctx, qd)
            if moving:
                plant.SetVelocities(ctx, vd)

        def mass_matrix():
            at(False)
            return plant.CalcMassMatrix(ctx)

        def bias():
            at(True)
            return plant.CalcBiasTerm(ctx), plant.CalcGravityGeneralizedForces(ctx)

        def gravity():
            at(False)
            return plant.CalcGravityGeneralizedForces(ctx)

        def inverse_dynamics():
            at(True)
            plant.CalcForceElementsContribution(ctx, forces)
            return plant.CalcInverseDynamics(ctx, vdot, forces)

        def forward_dynamics():
            at(True)
            port.FixValue(ctx, tau_d)
            return plant.EvalTimeDerivatives(ctx)

        def link_poses():
            at(False)
            return [plant.EvalBodyPoseInWorld(ctx, b) for b in bodies]

        def jacobian():
            at(False)
            return plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, body.body_frame(), np.zeros(3),
                                                     world, world)

        calls = {"mass_matrix": mass_matrix, "bias": bias, "gravity": gravity, "inverse_dynamics": inverse_dynamics,
                 "link_poses": link_poses}
        if not plant.num_constraints():  # continuous time evaluates no constraints (as-loaded mimic couplers)
            calls["forward_dynamics"] = forward_dynamics
        return calls if body.index() == plant.world_body().index() else calls | {"jacobian": jacobian}

    def body_parameters(self):
        """Per reference body, the Drake bodies of its links fused (as imported, or as put back):
        Σ Xᵀ I X of each link's spatial inertia moved to the body origin, split into m, c, I_c."""
        total = {name: np.zeros((6, 6)) for name in self.model.body_names}
        names = self.model.body_names
        for link, (b, T_body_link) in self.model.links.items():
            if b < 0:
                continue
            M = self.bodies[link].CalcSpatialInertiaInBodyFrame(self.context)
            m, c = M.get_mass(), M.get_com()
            I_c = M.Shift(c).CalcRotationalInertia().CopyToFullMatrix3() if m > 0 else np.zeros((3, 3))
            X = motion_transform(T_body_link[:3, :3], T_body_link[:3, 3])
            total[names[b]] += X.T @ spatial_inertia(m, c, I_c) @ X
        out = {}
        for name, I in total.items():
            m, c, I_c = inertia_parts(I)
            out[name] = {"mass": float(m), "com": c, "inertia": I_c}
        return out
