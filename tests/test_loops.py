"""Kinematic loops closed by equality constraints (seed slide 9): the reference's KKT dynamics on
the four-bar linkage and the two arms holding hands, then each engine's constraint against it."""

from __future__ import annotations

import ast
import importlib.util
import inspect
import json
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import reference as rd
from harness import engines, loops
from harness.cli import main
from models import synthetic
from reference.constraints import constrained_dynamics, project_configuration, project_velocity


@pytest.fixture(scope="module", params=[loop.name for loop in loops.LOOPS])
def case(request, tmp_path_factory):
    loop = next(loop for loop in loops.LOOPS if loop.name == request.param)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        return loops.prepare(loop, tmp_path_factory.mktemp(loop.name))


def consistent_states(case, n=5, seed=0):
    """Random states on the constraint manifold: φ(q) = 0, J v = 0 (near the start, same branch)."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = project_configuration(case.model, case.constraint, case.q0 + rng.normal(scale=0.2, size=case.model.nq))
        yield q, project_velocity(case.model, case.constraint, q, 3 * rng.normal(size=case.model.nv))


def needs(package):
    return pytest.mark.skipif(importlib.util.find_spec(package) is None, reason=f"{package} is not installed")


# ------------------------------------------------------------------ the reference


def test_start_is_consistent(case):
    assert np.abs(case.constraint.residual(case.model, case.q0)).max() < 1e-14
    assert np.abs(case.constraint.jacobian(case.model, case.q0) @ case.v0).max() < 1e-14
    assert np.abs(case.v0).max() > 0.2  # and it moves


def test_drift_term_is_the_time_derivative_of_the_jacobian(case, rng):
    """J̇q̇ from the RNEA forward pass = (J(q + h q̇) - J(q - h q̇)) q̇ / 2h; the central difference
    is good to O(h²) + rounding/h ≈ 1e-10 here."""
    m, c, h = case.model, case.constraint, 1e-6
    for _ in range(5):
        q, v = rd.random_configuration(m, rng), rng.normal(size=m.nv)
        numeric = (c.jacobian(m, q + h * v) - c.jacobian(m, q - h * v)) @ v / (2 * h)
        assert np.abs(c.drift(m, q, v) - numeric).max() <= 1e-8 * max(1.0, np.abs(numeric).max())


def test_four_bar_constraint_against_its_closed_form(rng, tmp_path):
    """The four-bar in the x-z plane, joints about -y (a bar at angle θ points along (cos θ, sin θ)):
    φ = crank·e(θ₁) + coupler·e(θ₁+θ₂) - (ground, 0) - rocker·e(θ₃), its Jacobian, and
    J̇q̇ = -crank θ̇₁² e(θ₁) - coupler (θ̇₁+θ̇₂)² e(θ₁+θ₂) + rocker θ̇₃² e(θ₃), written out by hand,
    against the reference's (link poses, Jacobians, bias accelerations)."""
    bars = {k: p.default for k, p in inspect.signature(synthetic.four_bar_urdf).parameters.items() if k != "masses"}
    loop = next(loop for loop in loops.LOOPS if loop.name == "four_bar")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        case = loops.prepare(loop, tmp_path)
    m, c = case.model, case.constraint
    assert m.joint_names == ["crank_joint", "coupler_joint", "rocker_joint"] and c.axes == (0, 2)
    crank, coupler, rocker, ground = (bars[k] for k in ("crank", "coupler", "rocker", "ground"))

    def e(t):
        return np.array([np.cos(t), np.sin(t)])

    def n(t):  # d e / dθ
        return np.array([-np.sin(t), np.cos(t)])

    for _ in range(5):
        (t1, t2, t3), (w1, w2, w3) = rng.uniform(-np.pi, np.pi, 3), rng.normal(size=3)
        phi = crank * e(t1) + coupler * e(t1 + t2) - np.array([ground, 0.0]) - rocker * e(t3)
        J = np.column_stack([crank * n(t1) + coupler * n(t1 + t2), coupler * n(t1 + t2), -rocker * n(t3)])
        drift = -crank * w1**2 * e(t1) - coupler * (w1 + w2) ** 2 * e(t1 + t2) + rocker * w3**2 * e(t3)
        q, v = np.array([t1, t2, t3]), np.array([w1, w2, w3])
        np.testing.assert_allclose(c.residual(m, q), phi, atol=1e-14)
        np.testing.assert_allclose(c.jacobian(m, q), J, atol=1e-14)
        np.testing.assert_allclose(c.drift(m, q, v), drift, atol=1e-13)


