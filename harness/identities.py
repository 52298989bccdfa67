"""Physics identities that need no ground truth, checked on every engine through its adapter.

Each engine is checked against *itself* (its own M, bias, gravity, energies and dynamics, in the
project's convention), on the run's sampled states (:func:`harness.sampling.sample_states`).
Finite differences are :mod:`reference.lagrangian`'s, fed the engine's M and P; on a floating base
they are taken in its chart ``q0 ⊕ ξ`` (true coordinates), results converted back to v.

- ``mass_matrix_spd``: M(q) symmetric, residual ``|M - Mᵀ| / |M|``, and positive definite (the
  detail gives λ_min and λ_min/λ_max; λ_min ≤ nv·ε·λ_max fails).
- ``christoffel_bias`` (seed slide 12): ``c_k = Σ_ij Γ_ij,k q̇_i q̇_j``, Γ from central differences of
  the engine's M, plus ∂P/∂q of the engine's potential energy, equals the engine's bias. Without a
  potential energy the engine's gravity takes the place of ∂P/∂q (the detail says so).
- ``gravity_potential`` (slide 12): the engine's gravity equals ∂P/∂q of its potential energy.
- ``mdot_2c_skew`` (slide 12): ``Ṁ - 2C`` skew, i.e. ``Ṁ = C + Cᵀ``, Ṁ by central differences of the
  engine's M and C from the engine's bias alone: c = b - gravity is quadratic in q̇, so
  ``C[:, j] = (c(q̇ + e_j) - c(q̇ - e_j)) / 4`` exactly (Christoffel's C, Γ symmetric in i, j).
  (C from the Γ of the same M would make ``Ṁ = C + Cᵀ`` an algebraic tautology.)
- ``kinetic_energy``: the engine's kinetic energy equals ``½ q̇ᵀ M q̇``.
- ``inverse_forward``: the engine's inverse dynamics of its forward dynamics returns τ.
- ``power_balance`` (slide 13): ``dH/dt = q̇ᵀ τ``. The engine's forward dynamics with constant τ is
  integrated by RK4 (:func:`reference.integrators.rk4`, STEPS = 50 steps of DT = 1 ms), and ``ΔH`` is compared with the
  trapezoid-integrated work; ``H = KE + PE`` (``½ q̇ᵀ M q̇`` for KE where the engine has none).
  Without PE: ``Δ(KE) = ∫ q̇ᵀ (τ - gravity(q)) dt``.
- ``momentum`` (floating base only): with gravity off and no applied force, the spatial momentum is
  constant. The engine's forward dynamics with τ = its gravity(q) (that is, ``M q̈ = -(b - gravity)``)
  is integrated as above. The base block of the generalized momentum ``p = M(q) v``, ``p[:6] =
  [L_b, K_b]``, is the robot's linear momentum and its angular momentum about the base origin, both
  in base axes; in world, ``L = R L_b`` and ``K = R K_b + x × L`` (about the world origin; R and x
  the base orientation and origin, from q[3:7] and q[:3]).
  The residual is ``|[L, K](T) - [L, K](0)| / |[L, K](0)|``.

Residuals are relative: the largest absolute difference over the larger magnitude of the two sides
(of ``ΔH`` and the work; of the initial momentum). Each row's ``bound`` is what the numerics allow,
``SAFETY`` = 10 times their error estimate:

- central differences with step h = ``FD_STEP`` = 1e-5: truncation ``h²|f'''|/6``, estimated by step
  doubling as ``|D(2h) - D(h)| / 3``, plus rounding ``ε |f| / h`` with ε = 2.2e-16 and |f| the size of
  what is differenced (``1.5 |M| |q̇|₁²`` for c, ``|M| |q̇|₁`` for Ṁ, ``|P|`` for ∂P/∂q);
- trajectories: the step-doubling estimate ``|r(2 dt) - r(dt)| / (2^p - 1)`` of the mismatch r, with
  p = 2 for the trapezoid rule, 4 for RK4, plus rounding ``ε · STEPS`` times the size of H or momentum;
- no finite differences (symmetry, KE, inverse of forward): ``DOUBLE_PRECISION`` = 1e-9 of
  :mod:`harness.quantities`, what two double-precision formulations of one model reach.

A row's ``passed`` is None where nothing was measured: ``detail`` then starts with
``unsupported:`` (the engine lacks a quantity) or ``error:``.

What they cannot see (:data:`BLIND_SPOTS`, also in the report): every identity compares an engine
with itself, so a wrong model applied consistently passes them all: a wrong mass or inertia, gravity,
frame or joint map describes another robot correctly. ``tests/test_identities.py`` pins it: a MuJoCo
adapter with one link's inertia ×1.01, or with two joints swapped in its map, passes every identity
and fails ``harness check`` (:mod:`benchmarks.mutations`). Forces that do no work are invisible to
``power_balance`` (a gyroscopic term's error shows in ``christoffel_bias``, not there), and its
sensitivity is that of the trapezoid work over 50 ms: on panda (5 states) it flags a joint damping of
1e-4 N·m·s/rad but not 1e-5, and a Coriolis vector scaled by 1 - 1e-3 but not by 1 - 1e-4
(``python -m benchmarks.mutations --sensitivity`` measures both).
"""

