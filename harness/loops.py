"""``harness loops``: kinematic loops closed by equality constraints (seed slide 9).

Two loops, written as tree URDFs cut open at one joint (:mod:`models.synthetic`) and closed by
``φ(q) = p_a(q) - p_b(q) = 0`` (:class:`reference.constraints.LoopClosure`):

- ``four_bar``: a planar four-bar linkage (1 dof), cut at the coupler-rocker pin;
- ``two_arms``: two 3-dof arms on one base holding hands (3 dof), cut at the hands.

Per loop and engine:

- ``qdd`` / ``qdd_rest``: the engine's constrained q̈ at the moving start / at rest, against the
  reference's KKT solution of ``M q̈ + b = τ + Jᵀλ, J q̈ + J̇ q̇ = 0`` (τ = 0, gravity only);
  ``constraint_acc``: how far the engine's q̈ is from the constraint, ``‖J q̈ + J̇ q̇‖∞``;
- ``drift_1s*``: max ``‖φ‖∞`` over one simulated second from the start; ``energy_1s*``: max
  ``|E(t) - E(0)|`` (nothing does work: the exact motion conserves E, slide 13).

How each engine closes the loop and moves in time:

- reference: the KKT solve; RK4 at 1 ms with and without Baumgarte stabilization;
- pinocchio: ``constraintDynamics`` with a ``CONTACT_3D`` RigidConstraintModel between the two link
  frames; Pinocchio has no time stepping of its own, so it gets the reference's RK4, its
  Baumgarte corrector set to the same gains (``Kp = β²``, ``Kd = 2α``);
- mujoco: a ``connect`` equality, a soft constraint by design; ``mj_step`` (Euler, and RK4);
- dart: a ``BallJointConstraint`` in the world's constraint solver; ``World.step``;
- pybullet: ``createConstraint(..., JOINT_POINT2POINT, ...)``; ``stepSimulation``.

DART and PyBullet constrain velocities once per step (impulses), so their q̈ is the one-step
``(v⁺ - v) / dt``. Every state is in the project's convention (CONVENTIONS.md); φ and E of
every trajectory are evaluated by the reference.
"""

from __future__ import annotations

import csv
import json
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import reference as rd
from harness import engines as engine_registry
from models import synthetic
from reference.constraints import LoopClosure, constrained_dynamics, project_configuration, project_velocity
from reference.integrators import System, rk4

DT = 1e-3  # s, every integrator and engine step
STEPS = 1000  # one simulated second
BAUMGARTE = (20.0, 20.0)  # (α, β): φ̈ + 2α φ̇ + β² φ = 0, critically damped, time constant 1/β = 50 ms
SERIES_EVERY = 10  # keep every 10th step of the drift series (the maxima use every step)
ENGINES = ("reference", "pinocchio", "mujoco", "dart", "pybullet")
# MuJoCo's defaults, and the stiffest it allows: solimp's impedance is clamped to mjMAXIMP = 0.9999,
# and solref's time constant to 2 dt ("refsafe"); stiffer direct values, solref = (-1e6, -2e3), make
# mj_step diverge within 50 ms on both loops
MUJOCO_SETTINGS = {
    "mujoco": ((0.02, 1.0), (0.9, 0.95, 0.001, 0.5, 2.0), "MuJoCo's default solref/solimp"),
    "mujoco_stiff": ((2 * DT, 1.0), (0.9999, 0.9999, 0.001, 0.5, 2.0),
                     "solref (2 dt, 1), solimp 0.9999: as stiff as MuJoCo allows"),
}
PYBULLET_ITERATIONS = 10_000  # PGS sweeps a step (PyBullet's default 50 leaves 3e-3 relative in q̈)


@dataclass(frozen=True)
class Loop:
    """A kinematic loop: its tree URDF, the closure, and a start near φ = 0 (projected onto it)."""

    name: str
    urdf: Callable[[], str]
    constraint: LoopClosure
    q_guess: tuple[float, ...]
    v_guess: tuple[float, ...]


LOOPS = (
    Loop("four_bar", synthetic.four_bar_urdf, LoopClosure("coupler_tip", "rocker_tip", axes=(0, 2)),
         (1.0, -0.8, 1.9), (3.0, 0.0, 0.0)),
    Loop("two_arms", synthetic.two_arms_urdf, LoopClosure("left_hand", "right_hand"),
         (-0.6, 0.3, 0.8, 0.6, 0.3, 0.8), (1.5, 0.5, -1.0, -1.5, 0.5, 1.0)),
)