def allowed_motion(case, q, rng, h=1e-6):
    """A random u with φ(q + h u) = φ(q) to first order, from central differences of φ itself (not
    from the constraint's analytic Jacobian)."""
    m, c = case.model, case.constraint
    J = np.stack([(c.residual(m, q + h * e) - c.residual(m, q - h * e)) / (2 * h) for e in np.eye(m.nv)], axis=-1)
    u = rng.normal(size=m.nv)
    return u - np.linalg.lstsq(J, J @ u, rcond=None)[0]


def test_kkt_acceleration_keeps_the_loop_closed_to_second_order(case):
    """Slide 9's J q̈ + J̇ q̇ = 0 means φ̈ = 0: along q(t) = q + t v + t²/2 q̈ the second central
    difference of φ (link positions only: no J, no J̇q̇) vanishes to O(h²) + rounding/h²: measured
    2.7e-8 of max |q̈| (a dropped J̇q̇ would leave O(|q̇|² L) ≈ 1); 1e-6 leaves 37×."""
    m, c, h = case.model, case.constraint, 1e-4
    for q, v in consistent_states(case):
        qdd, _ = constrained_dynamics(m, q, v, np.random.default_rng(1).normal(size=m.nv), c)

        def phi(t):
            return c.residual(m, q + t * v + t * t / 2 * qdd)

        phi_dd = (phi(h) - 2 * phi(0.0) + phi(-h)) / h**2
        assert np.abs(phi_dd).max() <= 1e-6 * max(1.0, np.abs(qdd).max())


def test_constraint_force_does_no_work_on_allowed_motions(case):
    """The force the KKT q̈ needs beyond τ, ``rnea(q, v, q̈) - τ`` (inverse dynamics: not the KKT's M
    and b), is a constraint force: it does no work on any motion the loop allows (slide 5), the
    allowed motions taken from differences of φ. Measured 1.7e-10 relative (the differences' error);
    1e-8 leaves 57×."""
    m, c = case.model, case.constraint
    rng = np.random.default_rng(2)
    for q, v in consistent_states(case):
        tau = rng.normal(size=m.nv)
        qdd, _ = constrained_dynamics(m, q, v, tau, c)
        force = rd.rnea(m, q, v, qdd) - tau
        for _ in range(2):
            u = allowed_motion(case, q, rng)
            assert abs(u @ force) <= 1e-8 * np.linalg.norm(u) * np.linalg.norm(force)


def test_energy_is_conserved_without_stabilization(case):
    """τ = 0 and a workless constraint force: E = K + P is constant (slide 13). RK4's error at
    dt = 1 ms over 0.2 s is 2e-12 J (four-bar, K ≤ 0.03 J) and 6e-9 J (two arms, K ≤ 4 J):
    1e-8 of the kinetic energy scale leaves ≥ 7× margin."""
    m, zero = case.model, np.zeros(case.model.nv)
    Q, V = engines.load("reference", case.path).simulate_closed(case.q0, case.v0, zero, loops.DT, 200,
                                                                case.constraint, integrator="rk4")
    K = rd.kinetic_energy(m, Q, V)
    E = K + rd.potential_energy(m, Q)
    assert np.abs(E - E[0]).max() <= 1e-8 * K.max()


