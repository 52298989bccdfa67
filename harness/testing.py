"""Cross-engine checks of your own URDF in your pytest suite (the ``pytest11`` plugin ``rbd_harness``).

In a test::

    from harness.testing import assert_engines_agree

    def test_my_robot():
        assert_engines_agree("urdf/my_robot.urdf", engines=["pinocchio", "mujoco"], floating_base=True)

fails with the diagnosis's findings (which body, joint or parameter, engine value against the URDF's)
as its message. On the command line, ``pytest --rbd-urdf urdf/my_robot.urdf [--rbd-engines LIST]
[--rbd-baseline DIR]`` adds one test per engine × quantity, ``urdf/my_robot.urdf::engines_agree[my_robot-mujoco-mass_matrix]``;
``--junitxml`` gives CI its report. The engines run as ``harness check`` runs them (the runner, each
engine in its own worker process) and are diagnosed by :func:`harness.diagnosis.diagnose_engine`.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import time
import types
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import reference as rd
from harness import engines as engine_registry
from harness.diagnosis import EngineDiagnosis, diagnose_engine
from harness.diagnosis.findings import AFFECTS, DYNAMICS
from harness.quantities import QUANTITIES
from harness.runner import RunConfig, compare, run_tasks
from harness.sampling import sample_states


@dataclass
class Run:
    """One URDF run through the runner: the configuration, the task results, the pairwise rows and
    each engine's diagnosis ``{(robot, mode, engine): EngineDiagnosis}``."""

    cfg: RunConfig
    results: list
    rows: list[dict]
    diagnoses: dict[tuple, EngineDiagnosis]
    seconds: float


def diagnose_results(results) -> dict[tuple, EngineDiagnosis]:
    """Each engine's :class:`~harness.diagnosis.EngineDiagnosis` against the reference's result of the
    same robot and mode, from the runner's task results (the states drawn again by the one sampler)."""
    out = {}
    refs = {(r.task["robot"], r.task["mode"]): r for r in results if r.engine == "reference" and not r.failure}
    for r in results:
        t = r.task
        ref = refs.get((t["robot"], t["mode"]))
        if r.engine == "reference" or ref is None:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = rd.load_urdf(t["urdf"], t["floating_base"])
        listed = sample_states(model, t["samples"], t["seed"])
        states = {k: np.array([getattr(s, k) for s in listed]) for k in ("q", "v", "a", "tau")}
        status = ("failed", r.failure) if r.failure else None
        traits = getattr(engine_registry.engine_class(r.engine), "known_traits", {})
        out[(t["robot"], t["mode"], r.engine)] = diagnose_engine(
            model, t["urdf"], r.engine, states, ref.arrays, r.arrays, body_parameters=r.body_parameters,
            notes=r.notes, known_traits=traits, status=status)
    return out


def _scratch(prefix: str) -> str:
    """A temporary folder that lives as long as this process (a :class:`Run`'s results are read from its
    runs folder on demand), then is removed: a test suite calling :func:`run` leaves nothing in ``/tmp``."""
    path = tempfile.mkdtemp(prefix=prefix)
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path


def run(urdf, engines=None, floating_base: bool = False, mode: str = "aligned", samples: int = 20, seed: int = 0,
        timeout: float = 300.0, cache_dir=None) -> Run:
    """Run ``engines`` (default: every installed one) and the reference on ``urdf`` and diagnose each.
    A URDF the reference cannot read raises :class:`reference.URDFError` (file, element, reason)."""
    path = Path(urdf).resolve()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rd.load_urdf(path, floating_base=floating_base)
    robot = types.SimpleNamespace(name=path.stem, path=path, floating_base=floating_base, source=str(urdf))
    chosen = engines or [e for e, v in engine_registry.available().items() if v]
    cfg = RunConfig(robots=[robot], engines=["reference"] + [e for e in chosen if e != "reference"], modes=[mode],
                    samples=samples, seed=seed, timing=False, timeout=timeout,
                    cache_dir=Path(cache_dir or _scratch("rbd-harness-runs-")))
    t0 = time.perf_counter()
    results = run_tasks(cfg)
    rows = compare(results, cfg.quantities)
    return Run(cfg, results, rows, diagnose_results(results), time.perf_counter() - t0)


