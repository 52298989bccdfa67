"""The report: ``report.md`` (readable alone), ``report.html`` (the same with plots, self-contained),
and the data: ``results.csv`` (one row per robot × mode × quantity × engine pair), ``timings.csv``,
``failures.csv`` (engines that refused a robot or a quantity, with the reason) and ``summary.json``.
Every number in them was measured in the run that wrote them.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import os
import platform
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from harness.quantities import QUANTITIES
from harness.runner import engine_status

BASELINE = "pinocchio"  # timings are reported as ratios to this engine, measured in the same run
# a worker report's timings -> their path: the engine's own calls, through the adapter, the reference batched
TIMING_PATHS = {"timings_native": "native", "timings": "adapter", "timings_batch": "batch1024"}
# the baseline's path a row's ratio is taken to: the row's own; a batch's, the engine's native call
RATIO_PATH = {"native": "native", "adapter": "adapter", "batch1024": "native"}
NATIVE_PATHS = ("native", "batch1024")  # what the engine (or the batched reference) itself costs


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


def _fmt(x: float) -> str:
    return "0" if x == 0 else f"{x:.1e}"


def failures(results: list[dict]) -> list[dict]:
    """Engines that produced nothing for a robot, or nothing for a quantity, and why."""
    out = []
    for r in results:
        t = r["task"]
        status = engine_status(r)
        if status:
            out.append({"robot": t["robot"], "engine": t["engine"], "mode": t["mode"], "quantity": "*",
                        "kind": "load", "reason": status})
            continue
        for q, s in r.get("quantities", {}).items():
            if s["status"] != "ok":
                out.append({"robot": t["robot"], "engine": t["engine"], "mode": t["mode"], "quantity": q,
                            "kind": s["status"], "reason": s["reason"]})
    return out


def timing_rows(results: list[dict]) -> list[dict]:
    """Median time per call per robot × engine × mode × quantity × ``path`` (``native``: the engine's
    own call, inputs already in its format; ``adapter``: through the harness's adapter, conversions
    included; ``batch1024``: the reference's time per state in a batch of 1024), with the ratio to
    :data:`BASELINE` on the same robot, mode and path (a batch: to the baseline's native call)."""
    rows = []
    for r in results:
        t = r["task"]
        for key, path in TIMING_PATHS.items():
            engine = t["engine"] + (" (batch 1024)" if path == "batch1024" else "")
            for q, s in r.get(key, {}).items():
                if "median" in s:
                    rows.append({"robot": t["robot"], "engine": engine, "path": path, "mode": t["mode"], "quantity": q,
                                 "median_us": s["median"] * 1e6, "q1_us": s["q1"] * 1e6, "q3_us": s["q3"] * 1e6,
                                 "min_us": s["min"] * 1e6})
    base = {(r["robot"], r["mode"], r["quantity"], r["path"]): r["median_us"] for r in rows if r["engine"] == BASELINE}
    for r in rows:
        b = base.get((r["robot"], r["mode"], r["quantity"], RATIO_PATH[r["path"]]))
        r["ratio_to_" + BASELINE] = r["median_us"] / b if b else None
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


def adapter_doc(engine: str) -> str:
    """The adapter module's docstring without its title line: the quirks it converts."""
    import importlib

    from harness.engines import registry

    module, _, _ = registry()[engine]
    try:
        doc = importlib.import_module(f"harness.engines.{module}" if "." not in module else module).__doc__ or ""
    except ImportError as exc:
        return f"(adapter not importable: {exc})"
    return doc.split("\n", 1)[-1].strip()


def _write_csv(path: Path, rows: list[dict]):
    keys = list(dict.fromkeys(k for r in rows for k in r)) if rows else ["empty"]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: ("; ".join(v) if isinstance(v, list) else v) for k, v in r.items()})