from __future__ import annotations

import time
import warnings
from typing import NamedTuple

import numpy as np
import pandas as pd

from harness.engines import Unsupported, load
from harness.errors import one_line, relative_error
from harness.quantities import DOUBLE_PRECISION
from harness.sampling import sample_states
from reference import integrators, lagrangian
from reference.spatial import quat_to_matrix

EPS = np.finfo(float).eps
H = lagrangian.FD_STEP
DT, STEPS = 1e-3, 50
SAFETY = 10.0
DEFAULT_ROBOTS = ("double_pendulum", "panda", "solo12")


class Check(NamedTuple):
    residual: float
    bound: float
    detail: str
    holds: bool = True  # a condition beyond residual ≤ bound (M positive definite)

    @property
    def passed(self) -> bool:
        return bool(self.holds and self.residual <= self.bound)


def _max(x) -> float:
    return float(np.max(np.abs(x)))


def bound_ratio(residual: float, bound: float) -> float:
    """How near a residual is to its bound; NaN (an engine's NaN output) is the worst."""
    ratio = residual / bound
    return ratio if np.isfinite(ratio) else np.inf


def _batched(fn):
    """A one-state engine method as the batched callable :mod:`reference.lagrangian` takes."""
    return lambda qs: np.array([fn(q) for q in qs])


def _supports(fn, *args) -> bool:
    try:
        fn(*args)
    except Unsupported:
        return False
    return True


def _step_doubled(r1, r2, target, order: int, rounding: float, scale: float, what: str) -> Check:
    """``r1`` (step s) and ``r2`` (step 2s) approximate ``target`` with error O(s^order)."""
    estimate = _max(np.asarray(r2) - r1) / (2**order - 1)
    scale = max(scale, 1e-300)
    return Check(_max(np.asarray(r1) - target) / scale, SAFETY * (estimate + rounding) / scale,
                 f"{what}; error ≈ {estimate / scale:.1e} (step doubling) + {rounding / scale:.1e} (rounding), "
                 f"×{SAFETY:g}")


def _central_difference(estimate, target, size: float, what: str) -> Check:
    """``estimate(h)``, built on central differences of step h, against the engine's ``target``."""
    d1, d2 = estimate(H), estimate(2 * H)
    return _step_doubled(d1, d2, target, 2, EPS * size / H, max(_max(d1), _max(target)), f"h={H:g}, {what}")


def _exact(a, b, what: str) -> Check:
    return Check(float(relative_error(a, b)), DOUBLE_PRECISION,
                 f"{what}; bound: double-precision tolerance DOUBLE_PRECISION={DOUBLE_PRECISION:g}")


# -- the identities: each (engine, state) -> Check, raising Unsupported where the engine lacks a quantity

def mass_matrix_spd(engine, s) -> Check:
    M = engine.mass_matrix(s.q)
    lam = np.linalg.eigvalsh(0.5 * (M + M.T))
    check = _exact(M, M.T, f"λ_min={lam[0]:.3g}, λ_min/λ_max={lam[0] / lam[-1]:.1e}")
    return check._replace(holds=bool(lam[0] > engine.nv * EPS * lam[-1]))


