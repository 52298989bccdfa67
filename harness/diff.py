"""What changed between two reports (``harness diff OLD NEW``, ``harness report --baseline DIR``).

A report is a folder ``harness report`` wrote (or its ``summary.json``; ``results.csv`` and
``timings.csv`` are read from next to it where they are). Per robot × mode × quantity × engine:

- ``coverage``: robots, modes or engines that only one of the two reports ran (listed once, their rows
  not compared), and other sampled states (samples, seed);
- ``verdict``: the engine's verdict on the quantity against the reference (the diagnosis's
  ``agree``/``explained``/``disagree`` where summary.json has the per-engine blocks, otherwise
  ``agree``/``disagree`` from results.csv); worse is a regression;
- ``error``: the engine's largest relative error against the reference moved by more than
  ``factor`` (errors below :data:`FLOOR` of their tolerance count as that floor: rounding); larger
  is a regression;
- ``finding``: a diagnosis finding (kind, link, joint, parameter) that appeared (a regression) or
  vanished, when both summaries have the diagnosis (an older one without it is compared without them);
- ``refusal``: an engine that newly refuses a robot or a quantity (a regression), or no longer does;
- ``version``: engine and project versions (listed);
- ``timing``: a ratio to Pinocchio whose interval in one report does not overlap its interval in the
  other (each ratio's interval from the measured quartiles, or the run's own ``ratio_lo``/``ratio_hi``
  where timings.csv has them) and that moved by more than :data:`TIMING_SHIFT`; slower is a regression
  only with ``fail_on_slower``: timings from two machines are not comparable. Nor from one machine at
  two speeds: where the baseline's own calls on a robot took more than :data:`TIMING_SHIFT` longer or
  shorter in one report (:func:`baseline_speeds`), that is listed, and a slower ratio on that robot is
  not a regression (see :data:`TIMING_SHIFT`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pandas as pd

from harness.verdicts import short_paths

FLOOR = 1e-3  # of a quantity's tolerance: errors below are rounding (they differ by machine), compared as this floor
RANK = {"agree": 0, "explained": 1, "disagree": 2, "failed": 2, "refused": 2}
TIMING_BASELINE = "pinocchio"
# a timing ratio also has to move by more than this to be listed: two identical runs on one machine keep
# 95-97 % of their ratios within ±10 % (benchmarks/repeatability.py), while one run's own interval is
# ±3 %, so intervals alone listed 357 of the default report's ratios between two runs of the same code
TIMING_SHIFT = 0.10
# ... and only at one speed of the machine. This VM's CPU runs in speed states (Pinocchio's crba on
# talos_reduced 5.2, 7.4 or 9.0 µs in timing processes seconds apart, the same code; busy loops on the
# other core moved it by under 4 %: the host, not this machine's load), and the engines do not slow alike:
# over the 528 pairs of 33 such timing processes per robot (every engine; the worker's rounds and variants
# of its sub-blocks), the native calls' ratios kept within ±10 % 88-90 % of the time when Pinocchio's own
# times moved less than 5 %, 37-57 % when they moved more than 40 % (panda, talos_reduced, 2026-12-20;
# benchmarks/speed_states.py). So where the baseline's own calls moved by more than TIMING_SHIFT on a
# robot, its ratios are listed with that, and are not regressions.
KINDS = ("coverage", "verdict", "error", "finding", "refusal", "version", "timing")


class BadReport(ValueError):
    """Not a report: the message is the one line the CLI prints."""


@dataclass
class Report:
    path: Path
    summary: dict
    results: pd.DataFrame
    timings: pd.DataFrame


def _csv(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(path) if path.is_file() else pd.DataFrame()
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise BadReport(f"{path}: not a report's CSV ({str(exc).splitlines()[0]})") from None


def load(path) -> Report:
    """The report in folder ``path`` (or the folder of the ``summary.json`` given)."""
    path = Path(path)
    folder = path.parent if path.name == "summary.json" else path
    summary_path = folder / "summary.json"
    if not folder.exists():
        raise BadReport(f"{folder}: no such folder")
    if not summary_path.is_file():
        raise BadReport(f"{path}: not a report (give a folder `harness report --out` wrote, or its summary.json)")
    try:
        summary = json.loads(summary_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BadReport(f"{summary_path}: not JSON ({exc})") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("meta"), dict):
        raise BadReport(f"{summary_path}: not a report's summary (no 'meta' object)")
    return Report(folder, summary, _csv(folder / "results.csv"), _csv(folder / "timings.csv"))


@dataclass
class Change:
    kind: str  # one of KINDS
    robot: str | None
    mode: str | None
    quantity: str | None
    engine: str | None
    old: object
    new: object
    regression: bool
    message: str


@dataclass
class Diff:
    old: str
    new: str
    factor: float
    changes: list[Change] = field(default_factory=list)

    @property
    def regression(self) -> bool:
        return any(c.regression for c in self.changes)

    def to_json(self) -> dict:
        return {"old": self.old, "new": self.new, "factor": self.factor, "regression": self.regression,
                "changes": [asdict(c) for c in self.changes]}

    def markdown(self) -> str:
        from harness.report import md_table

        n = sum(c.regression for c in self.changes)
        head = (f"{self.old} → {self.new}: {len(self.changes)} change(s), {n} regression(s) "
                f"(errors compared at a factor of {self.factor:g})")
        if not self.changes:
            return head + "\n\nNothing changed."
        parts = [head]
        for kind in KINDS:
            mine = [c for c in self.changes if c.kind == kind]
            if mine:
                table = pd.DataFrame([{"": "✗" if c.regression else "", "robot": c.robot or "", "mode": c.mode or "",
                                       "quantity": c.quantity or "", "engine": c.engine or "", "change": c.message}
                                      for c in mine])
                parts.append(f"### {kind} ({len(mine)})\n\n{md_table(table)}")
        return "\n\n".join(parts)


# ------------------------------------------------------------------ what each report says, keyed alike


def diagnoses(summary: dict) -> dict[tuple, dict]:
    """``{(robot, mode, engine): block}`` of the per-engine diagnosis blocks (``{"verdict", "findings",
    "quantities"}``) in ``summary["verdicts"]`` (as ``harness report`` writes it): a list of blocks with ``robot``, ``mode`` and ``engine``,
    or nested ``{robot: {mode: {engine: block}}}``; empty for an older summary without them."""
    data = summary.get("verdicts") or {}
    if isinstance(data, list):
        return {(b["robot"], b["mode"], b["engine"]): b for b in data if isinstance(b, dict) and "engine" in b}
    return {(r, m, e): b for r, modes in data.items() if isinstance(modes, dict)
            for m, engs in modes.items() if isinstance(engs, dict) for e, b in engs.items() if isinstance(b, dict)}


def _errors(report: Report, with_diagnosis: bool = True) -> dict[tuple, dict]:
    """``{(robot, mode, quantity, engine): {"error", "tolerance", "verdict"}}`` against the reference
    (the diagnosis's verdicts where ``with_diagnosis``, else results.csv's agree/disagree)."""
    out = {}
    res = report.results
    if not res.empty and {"engine_a", "engine_b", "max_rel"} <= set(res.columns):
        for r in res[res["engine_a"] == "reference"].itertuples(index=False):
            out[(r.robot, r.mode, r.quantity, r.engine_b)] = {
                "error": float(r.max_rel), "tolerance": float(r.tolerance),
                "verdict": "agree" if str(r.passed) == "True" else "disagree"}
    for (robot, mode, engine), block in (diagnoses(report.summary) if with_diagnosis else {}).items():
        for q, v in (block.get("quantities") or {}).items():
            out[(robot, mode, q, engine)] = {"error": v.get("error"), "tolerance": v.get("tolerance"),
                                             "verdict": v.get("verdict")}
    return out


def _engine_verdicts(report: Report) -> dict[tuple, dict]:
    """``{(robot, mode, engine): block}`` of engines that produced nothing (failed or refused)."""
    return {k: b for k, b in diagnoses(report.summary).items() if b.get("verdict") in ("failed", "refused")}


def _findings(report: Report) -> dict[tuple, dict]:
    out = {}
    for (robot, mode, engine), block in diagnoses(report.summary).items():
        for f in block.get("findings") or []:
            out[(robot, mode, engine, f.get("kind"), f.get("link"), f.get("joint"), f.get("parameter"))] = f
    return out


def _refusals(report: Report) -> dict[tuple, dict]:
    return {(f["robot"], f["mode"], f["quantity"], f["engine"]): f for f in report.summary.get("failures") or []}


def _versions(report: Report) -> dict[str, str]:
    meta = report.summary["meta"]
    out = dict(meta.get("engine_versions") or {})
    if meta.get("harness_version"):
        out["rbd-harness"] = meta["harness_version"]
    return out


def baseline_speeds(old: pd.DataFrame, new: pd.DataFrame) -> dict[tuple, tuple[float, int]]:
    """``{(robot, mode): (f, n)}`` from two timings tables: how many times longer the baseline engine's own
    native calls on that robot took in ``new`` than in ``old``, the median of the ``n`` quantities both timed."""
    def native(t: pd.DataFrame) -> dict:
        if t.empty or "median_us" not in t.columns:
            return {}
        t = t[(t["engine"] == TIMING_BASELINE) & (t["path"] == "native") & (t["median_us"] > 0)]
        return {(r.robot, r.mode, r.quantity): r.median_us for r in t.itertuples(index=False)}
    a, b = native(old), native(new)
    per: dict = {}
    for key in a.keys() & b.keys():
        per.setdefault(key[:2], []).append(b[key] / a[key])
    return {key: (float(pd.Series(f).median()), len(f)) for key, f in per.items()}


def speed_moved(f: float) -> bool:
    """Whether a :func:`baseline_speeds` factor says the baseline's own calls moved by more than
    :data:`TIMING_SHIFT`, either way: the two reports timed at different speeds of the machine."""
    return max(f, 1 / f) > 1 + TIMING_SHIFT


def _ratio_intervals(report: Report) -> dict[tuple, tuple[float, float, float]]:
    """``{(robot, mode, quantity, engine, path): (ratio, lo, hi)}``: each timing's ratio to
    :data:`TIMING_BASELINE` and its interval (the run's own, or quartile over quartile)."""
    t = report.timings
    ratio = f"ratio_to_{TIMING_BASELINE}"
    if t.empty or ratio not in t.columns:
        return {}
    t = t[t[ratio].notna() & (t["engine"] != TIMING_BASELINE) & ~t["quantity"].str.startswith("_")]  # not the loop's own
    if {"ratio_lo", "ratio_hi"} <= set(t.columns):
        lo, hi = t["ratio_lo"], t["ratio_hi"]
    else:  # the engine's quartiles over the baseline's, the baseline row the ratio was taken to
        lo, hi = t[ratio] * t["q1_us"] / t["median_us"], t[ratio] * t["q3_us"] / t["median_us"]
        base = report.timings[report.timings["engine"] == TIMING_BASELINE]
        spread = {(b.robot, b.mode, b.quantity, b.path): (b.q1_us / b.median_us, b.q3_us / b.median_us)
                  for b in base.itertuples(index=False)}
        path = t["path"].map(lambda p: "native" if p.startswith("batch") else p)  # older reports: "batch1024"
        keys = list(zip(t["robot"], t["mode"], t["quantity"], path))
        lo = lo / [spread.get(k, (1.0, 1.0))[1] for k in keys]
        hi = hi / [spread.get(k, (1.0, 1.0))[0] for k in keys]
    return {(r.robot, r.mode, r.quantity, r.engine, r.path): (float(getattr(r, ratio)), float(a), float(b))
            for r, a, b in zip(t.itertuples(index=False), lo, hi)}


# ------------------------------------------------------------------ the comparison


def _sci(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2e}"


def diff(old: Report, new: Report, factor: float = 10.0, fail_on_slower: bool = False) -> Diff:
    """Every change from ``old`` to ``new`` (see the module docstring)."""
    out = Diff(str(old.path), str(new.path), factor)
    add = out.changes.append
    ran = {}
    for what in ("robots", "modes", "engines"):
        a, b = (list(r.summary["meta"].get(what) or []) for r in (old, new))
        ran[what] = set(a) & set(b)
        for side, only in (("old", [x for x in a if x not in b]), ("new", [x for x in b if x not in a])):
            if only:
                add(Change("coverage", None, None, None, None, only if side == "old" else None,
                           only if side == "new" else None, False, f"{what} only in the {side} report: {', '.join(only)}"))
    for setting in ("samples", "seed"):
        a, b = (r.summary["meta"].get(setting) for r in (old, new))
        if a != b:
            add(Change("coverage", None, None, None, None, a, b, False,
                       f"{setting} {a} → {b}: the errors are over other states"))

    def both(key):  # (robot, mode, ..., engine) both reports ran
        engine = key[-1].split(" (")[0]
        return key[0] in ran["robots"] and key[1] in ran["modes"] and (engine in ran["engines"] or not ran["engines"])

    with_findings = bool(diagnoses(old.summary)) and bool(diagnoses(new.summary))  # both newer than findings
    a, b = ({k: v for k, v in _errors(r, with_findings).items() if both(k)} for r in (old, new))
    for key in sorted(a.keys() & b.keys()):
        robot, mode, q, engine = key
        o, n = a[key], b[key]
        if o["verdict"] != n["verdict"]:
            worse = RANK.get(n["verdict"], 2) > RANK.get(o["verdict"], 2)
            add(Change("verdict", robot, mode, q, engine, o["verdict"], n["verdict"], worse,
                       f"{o['verdict']} → {n['verdict']} (error {_sci(o['error'])} → {_sci(n['error'])}, "
                       f"tolerance {n['tolerance']:g})"))
        elif o["error"] is not None and n["error"] is not None:
            floor = FLOOR * (n["tolerance"] or 1.0)
            moved = max(n["error"], floor) / max(o["error"], floor)
            if moved > factor or moved < 1 / factor:
                add(Change("error", robot, mode, q, engine, o["error"], n["error"], moved > factor,
                           f"error {_sci(o['error'])} → {_sci(n['error'])} (×{moved:.3g}; tolerance {n['tolerance']:g})"))
    refused = _refusals(old).keys() | _refusals(new).keys()
    for key in sorted(a.keys() ^ b.keys()):
        robot, mode, q, engine = key
        if key in refused or (robot, mode, "*", engine) in refused:
            continue  # a refusal, listed below
        gone = key in a
        v = (a if gone else b)[key]["verdict"]
        add(Change("verdict", robot, mode, q, engine, v if gone else None, None if gone else v, False,
                   f"no longer compared (was {v})" if gone else f"newly compared: {v}"))

    a, b = ({k: v for k, v in _engine_verdicts(r).items() if both(k) and with_findings} for r in (old, new))
    for key in sorted(b.keys() - a.keys()):
        add(Change("verdict", key[0], key[1], None, key[2], None, b[key]["verdict"], True,
                   f"{b[key]['verdict']}: {b[key].get('reason', '')}"))

    a, b = ({k: v for k, v in _findings(r).items() if both(k[:3]) and with_findings} for r in (old, new))
    for key in sorted(a.keys() ^ b.keys(), key=str):
        robot, mode, engine = key[:3]
        appeared = key in b
        f = (b if appeared else a)[key]
        add(Change("finding", robot, mode, f.get("parameter") if f.get("kind") == "unknown" else None, engine,
                   None if appeared else f.get("message"), f.get("message") if appeared else None, appeared,
                   f"{'appeared' if appeared else 'vanished'}: {f.get('kind')}: {f.get('message')}"))

    a, b = ({k: v for k, v in _refusals(r).items() if both(k)} for r in (old, new))
    for key in sorted(a.keys() | b.keys()):
        robot, mode, q, engine = key
        o, n = a.get(key), b.get(key)
        if o and n and short_paths(o.get("reason") or "") == short_paths(n.get("reason") or ""):
            continue  # the same reason, wherever the two runs had their files (a clone's own venv)
        if o and n:
            add(Change("refusal", robot, mode, q, engine, o["reason"], n["reason"], False,
                       f"reason changed: {o['reason']} → {n['reason']}"))
        elif n:
            add(Change("refusal", robot, mode, q, engine, None, n["reason"], True, f"newly refused ({n['kind']}): {n['reason']}"))
        else:
            add(Change("refusal", robot, mode, q, engine, o["reason"], None, False, f"no longer refused (was: {o['reason']})"))

    a, b = _versions(old), _versions(new)
    for name in sorted(n for n in a.keys() | b.keys() if n in ran["engines"] or n == "rbd-harness"):
        if a.get(name) != b.get(name):
            add(Change("version", None, None, None, name, a.get(name), b.get(name), False,
                       f"{name} {a.get(name) or 'absent'} → {b.get(name) or 'absent'}"))

    moved = {}  # (robot, mode): the baseline's own speed factor, where it moved by more than TIMING_SHIFT
    for (robot, mode), (f, n) in sorted(baseline_speeds(old.timings, new.timings).items()):
        if both((robot, mode, None, TIMING_BASELINE)) and speed_moved(f):
            moved[robot, mode] = f
            add(Change("timing", robot, mode, None, f"{TIMING_BASELINE} (native)", None, f, False,
                       f"{TIMING_BASELINE}'s own calls took ×{f:.2f} the old report's (median of {n} quantities): "
                       f"the machine ran at another speed (or {TIMING_BASELINE} changed), and the engines do not "
                       f"slow alike: this robot's ratios are not compared as regressions"))
    a, b = ({k: v for k, v in _ratio_intervals(r).items() if both(k[:4])} for r in (old, new))
    for key in sorted(a.keys() & b.keys()):
        robot, mode, q, engine, path = key
        (r0, lo0, hi0), (r1, lo1, hi1) = a[key], b[key]
        if (lo1 > hi0 or hi1 < lo0) and abs(r1 / r0 - 1) > TIMING_SHIFT:
            slower = lo1 > hi0
            speed = moved.get((robot, mode))
            add(Change("timing", robot, mode, q, f"{engine} ({path})", r0, r1, slower and fail_on_slower and not speed,
                       f"ratio to {TIMING_BASELINE} {r0:.3g} [{lo0:.3g}, {hi0:.3g}] → {r1:.3g} [{lo1:.3g}, {hi1:.3g}] "
                       f"({'slower' if slower else 'faster'}" + (f"; {TIMING_BASELINE} itself ×{speed:.2f})" if speed else ")")))
    return out
