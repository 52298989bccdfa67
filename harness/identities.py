"""Physics identities that need no ground truth, checked on every engine through its adapter.

Each engine is checked against *itself* (its own M, bias, gravity, energies and dynamics, in the
project's convention), on the run's sampled states (:func:`harness.worker.sample_states`).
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
  integrated by RK4 (STEPS = 50 steps of DT = 1 ms), and ``ΔH`` is compared with the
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
- no finite differences (symmetry, KE, inverse of forward): ``EXACT`` = 1e-9 of
  :mod:`harness.quantities`, what two double-precision formulations of one model reach.

A row's ``passed`` is None where nothing was measured: ``detail`` then starts with
``unsupported:`` (the engine lacks a quantity) or ``error:``.
"""

from __future__ import annotations

import csv
import json
import sys
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np

import reference as rd
from harness.engines import Unsupported, available, load
from harness.quantities import EXACT
from harness.worker import one_line, sample_states
from reference import lagrangian
from reference.spatial import quat_to_matrix

EPS = np.finfo(float).eps
H = lagrangian.FD_STEP
DT, STEPS = 1e-3, 50
SAFETY = 10.0
DEFAULT_ROBOTS = "double_pendulum,panda,solo12"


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


def _relative(a, b) -> float:
    return _max(np.asarray(a) - b) / max(_max(a), _max(b), 1e-300)


def _ratio(residual: float, bound: float) -> float:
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
    return Check(_relative(a, b), EXACT, f"{what}; bound: double-precision tolerance EXACT={EXACT:g}")


# -- the identities: each (engine, state) -> Check, raising Unsupported where the engine lacks a quantity

def mass_matrix_spd(engine, s) -> Check:
    M = engine.mass_matrix(s["q"])
    lam = np.linalg.eigvalsh(0.5 * (M + M.T))
    check = _exact(M, M.T, f"λ_min={lam[0]:.3g}, λ_min/λ_max={lam[0] / lam[-1]:.1e}")
    return check._replace(holds=bool(lam[0] > engine.nv * EPS * lam[-1]))


def christoffel_bias(engine, s) -> Check:
    q, v, m = s["q"], s["v"], engine.model
    M, P = _batched(engine.mass_matrix), _batched(engine.potential_energy)
    has_pe = _supports(engine.potential_energy, q)
    size = 1.5 * _max(engine.mass_matrix(q)) * np.abs(v).sum() ** 2 + (abs(engine.potential_energy(q)) if has_pe else 0)

    def estimate(h):
        gravity = lagrangian.gravity_from_potential(m, q, h, P) if has_pe else engine.gravity(q)
        return lagrangian.coriolis_from_christoffel(m, q, v, h, M) + gravity

    what = "c(Γ of M) + ∂P/∂q" if has_pe else "c(Γ of M) + the engine's gravity (it has no potential energy)"
    return _central_difference(estimate, engine.bias(q, v), size, f"|f|={size:.3g}, {what}")


def gravity_potential(engine, s) -> Check:
    q, P = s["q"], _batched(engine.potential_energy)
    size = abs(engine.potential_energy(q))
    return _central_difference(lambda h: lagrangian.gravity_from_potential(engine.model, q, h, P),
                               engine.gravity(q), size, f"|f|=|P|={size:.3g}")


def mdot_2c_skew(engine, s) -> Check:
    q, v, m = s["q"], s["v"], engine.model
    M, g = engine.mass_matrix(q), engine.gravity(q)

    def c_chart(w):  # the Coriolis vector in the chart at ξ = 0 (lagrangian.coriolis_from_christoffel)
        return engine.bias(q, w) - g + M @ lagrangian._chart_drift(m, w)

    C = np.array([c_chart(v + e) - c_chart(v - e) for e in np.eye(engine.nv)]).T / 4
    size = _max(M) * np.abs(v).sum()
    M_of = _batched(engine.mass_matrix)
    return _central_difference(lambda h: lagrangian.mass_matrix_rate(m, q, v, h, M_of), C + C.T, size,
                               f"|f|={size:.3g}, Ṁ vs C + Cᵀ, C from the bias")


def kinetic_energy(engine, s) -> Check:
    q, v = s["q"], s["v"]
    return _exact(engine.kinetic_energy(q, v), 0.5 * v @ engine.mass_matrix(q) @ v, "KE vs ½q̇ᵀMq̇")


def inverse_forward(engine, s) -> Check:
    q, v, tau = s["q"], s["v"], s["tau"]
    a = engine.forward_dynamics(q, v, tau)
    return _exact(engine.inverse_dynamics(q, v, a), tau, "ID(q, q̇, FD(q, q̇, τ)) vs τ")