def christoffel_bias(engine, s) -> Check:
    q, v, m = s.q, s.v, engine.model
    M, P = _batched(engine.mass_matrix), _batched(engine.potential_energy)
    has_pe = _supports(engine.potential_energy, q)
    size = 1.5 * _max(engine.mass_matrix(q)) * np.abs(v).sum() ** 2 + (abs(engine.potential_energy(q)) if has_pe else 0)

    def estimate(h):
        gravity = lagrangian.gravity_from_potential(m, q, h, P) if has_pe else engine.gravity(q)
        return lagrangian.coriolis_from_christoffel(m, q, v, h, M) + gravity

    what = "c(Γ of M) + ∂P/∂q" if has_pe else "c(Γ of M) + the engine's gravity (it has no potential energy)"
    return _central_difference(estimate, engine.bias(q, v), size, f"|f|={size:.3g}, {what}")


def gravity_potential(engine, s) -> Check:
    q, P = s.q, _batched(engine.potential_energy)
    size = abs(engine.potential_energy(q))
    return _central_difference(lambda h: lagrangian.gravity_from_potential(engine.model, q, h, P),
                               engine.gravity(q), size, f"|f|=|P|={size:.3g}")


def mdot_2c_skew(engine, s) -> Check:
    q, v, m = s.q, s.v, engine.model
    M, g = engine.mass_matrix(q), engine.gravity(q)

    def c_chart(w):  # the Coriolis vector in the chart at ξ = 0 (lagrangian.coriolis_from_christoffel)
        return engine.bias(q, w) - g + M @ lagrangian._chart_drift(m, w)

    C = np.array([c_chart(v + e) - c_chart(v - e) for e in np.eye(engine.nv)]).T / 4
    size = _max(M) * np.abs(v).sum()
    M_of = _batched(engine.mass_matrix)
    return _central_difference(lambda h: lagrangian.mass_matrix_rate(m, q, v, h, M_of), C + C.T, size,
                               f"|f|={size:.3g}, Ṁ vs C + Cᵀ, C from the bias")


def kinetic_energy(engine, s) -> Check:
    q, v = s.q, s.v
    return _exact(engine.kinetic_energy(q, v), 0.5 * v @ engine.mass_matrix(q) @ v, "KE vs ½q̇ᵀMq̇")


def inverse_forward(engine, s) -> Check:
    q, v, tau = s.q, s.v, s.tau
    a = engine.forward_dynamics(q, v, tau)
    return _exact(engine.inverse_dynamics(q, v, a), tau, "ID(q, q̇, FD(q, q̇, τ)) vs τ")


