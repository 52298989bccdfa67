"""Per-engine verdicts against the reference, and the exit codes a CI gates on (issues 8, 9, 15).

:func:`judge` runs the diagnosis (:mod:`harness.diagnosis`) once per robot × mode × engine on the
arrays the workers saved, in the parent process: an engine within tolerance on every quantity is
``agree`` without a search, one that differs gets its findings, proven by re-running the reference.
An engine that raised when loading the robot is ``refused``; one whose worker crashed or hung, or
that failed on a quantity it should compute, is ``failed``.

:func:`exit_code` turns the verdicts into 0 (every engine agrees, or differs only by causes its
adapter lists in ``known_traits``), 1 (something unexplained, unexpected or failed) or 2 (nothing
was compared), with one line saying which.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass

import numpy as np

from harness.diagnosis import EngineDiagnosis, diagnose_engine
from harness.engines import engine_class
from harness.envs import parse_spec
from harness.results import TaskResult
from harness.sampling import read_model, sample_states

# what the runner writes as the failure of a worker that never finished (a crash or a hang) or never
# started (a pinned version without an environment): failures of the run, not refusals of the engine
_WORKER_FAILURES = ("the worker process crashed", "timed out after", "no environment: ")


@dataclass
class Verdict:
    """One engine on one robot and mode: its diagnosis against the reference."""

    robot: str
    mode: str
    diagnosis: EngineDiagnosis

    @property
    def engine(self) -> str:
        return self.diagnosis.engine

    @property
    def verdict(self) -> str:
        return self.diagnosis.verdict

    def known(self, strict: bool = False) -> bool:
        """Does this verdict let a CI pass: agree, or (not ``strict``) explained by known traits only?"""
        d = self.diagnosis
        return d.verdict == "agree" or (not strict and d.verdict == "explained" and d.expected)

    def to_json(self) -> dict:
        return {"robot": self.robot, "mode": self.mode, "engine": self.engine, **self.diagnosis.to_json()}


def known_traits(engine: str) -> dict:
    """The adapter's ``known_traits`` (finding kind -> why it is expected of that engine)."""
    try:
        return dict(getattr(engine_class(parse_spec(engine).engine), "known_traits", {}) or {})
    except ImportError:
        return {}


def _status(result: TaskResult):
    """``(verdict, reason)`` for an engine that produced nothing or failed a quantity, else None."""
    if result.failure:
        crashed = result.failure.startswith(_WORKER_FAILURES) or result.traceback
        return ("failed" if crashed else "refused"), result.failure
    errors = [f"{q}: {s['reason']}" for q, s in result.quantities.items() if s["status"] == "error"]
    return ("failed", "; ".join(errors)) if errors else None


def _compared(arrays: dict) -> dict:
    """The arrays that hold values (a robot without moving joints has empty Jacobians and matrices)."""
    return {k: v for k, v in arrays.items() if np.size(v)}


def judge(results: list[TaskResult], cache_dir=None) -> list[Verdict]:
    """One :class:`Verdict` per robot × mode × engine other than the reference, in the results' order
    (``refused`` where the reference refused the URDF, ``failed`` where it crashed; robots and modes the
    reference was not run on are not judged); with ``cache_dir``, each diagnosis is stored there and read back next time."""
    refs = {(r.task["robot"], r.task["mode"]): r for r in results if r.engine == "reference"}
    setups: dict = {}
    ref_arrays: dict = {}  # the reference's arrays once a robot and mode (large ones are read at each access)
    out = []
    for r in results:
        key = (r.task["robot"], r.task["mode"])
        if r.engine == "reference" or key not in refs:
            continue
        if refs[key].failure:  # nothing to judge against: the engine is not compared
            # a URDF the reference refuses (bad input, said why) refuses the row; a reference that crashed fails it
            verdict = _status(refs[key])[0]
            why = (f"not compared: the reference {'refuses this URDF' if verdict == 'refused' else 'produced nothing'} "
                   f"({refs[key].failure})")
            out.append(Verdict(*key, diagnose_engine(None, None, r.engine, None, None, None, status=(verdict, why))))
            continue
        traits = known_traits(r.engine)
        status = _status(r)
        if r.failure:
            out.append(Verdict(*key, diagnose_engine(None, None, r.engine, None, None, None, status=status)))
            continue
        t = refs[key].task  # the modes of a robot read one file and sample the same states: set up once
        drawn = (t["urdf"], t["floating_base"], t["samples"], t["seed"])
        if drawn not in setups:
            setups[drawn] = _setup(refs[key])
        model, states = setups[drawn]
        if key not in ref_arrays:
            ref_arrays[key] = _compared(refs[key].arrays)
        ref = ref_arrays[key]
        d = diagnose_engine(model, r.task["urdf"], r.engine, states, ref, _compared(r.arrays),
                            body_parameters=r.body_parameters, notes=r.notes, known_traits=traits, cache_dir=cache_dir)
        if status is not None:  # failed on a quantity: the findings stay, the verdict says it failed
            d.verdict, d.reason, d.expected = "failed", status[1], False
        out.append(Verdict(*key, d))
    return out


