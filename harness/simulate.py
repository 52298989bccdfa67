"""``harness simulate``: each engine's own time stepping, judged against one high-accuracy solution.

Every engine starts from the same state (seeded, :func:`initial_state`), gravity on, no contacts,
joint limits or damping, under a constant generalized force (:func:`constant_torque`, zero by
default), and steps with its
own integrators (``Engine.integrators``) over a sweep of time steps. Each trajectory is measured
with the reference model, so every engine is judged by one yardstick:

- **trajectory error**: ``max_t ‖q_true(t) ⊖ q(t)‖₂`` (``reference.difference``: radians and metres
  mixed, as in v), ``q_true`` from scipy's DOP853 on the reference dynamics, rtol = atol = 1e-12
  (:func:`reference.integrators.dop853_solution`; a free base's quaternion integrated as four
  numbers and renormalized);
- **energy drift**: ``max_t |H(t) - H(0)| / max_t T_true(t)``, ``H = T + P - τᵀq`` of the reference
  on the engine's states (constant joint torques are the force of the potential ``-τᵀq``, so H is
  conserved by the exact motion): the drift as a fraction of the largest kinetic energy of the true
  motion;
- **wall time per simulated second** of the ``simulate`` call (the adapter's conversions at every
  step included: that is what a user of the adapter pays), one run.

Orders of convergence are fitted, per curve, as the least-squares slope of log(error) against
log(dt) over the points with ``FIT_WINDOW[0] ≤ error ≤ FIT_WINDOW[1]``: above it the trajectory has
lost track (not asymptotic), below it the error approaches the reference solution's own (~1e-11).

The defaults (double_pendulum, panda, solo12; dt ∈ {1, 2, 4, 8} ms over 0.5 s; every installed
engine) take ~40 s on a 2-core machine (measured: 41 s, 2 × Xeon cores, otherwise idle), well
under a minute: the numpy reference's forward dynamics costs ~0.5-1 ms a call and its RK4 and
Störmer–Verlet need 4 to 7 of them a step (the finer 0.5 ms and 1 s would take ~3 times longer).
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

import reference as rd
from harness import engines as engine_registry
from harness.errors import one_line
from reference import integrators

DEFAULT_ROBOTS = ("double_pendulum", "panda", "solo12")
DEFAULT_DTS = (1e-3, 2e-3, 4e-3, 8e-3)  # seconds
DEFAULT_DURATION = 0.5
TRUTH_TOL = 1e-12  # DOP853's rtol and atol
FIT_WINDOW = (1e-9, 0.5)
# the order each engine's integrator should show
EXPECTED_ORDER = integrators.ORDERS | {"euler": 1, "implicitfast": 1, "step": 1}


def initial_state(model, seed: int = 0):
    """``(q0, v0)``: every velocity coordinate uniform in [-1, 1] (rad, m, per second for v0), q0 as
    the neutral configuration moved by such a vector (joint limits ignored: the convention has none)."""
    rng = np.random.default_rng(seed)
    q0 = rd.integrate(model, rd.neutral_configuration(model), rng.uniform(-1, 1, model.nv))
    return q0, rng.uniform(-1, 1, model.nv)


def constant_torque(model, scale: float, seed: int = 0) -> np.ndarray:
    """The constant generalized force: each joint's uniform in [-scale, scale] (N·m or N, seeded), a
    free base's zero (a fixed-torque motion; scale 0 is the unforced one)."""
    tau = np.zeros(model.nv)
    joints = [j.v_index for j in model.joints if j.type != "floating"]
    tau[joints] = np.random.default_rng(seed + 1).uniform(-scale, scale, len(joints))
    return tau


def _robot(robot):
    """A catalog robot by name, or anything with ``name``, ``path`` and ``floating_base``."""
    if isinstance(robot, str):
        from models import catalog

        return catalog.get(robot)
    return robot


def _steps(dt: float, duration: float) -> int:
    return max(1, int(round(duration / dt)))


def _time_grid(dts, duration):
    """The union of every dt's output times, and for each dt the indices of its own times in it."""
    grids = [np.arange(_steps(dt, duration) + 1) * dt for dt in dts]
    times = np.unique(np.concatenate(grids))
    return times, [np.searchsorted(times, g) for g in grids]


def energy(model, tau, qs, vs) -> np.ndarray:
    """``H = T + P - τᵀq`` along a trajectory (τ on one-coordinate joints only: a free base's is zero),
    the first integral of the motion under a constant joint torque τ."""
    joints = [j for j in model.joints if j.type != "floating"]
    qi, vi = [j.q_index for j in joints], [j.v_index for j in joints]
    return rd.kinetic_energy(model, qs, vs) + rd.potential_energy(model, qs) - qs[:, qi] @ tau[vi]


