"""Pinocchio adapter.

Quirks converted here (checked on pin 4.1): joint order is Pinocchio's own depth-first order
(different from the URDF's on HyQ, Talos, branching trees), so coordinates are mapped by joint
name; a continuous joint has nq = 2, (cos θ, sin θ); ``crba`` fills only the upper triangle;
Jacobians and spatial vectors are linear-first. The free flyer already matches the convention
(p, quaternion xyzw; v = [v, ω] in the base frame). ``mimic`` is not applied (the default). Pinocchio has no time stepping: ``simulate`` and
``simulate_closed`` run the project's integrators on ``aba`` / ``constraintDynamics``. A loop
closure is a ``CONTACT_3D`` ``RigidConstraintModel`` between the two link frames, solved with
proximal iterations (a planar loop's redundant out-of-plane row is then harmless), its Baumgarte
corrector ``Kp = β²``, ``Kd = 2α``.
"""

from __future__ import annotations

import os

import numpy as np

from reference import integrators as schemes  # not to be confused with Engine.integrators

from .base import Engine, one_line

import pinocchio as pin  # noqa: E402  (the adapter imports only its own engine)


class PinocchioEngine(Engine):
    name = "pinocchio"
    known_traits: dict[str, str] = {}  # reads the URDF's inertias as written: no expected differences
    integrators = tuple(schemes.INTEGRATORS)
    # the versions this adapter is tested on (harness.envs refuses others; benchmarks/version_matrix.py)
    supported_versions = ">=3.9,<4.2"
    # pin 3.x requires cmeel-urdfdom>=4 (and urdfdom any tinyxml2), but links liburdfdom_*.so.4.0 and
    # libtinyxml2.so.10: the newest of both (urdfdom 6, tinyxml2 11) do not load
    install_constraints = {"<4": ["cmeel-urdfdom>=4,<5", "cmeel-tinyxml2>=10,<11"]}

    @staticmethod
    def version() -> str:
        return pin.__version__

    converts = (
        "Joints mapped by name from Pinocchio's own depth-first order.",
        "A continuous joint's (cos θ, sin θ) pair to one angle.",
        "crba's upper triangle to the full symmetric mass matrix.",
        "Jacobians from linear-first to angular-first rows.",
    )

    def __init__(self, urdf_path, floating_base=False, mode="aligned", robot=None):
        super().__init__(urdf_path, floating_base, mode, robot)
        self._refuse_too_large()
        path = self.prepared_urdf()
        try:
            if floating_base:
                self.pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            else:
                self.pm = pin.buildModelFromUrdf(str(path))
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with the parser's text
            raise self.error(f"cannot load: {one_line(exc)}") from exc
        try:
            self.pd = self.pm.createData()
        except MemoryError as exc:  # its Data grows as nv³ (measured: 0.35 GB at nv = 200, 2.1 GB at 400, 7 GB at 600)
            raise self.error(f"cannot load: Pinocchio's createData() ran out of memory at nv = {self.pm.nv} (its Data "
                             "holds second-order derivative tensors of nv³ entries)") from exc
        self._map_joints()
        self._frames = {link: self.pm.getFrameId(link, pin.BODY) for link in self.link_names}

    def _refuse_too_large(self):
        """Pinocchio's Data holds second-order derivative tensors of nv × nv × nv doubles, allocated by
        ``createData()``: 32 nv³ bytes fits what it was measured to take (2.1 GB resident at nv = 400,
        7.0 GB at 600; 5.5 GB allocated at nv = 5000 before its MemoryError). Refused before loading
        where that exceeds this machine's physical memory (building the model alone took 0.9 GB at nv = 5000)."""
        need, have = 32 * self.model.nv**3, os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        if need > have:
            raise self.error(f"cannot load: Pinocchio's Data at nv = {self.model.nv} would need about "
                             f"{need / 2**30:,.0f} GB (createData allocates nv³ second-order derivative tensors), "
                             f"more than this machine's {have / 2**30:.0f} GB")

    def _map_joints(self):
        self.v_perm = np.zeros(self.nv, dtype=int)  # project column c -> Pinocchio v index
        self.q_map = []  # (project q index, Pinocchio q index, kind)
        for j in self.model.joints:
            jid = 1 if j.type == "floating" else self.pm.getJointId(j.name)
            if jid >= self.pm.njoints:
                raise self.error(f"joint {j.name!r} is missing from Pinocchio's model")
            pj = self.pm.joints[jid]
            self.v_perm[j.v_index:j.v_index + j.nv] = np.arange(pj.idx_v, pj.idx_v + pj.nv)
            kind = "free" if j.type == "floating" else ("cos_sin" if pj.nq == 2 else "scalar")
            self.q_map.append((j.q_index, pj.idx_q, kind))
        if self.pm.nv != self.nv:
            raise self.error(f"Pinocchio has nv = {self.pm.nv}, the URDF {self.nv}")

    # -- conversions at the boundary
    def _q(self, q):
        q = np.asarray(q, float)
        pq = np.zeros(self.pm.nq)
        for qi, pi, kind in self.q_map:
            if kind == "free":
                pq[pi:pi + 3] = q[qi:qi + 3]
                pq[pi + 3:pi + 7] = q[qi + 3:qi + 7] / np.linalg.norm(q[qi + 3:qi + 7])
            elif kind == "cos_sin":
                pq[pi], pq[pi + 1] = np.cos(q[qi]), np.sin(q[qi])
            else:
                pq[pi] = q[qi]
        return pq

    def _v(self, v):
        pv = np.zeros(self.pm.nv)
        pv[self.v_perm] = v
        return pv

    def _tau(self, pt):
        return np.asarray(pt)[self.v_perm]

    # -- quantities
    def mass_matrix(self, q):
        M = pin.crba(self.pm, self.pd, self._q(q))
        M = np.triu(M) + np.triu(M, 1).T
        return M[np.ix_(self.v_perm, self.v_perm)]

    def bias(self, q, v):
        return self._tau(pin.nonLinearEffects(self.pm, self.pd, self._q(q), self._v(v)))

    def gravity(self, q):
        return self._tau(pin.computeGeneralizedGravity(self.pm, self.pd, self._q(q)))

    def inverse_dynamics(self, q, v, a):
        return self._tau(pin.rnea(self.pm, self.pd, self._q(q), self._v(v), self._v(a)))

    def forward_dynamics(self, q, v, tau):
        return self._tau(pin.aba(self.pm, self.pd, self._q(q), self._v(v), self._v(tau)))

    def link_poses(self, q):
        pin.framesForwardKinematics(self.pm, self.pd, self._q(q))
        return {name: self.pd.oMf[self._frame(name)].homogeneous.copy() for name in self.link_names}

    def _frame(self, link):
        fid = self._frames.get(link, self.pm.nframes)
        if fid >= self.pm.nframes:
            raise self.error(f"link {link!r} has no Pinocchio BODY frame")
        return fid

    def jacobian(self, q, link, frame="world"):
        ref = {"world": pin.LOCAL_WORLD_ALIGNED, "local": pin.LOCAL}[frame]
        J = pin.computeFrameJacobian(self.pm, self.pd, self._q(q), self._frame(link), ref)
        return np.vstack([J[3:], J[:3]])[:, self.v_perm]  # linear-first -> angular-first

    def to_engine_state(self, q, v):
        """Pinocchio's own ``(q, v)``: its joint order, (cos θ, sin θ) for a continuous joint."""
        return self._q(q), self._v(v)

    def batch_calls(self, q, v, a, threads: int = 1) -> tuple[dict, dict]:
        """For a benchmark over a batch of states ``q`` (B, nq), ``v``, ``a`` (B, nv) in the project's
        convention, converted once here: ``(per_state, parallel)``. ``per_state[name](i)`` is Pinocchio's
        own call on state i (``crba``, ``rnea``, ``aba`` as ``forward_dynamics``, raw results);
        ``parallel[name]()`` is ``rneaInParallel`` / ``abaInParallel`` over the whole batch on ``threads``
        threads of a ``ModelPool``: the fastest Pinocchio offers from Python."""
        pq, pv = map(np.array, zip(*map(self.to_engine_state, q, v)))
        pa = np.array([self._v(ai) for ai in a])
        pm, pd = self.pm, self.pd
        pool = pin.ModelPool(pm, threads)
        cols = [np.asfortranarray(x.T) for x in (pq, pv, pa)]  # (nq or nv, B): the parallel calls' layout
        per_state = {"crba": lambda i: pin.crba(pm, pd, pq[i]),
                     "rnea": lambda i: pin.rnea(pm, pd, pq[i], pv[i], pa[i]),
                     "forward_dynamics": lambda i: pin.aba(pm, pd, pq[i], pv[i], pa[i])}
        parallel = {"rnea": lambda: pin.rneaInParallel(threads, pool, *cols),
                    "forward_dynamics": lambda: pin.abaInParallel(threads, pool, *cols)}
        return per_state, parallel

    # -- kinematic loops
    closure_options = {"default": "constraintDynamics, CONTACT_3D, LOCAL_WORLD_ALIGNED"}

    def closure_note(self, closure, option=None):
        note = super().closure_note(closure, option)
        if len(closure.axes) < 3:
            note += "; it keeps the out-of-plane row (J row = 0), which its proximal solver resolves"
        return note

    def _closed_dynamics(self, closure, baumgarte):
        """``(q, v, tau) -> q̈`` by ``constraintDynamics`` with one CONTACT_3D RigidConstraintModel between
        the two link frames, its Baumgarte corrector ``Kp = β²``, ``Kd = 2α``; proximal iterations, so a
        redundant row (a planar loop's) is fine."""
        self.check_links(closure.link_a, closure.link_b)
        frames = [self.pm.frames[self._frame(link)] for link in (closure.link_a, closure.link_b)]
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, self.pm, frames[0].parentJoint, frames[0].placement,
                                      frames[1].parentJoint, frames[1].placement, pin.LOCAL_WORLD_ALIGNED)
        alpha, beta = (0.0, 0.0) if baumgarte is None else baumgarte
        gains = cm.m_baumgarte_parameters
        gains.Kp, gains.Kd = beta**2, 2 * alpha
        cm.m_baumgarte_parameters = gains
        models, datas, pd = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData(), self.pm.createData()
        models.append(cm)
        datas.append(cm.createData())
        pin.initConstraintDynamics(self.pm, pd, models, datas)
        prox = pin.ProximalSettings(1e-14, 1e-10, 100)

        def dynamics(q, v, tau):
            return self._tau(pin.constraintDynamics(self.pm, pd, self._q(q), self._v(v), self._v(tau), models, datas,
                                                    prox))

        return dynamics

    def constrained_forward_dynamics(self, q, v, tau, closure, baumgarte=None, option=None, dt=None):
        """``constraintDynamics`` (:meth:`_closed_dynamics`); ``dt`` plays no part (an exact solve)."""
        self._closure_option(option)
        return self._closed_dynamics(closure, baumgarte)(q, v, tau)

    def simulate_closed(self, q0, v0, tau, dt, steps, closure, baumgarte=None, option=None, integrator=None):
        """Pinocchio has no time stepping of its own: the project's integrators over the constrained q̈."""
        self._closure_option(option)
        system = schemes.System(self.model, self._closed_dynamics(closure, baumgarte), np.asarray(tau, float))
        return schemes.simulate(system, q0, v0, dt, steps, self._integrator(integrator))

    def native_calls(self, q, v, a, tau, link=None):
        """Pinocchio's algorithms on its own q, v (converted once): ``crba`` (upper triangle only),
        ``nonLinearEffects``, ``computeGeneralizedGravity``, ``rnea``, ``aba``,
        ``framesForwardKinematics`` then every link's ``oMf``, ``computeFrameJacobian``
        (LOCAL_WORLD_ALIGNED, linear-first)."""
        pm, pd = self.pm, self.pd
        pq, pv, pa, ptau = self._q(q), self._v(v), self._v(a), self._v(tau)
        oMf, frames = pd.oMf, [self._frame(name) for name in self.link_names]
        jacobian_frame = self._frame(self._native_link(link))

        def link_poses():
            pin.framesForwardKinematics(pm, pd, pq)
            return [oMf[f] for f in frames]  # ~1.5 µs a frame: Python's access to Pinocchio's vector

        return {
            "mass_matrix": lambda: pin.crba(pm, pd, pq),
            "bias": lambda: pin.nonLinearEffects(pm, pd, pq, pv),
            "gravity": lambda: pin.computeGeneralizedGravity(pm, pd, pq),
            "inverse_dynamics": lambda: pin.rnea(pm, pd, pq, pv, pa),
            "forward_dynamics": lambda: pin.aba(pm, pd, pq, pv, ptau),
            "link_poses": link_poses,
            "jacobian": lambda: pin.computeFrameJacobian(pm, pd, pq, jacobian_frame, pin.LOCAL_WORLD_ALIGNED),
        }

    def kinetic_energy(self, q, v):
        return float(pin.computeKineticEnergy(self.pm, self.pd, self._q(q), self._v(v)))

    def potential_energy(self, q):
        return float(pin.computePotentialEnergy(self.pm, self.pd, self._q(q)))

    def center_of_mass(self, q):
        return np.array(pin.centerOfMass(self.pm, self.pd, self._q(q)))

    def simulate(self, q0, v0, tau, dt, steps, integrator=None):
        """The project's integrators (:mod:`reference.integrators`) on ``pin.aba``; Störmer–Verlet also
        takes M from ``pin.crba`` and ``∂L/∂q`` from Pinocchio (:meth:`_mechanics`)."""
        system = schemes.System(self.model, self.forward_dynamics, np.asarray(tau, float), self._mechanics)
        return schemes.simulate(system, q0, v0, dt, steps, self._integrator(integrator))

    def _mechanics(self, q):
        """``(M(q), v ↦ ∂L/∂q(q, v))`` from Pinocchio: ``∂T/∂q = Cᵀ v`` on the joints, C from
        ``computeCoriolisMatrix`` (Ṁ = C + Cᵀ), zero on a free base (T does not change when the whole
        robot moves; there, on a group, Ṁ v - c is not ∂T/∂q), minus the gravity vector ∂P/∂q."""
        pq = self._q(q)
        M, gravity = self.mass_matrix(q), self.gravity(q)
        n_base = 6 if self.floating_base else 0

        def gradient(v):
            pv = self._v(v)
            dT = self._tau(pin.computeCoriolisMatrix(self.pm, self.pd, pq, pv).T @ pv)
            dT[:n_base] = 0.0
            return dT - gravity

        return M, gradient

    def body_parameters(self):
        out = {}
        for j in self.model.joints:
            jid = 1 if j.type == "floating" else self.pm.getJointId(j.name)
            inertia = self.pm.inertias[jid]
            out[j.child_link] = {"mass": float(inertia.mass), "com": np.array(inertia.lever),
                                 "inertia": np.array(inertia.inertia)}
        return out