def _trajectories(engine, s, accel, observe):
    """``observe(states, dt)`` on the RK4 trajectory (:func:`reference.integrators.rk4`) of
    ``q̈ = accel(q, v)``, STEPS steps of DT, and STEPS/2 of 2·DT; ``states``: the ``(q, v)`` pairs."""
    system = integrators.System(engine.model, lambda q, v, _tau: accel(q, v), np.zeros(engine.nv))
    runs = (integrators.simulate(system, s.q, s.v, DT * k, STEPS // k, "rk4") for k in (1, 2))
    return [observe(list(zip(*run)), DT * k) for k, run in zip((1, 2), runs)]


def power_balance(engine, s) -> Check:
    tau = s.tau
    has_ke, has_pe = _supports(engine.kinetic_energy, s.q, s.v), _supports(engine.potential_energy, s.q)

    def energy(q, v):
        kinetic = engine.kinetic_energy(q, v) if has_ke else 0.5 * v @ engine.mass_matrix(q) @ v
        return kinetic + (engine.potential_energy(q) if has_pe else 0.0)

    def power(q, v):
        return v @ (tau if has_pe else tau - engine.gravity(q))

    what = ("KE" if has_ke else "½q̇ᵀMq̇") + (" + PE" if has_pe else ", work of τ - gravity (no PE)")

    def observe(states, dt):
        P = np.array([power(q, v) for q, v in states])
        H0, H1 = energy(*states[0]), energy(*states[-1])
        work = dt * (P.sum() - 0.5 * (P[0] + P[-1]))
        return H1 - H0 - work, max(abs(H1 - H0), abs(work)), EPS * STEPS * (abs(H0) + dt * np.abs(P).sum())

    def accel(q, v):
        return engine.forward_dynamics(q, v, tau)

    (r1, scale, rounding), (r2, _, _) = _trajectories(engine, s, accel, observe)
    return _step_doubled(r1, r2, 0.0, 2, rounding, scale,
                         f"H = {what}: ΔH - work, RK4 {STEPS}×{DT * 1e3:g} ms, trapezoid work")


def _world_momentum(engine, q, v) -> np.ndarray:
    """``[L, K]`` in world (K about the world origin) from the base block of ``M(q) v``."""
    p = engine.mass_matrix(q)[:6] @ v
    R = quat_to_matrix(q[3:7] / np.linalg.norm(q[3:7]))
    L = R @ p[:3]
    return np.concatenate([L, R @ p[3:6] + np.cross(q[:3], L)])


def momentum(engine, s) -> Check:
    def accel(q, v):  # τ = gravity(q): M q̈ = -(b - gravity), no gravity and no applied force
        return engine.forward_dynamics(q, v, engine.gravity(q))

    def observe(states, _dt):
        h0, h1 = (_world_momentum(engine, *x) for x in (states[0], states[-1]))
        return h1 - h0, _max(h0)

    (r1, scale), (r2, _) = _trajectories(engine, s, accel, observe)
    return _step_doubled(r1, r2, 0.0, 4, EPS * STEPS * scale, scale,
                         f"world spatial momentum drift, gravity cancelled, RK4 {STEPS}×{DT * 1e3:g} ms")


BLIND_SPOTS = ("These identities compare each engine with itself: a wrong mass, inertia, gravity vector, frame or "
               "joint map applied consistently passes every one (a link's inertia ×1.01 and two swapped joints do); "
               "only the cross-engine comparison (`harness check`, the agreement tables) sees those. "
               "`power_balance` cannot see forces that do no work, and flags a damping of 1e-4 N·m·s/rad or a "
               "Coriolis error of 1e-3 relative on panda, not less.")


IDENTITIES = {f.__name__: f for f in [mass_matrix_spd, christoffel_bias, gravity_potential, mdot_2c_skew,
                                       kinetic_energy, inverse_forward, power_balance, momentum]}
FLOATING_ONLY = {"momentum"}


def _row(robot: str, engine: str, identity: str, residual=None, bound=None, passed=None, detail="") -> dict:
    return {"robot": robot, "engine": engine, "identity": identity, "residual": residual, "bound": bound,
            "passed": passed, "detail": detail}


def identity_residuals(engine, states: list[dict]) -> list[dict]:
    """One row per identity: the worst state (largest residual / bound), passed if every state passes."""
    rows = []
    for name, fn in IDENTITIES.items():
        if name in FLOATING_ONLY and not engine.floating_base:
            continue
        try:
            checks = [fn(engine, s) for s in states]
        except Unsupported as exc:
            rows.append(_row(engine.robot, engine.name, name, detail=f"unsupported: {exc.reason}"))
            continue
        except Exception as exc:  # noqa: BLE001 - recorded with its reason; the other identities go on
            rows.append(_row(engine.robot, engine.name, name, detail=f"error: {one_line(exc)}"))
            continue
        worst = max(checks, key=lambda c: (not c.holds, bound_ratio(c.residual, c.bound)))
        rows.append(_row(engine.robot, engine.name, name, worst.residual, worst.bound,
                         all(c.passed for c in checks), worst.detail))
    return rows


COLUMNS = ["robot", "engine", "identity", "residual", "bound", "passed", "detail"]


def run_identities(robots: list[str], engines: list[str], samples: int = 5, seed: int = 0,
                   progress=None) -> pd.DataFrame:
    """Every identity for robots × engines (catalog names), in this process, one row each (:data:`COLUMNS`;
    ``passed`` None where nothing was measured); an engine or robot that fails to load is one row
    carrying the reason, and the other rows go on."""
    from models import catalog

    rows = []
    for robot_name in robots:
        for engine_name in engines:
            t0 = time.perf_counter()
            try:
                robot = catalog.get(robot_name)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    engine = load(engine_name, robot.path, robot.floating_base, robot=robot_name)
                new = identity_residuals(engine, sample_states(engine.model, samples, seed))
            except Exception as exc:  # noqa: BLE001 - the reason is the row
                new = [_row(robot_name, engine_name, "load", detail=f"error: {one_line(exc)}")]
            rows += new
            if progress:
                failed = [r["identity"] for r in new if r["passed"] is False]
                progress(f"{robot_name} × {engine_name}: {time.perf_counter() - t0:.1f} s, "
                         + (f"failed: {', '.join(failed)}" if failed else "no failures"))
    frame = pd.DataFrame(rows, columns=COLUMNS)
    frame["passed"] = frame["passed"].astype(object)  # True, False, or None: not measured
    return frame