def test_baumgarte_stabilization_pulls_the_state_back_onto_the_constraint(case):
    """Started 1e-3 off φ = 0: without stabilization φ̈ = 0 keeps the error; with it,
    φ̈ + 2α φ̇ + β² φ = 0 (α = β = 20 /s) decays it to e^{-6}·7 ≈ 1.7 % after 0.3 s."""
    m, zero, ref = case.model, np.zeros(case.model.nv), engines.load("reference", case.path)
    plain, stabilized = (
        np.abs(case.constraint.residual(m, ref.simulate_closed(case.q0 + 1e-3, case.v0, zero, loops.DT, 300,
                                                               case.constraint, gains, integrator="rk4")[0][-1])).max()
        for gains in (None, loops.BAUMGARTE))
    start = np.abs(case.constraint.residual(m, case.q0 + 1e-3)).max()
    assert plain >= 0.5 * start
    assert stabilized <= 0.03 * plain


# ------------------------------------------------------------------ the engines


def reference_qdd(case):
    """The reference's KKT q̈ at the moving start and at rest."""
    zero = np.zeros(case.model.nv)
    return [constrained_dynamics(case.model, case.q0, v, zero, case.constraint)[0] for v in (case.v0, zero)]


def relative(x, ref):
    return np.abs(x - ref).max() / np.abs(ref).max()


@needs("pinocchio")
def test_pinocchio_constraint_dynamics_agrees(case):
    """Both solve the same KKT system in double precision: ~1e-15 relative measured."""
    qdd, qdd_rest = reference_qdd(case)
    (pin,) = loops.measure(engines.load("pinocchio", case.path), case)
    assert relative(pin.qdd, qdd) <= 1e-9
    assert relative(pin.qdd_rest, qdd_rest) <= 1e-9


@needs("mujoco")
def test_mujoco_soft_constraint_error_is_bounded(case):
    """MuJoCo's constraints are soft: q̈ solves a regularized problem, R = (1 - d)/d · diag(A) with
    the impedance d ≤ 0.9999. Measured, as stiff as MuJoCo allows: 1.2e-3 relative (four-bar: one
    dof left of three, so the constraint force dominates) and 5e-5 (two arms); with its default
    solref/solimp 0.89 and 0.035. Over one second of mj_step (Euler) the loop opens by 1.0e-4 and
    1.5e-4 m. The bounds leave ~2.5× margin and also assert that the softness is there."""
    qdd, qdd_rest = reference_qdd(case)
    measured = {m.engine: m for m in loops.measure(engines.load("mujoco", case.path), case)}
    stiff, default = measured["mujoco_stiff"], measured["mujoco"]
    assert 1e-6 <= relative(stiff.qdd, qdd) <= 3e-3
    assert 1e-6 <= relative(stiff.qdd_rest, qdd_rest) <= 3e-3
    assert relative(default.qdd, qdd) >= 10 * relative(stiff.qdd, qdd)
    Q, _, _ = stiff.trajectories["drift_1s"]
    assert np.abs(case.constraint.residual(case.model, Q)).max() <= 4e-4


@pytest.mark.parametrize("engine", ["dart", "pybullet"])
def test_velocity_level_constraints_miss_the_drift_term(case, engine):
    """DART and PyBullet impose J v⁺ = 0 with an impulse each step: at rest their one-step q̈ is the
    KKT one (DART to its CFM, 5e-9; PyBullet to its PGS iterations, 1e-11 measured), moving it has
    J q̈ = 0 instead of -J̇q̇."""
    pytest.importorskip({"dart": "dartpy", "pybullet": "pybullet"}[engine])
    _, qdd_rest = reference_qdd(case)
    eng = engines.load(engine, case.path)
    try:
        (measured,) = loops.measure(eng, case)
    finally:
        eng.close()
    J = case.constraint.jacobian(case.model, case.q0)
    assert relative(measured.qdd_rest, qdd_rest) <= 1e-7
    assert np.abs(J @ measured.qdd).max() <= 1e-6 * np.abs(measured.qdd).max()


# ------------------------------------------------------------------ the command