@dataclass
class Case:
    """A loop ready to run: URDF written, the reference model, a start with φ(q0) = 0 and J v0 = 0."""

    loop: Loop
    path: Path
    model: rd.Model
    q0: np.ndarray
    v0: np.ndarray

    @property
    def constraint(self) -> LoopClosure:
        return self.loop.constraint


def prepare(loop: Loop, directory: Path) -> Case:
    """Write the loop's URDF and project its guessed start onto the constraint (slide 9: φ = 0, φ̇ = 0)."""
    path = synthetic.write(loop.urdf(), Path(directory) / f"{loop.name}.urdf")
    model = rd.load_urdf(path)
    q0 = project_configuration(model, loop.constraint, np.array(loop.q_guess))
    return Case(loop, path, model, q0, project_velocity(model, loop.constraint, q0, np.array(loop.v_guess)))


@dataclass
class Measured:
    """One engine (or one engine setting) on one loop: q̈ at the moving start and at rest, and
    trajectories ``{quantity: (Q, V, note)}`` from the moving start, ``STEPS + 1`` states each."""

    engine: str
    qdd: np.ndarray
    qdd_rest: np.ndarray
    trajectories: dict[str, tuple[np.ndarray, np.ndarray, str]]
    note: str


def trajectory(advance, q, v, steps: int):
    """``(Q, V)``: ``steps + 1`` states from ``(q, v)``, each made from the last by ``advance(q, v)``."""
    Q, V = [q], [v]
    for _ in range(steps):
        q, v = advance(q, v)
        Q.append(q)
        V.append(v)
    return np.array(Q), np.array(V)


def rk4_trajectory(accel, q, v, steps: int):
    """``steps`` RK4 steps of DT of ``q̈ = accel(q, v)`` from ``(q, v)`` (fixed base: q is a vector space)."""
    system = System(None, lambda q, v, _: accel(q, v), 0.0)
    return trajectory(lambda q, v: rk4(system, q, v, DT), q, v, steps)


@dataclass
class Stepper:
    """An engine's own time stepping at DT, in the project's convention: set a state, step, read it."""

    reset: Callable[[np.ndarray, np.ndarray], None]
    step: Callable[[], None]
    state: Callable[[], tuple[np.ndarray, np.ndarray]]

    def run(self, q, v, steps: int):
        self.reset(q, v)
        return trajectory(self._advance, q, v, steps)

    def _advance(self, q, v):
        """One engine step from the state the engine holds (the same as ``(q, v)``)."""
        self.step()
        return self.state()

    def step_acceleration(self, q, v):
        """``(v⁺ - v) / dt`` of one step from ``(q, v)``: the acceleration the step applied."""
        _, V = self.run(q, v, 1)
        return (V[1] - V[0]) / DT


# ------------------------------------------------------------------ engines


def _reference(case: Case) -> list[Measured]:
    """The KKT solve of slide 9; RK4 without and with Baumgarte stabilization, as one batch of two."""
    zero = np.zeros(case.model.nv)
    gains = np.array([(0.0, 0.0), BAUMGARTE]).T  # (α, β) per trajectory

    def kkt(q, v, alpha=0.0, beta=0.0):
        return constrained_dynamics(case.model, q, v, zero, case.constraint, alpha, beta)[0]

    Q, V = rk4_trajectory(lambda q, v: kkt(q, v, *gains), np.stack([case.q0] * 2), np.stack([case.v0] * 2),
                          STEPS)
    alpha, beta = BAUMGARTE
    return [Measured("reference", kkt(case.q0, case.v0), kkt(case.q0, zero), {
        "drift_1s": (Q[:, 0], V[:, 0], "RK4, dt = 1 ms, no stabilization"),
        "drift_1s_baumgarte": (Q[:, 1], V[:, 1], f"RK4, dt = 1 ms, Baumgarte α = {alpha:g}, β = {beta:g} /s"),
    }, "KKT solve (slide 9), J̇q̇ from the RNEA forward pass")]


