"""``report.html`` in a real browser: headless Chromium (Debian's ``chromium`` package, driven by
Playwright through ``executable_path``: no browser download) opens a small generated report and
finds no console error, every figure decoded, no literal markdown left, every table with rows, a
heatmap whose cells say which engine pair they stand for, verdict marks coloured by verdict,
and a working row filter."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from harness.cli import main

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

pytestmark = pytest.mark.skipif(not CHROMIUM.is_file(), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)")


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (the test extra)")
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--robots", "double_pendulum", "--engines", "pinocchio", "--skip", "simulate,loops",
                 "--samples", "3", "--out", str(out / "r"), "--cache", str(out / "cache"), "--quiet"]) == 0
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        tab = browser.new_page()
        errors = []
        tab.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        tab.on("pageerror", lambda exc: errors.append(str(exc)))
        tab.goto((out / "r" / "report.html").as_uri())
        tab.wait_for_load_state("load")
        yield tab, errors
        browser.close()


def test_no_console_errors(page):
    _, errors = page
    assert not errors, errors


def test_every_figure_is_decoded(page):
    tab, _ = page
    sizes = tab.eval_on_selector_all("img", "imgs => imgs.map(i => [i.alt, i.complete, i.naturalWidth])")
    assert sizes, "no figure on the page"
    assert [s for s in sizes if not (s[1] and s[2] > 0)] == []


def test_no_literal_markdown(page):
    tab, _ = page
    text = tab.inner_text("body")
    assert "**" not in text and "`" not in text, re.findall(r".{30}(?:\*\*|`).{30}", text)[:3]
    stray = tab.eval_on_selector_all("li", "items => items.filter(li => !li.closest('ul, ol')).length")
    assert stray == 0, "list items outside any list"


def test_every_table_has_rows(page):
    tab, _ = page
    counts = tab.eval_on_selector_all("table", "ts => ts.map(t => [t.rows.length, t.tHead ? t.tHead.rows.length : 0])")
    assert len(counts) >= 4
    assert [c for c in counts if c[0] - c[1] < 1] == [], "a table without body rows"


def test_heatmap_cells_name_their_engine_pair(page):
    tab, _ = page
    titles = tab.eval_on_selector_all("table.heatmap td", "tds => tds.map(td => td.title)")
    assert titles and all(re.search(r"worst pair \w+/\w+|not compared", t) for t in titles), titles[:3]
    assert any("reference/pinocchio" in t for t in titles)


def test_verdict_marks_are_coloured_by_verdict(page):
    """The robots × engines matrix: double_pendulum's Pinocchio agrees in both modes, two green marks
    in a cell with the agreeing background."""
    tab, _ = page
    cells = tab.eval_on_selector_all("td:has(span[class^='v-'])",
                                     "tds => tds.map(td => [td.className, Array.from(td.children, s => s.className)])")
    assert cells == [["good", ["v-agree", "v-agree"]]], cells
    assert tab.eval_on_selector("span.v-agree", "s => getComputedStyle(s).color") == "rgb(23, 112, 26)"


def test_long_tables_filter_their_rows(page):
    tab, _ = page
    boxes = tab.locator("input.filter")
    assert boxes.count() >= 1
    box = boxes.first
    table = box.evaluate_handle("b => b.nextElementSibling")
    visible = "t => Array.from(t.tBodies[0].rows).filter(r => !r.hidden).map(r => r.cells[0].textContent)"
    before = table.evaluate(visible)
    box.fill(before[1])  # a robot, an engine or a quantity: the first column's
    after = table.evaluate(visible)
    assert 0 < len(after) < len(before) and all(before[1] in r for r in after)
