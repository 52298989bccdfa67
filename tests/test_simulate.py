"""Time stepping: the reference integrators' orders and energy behaviour, every engine's ``simulate``
against the high-accuracy solution, and ``harness simulate``'s bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

import reference as rd
from harness import engines, report, simulate
from models import synthetic
from models.catalog import get
from reference import integrators
from reference.dynamics import tree_state

from .conftest import random_tree_model

DT, STEPS = 1e-3, 20  # the engines' short horizon: 20 ms


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    """The seed's two-link arm (configuration-dependent M) swinging from rest about its hanging pose."""
    path = synthetic.write(synthetic.two_link_arm_urdf(), tmp_path_factory.mktemp("arm") / "two_link_arm.urdf")
    model = rd.load_urdf(path)
    return model, np.array([-np.pi / 2 + 0.6, 0.4]), np.zeros(2)


def _errors(model, truth_q, dts, integrator, q0, v0, duration):
    """Max trajectory error of ``integrator`` at each dt (the truth sampled every millisecond)."""
    system = integrators.reference_system(model)
    out = []
    for dt in dts:
        qs, _ = integrators.simulate(system, q0, v0, dt, int(round(duration / dt)), integrator)
        out.append(np.linalg.norm(rd.difference(model, truth_q[::int(round(dt / 1e-3))], qs), axis=-1).max())
    return out


def _engine(name, robot):
    if not engines.available().get(name):
        pytest.skip(f"{name} is not installed")
    r = get(robot)
    return engines.load(name, r.path, r.floating_base)


# ------------------------------------------------------------------ building blocks of Störmer–Verlet


@pytest.mark.parametrize("which", ["solo12", "panda", "tree"])
def test_lagrangian_gradient_is_the_derivative_of_L(which, synth_dir, rng):
    """∂L/∂q at fixed v along q ⊕ δ, against central differences (step 1e-6: truncation ~1e-12,
    rounding ~1e-16 |L| / 1e-6 = 1e-10 |L|; measured ≤ 4e-9 relative)."""
    robot = None if which == "tree" else get(which)
    model = random_tree_model(3, synth_dir) if robot is None else rd.load_urdf(robot.path, robot.floating_base)
    q, v = rd.random_configuration(model, rng), rd.random_velocity(model, rng)

    def L(x):
        return rd.kinetic_energy(model, x, v) - rd.potential_energy(model, x)

    eps = 1e-6
    fd = np.array([(L(rd.integrate(model, q, eps * e)) - L(rd.integrate(model, q, -eps * e))) / (2 * eps)
                   for e in np.eye(model.nv)])
    s, D = tree_state(model, q[None])
    gradient = integrators.lagrangian_gradient(model, s, D, v)
    assert np.abs(gradient - fd).max() < 1e-7 * max(1, np.abs(fd).max())


@pytest.mark.parametrize("robot", ["panda", "solo12"])
def test_pinocchio_mechanics_equal_the_reference(robot, rng):
    """Pinocchio's M and ∂L/∂q (Cᵀv on the joints, zero on a free base) against the reference's
    (measured ≤ 4e-14 relative; 3e-13 on hyq)."""
    engine = _engine("pinocchio", robot)
    q, v = rd.random_configuration(engine.model, rng), rd.random_velocity(engine.model, rng)
    (M_pin, grad_pin), (M_ref, grad_ref) = engine._mechanics(q), integrators.reference_mechanics(engine.model)(q)
    assert np.allclose(M_pin, M_ref, rtol=0, atol=1e-12) and np.allclose(grad_pin(v), grad_ref(v), rtol=0, atol=1e-11)