def _pinocchio(case: Case) -> list[Measured]:
    """``constraintDynamics`` with one CONTACT_3D constraint between the two link frames."""
    import pinocchio as pin

    eng = engine_registry.load("pinocchio", case.path)
    pm = eng.pm

    def joint_placement(link):
        frame = pm.frames[pm.getFrameId(link, pin.BODY)]
        return frame.parentJoint, frame.placement

    def dynamics(alpha=0.0, beta=0.0):
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, pm, *joint_placement(case.constraint.link_a),
                                      *joint_placement(case.constraint.link_b), pin.LOCAL_WORLD_ALIGNED)
        gains = cm.m_baumgarte_parameters
        gains.Kp, gains.Kd = beta**2, 2 * alpha
        cm.m_baumgarte_parameters = gains
        models, datas, pd = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData(), pm.createData()
        models.append(cm)
        datas.append(cm.createData())
        pin.initConstraintDynamics(pm, pd, models, datas)
        prox = pin.ProximalSettings(1e-14, 1e-10, 100)  # proximal iterations: a redundant row is fine
        zero = np.zeros(pm.nv)
        return lambda q, v: eng._tau(pin.constraintDynamics(pm, pd, eng._q(q), eng._v(v), zero, models, datas, prox))

    alpha, beta = BAUMGARTE
    plain = dynamics()
    note = "constraintDynamics, CONTACT_3D, LOCAL_WORLD_ALIGNED"
    if len(case.constraint.axes) < 3:
        note += "; it keeps the out-of-plane row (J row = 0), which its proximal solver resolves"
    return [Measured("pinocchio", plain(case.q0, case.v0), plain(case.q0, 0 * case.v0), {
        "drift_1s": (*rk4_trajectory(plain, case.q0, case.v0, STEPS),
                     "no stepper of its own: the reference's RK4 (dt = 1 ms) over its q̈, no stabilization"),
        "drift_1s_baumgarte": (*rk4_trajectory(dynamics(alpha, beta), case.q0, case.v0, STEPS),
                               f"RK4 (dt = 1 ms), its Baumgarte corrector Kp = {beta**2:g}, Kd = {2 * alpha:g}"),
    }, note)]


def _mujoco_engine(case: Case, solref, solimp):
    """The MuJoCo adapter with its aligned model rebuilt: constraints on, dt = DT, and a ``connect``
    equality between the two links' bodies at their origins."""
    import mujoco

    eng = engine_registry.load("mujoco", case.path)
    spec = eng._spec()  # the adapter's aligned spec (constraints disabled there: re-enabled here)
    spec.option.disableflags = int(spec.option.disableflags) & ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    spec.option.timestep = DT
    spec.add_equality(type=mujoco.mjtEq.mjEQ_CONNECT, objtype=mujoco.mjtObj.mjOBJ_BODY, name1=case.constraint.link_a,
                      name2=case.constraint.link_b, data=[0.0] * 12, solref=list(solref), solimp=list(solimp))
    model = spec.compile()
    model.eq_data[0, 3:6] = 0.0  # the compiler puts body 2's anchor where body 1's is at qpos0: its origin instead
    eng.mm, eng.md = model, mujoco.MjData(model)  # same joints and dofs: the adapter's maps still hold
    return eng


def _mujoco_setting(case: Case, name: str, solref, solimp, note: str) -> Measured:
    """One solref/solimp setting: q̈ from ``mj_forward``, a second of ``mj_step`` with Euler and RK4."""
    import mujoco

    eng = _mujoco_engine(case, solref, solimp)
    m, d = eng.mm, eng.md

    def state():
        q = np.zeros(case.model.nq)
        q[eng.q_src] = d.qpos[eng.q_dst]
        return q, eng._from_mj(d.qvel, None)

    stepper = Stepper(eng._set, lambda: mujoco.mj_step(m, d), state)
    trajectories = {}
    for quantity, integrator, label in (("drift_1s", mujoco.mjtIntegrator.mjINT_EULER, "Euler (the default)"),
                                        ("drift_1s_rk4", mujoco.mjtIntegrator.mjINT_RK4, "RK4")):
        m.opt.integrator = integrator
        trajectories[quantity] = (*stepper.run(case.q0, case.v0, STEPS), f"mj_step, {label}, dt = 1 ms")
    zero = np.zeros(case.model.nv)
    return Measured(name, eng.forward_dynamics(case.q0, case.v0, zero), eng.forward_dynamics(case.q0, zero, zero),
                    trajectories, f"connect equality; {note}; q̈ from mj_forward")