def accepted(d: EngineDiagnosis, quantity: str | None = None, strict: bool = False) -> bool:
    """Whether an engine (or one of its quantities) passes: it agrees, or every difference is
    explained by its adapter's known traits (``expected``; ``strict``: only agreement passes)."""
    if d.verdict in ("failed", "refused"):
        return False
    verdict = d.verdict if quantity is None else d.quantities[quantity]["verdict"]
    return verdict == "agree" or (verdict == "explained" and d.expected and not strict)


def explain(robot: str, mode: str, d: EngineDiagnosis, quantity: str | None = None) -> str:
    """The failure message: the verdict, the errors, then each finding (on ``quantity``'s, if given)."""
    if d.verdict in ("failed", "refused"):
        return f"{robot} ({mode}): {d.engine} {d.verdict}: {d.reason}"
    names = [quantity] if quantity else [q for q, v in d.quantities.items() if v["verdict"] != "agree"]
    lines = [f"{robot} ({mode}): {d.engine} {d.verdict}" + ("" if not d.expected else " (expected: known traits)")]
    lines += [f"  {q}: error {d.quantities[q]['error']:.3g} (tolerance {d.quantities[q]['tolerance']:g}), "
              f"{d.quantities[q]['verdict']}" for q in names]
    for f in d.findings:
        if quantity is None or quantity in AFFECTS.get(f.kind, DYNAMICS) or f.parameter == quantity:
            lines.append(f"  finding {f.kind}{'' if f.explained else ' (unexplained)'}: {f.message}")
    return "\n".join(lines)


def assert_engines_agree(urdf, engines=None, floating_base: bool = False, mode: str = "aligned",
                         samples: int = 20, seed: int = 0, strict: bool = False) -> Run:
    """Fail (AssertionError) unless every engine agrees with the reference on ``urdf``, or differs only
    by its adapter's known traits (``strict``: agreement only); the message lists the findings."""
    result = run(urdf, engines, floating_base, mode, samples, seed)
    bad = [explain(robot, m, d) for (robot, m, _), d in result.diagnoses.items() if not accepted(d, strict=strict)]
    if bad:
        raise AssertionError("engines disagree with the reference:\n" + "\n".join(bad))
    return result


# ------------------------------------------------------------------ the plugin


def pytest_addoption(parser):
    group = parser.getgroup("rbd-harness", "cross-engine dynamics checks of a URDF (rbd-harness)")
    group.addoption("--rbd-urdf", action="append", default=[], metavar="PATH",
                    help="a URDF to check: one test per engine × quantity (repeatable)")
    group.addoption("--rbd-engines", metavar="LIST", help="comma-separated engines (default: every installed one)")
    group.addoption("--rbd-floating-base", action="store_true", help="attach the URDF's root by a free joint")
    group.addoption("--rbd-mode", default="aligned", choices=["aligned", "as_loaded"],
                    help="aligned: the same dynamic parameters for every engine; as_loaded: each engine's importer")
    group.addoption("--rbd-samples", type=int, default=20, help="sampled states (default 20)")
    group.addoption("--rbd-strict", action="store_true", help="known engine traits fail too")
    group.addoption("--rbd-baseline", metavar="DIR",
                    help="a report folder (e.g. written by --rbd-report): a change `harness diff` calls a "
                         "regression fails the test of its engine and quantity")
    group.addoption("--rbd-report", metavar="DIR",
                    help="write this run as a report folder (report.md, summary.json, results.csv): the next baseline")


class Disagreement(AssertionError):
    pass