def _setup(ref: TaskResult):
    """The reference model and the stacked sampled states of a task, as its worker had them."""
    t = ref.task
    model = read_model(t["urdf"], t["floating_base"])
    listed = sample_states(model, t["samples"], t["seed"])
    return model, {k: np.array([getattr(s, k) for s in listed]) for k in ("q", "v", "a", "tau")}


def compared(verdicts: list[Verdict]) -> list[Verdict]:
    """The verdicts of engines compared with the reference on at least one quantity."""
    return [v for v in verdicts if v.diagnosis.quantities]


def exit_code(verdicts: list[Verdict], strict: bool = False) -> tuple[int, str]:
    """``(code, one line)``: 2 when no engine was compared with the reference on any quantity; 1 when
    an engine failed, disagrees, or (``strict``: at all) differs by causes not among its known traits;
    else 0."""
    if not compared(verdicts):
        refused = [f"{v.engine} ({v.mode}): {v.diagnosis.reason}" for v in verdicts if v.diagnosis.reason]
        why = ("no engine besides the reference was run" if not verdicts else
               "every engine refused or failed: " + "; ".join(refused)[:300])
        return 2, f"nothing compared: {why}"
    counts = Counter(v.verdict for v in verdicts)
    said = ", ".join(f"{n} {k}" for k, n in counts.items())
    bad = [v for v in verdicts if v.verdict in ("disagree", "failed")]
    if bad:
        return 1, f"FAIL: {said} ({', '.join(sorted({f'{v.engine} {v.verdict}' for v in bad}))})"
    unknown = [v for v in verdicts if v.verdict == "explained" and not v.known(strict)]
    if unknown:
        how = "--strict: explained differences fail" if strict else "explained by causes not among its known traits"
        return 1, f"FAIL: {said}; {', '.join(sorted({v.engine for v in unknown}))} {how}"
    return 0, f"PASS: {said}"


def report_code(verdicts: list[Verdict]) -> int:
    """The report's exit code: 2 when nothing was compared, 1 when an engine disagrees unexplained or
    failed, else 0 (differences explained by proven causes pass, expected or not: the report names them)."""
    if not compared(verdicts):
        return 2
    return 1 if any(v.verdict in ("disagree", "failed") for v in verdicts) else 0


# ------------------------------------------------------------------ what a person reads first

LABELS = {"agree": "agrees", "expected": "differs only by named, expected importer behaviour",
          "explained": "differs by named causes not listed as expected of it", "disagree": "differs UNEXPLAINED",
          "failed": "FAILED", "refused": "refused"}
# one mark per verdict (the report's robots × engines matrix; its HTML colours each)
VERDICT_MARKS = {"agree": "✓", "expected": "≈", "explained": "!", "disagree": "✗", "failed": "✗✗", "refused": "–"}


def label(v: Verdict) -> str:
    """The verdict's key in :data:`LABELS`: an explained verdict whose causes are all expected is ``expected``."""
    return "expected" if v.verdict == "explained" and v.diagnosis.expected else v.verdict


