"""``report.html``: the markdown report rendered by markdown-it-py (CommonMark with tables) in a
jinja2 page, self-contained (figures inline as base64 PNGs, no external resource), read top-down:

- the title, the verdict (the markdown's ``## Verdict…`` section, wherever it is), the run facts
  (date, command, machine, versions: the markdown's preamble), then the agreement tables;
- a discrepancy heatmap per mode, an HTML table whose every cell says, on hover (``title``), which
  engine pair is worst there, its error against the tolerance and the named causes; each column
  header gives its quantity's tolerance, cells above it are outlined and marked ✗, the colour bar
  under it marks every tolerance, and robots an engine refused are marked with the engines' names;
- the other sections, each followed by its own figures;
- the verdict matrix's marks coloured by verdict, each cell's background by the worst of them;
- a filter box above every long table, hiding the rows that do not contain the typed text (a robot,
  an engine, a quantity).
"""

from __future__ import annotations

import math
import re

import jinja2
from markdown_it import MarkdownIt

from harness.verdicts import VERDICT_MARKS

FILTER_ROWS = 8  # tables with more rows than this get a filter box

TEMPLATE = jinja2.Environment(autoescape=True).from_string("""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>rbd-harness report</title>
<style>
body{font-family:sans-serif;max-width:1400px;margin:2em auto;font-size:14px}
table{border-collapse:collapse;margin:1em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}
td.bad{background:#fdd}td.good{background:#efe}td.warn{background:#fff3d6}
.v-agree,.v-expected{color:#17701a}.v-explained{color:#9a5b00}.v-disagree,.v-failed{color:#b00;font-weight:bold}.v-refused{color:#666}img{max-width:100%;display:block;margin:1em 0}
table.heatmap td{text-align:center;min-width:2.5em}input.filter{margin-top:1em;width:24em}
table.heatmap td.over{outline:3px solid #900;outline-offset:-3px;font-weight:bold}
th small,.refused{font-weight:normal;color:#900;font-size:11px}
table.colorbar td{width:2.2em;text-align:center;border:none;font-size:10px}table.colorbar td.tol{border-top:3px solid #000}
</style></head><body>
{{ title | safe }}
{{ verdict | safe }}
{{ facts | safe }}
{{ agreement | safe }}
{% for h in heatmaps %}
<h2>Worst disagreement between engines ({{ h.mode }}): log10 of the worst error</h2>
<p>Hover a cell for the engine pair, its error, the tolerance and the named causes; – where nothing was
compared. Outlined and ✗: above the quantity's tolerance (under its name). A robot an engine refused names it.</p>
<table class="heatmap"><thead><tr><th>robot</th>{% for q in h.quantities %}<th>{{ q }}<br><small>tol {{ h.tolerances[q] }}</small></th>{% endfor %}</tr></thead>
<tbody>{% for robot, refused, cells in h.rows %}<tr><th>{{ robot }}{% if refused %}<br><span class="refused">refused by {{ refused }}</span>{% endif %}</th>
{% for c in cells %}<td class="{{ c.cls }}" style="background:{{ c.color }}" title="{{ c.title }}">{{ c.text }}</td>{% endfor %}
</tr>{% endfor %}</tbody></table>
<table class="colorbar" aria-label="colour scale"><tr>{% for b in colorbar %}<td style="background:{{ b.color }}" class="{{ b.cls }}" title="{{ b.title }}">{{ b.log }}</td>{% endfor %}</tr>
<tr>{% for b in colorbar %}<td>{{ "▲ tol" if b.cls else "" }}</td>{% endfor %}</tr></table>
{% endfor %}
{% for section, pictures in rest %}{{ section | safe }}
{% for f in pictures %}<img alt="figure: {{ f.title }}" src="data:image/png;base64,{{ f.png }}">
{% endfor %}{% endfor %}
<script>
const MARKS = {{ marks | tojson }};  // verdict mark -> verdict (the robots × engines matrix)
for (const td of document.querySelectorAll("table:not(.heatmap) td")) {
  const tokens = td.textContent.trim().split(/\s+/);
  if (tokens.some(t => t !== "–") && tokens.every(t => t in MARKS)) {  // verdict marks ("–" alone: a gap), each coloured
    td.innerHTML = tokens.map(t => `<span class="v-${MARKS[t]}">${t}</span>`).join(" ");
    const worst = ["failed", "disagree", "explained"].find(v => tokens.some(t => MARKS[t] === v));
    td.classList.add(worst === "explained" ? "warn" : worst ? "bad" : "good");
    continue;
  }
  if (td.textContent.includes("✗")) td.classList.add("bad");
  else if (td.textContent.includes("✓")) td.classList.add("good");
}
for (const table of document.querySelectorAll("table")) {
  const rows = Array.from(table.tBodies[0] ? table.tBodies[0].rows : []);
  if (rows.length <= {{ filter_rows }}) continue;
  const box = document.createElement("input");
  box.className = "filter";
  box.placeholder = "filter these " + rows.length + " rows (robot, engine, quantity…)";
  box.addEventListener("input", () => {
    const text = box.value.toLowerCase();
    for (const row of rows) row.hidden = !row.textContent.toLowerCase().includes(text);
  });
  table.before(box);
}
</script>
</body></html>
""")