def _mujoco(case: Case) -> list[Measured]:
    """A ``connect`` equality at MuJoCo's default softness and as stiff as it allows."""
    return [_mujoco_setting(case, name, *setting) for name, setting in MUJOCO_SETTINGS.items()]


def _stepped(name: str, case: Case, stepper: Stepper, note: str, step_note: str) -> list[Measured]:
    """An engine whose constraint lives in its time step: one-step accelerations, one stepped second."""
    return [Measured(name, stepper.step_acceleration(case.q0, case.v0),
                     stepper.step_acceleration(case.q0, 0 * case.v0),
                     {"drift_1s": (*stepper.run(case.q0, case.v0, STEPS), step_note)}, note)]


def _dart(case: Case) -> list[Measured]:
    """A ``BallJointConstraint`` between the two links in the world's constraint solver."""
    import dartpy as dart

    eng = engine_registry.load("dart", case.path)
    world = dart.simulation.World()
    world.setGravity(case.model.gravity)
    world.setTimeStep(DT)
    world.addSkeleton(eng.sk)
    eng._set(case.q0, case.v0)  # the constraint keeps each body's anchor as it is at creation: at q0
    body_a, body_b = eng.nodes[case.constraint.link_a], eng.nodes[case.constraint.link_b]
    constraint = dart.constraint.BallJointConstraint(body_a, body_b, body_a.getWorldTransform().translation())
    world.getConstraintSolver().addConstraint(constraint)

    def state():
        q, v = np.zeros(case.model.nq), np.zeros(case.model.nv)
        q[eng.q_scalar] = eng.sk.getPositions()[eng.d_scalar]
        v[eng.q_scalar] = eng.sk.getVelocities()[eng.d_scalar]
        return q, v

    note = (f"BallJointConstraint (velocity-level impulses: J v⁺ = 0, no J̇q̇ term; ERP "
            f"{constraint.getErrorReductionParameter():g}, CFM {constraint.getConstraintForceMixing():g}); "
            "q̈ = (v⁺ - v)/dt of one step")
    return _stepped("dart", case, Stepper(eng._set, world.step, state), note, "World.step, dt = 1 ms")


def _pybullet(case: Case) -> list[Measured]:
    """``createConstraint(JOINT_POINT2POINT)`` between the two links of the one multibody."""
    import pybullet as p

    eng = engine_registry.load("pybullet", case.path)
    client, body = eng.client, eng.body
    p.setGravity(*case.model.gravity, physicsClientId=client)
    p.setPhysicsEngineParameter(fixedTimeStep=DT, numSolverIterations=PYBULLET_ITERATIONS, solverResidualThreshold=0.0,
                                physicsClientId=client)
    for link in range(-1, p.getNumJoints(body, physicsClientId=client)):  # PyBullet's default damping: off
        p.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, physicsClientId=client)
    p.setJointMotorControlArray(body, eng.dof_joints, p.VELOCITY_CONTROL, forces=[0.0] * len(eng.dof_joints),
                                physicsClientId=client)  # the default velocity motors: off

    def pivot(link):  # the link origin in the link's centre-of-mass frame, where PyBullet wants it
        k = eng.link_index[link] + 1
        return (-eng.R_lc[k].T @ eng.r_lc[k]).tolist()

    a, b = case.constraint.link_a, case.constraint.link_b
    cid = p.createConstraint(body, eng.link_index[a], body, eng.link_index[b], p.JOINT_POINT2POINT, [0, 0, 0],
                             pivot(a), pivot(b), physicsClientId=client)
    p.changeConstraint(cid, maxForce=1e12, physicsClientId=client)  # the default caps the force at 500 N

    def reset(q, v):
        for joint, qj, uj in zip(eng.dof_joints, eng._joint_q(q), eng.P @ v):
            p.resetJointState(body, joint, qj, uj, physicsClientId=client)

    def state():
        joints = p.getJointStates(body, eng.dof_joints, physicsClientId=client)
        q = np.zeros(case.model.nq)
        q[eng.q_cols] = [s[0] for s in joints]
        return q, eng.P.T @ np.array([s[1] for s in joints])  # fixed base: P is a permutation

    note = (f"JOINT_POINT2POINT (velocity-level impulses, no J̇q̇ term; maxForce raised from 500 N, "
            f"{PYBULLET_ITERATIONS} PGS iterations, damping and motors off); q̈ = (v⁺ - v)/dt of one step")
    try:
        return _stepped("pybullet", case, Stepper(reset, lambda: p.stepSimulation(physicsClientId=client), state),
                        note, "stepSimulation, dt = 1 ms")
    finally:
        eng.close()


