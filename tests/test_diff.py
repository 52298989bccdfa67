"""``harness diff``: a report against itself lists nothing; against a run where one engine changed
(the same engine name served by Pinocchio, then by Pinocchio with a body's mass seeded 1 % off) it
exits 1 naming robot, quantity, engine and the diagnosis's finding; bad input is one line, exit 2."""

from __future__ import annotations

import json
import re
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from harness import diff
from harness.testing import run as run_engines
from models.catalog import get

ROOT = Path(__file__).resolve().parent.parent
ROBOT = "ur5"  # MassFault seeds body 3 ('wrist_1_link'): a robot with at least four bodies
BEFORE = "candidate=harness.engines.pinocchio:PinocchioEngine"
AFTER = "candidate=tests.fault_engines:MassFault"


def harness(*args, engines=BEFORE):
    env = dict(os.environ, RBD_HARNESS_ENGINES=engines, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "harness.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=ROOT)


def _report(out: Path, engines: str, *extra):
    p = harness("report", "--robots", ROBOT, "--engines", "candidate", "--modes", "aligned", "--samples", 5,
                "--no-timing", "--skip", "identities,simulate,loops", "--out", out, "--cache", out.parent / f"cache-{out.name}",
                "--quiet", *extra, engines=engines)
    assert p.returncode == 0, p.stderr


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """Two real runs: ``old`` with the candidate agreeing, ``new`` with its mass fault (and the
    baseline section, ``--baseline old``)."""
    root = tmp_path_factory.mktemp("diff")
    _report(root / "old", BEFORE)
    _report(root / "new", AFTER, "--baseline", root / "old")
    return root / "old", root / "new"


def test_a_report_against_itself_lists_nothing(reports):
    old, _ = reports
    p = harness("diff", old, old / "summary.json")
    assert p.returncode == 0, p.stderr
    assert "0 change(s), 0 regression(s)" in p.stdout and "Nothing changed." in p.stdout
    p = harness("diff", old, old, "--json")
    assert json.loads(p.stdout)["changes"] == [] and p.returncode == 0


def test_one_engine_changed_is_a_regression_naming_robot_quantity_engine(reports):
    old, new = reports
    p = harness("diff", old, new, "--json", engines=AFTER)
    assert p.returncode == 1, p.stderr
    changes = json.loads(p.stdout)["changes"]
    mass = [c for c in changes if c["kind"] == "verdict" and c["quantity"] == "mass_matrix"]
    assert mass == [{"kind": "verdict", "robot": ROBOT, "mode": "aligned", "quantity": "mass_matrix",
                     # the report's diagnosis explains the seeded mass (a finding): still a regression
                     "engine": "candidate", "old": "agree", "new": "explained", "regression": True,
                     "message": mass[0]["message"]}]
    assert {c["quantity"] for c in changes if c["regression"]} >= {"mass_matrix", "gravity", "inverse_dynamics"}
    assert not [c for c in changes if c["quantity"] in ("link_position", "jacobian")]  # kinematics untouched
    text = harness("diff", old, new, engines=AFTER).stdout
    assert "| ✗  | ur5" in text and "agree → explained" in text


def _with_diagnosis(report: Path, engines: str, out: Path, monkeypatch) -> Path:
    """A copy of ``report`` whose summary.json has the diagnosis blocks of the same run, diagnosed
    again here by the real diagnosis (the layout check/report write: a list with robot, mode, engine)."""
    monkeypatch.setenv("RBD_HARNESS_ENGINES", engines)
    shutil.copytree(report, out)
    result = run_engines(get(ROBOT).path, ["candidate"], samples=5, cache_dir=out / "cache")
    summary = json.loads((out / "summary.json").read_text())
    summary["verdicts"] = [{"robot": ROBOT, "mode": m, "engine": e, **d.to_json()}
                            for (_, m, e), d in result.diagnoses.items()]
    (out / "summary.json").write_text(json.dumps(summary))
    return out


def test_a_finding_that_appeared_is_named(reports, tmp_path, monkeypatch):
    old = _with_diagnosis(reports[0], BEFORE, tmp_path / "old", monkeypatch)
    new = _with_diagnosis(reports[1], AFTER, tmp_path / "new", monkeypatch)
    result = diff.diff(diff.load(old), diff.load(new))
    found = [c for c in result.changes if c.kind == "finding"]
    assert len(found) == 1 and found[0].regression and found[0].engine == "candidate" and found[0].robot == ROBOT
    assert found[0].message.startswith("appeared: mass: body 'wrist_1_link' mass")
    assert diff.diff(diff.load(old), diff.load(old)).changes == []  # with findings, against itself: nothing
    older = tmp_path / "older"  # a summary from before the diagnosis: no verdicts block
    shutil.copytree(reports[0], older)
    summary = json.loads((older / "summary.json").read_text())
    summary.pop("verdicts")
    (older / "summary.json").write_text(json.dumps(summary))
    assert not [c for c in diff.diff(diff.load(older), diff.load(new)).changes if c.kind == "finding"]


def test_report_baseline_section(reports):
    text = (reports[1] / "report.md").read_text()
    section = text[text.index("Changes since the baseline"):]
    assert "regression(s)" in section and "mass_matrix" in section and "agree → explained" in section


def test_timing_moved_beyond_its_spread(tmp_path):
    """The committed baseline with one timing made 100× slower (median and quartiles): listed, a
    regression only with --fail-on-slower; nothing else moves."""
    edited = tmp_path / "edited"
    shutil.copytree(ROOT / "reports" / "baseline", edited)
    t = pd.read_csv(edited / "timings.csv")
    row = t.index[(t["engine"] == "mujoco") & (t["robot"] == "panda") & (t["path"] == "native")
                  & (t["quantity"] == "mass_matrix")][0]
    scaled = ["median_us", "q1_us", "q3_us", "min_us", "ratio_to_pinocchio", "ratio_lo", "ratio_hi"]
    t.loc[row, [c for c in scaled if c in t.columns]] *= 100  # the interval too, where the run measured one
    t.to_csv(edited / "timings.csv", index=False)
    p = harness("diff", ROOT / "reports" / "baseline", edited, "--json")
    changes = json.loads(p.stdout)["changes"]
    assert p.returncode == 0 and [(c["kind"], c["robot"], c["quantity"], c["engine"]) for c in changes] == [
        ("timing", "panda", "mass_matrix", "mujoco (native)")]
    assert "(slower)" in changes[0]["message"]
    assert harness("diff", ROOT / "reports" / "baseline", edited, "--fail-on-slower").returncode == 1


def test_a_refusal_reason_naming_another_folder_is_the_same_reason(tmp_path):
    """The baseline run somewhere else: its refusal reasons name the URDFs under another folder (another
    clone's venv), which is no change; a reason that says something else is."""
    edited = tmp_path / "edited"
    shutil.copytree(ROOT / "reports" / "baseline", edited)
    summary = json.loads((edited / "summary.json").read_text())
    refused = next(f for f in summary["failures"] if "/" in f["reason"])
    folder = re.search(r"/\S+/", refused["reason"])[0]
    for f in summary["failures"]:
        f["reason"] = f["reason"].replace(folder, "/elsewhere/venv/lib/")
    (edited / "summary.json").write_text(json.dumps(summary))
    changes = json.loads(harness("diff", ROOT / "reports" / "baseline", edited, "--json").stdout)["changes"]
    assert [c for c in changes if c["kind"] == "refusal"] == []
    refused = next(f for f in summary["failures"] if "/" in f["reason"])
    refused["reason"] += " (and something else)"
    (edited / "summary.json").write_text(json.dumps(summary))
    changes = json.loads(harness("diff", ROOT / "reports" / "baseline", edited, "--json").stdout)["changes"]
    assert [c["engine"] for c in changes if c["kind"] == "refusal"] == [refused["engine"]]


def test_timing_within_run_to_run_variation_is_not_listed(tmp_path):
    """A ratio 5 % slower, its interval no longer overlapping the baseline's: within what two identical
    runs vary by (diff.TIMING_SHIFT), so not listed; 15 % slower is."""
    from harness.diff import TIMING_SHIFT

    edited = tmp_path / "edited"
    shutil.copytree(ROOT / "reports" / "baseline", edited)
    t = pd.read_csv(edited / "timings.csv")
    row = t.index[(t["engine"] == "mujoco") & (t["robot"] == "panda") & (t["path"] == "native")
                  & (t["quantity"] == "mass_matrix")][0]
    r = t.loc[row, "ratio_to_pinocchio"]
    listed = []
    for factor in (1 + TIMING_SHIFT / 2, 1 + 1.5 * TIMING_SHIFT):
        t.loc[row, ["ratio_to_pinocchio", "ratio_lo", "ratio_hi"]] = r * factor, r * factor * 0.999, r * factor * 1.001
        t.to_csv(edited / "timings.csv", index=False)
        assert t.loc[row, "ratio_lo"] > pd.read_csv(ROOT / "reports" / "baseline" / "timings.csv").loc[row, "ratio_hi"]
        p = harness("diff", ROOT / "reports" / "baseline", edited, "--json")
        listed.append([c["engine"] for c in json.loads(p.stdout)["changes"] if c["kind"] == "timing"])
    assert listed == [[], ["mujoco (native)"]]


def test_timing_at_another_machine_speed_is_listed_not_a_regression(tmp_path):
    """Pinocchio's own native calls on panda made 40 % longer (another speed state of the machine) and one
    ratio 3× slower: the speed is listed for panda, and the slower ratio, with it, is no regression even with
    --fail-on-slower; the same ratio at an unchanged Pinocchio is one."""
    edited = tmp_path / "edited"
    shutil.copytree(ROOT / "reports" / "baseline", edited)
    t = pd.read_csv(edited / "timings.csv")
    row = t.index[(t["engine"] == "mujoco") & (t["robot"] == "panda") & (t["path"] == "native")
                  & (t["quantity"] == "mass_matrix")][0]
    t.loc[row, ["ratio_to_pinocchio", "ratio_lo", "ratio_hi"]] *= 3
    t.to_csv(edited / "timings.csv", index=False)
    assert harness("diff", ROOT / "reports" / "baseline", edited, "--fail-on-slower").returncode == 1
    pin = (t["engine"] == "pinocchio") & (t["robot"] == "panda") & (t["path"] == "native")
    t.loc[pin, ["median_us", "q1_us", "q3_us", "min_us"]] *= 1.4
    t.to_csv(edited / "timings.csv", index=False)
    p = harness("diff", ROOT / "reports" / "baseline", edited, "--json", "--fail-on-slower")
    changes = [c for c in json.loads(p.stdout)["changes"] if c["kind"] == "timing"]
    assert p.returncode == 0, p.stdout
    assert [(c["robot"], c["engine"], c["regression"]) for c in changes] == [
        ("panda", "pinocchio (native)", False), ("panda", "mujoco (native)", False)]
    assert "×1.40" in changes[0]["message"] and "pinocchio itself ×1.40" in changes[1]["message"]


@pytest.mark.parametrize("case", ["missing", "not_a_report", "not_json", "bad_factor"])
def test_bad_input_is_one_line_exit_2(tmp_path, case):
    good = ROOT / "reports" / "baseline"
    if case == "missing":
        args, expect = [tmp_path / "nowhere", good], "no such folder"
    elif case == "not_a_report":
        args, expect = [tmp_path, good], "not a report"
    elif case == "not_json":
        (tmp_path / "summary.json").write_text("{not json")
        args, expect = [good, tmp_path], "not JSON"
    else:
        args, expect = [good, good, "--factor", "0.5"], "a factor is a number above 1"
    p = harness("diff", *args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()  # one line, a usage error included
    assert len(lines) == 1 and expect in lines[-1] and "Traceback" not in p.stderr