def measure(model, tau, truth_q, energy_scale: float, qs, vs) -> dict:
    """The trajectory error and energy drift of one trajectory against the truth at the same times."""
    if not (np.all(np.isfinite(qs)) and np.all(np.isfinite(vs))):
        raise FloatingPointError("the trajectory left the finite numbers (it diverged)")
    H = energy(model, tau, qs, vs)
    return {"trajectory_error": float(np.linalg.norm(rd.difference(model, truth_q, qs), axis=-1).max()),
            "energy_drift": float(np.abs(H - H[0]).max() / energy_scale)}


def _truth(model, q0, v0, tau, times) -> dict:
    system = integrators.reference_system(model, tau)
    start = time.perf_counter()
    qs, vs = integrators.dop853_solution(system, q0, v0, times, rtol=TRUTH_TOL, atol=TRUTH_TOL)
    H, T = energy(model, tau, qs, vs), rd.kinetic_energy(model, qs, vs)
    return {"q": qs, "seconds": time.perf_counter() - start, "energy_scale": float(T.max()),
            "energy_drift": float(np.abs(H - H[0]).max() / T.max())}


def _row(robot, engine, integrator, dt=None, **fields) -> dict:
    return {"robot": robot, "engine": engine, "integrator": integrator,
            "dt_ms": None if dt is None else dt * 1e3, **fields}


def _failure(robot, engine, integrator, exc, dt=None) -> dict:
    status = "unsupported" if isinstance(exc, engine_registry.Unsupported) else "failed"
    reason = getattr(exc, "reason", None) or one_line(exc)
    return _row(robot, engine, integrator, dt, status=status, reason=reason)


def _run_engine(engine, model, q0, v0, tau, dts, duration, truth, index) -> list[dict]:
    """Every (integrator, dt) of one loaded engine on one robot; a failed run is a row with its reason."""
    rows = []
    for integrator in engine.integrators:
        for dt, idx in zip(dts, index):
            steps = _steps(dt, duration)
            try:
                start = time.perf_counter()
                qs, vs = engine.simulate(q0, v0, tau, dt, steps, integrator)
                wall = time.perf_counter() - start
                metrics = measure(model, tau, truth["q"][idx], truth["energy_scale"], qs, vs)
            except Exception as exc:  # an engine's failure is recorded, never lost with the other rows
                rows.append(_failure(engine.robot, engine.name, integrator, exc, dt))
                continue
            rows.append(_row(engine.robot, engine.name, integrator, dt, status="ok", steps=steps, **metrics,
                             wall_us_per_sim_s=wall / (steps * dt) * 1e6))
    return rows


def _run_robot(robot, engines, dts, duration, seed, torque, progress) -> tuple[dict, list[dict]]:
    """The truth and every engine's rows for one robot."""
    model = rd.load_urdf(robot.path, floating_base=robot.floating_base)
    q0, v0 = initial_state(model, seed)
    tau = constant_torque(model, torque, seed)
    times, index = _time_grid(dts, duration)
    progress(f"{robot.name}: reference solution (DOP853, {len(times)} output times)")
    truth = _truth(model, q0, v0, tau, times)
    info = {"nq": model.nq, "nv": model.nv, "q0": q0.tolist(), "v0": v0.tolist(), "tau": tau.tolist(),
            **{k: truth[k] for k in ("seconds", "energy_scale", "energy_drift")}}
    rows = []
    for name in engines:
        progress(f"{robot.name}: {name}")
        try:
            engine = engine_registry.load(name, robot.path, robot.floating_base, robot=robot.name)
        except Exception as exc:
            rows.append(_failure(robot.name, name, "*", exc))
            continue
        if not engine.integrators:
            rows.append(_failure(robot.name, name, "*", engine.unsupported("time stepping")))
            continue
        rows += _run_engine(engine, model, q0, v0, tau, dts, duration, truth, index)
    return info, rows


def fit_order(dts, errors) -> tuple[float | None, int]:
    """``(slope of log error against log dt, points used)`` over :data:`FIT_WINDOW`; None under 2 points."""
    pts = [(dt, e) for dt, e in zip(dts, errors) if e is not None and FIT_WINDOW[0] <= e <= FIT_WINDOW[1]]
    if len(set(dt for dt, _ in pts)) < 2:
        return None, len(pts)
    x, y = np.log([dt for dt, _ in pts]), np.log([e for _, e in pts])
    return float(np.polyfit(x, y, 1)[0]), len(pts)