RUNNERS = {"reference": _reference, "pinocchio": _pinocchio, "mujoco": _mujoco, "dart": _dart, "pybullet": _pybullet}


# ------------------------------------------------------------------ comparison rows


def _row(case, engine, quantity, value, vs_reference, note):
    return {"model": case.loop.name, "engine": engine, "quantity": quantity,
            "value": None if value is None else float(value),
            "vs_reference": None if vs_reference is None else float(vs_reference), "note": note}


def _relative(x, ref) -> float:
    return float(np.abs(x - ref).max() / np.abs(ref).max())


def _trajectory_rows(case: Case, engine: str, quantity: str, Q, V, note: str):
    """max ‖φ‖∞ and max |E - E0| of one trajectory, and its φ series."""
    phi = np.abs(case.constraint.residual(case.model, Q)).max(axis=-1)
    energy = rd.kinetic_energy(case.model, Q, V) + rd.potential_energy(case.model, Q)
    rows = [_row(case, engine, quantity, phi.max(), None, note),
            _row(case, engine, quantity.replace("drift", "energy"), np.abs(energy - energy[0]).max(), None, note)]
    series = {"t": (np.arange(len(phi)) * DT)[::SERIES_EVERY].tolist(), "phi": phi[::SERIES_EVERY].tolist()}
    return rows, series


def compare(case: Case, ref: Measured, measured: Measured):
    """The rows (q̈ against the reference's, constraint acceleration, drift, energy) and φ series."""
    J = case.constraint.jacobian(case.model, case.q0)
    drift = case.constraint.drift(case.model, case.q0, case.v0)
    e = measured.engine
    rows = [_row(case, e, "qdd", np.abs(measured.qdd).max(), _relative(measured.qdd, ref.qdd), measured.note),
            _row(case, e, "qdd_rest", np.abs(measured.qdd_rest).max(), _relative(measured.qdd_rest, ref.qdd_rest),
                 "at q̇ = 0 (J̇q̇ = 0)"),
            _row(case, e, "constraint_acc", np.abs(J @ measured.qdd + drift).max(), None,
                 "‖J q̈ + J̇ q̇‖∞ at the moving start (m/s²)")]
    series = {}
    for quantity, (Q, V, note) in measured.trajectories.items():
        more, series[f"{e} {quantity}"] = _trajectory_rows(case, e, quantity, Q, V, note)
        rows += more
    return rows, series


def _chosen(engines) -> list[str]:
    """The reference first, then the chosen (default: every known) engines, validated."""
    chosen = list(ENGINES) if engines is None else list(engines)
    unknown = [e for e in chosen if e not in ENGINES]
    if unknown:
        raise ValueError(f"unknown engine {unknown[0]!r}; valid names: {', '.join(ENGINES)}")
    return ["reference"] + [e for e in chosen if e != "reference"]


def _measure(name: str, case: Case, installed: dict) -> tuple[list[Measured], str | None]:
    """``(measurements, None)``, or ``([], why not)`` for an engine that is not installed or fails."""
    if name == "reference":  # everything is compared with it: its failure is the harness's own
        return RUNNERS[name](case), None
    if not installed.get(name):
        return [], "not installed"
    try:
        return RUNNERS[name](case), None
    except Exception as exc:  # an engine's failure is reported, never skipped silently
        return [], f"could not run: {type(exc).__name__}: {' '.join(str(exc).split())}"