def headline(verdicts: list[Verdict], causes: int = 3, kinds=tuple(LABELS)) -> list[str]:
    """Per engine, one line per kind of verdict it got: the robots concerned (each robot once, its
    modes after it; "every robot, both modes" when it is all of them) and its largest causes, or the
    reasons of a refusal with file paths cut to the file's name (the full reason is in summary.json):
    the first screen of ``check`` and of the report (``kinds``: the verdicts given a line)."""
    lines = []
    engines = list(dict.fromkeys(v.engine for v in verdicts))
    everywhere = {(v.robot, v.mode) for v in verdicts}
    for engine in engines:
        mine = [v for v in verdicts if v.engine == engine]
        for kind in kinds:
            these = [v for v in mine if label(v) == kind]
            if not these:
                continue
            text = f"- **{engine}** {LABELS[kind]}: {_where(these, everywhere)}"
            if kind in ("failed", "refused"):
                text += " — " + "; ".join(dict.fromkeys(short_paths(v.diagnosis.reason or "")[:160] for v in these))
            else:
                top = sorted((f for v in these for f in v.diagnosis.findings), key=lambda f: -f.size)
                named = list(dict.fromkeys(f.kind + ("" if f.explained else " (unexplained)") for f in top))
                if named:
                    text += " — top causes: " + ", ".join(named[:causes])
            lines.append(text)
    return lines


def _where(these: list[Verdict], everywhere: set) -> str:
    """``panda (aligned, as_loaded), z1 (as_loaded)``; "every robot" when ``these`` cover all of ``everywhere``."""
    modes = list(dict.fromkeys(m for _, m in everywhere))
    if {(v.robot, v.mode) for v in these} == everywhere and len(everywhere) > len(modes):
        return "every robot" + (", both modes" if len(modes) == 2 else f" ({', '.join(modes)})")
    robots: dict = {}
    for v in these:
        robots.setdefault(v.robot, []).append(v.mode)
    return ", ".join(f"{robot} ({', '.join(dict.fromkeys(m))})" for robot, m in robots.items())


def short_paths(text: str) -> str:
    """``text`` with every absolute file path cut to the file's name (``/…/site-packages/…/talos.urdf:521``
    → ``talos.urdf:521``): what a person reads; the full text stays in the JSON and CSV."""
    return re.sub(r"(?<![\w.:/])/(?:[^\s/:'\"]+/)+([^\s/:'\"]+)", r"\1", text)


def findings_lines(v: Verdict, limit: int | None = None) -> list[str]:
    """The findings of one verdict, largest first, each with its size and whether it is proven."""
    fs = v.diagnosis.findings[:limit] if limit else v.diagnosis.findings
    out = [f"{f.size:9.2e}  {f.kind:22} {'' if f.explained else 'UNEXPLAINED '}{f.message}" for f in fs]
    if limit and len(v.diagnosis.findings) > limit:
        out.append(f"… and {len(v.diagnosis.findings) - limit} smaller findings (--json for all)")
    return out


def breakdown(verdicts: list[Verdict], results: list[TaskResult]) -> str:
    """The verdicts counted per mode and kind, and the engines' unsupported quantities and refusals:
    the closing line of ``harness report``."""
    parts = []
    for mode in dict.fromkeys(v.mode for v in verdicts):
        c = Counter(label(v) for v in verdicts if v.mode == mode)
        parts.append(f"{mode}: " + ", ".join(f"{c[k]} {k if k != 'expected' else 'explained (expected)'}"
                                             for k in LABELS if c[k]))
    unsupported = sum(s["status"] == "unsupported" for r in results for s in r.quantities.values())
    return "; ".join(parts) + f"; {unsupported} quantities an engine does not provide"


# ------------------------------------------------------------------ the experiments' verdicts