def _color(log_error: float) -> str:
    """Green (1e-16) through yellow to red (1 and above), as HSL."""
    t = min(max((log_error + 16) / 16, 0.0), 1.0)
    return f"hsl({120 * (1 - t):.0f}, 70%, 75%)"


def heatmap(worst: dict, robots: list[str], quantities: list[str], mode: str, tolerances: dict,
            refused: dict | None = None) -> dict:
    """One mode's heatmap for the page: ``worst``, ``{(mode, robot, quantity): worst comparison row}``;
    ``tolerances``, ``{quantity: tolerance}``; ``refused``, ``{(mode, robot): engines that refused it}``."""
    rows = []
    for robot in robots:
        cells = []
        for q in quantities:
            r = worst.get((mode, robot, q))
            if r is None:
                cells.append({"color": "#fff", "title": f"{robot}, {q} ({mode}): not compared", "text": "–",
                              "cls": ""})
                continue
            log = math.log10(max(r["max_rel"], 1e-17))
            causes = sorted(set(r.get("causes") or []))
            title = (f"{robot}, {q} ({mode}): worst pair {r['engine_a']}/{r['engine_b']}, error {r['max_rel']:.1e}, "
                     f"tolerance {r['tolerance']:g}: {'agree' if r['passed'] else 'DISAGREE'}"
                     + ("; causes: " + "; ".join(causes) if causes else ""))
            cells.append({"color": _color(log), "title": title, "cls": "" if r["passed"] else "over",
                          "text": str(round(log)) + ("" if r["passed"] else " ✗")})
        rows.append((robot, ", ".join((refused or {}).get((mode, robot), [])), cells))
    return {"mode": mode, "quantities": quantities, "rows": rows,
            "tolerances": {q: f"{tolerances[q]:g}" for q in quantities}}


def colorbar(tolerances: dict) -> list[dict]:
    """The heatmaps' colour scale, log10 from -16 to 0, each step holding a tolerance marked with its quantities."""
    at: dict = {}
    for q, tol in tolerances.items():
        at.setdefault(round(math.log10(tol)), []).append(q)
    return [{"log": k, "color": _color(k), "cls": "tol" if k in at else "",
             "title": f"1e{k}" + (": the tolerance of " + ", ".join(at[k]) if k in at else "")} for k in range(-16, 1)]


def render(markdown: str, heatmaps: list[dict], figures: list[tuple[str, str]], tolerances: dict) -> str:
    """The page, top-down: the markdown's title, its ``Verdict`` section, its preamble (the run facts),
    its ``Agreement`` sections, the heatmaps with their colour bar, then its other sections, each followed
    by the ``figures`` whose title (``(section title, base64 PNG)``) it starts with; figures no section
    takes follow the heatmaps."""
    html = MarkdownIt("commonmark").enable("table").render(markdown)
    head, *sections = re.split(r"(?=<h2>)", html)
    title, h1_end, facts = head.partition("</h1>")

    def heading(section: str) -> str:
        return re.sub(r"<[^>]+>", "", section.split("</h2>", 1)[0]).strip()

    verdict = "".join(s for s in sections if heading(s).startswith("Verdict"))
    agreement = "".join(s for s in sections if heading(s).startswith("Agreement"))
    others = [s for s in sections if not heading(s).startswith(("Verdict", "Agreement"))]
    placed = {i: [] for i in range(len(others))}
    loose = []
    for name, png in figures:
        where = next((i for i, s in enumerate(others) if heading(s).startswith(name)), None)
        (placed[where] if where is not None else loose).append({"title": name, "png": png})
    rest = [("", loose)] + [(s, placed[i]) for i, s in enumerate(others)]
    return TEMPLATE.render(title=title + h1_end, verdict=verdict, facts=facts, agreement=agreement,
                           heatmaps=heatmaps, colorbar=colorbar(tolerances), rest=rest, filter_rows=FILTER_ROWS,
                           marks={mark: verdict for verdict, mark in VERDICT_MARKS.items()})