def _rk4(engine, q0, v0, accel, dt: float, steps: int) -> list:
    """States ``(q, v)`` along RK4 steps of ``q̈ = accel(q, v)``, in the chart ξ around q0 (true
    coordinates there, ``ξ̇ = T(ξ)⁻¹ v``), so that it is fourth order on a floating base too."""
    m = engine.model

    def f(xi, v):
        return np.linalg.solve(lagrangian.chart_tangent(m, xi), v), accel(rd.integrate(m, q0, xi), v)

    xi, v = np.zeros(engine.nv), np.asarray(v0, float)
    out = [(np.asarray(q0, float), v)]
    for _ in range(steps):
        k1 = f(xi, v)
        k2 = f(xi + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1])
        k3 = f(xi + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1])
        k4 = f(xi + dt * k3[0], v + dt * k3[1])
        xi = xi + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append((rd.integrate(m, q0, xi), v))
    return out


def _trajectories(engine, s, accel, observe):
    """``observe(states, dt)`` on the RK4 trajectory of STEPS steps of DT, and of STEPS/2 of 2·DT."""
    return [observe(_rk4(engine, s["q"], s["v"], accel, DT * k, STEPS // k), DT * k) for k in (1, 2)]


def power_balance(engine, s) -> Check:
    tau = s["tau"]
    has_ke, has_pe = _supports(engine.kinetic_energy, s["q"], s["v"]), _supports(engine.potential_energy, s["q"])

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
        worst = max(checks, key=lambda c: (not c.holds, _ratio(c.residual, c.bound)))
        rows.append(_row(engine.robot, engine.name, name, worst.residual, worst.bound,
                         all(c.passed for c in checks), worst.detail))
    return rows


def run_identities(robots: list[str], engines: list[str], samples: int = 5, seed: int = 0,
                   progress=None) -> list[dict]:
    """Every identity for robots × engines (catalog names), in this process; an engine or robot that
    fails to load is one row carrying the reason, and the other rows go on."""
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
    return rows


def _mark(passed) -> str:
    return {True: "✓", False: "✗", None: "–"}[passed]


def table(rows: list[dict]) -> str:
    """The rows as printed by ``harness identities``."""
    lines = [f"{'robot':16} {'engine':10} {'identity':18} {'residual':>9} {'bound':>9}  ok  detail"]
    for r in rows:
        nums = f"{r['residual']:9.1e} {r['bound']:9.1e}" if r["residual"] is not None else " " * 19
        lines.append(f"{r['robot']:16} {r['engine']:10} {r['identity']:18} {nums}  {_mark(r['passed'])}   "
                     f"{r['detail']}")
    return "\n".join(lines)


def summary_markdown(rows: list[dict]) -> str:
    """Engine × identity: the worst relative residual over robots (the one nearest its bound, with
    that bound), ✓ if every one is within its bound, "unsupported"/"error" where nothing was measured."""
    names = [n for n in IDENTITIES if any(r["identity"] == n for r in rows)]
    out = ["| engine | " + " | ".join(f"`{n}`" for n in names) + " |", "|---|" + "---|" * len(names)]
    for engine in dict.fromkeys(r["engine"] for r in rows):
        cells = []
        for name in names:
            mine = [r for r in rows if r["engine"] == engine and r["identity"] == name]
            measured = [r for r in mine if r["passed"] is not None]
            if measured:
                worst = max(measured, key=lambda r: _ratio(r["residual"], r["bound"]))
                sign = "≤" if worst["passed"] else ">"
                cells.append(f"{worst['residual']:.1e} {sign} {worst['bound']:.0e} "
                             f"{_mark(all(r['passed'] for r in measured))}")
            else:
                cells.append("unsupported" if any(r["detail"].startswith("unsupported") for r in mine) else "error")
        out.append(f"| {engine} | " + " | ".join(cells) + " |")
    failed_loads = [f"- {r['engine']} on {r['robot']}: {r['detail']}" for r in rows if r["identity"] == "load"]
    return "\n".join(out + ([""] + failed_loads if failed_loads else []))


def write(rows: list[dict], out: Path):
    """``identities.csv`` and ``identities.json`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "identities.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "identities.json").write_text(json.dumps(rows, indent=1, ensure_ascii=False))


def cmd_identities(args) -> int:
    """Physics identities (no ground truth needed) per engine: residual, bound, verdict; exit 1 on a failure."""
    from harness.cli import _csv

    names = _csv(args.engines) if args.engines else [e for e, v in available().items() if v]
    rows = run_identities(_csv(args.robots), names, args.samples, args.seed,
                          None if args.quiet else lambda m: print(m, file=sys.stderr))
    print(table(rows))
    if args.out:
        write(rows, Path(args.out))
    return 1 if any(r["passed"] is False for r in rows) else 0


def add_parser(subparsers):
    p = subparsers.add_parser("identities", help=cmd_identities.__doc__, description=cmd_identities.__doc__)
    p.add_argument("--robots", default=DEFAULT_ROBOTS,
                   help=f"comma-separated catalog names (default {DEFAULT_ROBOTS})")
    p.add_argument("--engines", help="comma-separated engines (default: every installed one)")
    p.add_argument("--samples", type=int, default=5, help="sampled states per robot (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled states (default 0)")
    p.add_argument("--out", help="folder for identities.csv and identities.json")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(fn=cmd_identities)
    return p