class UrdfFile(pytest.File):
    """The tests of one ``--rbd-urdf``: engines × quantities, run together on first use."""

    def collect(self):
        opt = self.config.getoption
        chosen = [e.strip() for e in (opt("rbd_engines") or "").split(",") if e.strip()]
        self.engines = chosen or [e for e, v in engine_registry.available().items() if v and e != "reference"]
        self.outcome = None
        for engine in self.engines:
            for quantity in QUANTITIES:
                yield EngineQuantity.from_parent(self, name=f"engines_agree[{self.path.stem}-{engine}-{quantity}]",
                                                 engine=engine, quantity=quantity)

    def outcome_once(self):
        """``(run, regressions {(engine, quantity | None): [messages]})``, computed by the first test."""
        if self.outcome is None:
            opt = self.config.getoption
            result = run(self.path, self.engines, opt("rbd_floating_base"), opt("rbd_mode"), opt("rbd_samples"))
            self.outcome = (result, self._regressions(result))
        return self.outcome

    def _regressions(self, result: Run) -> dict:
        opt = self.config.getoption
        out_dir, baseline = opt("rbd_report"), opt("rbd_baseline")
        if not (out_dir or baseline):
            return {}
        from harness import diff, report

        out_dir = Path(out_dir or _scratch("rbd-harness-report-"))
        report.write_report(out_dir, result.cfg, result.results, result.rows, result.seconds,
                            f"pytest --rbd-urdf {self.path}")
        if not baseline:
            return {}
        found: dict = {}
        for c in diff.diff(diff.load(baseline), diff.load(out_dir)).changes:
            if c.regression and c.robot in (None, self.path.stem):
                found.setdefault((c.engine, c.quantity), []).append(f"since the baseline {baseline}: {c.message}")
        return found


class EngineQuantity(pytest.Item):
    def __init__(self, *, engine: str, quantity: str, **kw):
        super().__init__(**kw)
        self.engine, self.quantity = engine, quantity

    def runtest(self):
        result, regressions = self.parent.outcome_once()
        robot, mode = self.parent.path.stem, self.config.getoption("rbd_mode")
        d = result.diagnoses.get((robot, mode, self.engine))
        if d is None:
            raise Disagreement(f"{robot}: no result for {self.engine} (the reference failed)")
        if d.verdict not in ("failed", "refused") and self.quantity not in d.quantities:
            status = next((r.quantities.get(self.quantity, {}) for r in result.results if r.engine == self.engine), {})
            pytest.skip(f"{self.engine} {self.quantity}: {status.get('reason', 'not computed')}")
        problems = [] if accepted(d, self.quantity, self.config.getoption("rbd_strict")) else \
            [explain(robot, mode, d, None if d.verdict in ("failed", "refused") else self.quantity)]
        problems += regressions.get((self.engine, self.quantity), []) + regressions.get((self.engine, None), [])
        if problems:
            raise Disagreement("\n".join(problems))

    def repr_failure(self, excinfo):
        if isinstance(excinfo.value, Disagreement):
            return str(excinfo.value)
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.parent.path, None, f"{self.engine} {self.quantity}"


@pytest.hookimpl(tryfirst=True)  # before -k / -m deselect
def pytest_collection_modifyitems(session, config, items):
    valid = engine_registry.registry()
    bad = [e for e in (config.getoption("rbd_engines") or "").split(",") if e.strip() and e.strip() not in valid]
    if bad:
        raise pytest.UsageError(f"--rbd-engines: unknown engine {bad[0].strip()!r}; valid: {', '.join(valid)}")
    for urdf in config.getoption("rbd_urdf"):
        path = Path(urdf).resolve()
        if not path.is_file():
            raise pytest.UsageError(f"--rbd-urdf {urdf}: no such file")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                rd.load_urdf(path, floating_base=config.getoption("rbd_floating_base"))
        except rd.URDFError as exc:
            raise pytest.UsageError(f"--rbd-urdf {exc}") from None
        items.extend(UrdfFile.from_parent(session, path=path).collect())