def test_loops_command_writes_its_rows(tmp_path, monkeypatch, capsys):
    """``harness loops`` end to end on a short run; an engine that is not installed gets a row saying so."""
    monkeypatch.setattr(loops, "STEPS", 20)
    available = loops.engine_registry.available()
    monkeypatch.setattr(loops.engine_registry, "available", lambda: available | {"dart": None})
    assert main(["loops", "--engines", "pinocchio,dart", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "loops.json").read_text())
    assert (tmp_path / "loops.csv").is_file()
    engines_run = {(r["model"], r["engine"]) for r in result["rows"] if r["quantity"] != "not_run"}
    assert {(loop.name, "reference") for loop in loops.LOOPS} <= engines_run
    assert [r["note"] for r in result["rows"] if r["engine"] == "dart"] == ["not installed"] * len(loops.LOOPS)
    frame = pd.read_csv(tmp_path / "loops.csv")
    frame.attrs = {key: value for key, value in result.items() if key != "rows"}
    assert "| four_bar | reference | qdd |" in loops.summary_markdown(frame)
    assert "drift_1s_baumgarte" in capsys.readouterr().out


def test_loops_use_only_the_engine_interface():
    """Every engine call lives in its adapter (issue 7): ``harness/loops.py`` imports no engine package
    and reads no underscore attribute of another object."""
    tree = ast.parse(Path(loops.__file__).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert not imported & {"pinocchio", "mujoco", "pybullet", "dartpy"}
    private = [node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)
               and node.attr.startswith("_") and not node.attr.startswith("__")]
    assert private == []


@pytest.mark.parametrize("engine", loops.ENGINES)
def test_closure_refusals_name_the_reason(engine, tmp_path):
    """An unknown link is an EngineError naming it; an unknown closure option, or Baumgarte gains asked
    of an engine whose constraint corrects errors its own way, is Unsupported, saying so."""
    if not engines.available().get(engine):
        pytest.skip(f"{engine} is not installed")
    loop = loops.LOOPS[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        case = loops.prepare(loop, tmp_path)
    eng = engines.load(engine, case.path)
    zero = np.zeros(eng.nv)
    try:
        with pytest.raises(engines.EngineError, match="no link 'nowhere'"):
            eng.constrained_forward_dynamics(case.q0, zero, zero, type(case.constraint)("left_hand", "nowhere"),
                                             dt=loops.DT)
        with pytest.raises(engines.Unsupported, match="option 'nonsense' is not available"):
            eng.constrained_forward_dynamics(case.q0, zero, zero, case.constraint, option="nonsense", dt=loops.DT)
        if engine in ("mujoco", "dart", "pybullet"):  # soft or impulse-based constraints
            with pytest.raises(engines.Unsupported, match="Baumgarte"):
                eng.constrained_forward_dynamics(case.q0, zero, zero, case.constraint, loops.BAUMGARTE, dt=loops.DT)
    finally:
        eng.close()


def test_run_loops_returns_a_frame_of_rows(monkeypatch):
    """One row per loop × engine (setting) × quantity, the CSV's columns; the drift series and the
    settings in ``attrs``; for the reference: q̈ identical to itself, its two trajectories' φ and E."""
    monkeypatch.setattr(loops, "STEPS", 5)
    frame = loops.run_loops(["reference"])
    assert isinstance(frame, pd.DataFrame) and list(frame.columns) == loops.COLUMNS
    quantities = ["qdd", "qdd_rest", "constraint_acc", "drift_1s", "energy_1s", "drift_1s_baumgarte",
                  "energy_1s_baumgarte"]
    for loop in loops.LOOPS:
        rows = frame[(frame.model == loop.name) & (frame.engine == "reference")]
        assert list(rows.quantity) == quantities
        assert (rows.set_index("quantity").loc[["qdd", "qdd_rest"], "vs_reference"] == 0).all()
        assert len(frame.attrs["series"][loop.name]["reference drift_1s"]["phi"]) == 1  # steps 0 (every 10th of 6)
    assert frame.attrs["settings"]["dt"] == loops.DT