def test_difference_jacobians_and_chart_rate_on_a_free_base(rng):
    """The free joint's Jacobians of ``b ⊖ a`` and the chart rate, against central differences
    (measured ≤ 2e-10 at step 1e-6)."""
    model = rd.load_urdf(get("solo12").path, floating_base=True)
    a = rd.random_configuration(model, rng)
    b = rd.integrate(model, a, 0.5 * rd.random_velocity(model, rng))
    eps, basis = 1e-6, np.eye(model.nv)
    Ja, Jb = integrators.difference_jacobians(model, a, b)
    fa = np.array([rd.difference(model, rd.integrate(model, a, eps * e), b) - rd.difference(
        model, rd.integrate(model, a, -eps * e), b) for e in basis]).T / (2 * eps)
    fb = np.array([rd.difference(model, a, rd.integrate(model, b, eps * e)) - rd.difference(
        model, a, rd.integrate(model, b, -eps * e)) for e in basis]).T / (2 * eps)
    assert np.abs(Ja - fa).max() < 1e-8 and np.abs(Jb - fb).max() < 1e-8
    xi, v = 0.5 * rd.random_velocity(model, rng), rd.random_velocity(model, rng)
    rate, at = integrators.chart_rate(model, xi, v), rd.integrate(model, a, xi)
    moved = (rd.difference(model, at, rd.integrate(model, a, xi + eps * rate))
             - rd.difference(model, at, rd.integrate(model, a, xi - eps * rate))) / (2 * eps)
    assert np.abs(moved - v).max() < 1e-8  # moving ξ at that rate moves the robot with velocity v


# ------------------------------------------------------------------ orders and energy


def test_orders_of_convergence(arm):
    """Fitted slopes of log error against log dt over 1 s, within ±0.5 of the order (measured 1.00,
    3.96 and 2.02 on the seed's arm swinging from 0.6 rad)."""
    model, q0, v0 = arm
    truth_q, _ = integrators.dop853_solution(integrators.reference_system(model), q0, v0, np.arange(1001) * 1e-3)
    for integrator, dts in (("semi_implicit_euler", [4e-3, 2e-3, 1e-3]), ("rk4", [20e-3, 10e-3, 5e-3]),
                            ("stormer_verlet", [20e-3, 10e-3, 5e-3])):
        errors = _errors(model, truth_q, dts, integrator, q0, v0, 1.0)
        slope, used = simulate.fit_order(dts, errors)
        assert used == 3, (integrator, errors)
        assert abs(slope - integrators.ORDERS[integrator]) <= 0.5, (integrator, slope, errors)


def test_stormer_verlet_energy_stays_bounded_where_explicit_euler_grows(arm):
    """20 s (≈ 15 periods) at dt = 20 ms, |H - H₀| / max T per quarter of the run: Störmer–Verlet's
    oscillates without growing (measured 1.3e-3 in every quarter: a modified Hamiltonian is conserved),
    explicit Euler's grows (0.2, 0.75, 0.94, 0.96: the arm spins up)."""
    model, q0, v0 = arm
    system = integrators.reference_system(model)

    def quarters(integrator):
        qs, vs = integrators.simulate(system, q0, v0, 20e-3, 1000, integrator)
        H = simulate.energy(model, system.tau, qs, vs)
        drift = np.abs(H - H[0])
        scale = rd.kinetic_energy(model, qs, vs).max()
        return [d.max() / scale for d in np.array_split(drift, 4)]

    sv, euler = quarters("stormer_verlet"), quarters("explicit_euler")
    assert max(sv) < 3e-3 and sv[-1] < 1.2 * sv[0], sv
    assert euler[-1] > 3 * euler[0], euler


# ------------------------------------------------------------------ the engines' own stepping


@pytest.fixture(scope="module")
def short_truth():
    """Per (robot, joint torque scale): (model, q0, v0, τ, truth q and q̈ over the short horizon)."""
    out = {}
    for robot in ("double_pendulum", "solo12"):
        r = get(robot)
        model = rd.load_urdf(r.path, r.floating_base)
        q0, v0 = simulate.initial_state(model)
        for scale in (0.0, 0.1):
            tau = simulate.constant_torque(model, scale)
            system = integrators.reference_system(model, tau)
            qs, vs = integrators.dop853_solution(system, q0, v0, np.arange(STEPS + 1) * DT)
            accelerations = rd.forward_dynamics(model, qs, vs, np.broadcast_to(tau, vs.shape))
            out[robot, scale] = model, q0, v0, tau, qs, accelerations
    return out


