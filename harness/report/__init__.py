"""The output layer: every file the harness writes, from the experiments' data, through pandas.

The report: ``report.md`` (readable alone), ``report.html`` (the same rendered by markdown-it-py in
a jinja2 page, with a discrepancy heatmap, plots and row filters, self-contained), and the data:
``results.csv`` (one row per robot × mode × quantity × engine pair), ``timings.csv``,
``failures.csv`` (engines that refused a robot or a quantity, with the reason) and ``summary.json``;
the experiments' ``identities.csv``/``.json``, ``simulation.csv``/``.json``/``.md``/``_<robot>.png``
and ``loops.csv``/``.json`` (each ``write_*`` returns the report's :class:`Section` for it).
Every number in them was measured in the run that wrote them.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import sys
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from harness import identities, loops, simulate, verdicts
from harness.engines import engine_class
from harness.envs import parse_spec
from harness.quantities import ADAPTER_TOLERANCES, QUANTITIES
from harness.report import page
from harness.report.files import atomic, write_text
from harness.timing import MAX_ROUNDS, MIN_ROUNDS
from harness.worker import BATCH, TIMING_BUDGET
from harness.results import TaskResult

BASELINE = "pinocchio"  # timings are reported as ratios to this engine, measured in the same run
# a worker report's timings -> their path: the engine's own calls, through the adapter, the reference batched
TIMING_PATHS = {"timings_native": "native", "timings": "adapter", "timings_batch": "batch"}
# the baseline's path a row's ratio is taken to: the row's own; a batch's, the engine's native call
RATIO_PATH = {"native": "native", "adapter": "adapter", "batch": "native"}
NATIVE_PATHS = ("native", "batch")  # what the engine (or the batched reference) itself costs
FAILURE_COLUMNS = ["robot", "engine", "mode", "quantity", "kind", "reason"]
RESULT_COLUMNS = ["robot", "mode", "quantity", "engine_a", "engine_b", "max_abs", "max_rel", "median_rel", "tolerance",
                  "passed", "samples", "worst_sample"]
TIMING_COLUMNS = ["robot", "engine", "path", "mode", "quantity", "median_us", "q1_us", "q3_us", "min_us",
                  "ratio_to_" + BASELINE, "ratio_lo", "ratio_hi", "rounds"]


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "os": platform.platform(), "python": sys.version.split()[0]}


def harness_version() -> str | None:
    """This project's installed version (``summary.json``'s ``meta.harness_version``, which ``harness diff`` compares)."""
    try:
        return importlib.metadata.version("rbd-harness")
    except importlib.metadata.PackageNotFoundError:
        return None


def _fmt(x: float) -> str:
    return "0" if x == 0 else f"{x:.1e}"


def failures(results: list[TaskResult]) -> list[dict]:
    """Engines that produced nothing for a robot, or nothing for a quantity, and why."""
    out = []
    for r in results:
        t = r.task
        if r.failure:
            out.append({"robot": t["robot"], "engine": t["engine"], "mode": t["mode"], "quantity": "*",
                        "kind": "load", "reason": r.failure})
            continue
        for q, s in r.quantities.items():
            if s["status"] != "ok":
                out.append({"robot": t["robot"], "engine": t["engine"], "mode": t["mode"], "quantity": q,
                            "kind": s["status"], "reason": s["reason"]})
    return out


def timing_rows(results: list[TaskResult]) -> list[dict]:
    """Median time per call per robot × engine × mode × quantity × ``path`` (``native``: the engine's
    own call, inputs already in its format; ``adapter``: through the harness's adapter, conversions
    included; ``batch``: the reference's time per state in a batch of :data:`~harness.worker.BATCH`), with the ratio to
    :data:`BASELINE` on the same robot, mode and path (a batch: to the baseline's native call)."""
    rows = []
    for r in results:
        t = r.task
        for key, path in TIMING_PATHS.items():
            engine = t["engine"] + (f" (batch {BATCH})" if path == "batch" else "")
            for q, s in getattr(r, key).items():
                if "median" in s:
                    rows.append({"robot": t["robot"], "engine": engine, "path": path, "mode": t["mode"], "quantity": q,
                                 "median_us": s["median"] * 1e6, "q1_us": s["q1"] * 1e6, "q3_us": s["q3"] * 1e6,
                                 "min_us": s["min"] * 1e6, "ratio_lo": s.get("ratio_lo"), "ratio_hi": s.get("ratio_hi"),
                                 "rounds": s.get("blocks"), "ratio": s.get("ratio")})
    base = {(r["robot"], r["mode"], r["quantity"], r["path"]): r["median_us"] for r in rows if r["engine"] == BASELINE}
    for r in rows:  # the median of the per-round ratios where timed in rounds, else the ratio of the medians
        b = base.get((r["robot"], r["mode"], r["quantity"], RATIO_PATH[r["path"]]))
        paired = r.pop("ratio")
        r["ratio_to_" + BASELINE] = paired if paired is not None else (r["median_us"] / b if b else None)
        if r["engine"] == BASELINE:
            r["ratio_lo"] = r["ratio_hi"] = r["ratio_to_" + BASELINE]
    return rows


def _timing_index(timings: list[dict], mode: str) -> dict:
    """``{(robot, engine, quantity, "native" | "adapter"): row}`` of one mode; a batch row counts as native."""
    return {(r["robot"], r["engine"], r["quantity"], "native" if r["path"] in NATIVE_PATHS else r["path"]): r
            for r in timings if r["mode"] == mode}


def agreement(rows: list[dict]) -> dict:
    """``{(mode, robot, quantity): worst row}`` over engine pairs."""
    out = {}
    for r in rows:
        key = (r["mode"], r["robot"], r["quantity"])
        if key not in out or r["max_rel"] > out[key]["max_rel"]:
            out[key] = r
    return out


def adapter_converts(engine: str) -> list[str]:
    """What an adapter converts, in short sentences: its class's ``converts``, or, for an adapter
    without one, its module's docstring without the title line."""
    try:
        cls = engine_class(engine)
    except ImportError as exc:
        return [f"(adapter not importable: {exc})"]
    converts = getattr(cls, "converts", None)
    if converts:
        return list(converts)
    doc = sys.modules[cls.__module__].__doc__ or ""
    return [" ".join(doc.split("\n", 1)[-1].split())]


def _cell(value) -> object:
    return "; ".join(value) if isinstance(value, list) else value


def frame(rows, columns: list[str] | None = None) -> pd.DataFrame:
    """Rows (dicts) as a DataFrame, list values joined by "; " (the causes of a row)."""
    return pd.DataFrame([{k: _cell(v) for k, v in r.items()} for r in rows], columns=columns)


def write_csv(data, path: Path, columns: list[str] | None = None) -> Path:
    """A DataFrame (or rows) as CSV, without the index."""
    data = data if isinstance(data, pd.DataFrame) else frame(data, columns)
    with atomic(path) as tmp:
        data.to_csv(tmp, index=False)
    return path


def md_table(data: pd.DataFrame) -> str:
    """A DataFrame as a GitHub markdown table (cells as they are: no number parsing)."""
    return data.to_markdown(index=False, disable_numparse=True)


def text_table(data: pd.DataFrame) -> str:
    """A DataFrame as the fixed-width text a command prints (text left-aligned, no number parsing)."""
    return data.fillna("–").to_markdown(index=False, tablefmt="plain", disable_numparse=True)


@dataclass(frozen=True)
class Section:
    """A section of the report: title, markdown body and its figures (base64 PNGs, for the page)."""

    title: str
    markdown: str
    figures: tuple[str, ...] = field(default=(), repr=False)


def write_report(out_dir, cfg, results: list[TaskResult], rows: list[dict], seconds: float, command: str,
                 sections: list[Section] = (), judged: list = (), baseline=None, phases: dict | None = None) -> dict:
    """Write every report file into ``out_dir``; return the summary (also ``summary.json``).
    ``judged``: the per-engine :class:`~harness.verdicts.Verdict` list (:func:`harness.verdicts.judge`);
    with a ``baseline`` report folder, the report ends with the changes since it (:mod:`harness.diff`);
    ``phases``: ``{part of the run: (wall seconds, CPU seconds)}`` (``meta.phases``, and one line of the report)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fails, timings = failures(results), timing_rows(results)
    worst = agreement(rows)
    robots = list(dict.fromkeys(r.name for r in cfg.robots))
    versions = {}
    for r in results:
        if r.version:
            versions[r.engine] = r.version
    meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "command": command,
            "machine": machine(), "engine_versions": versions, "harness_version": harness_version(), "seconds": round(seconds, 1),
            "samples": cfg.samples, "seed": cfg.seed, "modes": cfg.modes, "engines": cfg.engines,
            "accuracy_on": f"the Dask cluster at {cfg.scheduler}" if cfg.executor == "dask" else "this machine",
            "timings_on": "this machine", "robots": robots, "phases": {k: {"seconds": round(w, 1), "cpu_seconds": round(c, 1)} for k, (w, c) in (phases or {}).items()},
            "timed": _timed(cfg, robots), "timing_budget_s": getattr(cfg, "timing_budget", None) or TIMING_BUDGET,
            "tolerances": {q.name: {"tolerance": q.tolerance, "unit": q.unit, "why": q.reason}
                                             for q in QUANTITIES.values()}}
    summary = {"meta": meta, "pairs_compared": len(rows), "pairs_failed": sum(not r["passed"] for r in rows),
               "agreement": [worst[k] for k in sorted(worst)], "failures": fails,
               "notes": {f"{r.engine}:{r.task['robot']}:{r.task['mode']}": r.notes for r in results if r.notes},
               "verdict": {"exit_code": verdicts.report_code(judged), "breakdown": verdicts.breakdown(judged, results),
                           "headline": verdicts.headline(judged)},
               "verdicts": _nested(judged)}
    _attach_causes(rows, judged)
    write_csv(rows, out / "results.csv", None if rows else RESULT_COLUMNS)  # "causes" only where one failed
    write_csv(timings, out / "timings.csv", TIMING_COLUMNS)
    write_csv(fails, out / "failures.csv", FAILURE_COLUMNS)
    write_text(out / "summary.json", json.dumps(summary, indent=1, default=float))
    if baseline is not None:
        from harness.report.changes import changes_section

        sections = [*sections, changes_section(baseline, out)]

    md = _markdown(meta, cfg, worst, rows, fails, timings, robots, sections, judged, results)
    write_text(out / "report.md", md)
    refused: dict = {}  # (mode, robot) -> the engines that refused the robot, marked in the figures
    for f in fails:
        if f["quantity"] == "*":
            refused.setdefault((f["mode"], f["robot"]), []).append(f["engine"])
    from harness.report import figures  # matplotlib: 0.5 s to import, paid where a figure is drawn

    pictures = [("Timings", figures.timing_png(timings, meta["timed"], _timing_index(timings, "aligned"),
                                               refused))] if timings else []
    pictures += [(s.title, f) for s in sections for f in s.figures]
    tolerances = {q.name: q.tolerance for q in QUANTITIES.values()}
    heatmaps = [page.heatmap(worst, robots, list(QUANTITIES), mode, tolerances, refused) for mode in cfg.modes]
    write_text(out / "report.html", page.render(md, heatmaps, pictures, tolerances))
    return summary


def _attach_causes(rows: list[dict], judged, top: int = 3) -> None:
    """Give each pair outside tolerance the largest findings of its engines (for results.csv and the
    heatmap's hover text)."""
    found = {(v.robot, v.mode, v.engine): v.diagnosis.findings for v in judged}
    for r in rows:
        if not r["passed"]:
            r["causes"] = [f"{e}: {f.message}" for e in (r["engine_a"], r["engine_b"])
                           for f in found.get((r["robot"], r["mode"], e), [])[:top]]


def _nested(judged) -> dict:
    """``{robot: {mode: {engine: diagnosis JSON}}}``: summary.json's per-engine verdicts."""
    out: dict = {}
    for v in judged:
        out.setdefault(v.robot, {}).setdefault(v.mode, {})[v.engine] = v.diagnosis.to_json()
    return out


def _verdict_section(judged, results) -> str:
    """The first screen: the verdict of every engine on every robot, then per engine what it got where
    it does not agree, with its top causes or reasons."""
    code = verdicts.report_code(judged)
    head = {0: "**Verdict: PASS**: no engine differs from the reference unexplained.",
            1: "**Verdict: FAIL**: an engine differs from the reference unexplained, or failed.",
            2: "**Verdict: nothing compared**: no engine besides the reference produced a result."}[code]
    # no heading: the page (page.render) puts what precedes the first heading above the figures
    # the matrix shows where each engine agrees; the lines say the rest, with causes and reasons
    return "\n".join([head, "", _verdict_matrix(judged), "",
                      *verdicts.headline(judged, kinds=[k for k in verdicts.LABELS if k != "agree"]), "",
                      verdicts.breakdown(judged, results) + ". Findings per engine and body: "
                      "*Findings* below; every verdict in summary.json (`verdicts`)."])


def _verdict_matrix(judged) -> str:
    """Robots × engines, each cell the engine's verdict in every mode (aligned first), as marks."""
    modes = list(dict.fromkeys(v.mode for v in judged))
    engines = list(dict.fromkeys(v.engine for v in judged))
    marks = {(v.robot, v.engine, v.mode): verdicts.VERDICT_MARKS[verdicts.label(v)] for v in judged}
    body = [[robot] + [" ".join(marks.get((robot, e, m), " ") for m in modes) for e in engines]
            for robot in dict.fromkeys(v.robot for v in judged)]
    legend = "; ".join(f"{mark} {verdicts.LABELS[k]}" for k, mark in verdicts.VERDICT_MARKS.items())
    return (md_table(pd.DataFrame(body, columns=["robot"] + engines)) +
            f"\n\nEach cell: {', then '.join(modes)}. {legend}.")


def _findings_section(judged, limit: int = 8) -> str:
    """Every engine that differs from the reference: its findings, largest first."""
    parts = ["## Findings: why an engine differs from the reference",
             "Each finding is proven: applied to the reference, which is run again; *size* is the largest "
             "relative error it alone accounts for. ✓ reproduced within tolerance, ✗ left unexplained."]
    differ = [v for v in judged if v.diagnosis.findings]
    if not differ:
        parts.append("No engine differs from the reference on any compared quantity.")
    for v in differ:
        d = v.diagnosis
        expected = ", every cause a known trait of the engine" if d.expected else ""
        parts.append(f"**{v.robot}** ({v.mode}) — {v.engine}: {d.verdict}{expected}\n\n" + "\n".join(
            f"- {f.size:.2e} {'✓' if f.explained else '✗'} `{f.kind}`: {f.message}" for f in d.findings[:limit])
            + (f"\n- … {len(d.findings) - limit} smaller findings in summary.json" if len(d.findings) > limit else ""))
    return "\n\n".join(parts)


def _fewer(results) -> str:
    """The robots compared on fewer states than asked (a large robot's values kept within a budget), and why."""
    fewer = {r.task["robot"]: r.task["fewer_states"] for r in results if r.task.get("fewer_states")}
    return "".join(f"; {robot}: {why}" for robot, why in sorted(fewer.items()))


def _markdown(meta, cfg, worst, rows, fails, timings, robots, sections: list[Section], judged=(), results=()) -> str:
    m = meta["machine"]
    parts = [
        "# rbd-harness report",
        _verdict_section(judged, results),
        f"Generated {meta['date']} by `{meta['command']}` in {meta['seconds']} s on {m['cpu']} "
        f"({m['cores']} cores, {m['os']}), Python {m['python']}.",
        "Engine versions: " + ", ".join(f"{e} {v}" for e, v in meta["engine_versions"].items()) + ".",
        f"{cfg.samples} sampled states per robot (seed {cfg.seed}){_fewer(results)}; modes: {', '.join(cfg.modes)}. "
        "q, v, τ in the project's convention (CONVENTIONS.md); errors are relative to the larger of the "
        "two results (poses: metres and radians). ✓ within the quantity's tolerance, ✗ not.",
        f"Accuracy tasks ran on {meta['accuracy_on']}; timings on {meta['timings_on']}, one process at a time.",
    ]
    if meta["phases"]:
        parts.append(_phases_line(meta["phases"]))
    for mode in cfg.modes:
        parts.append(f"## Agreement ({mode}): worst pair per robot and quantity")
        body = []
        for robot in robots:
            cells = []
            for q in QUANTITIES:
                r = worst.get((mode, robot, q))
                if r is None:
                    cells.append("–")
                else:
                    mark = "✓" if r["passed"] else "✗"
                    pair = "" if r["passed"] else f" {r['engine_a']}/{r['engine_b']}"
                    cells.append(f"{_fmt(r['max_rel'])} {mark}{pair}")
            body.append([robot] + cells)
        parts.append(md_table(pd.DataFrame(body, columns=["robot"] + list(QUANTITIES))))
    parts.append(_findings_section(judged))
    parts.append("## Engines that refused a robot or a quantity")
    refused = [f for f in fails if f["kind"] != "unsupported"]
    if refused:
        table = frame(refused, FAILURE_COLUMNS).drop(columns="kind")
        parts.append(md_table(table.assign(reason=table["reason"].map(verdicts.short_paths).str.slice(0, 300))))
    else:
        parts.append("No engine refused a robot or failed on a quantity.")
    missing: dict = {}
    for f in fails:
        if f["kind"] == "unsupported":
            missing.setdefault((f["engine"], f["quantity"], f["reason"]), set()).add(f["robot"])
    # what the reference itself refuses is not defined on the robot (Quantity.undefined_on): one line, every engine
    undefined = {(q, reason): robots_ for (engine, q, reason), robots_ in missing.items() if engine == "reference"}
    for (q, reason), robots_ in sorted(undefined.items()):
        parts.append(f"- {q} is not compared on any engine ({reason}): {', '.join(sorted(robots_))}.")
    for (engine, q, reason), robots_ in sorted(missing.items()):
        if (q, reason) in undefined:
            continue
        which = "every robot" if set(robots_) >= set(robots) else ", ".join(sorted(robots_))
        parts.append(f"- {engine} does not provide {q} ({reason}): {which}.")
    if timings:
        parts += _timing_sections(timings, meta["timed"], cfg.modes[0], meta["timing_budget_s"])
    untimed = [r for r in robots if r not in meta["timed"]]
    if timings and untimed:
        parts.append(f"Not timed, to keep a run of {len(robots)} robots within minutes: {', '.join(untimed)} "
                     f"({len(untimed)} of {len(robots)}; `--timed all` times every one, or name them).")
    pinned = [e for e in meta["engine_versions"] if parse_spec(e).version]
    if timings and pinned:
        parts.append(f"Not timed: {', '.join(pinned)}: a pinned version runs in its own environment, and the "
                     "timings interleave the engines of one process (ratios within one run, one process).")
    for section in sections:
        parts.append(f"## {section.title}\n{section.markdown}")
    parts.append("## What each adapter converts\nEach item silently breaks a naive comparison; the adapter "
                 "handles it at its boundary (`harness/engines/<engine>.py`).")
    for engine in dict.fromkeys(parse_spec(e).engine for e in meta["engine_versions"]):  # one per adapter
        parts.append(f"**{engine}**: " + " ".join(adapter_converts(engine)))
    parts.append("## Tolerances\n" + md_table(pd.DataFrame(
        [[q.name, f"{q.tolerance:g} {q.unit}", q.reason] for q in QUANTITIES.values()],
        columns=["quantity", "tolerance", "why"])))
    parts.append("Adapters' own tolerances, where a measured import difference keeps an engine from the "
                 "quantity's in aligned mode (the conformance suite, tests/test_conformance.py, holds them to "
                 "it; the tables above still compare with the quantity's tolerance):\n\n" + md_table(pd.DataFrame(
                     [[e, r, q, f"{tol:g} {QUANTITIES[q].unit}", why] for (e, r, q), (tol, why) in ADAPTER_TOLERANCES.items()],
                     columns=["engine", "robot", "quantity", "tolerance", "why"])))
    notes = "Data: results.csv, timings.csv, failures.csv, summary.json (same folder)."
    return "\n\n".join(parts + [notes]) + "\n"


RUN_PHASES = ("accuracy tasks", "comparing", "diagnosis", "waited for the sections", "timing")  # one after the other


def _phases_line(phases: dict) -> str:
    """Where the run's time went: its phases one after the other, then the physics sections' own seconds,
    each with its CPU seconds (those of its processes: on a machine others load too, the wall time is longer)."""
    def said(k):
        cpu = f" (CPU {phases[k]['cpu_seconds']:g})" if phases[k]["cpu_seconds"] else ""
        return f"{k} {phases[k]['seconds']:g}{cpu}"

    serial = [said(k) for k in RUN_PHASES if k in phases]
    beside = [said(k) for k in phases if k not in RUN_PHASES]
    return ("Where the time went (s): " + ", ".join(serial) + "." + (
        " Beside the accuracy tasks and the diagnosis, in processes of their own, two at a time (each section's "
        "parts together): " + ", ".join(beside) + "; the timings start once they have ended, and run alone."
        if beside else ""))


def _timed(cfg, robots: list[str]) -> list[str]:
    """The robots whose timings the run measured (``cfg.timed``; None: every one)."""
    chosen = getattr(cfg, "timed", None)
    return [r for r in robots if chosen is None or r in chosen] if cfg.timing and "aligned" in cfg.modes else []


def _timing_sections(timings: list[dict], robots: list[str], mode: str, budget: float = TIMING_BUDGET) -> list[str]:
    """The timing section: per quantity, a robots × engines table of native times, each with its ratio
    to the baseline's native time and the time through the adapter."""
    parts = [f"## Timings: µs per call from Python (median over blocks; ×: ratio to {BASELINE} in this run)",
             "Each cell: the engine's native call, with the state already in the engine's format (converted "
             "once beforehand: `native_calls` in `harness/engines/<engine>.py` names the calls), what the engine "
             f"costs, with its ratio to {BASELINE}'s; then the same quantity through the adapter, which converts "
             "to and from the project's convention at every call (joint order, quaternions, frames, loops over "
             "links), what a call through the harness costs. PyBullet has no forward dynamics: its native time is "
             "its M and bias, then a numpy solve. The reference's batch column: time per state in a batch of "
             f"{BATCH}, ratio to {BASELINE}'s native call."]
    quantities = list(dict.fromkeys(r["quantity"] for r in timings if r["quantity"] != "_loop_overhead"))
    engines = list(dict.fromkeys(r["engine"] for r in timings))
    index = _timing_index(timings, mode)
    for q in quantities:
        body = [[robot] + [_timing_cell(index.get((robot, e, q, "native")), index.get((robot, e, q, "adapter")))
                           for e in engines] for robot in robots]
        parts.append(f"### {q}\n" + md_table(pd.DataFrame(body, columns=["robot"] + engines)))
    over = [t["median_us"] for t in timings if t["quantity"] == "_loop_overhead"]
    if over:
        parts.append(f"Empty-loop overhead of the timing loop: {np.median(over) * 1e3:.0f} ns per call (median), "
                     "included in the times above. Spread (interquartile range) per cell: timings.csv.")
    paired = [t for t in timings if t.get("rounds") and t.get("ratio_lo") is not None and t["engine"] != BASELINE
              and t["path"] in NATIVE_PATHS]
    if paired:
        rounds = [t["rounds"] for t in paired]
        wide = sum(max(t["ratio_hi"] - t["ratio_to_" + BASELINE], t["ratio_to_" + BASELINE] - t["ratio_lo"])
                   > 0.03 * t["ratio_to_" + BASELINE] for t in paired)
        parts.append(f"Engines timed interleaved in rounds on this machine, one robot at a time (each ratio: the "
                     f"median of per-round ratios [its 95 % interval]), {min(rounds):.0f}–{max(rounds):.0f} rounds; "
                     f"after {MIN_ROUNDS} rounds an engine's call leaves them once its interval is within ±3 %, and they "
                     f"end when none is left, else at {MAX_ROUNDS} rounds or {budget:g} CPU s of rounds per robot" +
                     (f" (less than the {TIMING_BUDGET:g} s by default: fewer rounds, wider "
                                            "intervals)" if budget < TIMING_BUDGET else "") +
                     f": {wide} of {len(paired)} intervals are wider than ±3 %. A call through the adapter is timed "
                     f"in the first {MIN_ROUNDS} rounds only: it is the engine's call plus the conversions, and the engines are "
                     "compared on their native calls. The intervals are this run's: another run repeats these ratios "
                     f"at the same speed of the machine, which {BASELINE}'s own times above show (a VM's CPU can change "
                     "speed, and the engines do not slow alike); `harness diff` lists a robot whose "
                     f"{BASELINE} moved by more than 10 % with that factor.")
    return parts


def _timing_cell(native: dict | None, adapter: dict | None) -> str:
    """``native µs (×ratio [95 % interval]; adapter µs)``; "–" for a missing time."""
    ratio = native and native.get("ratio_to_" + BASELINE)
    lo, hi = (native.get("ratio_lo"), native.get("ratio_hi")) if native else (None, None)
    known = ratio and lo is not None and hi is not None and lo == lo and lo != hi
    interval = f" [{lo:.2g}–{hi:.2g}]" if known else ""
    notes = ([f"×{ratio:.2g}{interval}"] if ratio else []) + \
        ([f"adapter {adapter['median_us']:.3g}"] if adapter else [])
    head = "–" if native is None else f"{native['median_us']:.3g}"
    return head + (f" ({'; '.join(notes)})" if notes else "")


# ------------------------------------------------------------------ the experiments' outputs


def _mark(passed) -> str:
    return {True: "✓", False: "✗", None: "–"}[passed]


def identities_summary(rows: pd.DataFrame) -> str:
    """Engine × identity: the worst relative residual over robots (the one nearest its bound, with
    that bound), ✓ if every one is within its bound, "unsupported"/"error" where nothing was measured;
    then the robots or engines that failed to load."""
    names = [n for n in identities.IDENTITIES if (rows["identity"] == n).any()]
    table = []
    for engine, mine in rows.groupby("engine", sort=False):
        cells = {"engine": engine}
        for name in names:
            these = mine[mine["identity"] == name]
            measured = these[these["passed"].notna()]
            if len(measured):
                worst = measured.iloc[int(np.argmax([identities.bound_ratio(r, b) for r, b in
                                                     zip(measured["residual"], measured["bound"])]))]
                sign = "≤" if worst["passed"] else ">"
                cells[f"`{name}`"] = (f"{worst['residual']:.1e} {sign} {worst['bound']:.0e} "
                                      f"{_mark(bool(measured['passed'].all()))}")
            else:
                cells[f"`{name}`"] = ("unsupported" if these["detail"].str.startswith("unsupported").any()
                                      else "error")
        table.append(cells)
    loads = rows[rows["identity"] == "load"]
    failed = [f"- {r.engine} on {r.robot}: {r.detail}" for r in loads.itertuples()]
    return "\n".join([md_table(pd.DataFrame(table))] + ([""] + failed if failed else [])
                     + ["", identities.BLIND_SPOTS])


def identities_table(rows: pd.DataFrame) -> str:
    """The rows as ``harness identities`` prints them: residual and bound to two digits, ✓ ✗ or –."""
    return text_table(rows.assign(residual=rows["residual"].map(_sci), bound=rows["bound"].map(_sci),
                                  passed=rows["passed"].map(_mark)))


def write_identities(rows: pd.DataFrame, out: Path) -> Section:
    """``identities.csv`` and ``identities.json`` in ``out``; the report's section on them."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "identities.csv")
    write_text(out / "identities.json", rows.to_json(orient="records", indent=1, force_ascii=False))
    return Section("Physics identities (identities.csv)", identities_summary(rows))


def _sci(x, digits: int = 1) -> str:
    return "–" if x is None or pd.isna(x) else f"{x:.{digits}e}"


def _order_cell(o: dict) -> str:
    if o["fitted"] is None:
        return f"n/a ({o['expected']}; {o['points']} points in the window)"
    return f"{o['fitted']:.2f} ({o['expected']}) {_mark(verdicts.order_verdict(o))}"


def _run_name(r) -> str:
    name = f"{r.robot} / {r.engine} / {r.integrator}"
    return name if pd.isna(r.dt_ms) else f"{name} / dt = {r.dt_ms:g} ms"


def simulation_summary(rows: pd.DataFrame) -> str:
    """Per robot, a table of every engine:integrator (fitted order, then per dt: trajectory error /
    energy drift / µs of wall time per simulated second); what failed and why. ``rows``: what
    :func:`harness.simulate.run_simulation` returns."""
    config, dts_ms = rows.attrs["config"], [dt * 1e3 for dt in rows.attrs["config"]["dts_s"]]
    order_of = {(o["robot"], o["engine"], o["integrator"]): o for o in rows.attrs["orders"]}
    torque = config["torque"]
    forcing = f"joint torques uniform in ±{torque:g}" if torque else "τ = 0"
    window = simulate.FIT_WINDOW
    out = [f"Simulated {config['duration_s']:g} s from a seeded state (gravity, no contacts, "
           f"{forcing}); truth: {config['truth']}. Cells: trajectory error (max ‖q_true ⊖ q‖) / "
           "energy drift (max |ΔH| / max T) / µs wall per simulated second. Order: fitted (expected), "
           f"over errors in [{window[0]:g}, {window[1]:g}]; ✓ within ±{verdicts.ORDER_MARGIN:.0%} of the expected "
           f"order, ✗ not. Run time {rows.attrs['seconds']:.0f} s."]
    curves = simulate.curves(rows)
    for robot, info in rows.attrs["robots"].items():
        table = []
        for (rb, engine, integrator), pts in curves.items():
            if rb != robot:
                continue
            by_dt = {r.dt_ms: r for r in pts.itertuples()}
            table.append([engine, integrator, _order_cell(order_of[rb, engine, integrator])] + [
                f"{_sci(r.trajectory_error)} / {_sci(r.energy_drift)} / {r.wall_us_per_sim_s:.3g}"
                if (r := by_dt.get(dt)) else "–" for dt in dts_ms])
        columns = ["engine", "integrator", "order"] + [f"dt = {dt:g} ms" for dt in dts_ms]
        out += ["", f"**{robot}** (nq = {info['nq']}, nv = {info['nv']}; reference solution "
                    f"{info['seconds']:.1f} s, its own energy drift {info['energy_drift']:.0e})", "",
                md_table(pd.DataFrame(table, columns=columns))]
    failed = rows[rows["status"] != "ok"]
    if len(failed):
        out += ["", "Not simulated:"] + [f"- {_run_name(r)}: {r.status}: {r.reason}" for r in failed.itertuples()]
    return "\n".join(out)


def _simulation_pngs(rows: pd.DataFrame, out: Path) -> list[Path]:
    return [Path(out) / f"simulation_{robot}.png" for robot in rows.attrs["robots"]]


def draw_simulation(rows: pd.DataFrame, out: Path) -> list[Path]:
    """One ``simulation_<robot>.png`` per simulated robot of ``rows`` (what
    :func:`harness.simulate.run_simulation` returns, for some robots or all) in ``out``: a robot's
    figure is drawn from its rows alone, so the runs of single robots give the same files as one run
    of all of them."""
    from harness.report import figures

    pngs = _simulation_pngs(rows, out)
    for robot, path in zip(rows.attrs["robots"], pngs):
        figures.simulation_png(robot, rows, path)
    return pngs


def write_simulation(rows: pd.DataFrame, out: Path, drawn: bool = False) -> Section:
    """``simulation.csv`` (one row per robot × engine × integrator × dt, failures with their reason),
    ``simulation.json`` (everything: config, initial states, rows, fitted orders), ``simulation.md``
    (:func:`simulation_summary`) and one ``simulation_<robot>.png`` per robot in ``out`` (``drawn``:
    :func:`draw_simulation` has put them there already), from what :func:`harness.simulate.run_simulation`
    returns; the report's section on them, the PNGs as its figures."""
    import base64

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "simulation.csv")
    everything = {"config": rows.attrs["config"], "robots": rows.attrs["robots"],
                  "rows": json.loads(rows.to_json(orient="records")), "orders": rows.attrs["orders"],
                  "seconds": rows.attrs["seconds"]}
    write_text(out / "simulation.json", json.dumps(everything, indent=1, ensure_ascii=False))
    text = verdicts.simulation_code(rows.attrs["orders"], int((rows["status"] == "failed").sum()))[1] + "\n\n" + \
        simulation_summary(rows)
    write_text(out / "simulation.md", text + "\n")
    pngs = _simulation_pngs(rows, out) if drawn else draw_simulation(rows, out)
    return Section("Simulation: speed versus accuracy (simulation.csv)", text,
                   tuple(base64.b64encode(p.read_bytes()).decode() for p in pngs))


LOOP_COLUMNS = ["model", "engine", "quantity", "value", "vs_reference", "note"]


def loops_frame(result) -> pd.DataFrame:
    """The rows of :func:`harness.loops.run_loops` (a DataFrame, or a dict with ``rows``) as a DataFrame."""
    if isinstance(result, pd.DataFrame):
        return result
    return frame(result["rows"], LOOP_COLUMNS)


def loops_table(result) -> str:
    """The rows of :func:`harness.loops.run_loops` as ``harness loops`` prints them."""
    rows = loops_frame(result)
    return text_table(rows.assign(value=rows["value"].map(lambda x: _sci(x, 2)),
                                  vs_reference=rows["vs_reference"].map(lambda x: _sci(x, 2))))


def write_loops(result, out: Path) -> Section:
    """``loops.csv`` (the rows) and ``loops.json`` (everything, with the drift series) in ``out``; the
    report's section (:func:`harness.loops.summary_markdown`, which brings its own heading)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = loops_frame(result)
    write_csv(rows, out / "loops.csv")
    everything = result if isinstance(result, dict) else {
        "rows": json.loads(rows.to_json(orient="records")), **rows.attrs}
    write_text(out / "loops.json", json.dumps(everything, indent=1))
    text = loops.summary_markdown(result)
    verdict = verdicts.loops_code(rows)[1]
    return Section(text.splitlines()[0].lstrip("# ") + " (loops.csv)", verdict + "\n\n" + text.split("\n", 1)[1].strip())