def curves(rows: pd.DataFrame) -> dict[tuple[str, str, str], pd.DataFrame]:
    """``{(robot, engine, integrator): its measured rows by increasing dt}``, in the rows' order; without
    ``rows.attrs`` (pandas deep-copies them into every frame and column taken from one: with the reference
    solutions in them, 1.5 of the 5 CPU s the report's main process spent writing the simulation section)."""
    ok = rows.copy(deep=False)
    ok.attrs = {}
    ok = ok[ok["status"] == "ok"]
    return {key: pts.sort_values("dt_ms", kind="stable")
            for key, pts in ok.groupby(["robot", "engine", "integrator"], sort=False)}


def orders(rows: pd.DataFrame) -> list[dict]:
    """The fitted order of every curve next to the order its integrator should have."""
    out = []
    for (robot, engine, integrator), pts in curves(rows).items():
        fitted, used = fit_order(pts["dt_ms"].tolist(), pts["trajectory_error"].tolist())
        out.append({"robot": robot, "engine": engine, "integrator": integrator,
                    "expected": EXPECTED_ORDER.get(integrator), "fitted": fitted, "points": used})
    return out


COLUMNS = ["robot", "engine", "integrator", "dt_ms", "steps", "trajectory_error", "energy_drift",
           "wall_us_per_sim_s", "status", "reason"]


def run_simulation(robots=None, engines=None, dts=None, duration: float = DEFAULT_DURATION, progress=None,
                   seed: int = 0, torque: float = 0.0) -> pd.DataFrame:
    """Simulate every robot with every engine's integrators at every dt (seconds) for ``duration``
    seconds, under :func:`constant_torque` ``(torque)``; a robot or engine that fails is recorded with
    the reason, the other rows are kept. Defaults: :data:`DEFAULT_ROBOTS`, every installed engine,
    :data:`DEFAULT_DTS`.

    One row per robot × engine × integrator × dt (:data:`COLUMNS`; a failure's ``status`` and
    ``reason``, ``dt_ms`` empty where it failed for every dt); ``attrs``: ``config``, ``robots`` (each
    one's nq, nv, initial state, torque and reference solution), ``orders`` (:func:`orders`), ``seconds``."""
    progress = progress or (lambda _: None)
    installed = engine_registry.available()
    robots = [_robot(r) for r in (robots or DEFAULT_ROBOTS)]
    engines = list(engines or [e for e, v in installed.items() if v])
    dts = sorted(float(dt) for dt in (dts or DEFAULT_DTS))
    start = time.perf_counter()
    rows, robot_info = [], {}
    usable = [e for e in engines if installed.get(e)]
    for robot in robots:
        rows += [_row(robot.name, e, "*", status="unsupported", reason=f"{e} is not installed")
                 for e in engines if e not in usable]
        try:
            robot_info[robot.name], robot_rows = _run_robot(robot, usable, dts, duration, seed, torque, progress)
        except Exception as exc:  # the robot itself (URDF, reference solution) failed
            rows += [_failure(robot.name, e, "*", exc) for e in usable]
            continue
        rows += robot_rows
    frame = pd.DataFrame(rows, columns=COLUMNS).astype({"steps": "Int64"})
    frame.attrs = {"config": {"robots": [r.name for r in robots], "engines": list(engines), "dts_s": dts,
                              "duration_s": duration, "seed": seed, "torque": torque,
                              "truth": f"DOP853 rtol=atol={TRUTH_TOL:g}", "fit_window": FIT_WINDOW,
                              "versions": {e: installed.get(e) for e in engines}},
                   "robots": robot_info, "orders": orders(frame), "seconds": time.perf_counter() - start}
    return frame


def combine(parts: list[pd.DataFrame]) -> pd.DataFrame:
    """Runs of :func:`run_simulation` on some of the robots each (same engines, time steps, duration,
    seed and torque) as the one run over all of them: rows in the parts' order, ``seconds`` their sum."""
    frame = pd.concat(parts, ignore_index=True).astype({"steps": "Int64"})
    config = dict(parts[0].attrs["config"], robots=[r for p in parts for r in p.attrs["config"]["robots"]])
    frame.attrs = {"config": config, "robots": {k: v for p in parts for k, v in p.attrs["robots"].items()},
                   "orders": orders(frame), "seconds": sum(p.attrs["seconds"] for p in parts)}
    return frame