# Tolerances on max ‖q_true ⊖ q‖ after 20 steps of 1 ms. A first-order step errs by ≤ h²/2 max‖q̈‖,
# so 20 ms of steps by ≈ T h/2 max‖q̈‖ (1.4e-3 on double_pendulum unforced, whose q̈ reaches
# 140 rad/s²; the flow's growth over 20 ms is ~1.2): allowed twice that (measured: 1.49e-3 unforced,
# 6.2e-5 under the 0.1 N·m torques; solo12 1.14e-4 and 5.1e-3). Second order (Störmer–Verlet):
# measured ≤ 7.8e-7, allowed 3e-6; RK4: measured ≤ 3.2e-11 (solo12 under torques: q̈ up to 500),
# against a reference solution good to ~1e-12: allowed 1e-10.
HIGHER_ORDER_TOL = {2: 3e-6, 4: 1e-10}


@pytest.mark.parametrize("torque", [0.0, 0.1])
@pytest.mark.parametrize("robot", ["double_pendulum", "solo12"])
@pytest.mark.parametrize("name", list(engines.ENGINES))
def test_engine_simulate_matches_the_high_accuracy_solution(name, robot, torque, short_truth):
    engine = _engine(name, robot)
    model, q0, v0, tau, truth_q, truth_a = short_truth[robot, torque]
    first_order_tol = 2 * (STEPS * DT) * DT / 2 * np.linalg.norm(truth_a, axis=-1).max()
    assert engine.integrators
    for integrator in engine.integrators:
        qs, vs = engine.simulate(q0, v0, tau, DT, STEPS, integrator)
        assert qs.shape == (STEPS + 1, model.nq) and vs.shape == (STEPS + 1, model.nv)
        error = np.linalg.norm(rd.difference(model, truth_q, qs), axis=-1).max()
        order = simulate.EXPECTED_ORDER[integrator]
        assert error < (first_order_tol if order == 1 else HIGHER_ORDER_TOL[order]), (integrator, error)


def _trajectory(name, robot, integrator, tau=None, steps=100):
    engine = _engine(name, robot)
    q0, v0 = simulate.initial_state(engine.model)
    tau = np.zeros(engine.nv) if tau is None else tau
    return engine.model, engine.simulate(q0, v0, tau, DT, steps, integrator)


@pytest.mark.parametrize("name, integrator, same_as", [
    ("mujoco", "euler", "semi_implicit_euler"), ("mujoco", "implicitfast", "semi_implicit_euler"),
    ("pybullet", "step", "semi_implicit_euler"), ("dart", "step", "semi_implicit_euler"),
    ("mujoco", "rk4", "rk4"), ("pinocchio", "stormer_verlet", "stormer_verlet")])
def test_same_scheme_same_trajectory_on_a_fixed_base(name, integrator, same_as):
    """On double_pendulum, 100 steps of 1 ms: each engine's step is the reference integrator named
    (measured ≤ 3e-16; PyBullet's default stepping would differ: damping 0.04, velocity motors, and the
    URDF's [0, 0] joint limits locking the joints). MuJoCo's implicitfast is its Euler here: with no
    damping nor actuator it has no velocity derivative to treat implicitly."""
    model, (qs, vs) = _trajectory(name, "double_pendulum", integrator)
    _, (ref_q, ref_v) = _trajectory("reference", "double_pendulum", same_as)
    assert np.abs(rd.difference(model, ref_q, qs)).max() < 1e-12 and np.abs(vs - ref_v).max() < 1e-12


