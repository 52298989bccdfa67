"""``harness loops``: kinematic loops closed by equality constraints (seed slide 9).

Two loops, written as tree URDFs cut open at one joint (:mod:`models.synthetic`) and closed by
``φ(q) = p_a(q) - p_b(q) = 0`` (:class:`reference.constraints.LoopClosure`):

- ``four_bar``: a planar four-bar linkage (1 dof), cut at the coupler-rocker pin;
- ``two_arms``: two 3-dof arms on one base holding hands (3 dof), cut at the hands.

Per loop and engine (each of its :attr:`~harness.engines.base.Engine.closure_options`):

- ``qdd`` / ``qdd_rest``: the engine's constrained q̈
  (:meth:`~harness.engines.base.Engine.constrained_forward_dynamics`) at the moving start / at rest,
  against the reference's KKT solution of ``M q̈ + b = τ + Jᵀλ, J q̈ + J̇ q̇ = 0`` (τ = 0, gravity
  only); ``constraint_acc``: how far the engine's q̈ is from the constraint, ``‖J q̈ + J̇ q̇‖∞``;
- ``drift_1s*``: max ``‖φ‖∞`` over one simulated second from the start
  (:meth:`~harness.engines.base.Engine.simulate_closed`); ``energy_1s*``: max ``|E(t) - E(0)|``
  (nothing does work: the exact motion conserves E, slide 13).

How each engine closes the loop and moves in time is its adapter's (``closure_note`` and the
``simulate_closed`` docstrings): the reference and Pinocchio solve the KKT system exactly and are
stepped by the project's RK4, without and with Baumgarte stabilization; MuJoCo's ``connect``
equality is soft by design (its default softness, and as stiff as it allows), stepped by ``mj_step``
(Euler and RK4); DART and PyBullet constrain velocities once per step (impulses), so their q̈ is the
one-step ``(v⁺ - v) / dt``. Every state is in the project's convention (CONVENTIONS.md); φ and E of
every trajectory are evaluated by the reference.
"""

from __future__ import annotations

import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

import reference as rd
from harness import engines as engine_registry
from models import synthetic
from reference.constraints import LoopClosure, project_configuration, project_velocity

DT = 1e-3  # s, every integrator and engine step
STEPS = 1000  # one simulated second
BAUMGARTE = (20.0, 20.0)  # (α, β): φ̈ + 2α φ̇ + β² φ = 0, critically damped, time constant 1/β = 50 ms
SERIES_EVERY = 10  # keep every 10th step of the drift series (the maxima use every step)
ENGINES = ("reference", "pinocchio", "mujoco", "dart", "pybullet")
# the trajectories run on each engine: (quantity, integrator, Baumgarte gains); default: its own stepping
EXACT_SOLVER = (("drift_1s", "rk4", None), ("drift_1s_baumgarte", "rk4", BAUMGARTE))
TRAJECTORIES = {"reference": EXACT_SOLVER, "pinocchio": EXACT_SOLVER,
                "mujoco": (("drift_1s", "euler", None), ("drift_1s_rk4", "rk4", None))}
OWN_STEPPING = (("drift_1s", None, None),)
COLUMNS = ["model", "engine", "quantity", "value", "vs_reference", "note"]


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


def _trajectory_note(eng, integrator, gains) -> str:
    alpha_beta = ("no stabilization" if gains is None else
                  "Baumgarte α = {:g}, β = {:g} /s".format(*gains))
    return f"{integrator or eng.integrators[0]}, dt = {DT * 1e3:g} ms, {alpha_beta}"


def measure(eng, case: Case) -> list[Measured]:
    """Every closure option of one engine adapter on one loop (the first named after the engine, the
    others ``<engine>_<option>``): its constrained q̈ at the start and at rest, and its trajectories."""
    zero, out = np.zeros(case.model.nv), []
    for k, option in enumerate(eng.closure_options):
        def qdd(v):
            return eng.constrained_forward_dynamics(case.q0, v, zero, case.constraint, option=option, dt=DT)

        trajectories = {
            quantity: (*eng.simulate_closed(case.q0, case.v0, zero, DT, STEPS, case.constraint, gains, option,
                                            integrator), _trajectory_note(eng, integrator, gains))
            for quantity, integrator, gains in TRAJECTORIES.get(eng.name, OWN_STEPPING)}
        out.append(Measured(eng.name if k == 0 else f"{eng.name}_{option}", qdd(case.v0), qdd(zero), trajectories,
                            eng.closure_note(case.constraint, option)))
    return out


def _measure_by_name(name: str, case: Case) -> list[Measured]:
    eng = engine_registry.load(name, case.path)
    try:
        return measure(eng, case)
    finally:
        eng.close()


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
        return _measure_by_name(name, case), None
    if not installed.get(name):
        return [], "not installed"
    try:
        return _measure_by_name(name, case), None
    except Exception as exc:  # an engine's failure is reported, never skipped silently
        return [], f"could not run: {type(exc).__name__}: {engine_registry.one_line(exc)}"


def run_loops(engines=None, progress=None, names=None) -> pd.DataFrame:
    """Run every loop (or those of ``names``) on the reference and the chosen engines: one row per loop ×
    engine (setting) × quantity, columns :data:`COLUMNS`; an engine that is not installed, or fails, gets
    a ``not_run`` row saying why. ``frame.attrs`` holds ``series`` (φ over time), ``settings``,
    ``seconds`` and ``start`` (the projected starts)."""
    chosen, installed = _chosen(engines), engine_registry.available()
    rows, series, seconds, start = [], {}, {}, {}
    with tempfile.TemporaryDirectory(prefix="rbd-loops-") as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", rd.URDFWarning)
        for loop in (loop for loop in LOOPS if names is None or loop.name in names):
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
    frame = pd.DataFrame(rows, columns=COLUMNS)
    frame.attrs = {"series": series, "seconds": seconds, "start": start,
                   "settings": {"dt": DT, "steps": STEPS, "baumgarte": dict(zip(("alpha", "beta"), BAUMGARTE))}}
    return frame


def combine(parts: list[pd.DataFrame]) -> pd.DataFrame:
    """Runs of :func:`run_loops` on some of the loops each (same engines) as the one run over all of them."""
    frame = pd.concat(parts, ignore_index=True)
    frame.attrs = {key: {k: v for p in parts for k, v in p.attrs[key].items()} for key in ("series", "seconds", "start")}
    frame.attrs["settings"] = parts[0].attrs["settings"]
    return frame


# ------------------------------------------------------------------ output


def _fmt(x, spec=".2e") -> str:
    return "—" if pd.isna(x) else format(x, spec)


def summary_markdown(frame: pd.DataFrame) -> str:
    """A report section: what was run, and the rows as a markdown table."""
    s = frame.attrs["settings"]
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
    body = [f"| {r.model} | {r.engine} | {r.quantity} | {_fmt(r.value)} | {_fmt(r.vs_reference)} | {r.note} |"
            for r in frame.itertuples()]
    return "\n".join(head + body) + "\n"
