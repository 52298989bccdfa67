"""``report.html``: the markdown report rendered by markdown-it-py (CommonMark with tables) in a
jinja2 page, self-contained (figures inline as base64 PNGs, no external resource), with:

- a discrepancy heatmap per mode, an HTML table whose every cell says, on hover (``title``), which
  engine pair is worst there, its error against the tolerance and the named causes;
- a filter box above every long table, hiding the rows that do not contain the typed text (a robot,
  an engine, a quantity).
"""

from __future__ import annotations

import math

import jinja2
from markdown_it import MarkdownIt

FILTER_ROWS = 8  # tables with more rows than this get a filter box

TEMPLATE = jinja2.Environment(autoescape=True).from_string("""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>rbd-harness report</title>
<style>
body{font-family:sans-serif;max-width:1400px;margin:2em auto;font-size:14px}
table{border-collapse:collapse;margin:1em 0;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}
td.bad{background:#fdd}td.good{background:#efe}img{max-width:100%;display:block;margin:1em 0}
table.heatmap td{text-align:center;min-width:2.5em}input.filter{margin-top:1em;width:24em}
</style></head><body>
{{ head | safe }}
{% for h in heatmaps %}
<h2>Worst disagreement between engines ({{ h.mode }}): log10 of the worst error</h2>
<p>Hover a cell for the engine pair, its error, the tolerance and the named causes; – where nothing was compared.</p>
<table class="heatmap"><thead><tr><th>robot</th>{% for q in h.quantities %}<th>{{ q }}</th>{% endfor %}</tr></thead>
<tbody>{% for robot, cells in h.rows %}<tr><th>{{ robot }}</th>
{% for c in cells %}<td style="background:{{ c.color }}" title="{{ c.title }}">{{ c.text }}</td>{% endfor %}
</tr>{% endfor %}</tbody></table>
{% endfor %}
{% for f in figures %}<img alt="figure {{ loop.index }}" src="data:image/png;base64,{{ f }}">
{% endfor %}
{{ body | safe }}
<script>
for (const td of document.querySelectorAll("table:not(.heatmap) td")) {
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


def heatmap(worst: dict, robots: list[str], quantities: list[str], mode: str) -> dict:
    """One mode's heatmap for the page: ``worst``, ``{(mode, robot, quantity): worst comparison row}``."""
    rows = []
    for robot in robots:
        cells = []
        for q in quantities:
            r = worst.get((mode, robot, q))
            if r is None:
                cells.append({"color": "#fff", "title": f"{robot}, {q} ({mode}): not compared", "text": "–"})
                continue
            log = math.log10(max(r["max_rel"], 1e-17))
            causes = sorted(set(r.get("causes") or []))
            title = (f"{robot}, {q} ({mode}): worst pair {r['engine_a']}/{r['engine_b']}, error {r['max_rel']:.1e}, "
                     f"tolerance {r['tolerance']:g}: {'agree' if r['passed'] else 'DISAGREE'}"
                     + ("; causes: " + "; ".join(causes) if causes else ""))
            cells.append({"color": _color(log), "title": title, "text": str(round(log))})
        rows.append((robot, cells))
    return {"mode": mode, "quantities": quantities, "rows": rows}


def render(markdown: str, heatmaps: list[dict], figures: list[str]) -> str:
    """The page: the markdown's title and preamble, the heatmaps, the figures, then the rest of it."""
    html = MarkdownIt("commonmark").enable("table").render(markdown)
    head, sep, body = html.partition("<h2>")
    return TEMPLATE.render(head=head, body=sep + body, heatmaps=heatmaps, figures=figures, filter_rows=FILTER_ROWS)