@pytest.mark.parametrize("forced", [False, True])
def test_engines_first_order_steps_agree_on_a_free_base(forced):
    """solo12, 100 steps of 1 ms, unforced or under joint torques and a base wrench (each engine's own
    way of applying one): MuJoCo's Euler and PyBullet's step are the same scheme (measured ≤ 2.2e-15),
    DART's differs at second order in its free-joint position update (measured ≤ 9.7e-9). All
    integrate the base's linear velocity in world axes, the reference's semi_implicit_euler in the
    base frame (the convention's v): both first order, 8e-5 apart (not asserted)."""
    tau = None
    if forced:
        model = rd.load_urdf(get("solo12").path, floating_base=True)
        tau = simulate.constant_torque(model, 0.1) + np.r_[0.5, -0.3, 0.8, 0.05, -0.02, 0.03, np.zeros(12)]
    model, (mj_q, _) = _trajectory("mujoco", "solo12", "euler", tau)
    _, (pb_q, _) = _trajectory("pybullet", "solo12", "step", tau)
    _, (dart_q, _) = _trajectory("dart", "solo12", "step", tau)
    assert np.abs(rd.difference(model, mj_q, pb_q)).max() < 1e-12
    assert np.abs(rd.difference(model, mj_q, dart_q)).max() < 1e-7


@pytest.mark.parametrize("name", list(engines.ENGINES))
def test_simulate_leaves_the_other_quantities_unchanged(name, rng):
    """Stepping changes the engine's settings (time step, gravity, motors); the dynamics queries after it
    answer as before (to rounding)."""
    engine = _engine(name, "solo12")
    q, v, tau = (rd.random_configuration(engine.model, rng), rd.random_velocity(engine.model, rng),
                 rd.random_velocity(engine.model, rng))
    before = engine.forward_dynamics(q, v, tau), engine.mass_matrix(q)
    engine.simulate(q, v, tau, DT, 5)
    after = engine.forward_dynamics(q, v, tau), engine.mass_matrix(q)
    assert all(np.allclose(a, b, rtol=1e-12, atol=1e-12) for a, b in zip(before, after))


def test_unknown_integrator_is_unsupported():
    engine = _engine("reference", "double_pendulum")
    q0, v0 = simulate.initial_state(engine.model)
    with pytest.raises(engines.Unsupported, match="not available"):
        engine.simulate(q0, v0, np.zeros(engine.nv), DT, 1, "leapfrog")


# ------------------------------------------------------------------ harness simulate


def test_run_simulation_records_a_failing_engine_and_keeps_the_rest(monkeypatch, tmp_path):
    if not engines.available().get("pinocchio"):
        pytest.skip("pinocchio is not installed")

    def broken(self, *args, **kwargs):
        raise RuntimeError("the engine blew up")

    monkeypatch.setattr(engines.engine_class("pinocchio"), "simulate", broken)
    result = simulate.run_simulation(["double_pendulum"], ["reference", "pinocchio"], [4e-3, 8e-3], 0.04)
    ok = [r for r in result.to_dict("records") if r["status"] == "ok"]
    failed = [r for r in result.to_dict("records") if r["status"] == "failed"]
    assert {r["engine"] for r in ok} == {"reference"} and len(ok) == 2 * len(integrators.INTEGRATORS)
    assert failed and all(r["engine"] == "pinocchio" and "blew up" in r["reason"] for r in failed)
    # the reference's rows are real measurements: halving dt divides each error by about 2^order
    # (measured: 2.0, 2.0, 16.2, 4.0 for explicit Euler, semi-implicit Euler, RK4, Störmer-Verlet)
    error = {(r["integrator"], r["dt_ms"]): r["trajectory_error"] for r in ok}
    for integrator, order in integrators.ORDERS.items():
        assert abs(np.log2(error[integrator, 8.0] / error[integrator, 4.0]) - order) <= 0.5, (integrator, error)
    section = report.write_simulation(result, tmp_path)
    assert len(section.figures) == 1 and "the engine blew up" in section.markdown
    written = {"simulation.csv", "simulation.json", "simulation.md", "simulation_double_pendulum.png"}
    assert {p.name for p in tmp_path.iterdir()} == written and all((tmp_path / f).stat().st_size for f in written)