def _md_table(header: list[str], body: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def _heatmap_png(worst: dict, robots: list[str], mode: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qs = list(QUANTITIES)
    data = np.full((len(robots), len(qs)), np.nan)
    for i, robot in enumerate(robots):
        for j, q in enumerate(qs):
            r = worst.get((mode, robot, q))
            if r:
                data[i, j] = np.log10(max(r["max_rel"], 1e-17))
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * len(qs), 1.0 + 0.35 * len(robots)))
    im = ax.imshow(data, cmap="RdYlGn_r", vmin=-16, vmax=0, aspect="auto")
    ax.set_xticks(range(len(qs)), qs, rotation=40, ha="right", fontsize=8)
    ax.set_yticks(range(len(robots)), robots, fontsize=8)
    for i in range(len(robots)):
        for j in range(len(qs)):
            if np.isfinite(data[i, j]):
                ax.text(j, i, f"{data[i, j]:.0f}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, label="log10 worst error over engine pairs")
    ax.set_title(f"Worst disagreement between engines ({mode})", fontsize=10)
    return _png(fig)


def _timing_png(timings: list[dict], robots: list[str]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qs = ["mass_matrix", "bias", "forward_dynamics", "link_poses"]
    engines = list(dict.fromkeys(r["engine"] for r in timings))
    index = _timing_index(timings, "aligned")

    def medians(engine, q, path):
        return [index[key]["median_us"] if (key := (rb, engine, q, path)) in index else np.nan for rb in robots]

    fig, axes = plt.subplots(1, len(qs), figsize=(4 * len(qs), 1.2 + 0.1 * len(robots) * len(engines)), sharey=True,
                             layout="constrained")
    width = 0.8 / max(1, len(engines))
    for ax, q in zip(np.atleast_1d(axes), qs):
        for k, e in enumerate(engines):
            y = np.arange(len(robots)) + k * width
            ax.barh(y, medians(e, q, "adapter"), height=width, color=f"C{k}", alpha=0.35, hatch="///")
            ax.barh(y, medians(e, q, "native"), height=width, color=f"C{k}", label=e)
        ax.set_xscale("log")
        ax.set_title(q, fontsize=9)
        ax.set_xlabel("µs per call")
    ax0 = np.atleast_1d(axes)[0]
    ax0.set_yticks(np.arange(len(robots)) + 0.4 - width / 2, robots, fontsize=8)
    fig.legend(*ax0.get_legend_handles_labels(), loc="outside lower center", ncol=len(engines), fontsize=8)
    fig.suptitle("Time per call: solid, the engine's native call; hatched, through the adapter", fontsize=10)
    return _png(fig)


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def write_report(out_dir, cfg, results: list[dict], rows: list[dict], seconds: float, command: str,
                 extra_sections: list[tuple[str, str]] = (), extra_figures: list[str] = ()) -> dict:
    """Write every report file into ``out_dir``; return the summary (also ``summary.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fails, timings = failures(results), timing_rows(results)
    worst = agreement(rows)
    robots = list(dict.fromkeys(r.name for r in cfg.robots))
    versions = {}
    for r in results:
        if r.get("version"):
            versions[r["task"]["engine"]] = r["version"]
    meta = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "command": command,
            "machine": machine(), "engine_versions": versions, "seconds": round(seconds, 1),
            "samples": cfg.samples, "seed": cfg.seed, "modes": cfg.modes, "engines": cfg.engines,
            "robots": robots, "tolerances": {q.name: {"tolerance": q.tolerance, "unit": q.unit, "why": q.reason}
                                             for q in QUANTITIES.values()}}
    summary = {"meta": meta, "pairs_compared": len(rows), "pairs_failed": sum(not r["passed"] for r in rows),
               "agreement": [worst[k] for k in sorted(worst)], "failures": fails,
               "notes": {f"{r['task']['engine']}:{r['task']['robot']}:{r['task']['mode']}": r["notes"]
                         for r in results if r.get("notes")}}
    _write_csv(out / "results.csv", rows)
    _write_csv(out / "timings.csv", timings)
    _write_csv(out / "failures.csv", fails)
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))

    md = _markdown(meta, cfg, worst, rows, fails, timings, robots, extra_sections)
    (out / "report.md").write_text(md)
    figures = [_heatmap_png(worst, robots, mode) for mode in cfg.modes]
    if timings:
        figures.append(_timing_png(timings, robots))
    figures += list(extra_figures)
    (out / "report.html").write_text(_html(md, figures))
    return summary


def _markdown(meta, cfg, worst, rows, fails, timings, robots, extra_sections) -> str:
    m = meta["machine"]
    parts = [
        "# rbd-harness report",
        f"Generated {meta['date']} by `{meta['command']}` in {meta['seconds']} s on {m['cpu']} "
        f"({m['cores']} cores, {m['os']}), Python {m['python']}.",
        "Engine versions: " + ", ".join(f"{e} {v}" for e, v in meta["engine_versions"].items()) + ".",
        f"{cfg.samples} sampled states per robot (seed {cfg.seed}); modes: {', '.join(cfg.modes)}. "
        "q, v, τ in the project's convention (CONVENTIONS.md); errors are relative to the larger of the "
        "two results (poses: metres and radians). ✓ within the quantity's tolerance, ✗ not.",
    ]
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
        parts.append(_md_table(["robot"] + list(QUANTITIES), body))
    causes = {}
    for r in rows:
        if not r["passed"]:
            key = (r["mode"], r["robot"], r["quantity"])
            causes.setdefault(key, set()).update(r.get("causes") or [])
    parts.append("## Named causes of disagreement")
    if not causes:
        parts.append("Every compared quantity agreed within its tolerance.")
    else:
        by_robot: dict = {}
        for (mode, robot, q), cs in sorted(causes.items()):
            by_robot.setdefault((mode, robot), {}).setdefault(tuple(sorted(cs)), []).append(q)
        for (mode, robot), groups in by_robot.items():
            for cs, qs in groups.items():
                text = "; ".join(cs) if cs else "no imported-parameter difference found: an algorithm or convention difference"
                parts.append(f"- **{robot}** ({mode}) — {', '.join(qs)}: {text}")
    parts.append("## Engines that refused a robot or a quantity")
    refused = [f for f in fails if f["kind"] != "unsupported"]
    if refused:
        parts.append(_md_table(["robot", "engine", "mode", "quantity", "reason"],
                               [[f["robot"], f["engine"], f["mode"], f["quantity"], f["reason"][:300]] for f in refused]))
    else:
        parts.append("No engine refused a robot or failed on a quantity.")
    missing: dict = {}
    for f in fails:
        if f["kind"] == "unsupported":
            missing.setdefault((f["engine"], f["quantity"], f["reason"]), set()).add(f["robot"])
    for (engine, q, reason), robots_ in sorted(missing.items()):
        which = "every robot" if set(robots_) >= set(robots) else ", ".join(sorted(robots_))
        parts.append(f"- {engine} does not provide {q} ({reason}): {which}.")
    if timings:
        parts += _timing_sections(timings, robots, cfg.modes[0])
    for title, text in extra_sections:
        parts.append(f"## {title}\n{text}")
    parts.append("## What each adapter converts\nEach item silently breaks a naive comparison; the adapter "
                 "handles it at its boundary (harness/engines/<engine>.py).")
    for engine in meta["engine_versions"]:
        parts.append(f"**{engine}**: " + " ".join(adapter_doc(engine).split()))
    parts.append("## Tolerances\n" + _md_table(
        ["quantity", "tolerance", "why"],
        [[q.name, f"{q.tolerance:g} {q.unit}", q.reason] for q in QUANTITIES.values()]))
    notes = "Data: results.csv, timings.csv, failures.csv, summary.json (same folder)."
    return "\n\n".join(parts + [notes]) + "\n"


def _timing_sections(timings: list[dict], robots: list[str], mode: str) -> list[str]:
    """The timing section: per quantity, a robots × engines table of native times, each with its ratio
    to the baseline's native time and the time through the adapter."""
    parts = [f"## Timings: µs per call from Python (median over blocks; ×: ratio to {BASELINE} in this run)",
             "Each cell: the engine's native call, with the state already in the engine's format (converted "
             "once beforehand: `native_calls` in harness/engines/<engine>.py names the calls), what the engine "
             f"costs, with its ratio to {BASELINE}'s; then the same quantity through the adapter, which converts "
             "to and from the project's convention at every call (joint order, quaternions, frames, loops over "
             "links), what a call through the harness costs. PyBullet has no forward dynamics: its native time is "
             "its M and bias, then a numpy solve. The reference's batch column: time per state in a batch of "
             f"1024, ratio to {BASELINE}'s native call."]
    quantities = list(dict.fromkeys(r["quantity"] for r in timings if r["quantity"] != "_loop_overhead"))
    engines = list(dict.fromkeys(r["engine"] for r in timings))
    index = _timing_index(timings, mode)
    for q in quantities:
        body = [[robot] + [_timing_cell(index.get((robot, e, q, "native")), index.get((robot, e, q, "adapter")))
                           for e in engines] for robot in robots]
        parts.append(f"### {q}\n" + _md_table(["robot"] + engines, body))
    over = [t["median_us"] for t in timings if t["quantity"] == "_loop_overhead"]
    if over:
        parts.append(f"Empty-loop overhead of the timing loop: {np.median(over) * 1e3:.0f} ns per call (median), "
                     "included in the times above. Spread (interquartile range) per cell: timings.csv.")
    return parts


def _timing_cell(native: dict | None, adapter: dict | None) -> str:
    """``native µs (×ratio; adapter µs)``; "–" for a missing time."""
    ratio = native and native.get("ratio_to_" + BASELINE)
    notes = ([f"×{ratio:.2g}"] if ratio else []) + ([f"adapter {adapter['median_us']:.3g}"] if adapter else [])
    head = "–" if native is None else f"{native['median_us']:.3g}"
    return head + (f" ({'; '.join(notes)})" if notes else "")


def _html(md: str, figures: list[str]) -> str:
    """A self-contained page: the plots, then the markdown rendered as simple HTML."""
    body = []
    table: list[str] = []

    def flush():
        if table:
            rows = [[c.strip() for c in line.strip("|").split("|")] for line in table if not set(line) <= set("|-")]
            head, *rest = rows
            body.append("<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head) + "</tr>"
                        + "".join("<tr>" + "".join(f"<td class='{_cls(c)}'>{html.escape(c)}</td>" for c in r) + "</tr>"
                                  for r in rest) + "</table>")
            table.clear()

    for block in md.split("\n"):
        if block.startswith("|"):
            table.append(block)
            continue
        flush()
        if block.startswith("#"):
            level = len(block) - len(block.lstrip("#"))
            body.append(f"<h{level}>{html.escape(block.lstrip('# '))}</h{level}>")
            if level == 1:
                body += [f'<img src="data:image/png;base64,{f}"/>' for f in figures]
        elif block.startswith("- "):
            body.append(f"<li>{html.escape(block[2:])}</li>")
        elif block.strip():
            body.append(f"<p>{html.escape(block)}</p>")
    flush()
    style = ("body{font-family:sans-serif;max-width:1400px;margin:2em auto;font-size:14px}"
             "table{border-collapse:collapse;margin:1em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}"
             "td.bad{background:#fdd}td.good{background:#efe}img{max-width:100%;display:block;margin:1em 0}")
    return f"<!doctype html><meta charset='utf-8'><title>rbd-harness report</title><style>{style}</style>" + "\n".join(body)


def _cls(cell: str) -> str:
    return "bad" if "✗" in cell else ("good" if "✓" in cell else "")