# a fitted order of convergence passes within ±25 % of its integrator's order: the default sweep's
# coarse steps are not all asymptotic (measured: RK4 on double_pendulum fits 4.68, errors up to 1.3e-2;
# Störmer–Verlet 1.86; Euler 0.96–1.02)
ORDER_MARGIN = 0.25


def order_verdict(order: dict) -> bool | None:
    """An order row of :func:`harness.simulate.orders`: True when its fitted order is within
    :data:`ORDER_MARGIN` of the expected one, False when not, None when either is missing (fewer than
    two errors in the fit window, e.g. RK4 already at the reference solution's own accuracy)."""
    if order.get("fitted") is None or order.get("expected") is None:
        return None
    return abs(order["fitted"] - order["expected"]) <= ORDER_MARGIN * order["expected"]


def simulation_code(orders: list[dict], rows_failed: int = 0) -> tuple[int, str]:
    """``(exit code, one line)`` of ``harness simulate``: 1 when a fitted order misses its integrator's
    or a run failed, else 0."""
    judged = [(o, order_verdict(o)) for o in orders]
    bad = [f"{o['robot']}/{o['engine']}/{o['integrator']} {o['fitted']:.2f} (expected {o['expected']})"
           for o, ok in judged if ok is False]
    unmeasured = sum(ok is None for _, ok in judged)
    passed = sum(ok is True for _, ok in judged)
    said = (f"{passed} orders within ±{ORDER_MARGIN:.0%} of their integrator's, {len(bad)} not"
            + (f", {unmeasured} not measurable (under two errors in the fit window)" if unmeasured else "")
            + (f", {rows_failed} runs failed" if rows_failed else ""))
    if bad or rows_failed:
        return 1, f"FAIL: {said}" + (f": {'; '.join(bad)}" if bad else "")
    return 0, f"PASS: {said}"


# kinematic loops: what each kind of solver is expected to hold (measured on the default loops, 1 ms
# steps over 1 s: the exact KKT solvers' drift 1.5e-8 m and q̈ 2e-15 from the reference's; the
# engines' soft or velocity-level constraints drift at most 1.6e-2 m, MuJoCo's default softness)
EXACT_SOLVERS = ("reference", "pinocchio")
EXACT_QDD, EXACT_CONSTRAINT_ACC, EXACT_DRIFT = 1e-9, 1e-9, 1e-6  # relative; m/s²; m
ENGINE_DRIFT = 5e-2  # m over one second, any engine's own loop closure


def loop_bound(engine: str, quantity: str) -> float | None:
    """The bound a loop row is held to (see the constants above), None for what is only reported."""
    exact = engine in EXACT_SOLVERS
    if quantity.startswith("drift"):
        return EXACT_DRIFT if exact else ENGINE_DRIFT
    if exact and quantity in ("qdd", "qdd_rest"):
        return EXACT_QDD
    if exact and quantity == "constraint_acc":
        return EXACT_CONSTRAINT_ACC
    return None


def loops_code(frame) -> tuple[int, str]:
    """``(exit code, one line)`` of ``harness loops`` (rows of :func:`harness.loops.run_loops`): 1 when
    a row exceeds its bound or an installed engine could not run, else 0."""
    bad, exceeded, held = [], 0, 0
    for r in frame.itertuples():
        if r.quantity == "not_run":
            if r.note != "not installed":
                bad.append(f"{r.model}/{r.engine}: {r.note}")
            continue
        bound = loop_bound(r.engine, r.quantity)
        if bound is None:
            continue
        value = r.vs_reference if r.quantity in ("qdd", "qdd_rest") else r.value
        held += 1
        if not value <= bound:
            exceeded += 1
            bad.append(f"{r.model}/{r.engine} {r.quantity} {value:.2e} > {bound:g}")
    said = (f"{held - exceeded} of {held} bounded rows within their bounds (exact solvers: q̈ {EXACT_QDD:g} "
            f"relative, drift {EXACT_DRIFT:g} m; engines' closures: drift {ENGINE_DRIFT:g} m over 1 s)")
    return (1, f"FAIL: {said}: {'; '.join(bad)}") if bad else (0, f"PASS: {said}")