def run_loops(engines=None, progress=None) -> dict:
    """Run every loop on the reference and the chosen engines: ``{"rows", "series", "settings",
    "seconds", "start"}``. An engine that is not installed, or fails, gets a ``not_run`` row saying why."""
    chosen, installed = _chosen(engines), engine_registry.available()
    rows, series, seconds, start = [], {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="rbd-loops-") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        for loop in LOOPS:
            case = prepare(loop, Path(tmp))
            start[loop.name] = {"q0": case.q0.tolist(), "v0": case.v0.tolist()}
            series[loop.name] = {}
            for name in chosen:
                if progress:
                    progress(f"loops: {loop.name}: {name}")
                t0 = time.perf_counter()
                measured, why_not = _measure(name, case, installed)
                seconds[f"{loop.name} {name}"] = time.perf_counter() - t0
                if why_not:
                    rows.append(_row(case, name, "not_run", None, None, why_not))
                if name == "reference":
                    ref = measured[0]
                for m in measured:
                    more, s = compare(case, ref, m)
                    rows += more
                    series[loop.name].update(s)
    settings = {"dt": DT, "steps": STEPS, "baumgarte": dict(zip(("alpha", "beta"), BAUMGARTE)),
                "mujoco": {k: {"solref": v[0], "solimp": v[1]} for k, v in MUJOCO_SETTINGS.items()}}
    return {"rows": rows, "series": series, "settings": settings, "seconds": seconds, "start": start}


# ------------------------------------------------------------------ output


def _fmt(x, spec=".2e") -> str:
    return "—" if x is None else format(x, spec)


def table(result: dict) -> str:
    """The rows as a fixed-width text table."""
    lines = [f"{'model':9} {'engine':13} {'quantity':19} {'value':>10} {'vs ref':>9}  note"]
    for r in result["rows"]:
        lines.append(f"{r['model']:9} {r['engine']:13} {r['quantity']:19} {_fmt(r['value']):>10} "
                     f"{_fmt(r['vs_reference']):>9}  {r['note']}")
    return "\n".join(lines)


def summary_markdown(result: dict) -> str:
    """A report section: what was run, and the rows as a markdown table."""
    s = result["settings"]
    head = [
        "## Kinematic loops (seed slide 9)",
        "",
        "A planar four-bar linkage and two 3-D arms holding hands, written as trees and closed by "
        "φ(q) = p_a(q) − p_b(q) = 0. `qdd`/`qdd_rest`: max |q̈| (rad/s²) at the moving start / at rest, "
        "and its relative difference from the reference's KKT solution (M q̈ + b = Jᵀλ with τ = 0, "
        "J q̈ + J̇q̇ = 0); "
        "`constraint_acc`: ‖J q̈ + J̇q̇‖∞ (m/s²); `drift_1s*`: max ‖φ‖∞ (m) over one second; "
        f"`energy_1s*`: max |E − E(0)| (J). Steps of {s['dt'] * 1e3:g} ms; Baumgarte "
        f"α = {s['baumgarte']['alpha']:g}, β = {s['baumgarte']['beta']:g} /s.",
        "",
        "| model | engine | quantity | value | vs reference | note |",
        "|---|---|---|---:|---:|---|",
    ]
    body = [f"| {r['model']} | {r['engine']} | {r['quantity']} | {_fmt(r['value'])} | {_fmt(r['vs_reference'])} | "
            f"{r['note']} |" for r in result["rows"]]
    return "\n".join(head + body) + "\n"


def write(result: dict, out) -> Path:
    """``loops.csv`` (the rows) and ``loops.json`` (everything, with the drift series) in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "loops.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["model", "engine", "quantity", "value", "vs_reference", "note"])
        writer.writeheader()
        writer.writerows(result["rows"])
    (out / "loops.json").write_text(json.dumps(result, indent=1))
    return out


def cmd_loops(args) -> int:
    """Kinematic loops (four-bar, two arms holding hands): constrained q̈ and drift against the reference."""
    chosen = None if not args.engines else [e.strip() for e in args.engines.split(",") if e.strip()]
    try:
        result = run_loops(chosen, progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    except ValueError as exc:
        raise SystemExit(f"harness: {exc}") from None
    print(table(result))
    if args.out:
        print(f"-> {write(result, args.out)}/loops.csv, loops.json")
    return 0


def add_parser(subparsers):
    """Register ``harness loops`` on the CLI's subparsers."""
    p = subparsers.add_parser("loops", help=cmd_loops.__doc__, description=cmd_loops.__doc__)
    p.add_argument("--engines", help=f"comma-separated, from {', '.join(ENGINES)} (default: all; reference always)")
    p.add_argument("--out", help="folder to write loops.csv and loops.json to")
    p.set_defaults(fn=cmd_loops)
    return p
