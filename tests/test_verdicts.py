"""Per-engine verdicts a CI can gate on (issues 8, 9, 14, 15): `check` exits 0 on agreement or known
traits only, 1 on a fault (named in the terminal and in --json), 2 when nothing was compared; the
report opens with the verdict and exits 1 on an unexplained difference."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness import verdicts
from harness.diagnosis import EngineDiagnosis
from harness.cli import main
from models import synthetic

from .fault_engines import PLUGINS, MassFault


@pytest.fixture
def tree_urdf(tmp_path):
    return synthetic.write(synthetic.random_tree_urdf(np.random.default_rng(11), 8, p_massless=0.0), tmp_path / "tree.urdf")


@pytest.fixture
def plugins(monkeypatch):
    monkeypatch.setenv("RBD_HARNESS_ENGINES", PLUGINS)


def run(capsys, *argv):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # options refused when parsed: argparse's usage error
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def check(capsys, tmp_path, urdf, engines, *more):
    return run(capsys, "check", urdf, "--engines", engines, "--samples", "4", "--cache", tmp_path / "c", *more)


def test_agreeing_engine_exit_0_with_its_verdict_in_json(capsys, tmp_path, tree_urdf):
    code, out, _ = check(capsys, tmp_path, tree_urdf, "pinocchio", "--json", tmp_path / "v.json")
    assert code == 0, out
    assert "pinocchio (aligned): agree" in out and out.splitlines()[-1].startswith("PASS")
    data = json.loads((tmp_path / "v.json").read_text())
    pin = data["verdicts"]["aligned"]["pinocchio"]
    assert data["exit_code"] == 0 and pin["verdict"] == "agree" and pin["findings"] == []
    assert pin["quantities"]["mass_matrix"]["verdict"] == "agree"
    assert pin["quantities"]["mass_matrix"]["error"] <= pin["quantities"]["mass_matrix"]["tolerance"]


def _seeded_mass(tree_urdf):
    """The link and the mass MassFault seeds into the tree (read from the URDF, not assumed)."""
    import reference as rd

    model = rd.load_urdf(tree_urdf, False)
    link = model.joints[MassFault.body].child_link
    from lxml import etree

    el = next(e for e in etree.parse(str(tree_urdf)).iter("link") if e.get("name") == link)
    return link, float(el.find("inertial/mass").get("value")) * MassFault.factor


def test_fault_exit_1_names_engine_link_kind_and_value(capsys, tmp_path, tree_urdf, plugins):
    code, out, _ = check(capsys, tmp_path, tree_urdf, "pinocchio,fault_mass", "--json", tmp_path / "v.json")
    link, mass = _seeded_mass(tree_urdf)
    assert code == 1, out
    assert "pinocchio (aligned): agree" in out
    line = next(line for line in out.splitlines() if line.strip().split()[1:2] == ["mass"])
    assert repr(link) in line and f"{mass:.6g}" in line, line
    assert "not among its known traits" in out.splitlines()[-1]
    d = json.loads((tmp_path / "v.json").read_text())["verdicts"]["aligned"]["fault_mass"]
    assert d["verdict"] == "explained" and d["expected"] is False
    (f,) = [f for f in d["findings"] if f["kind"] == "mass"]
    assert f["link"] == link and f["explained"] and f["engine_value"] == pytest.approx(mass, rel=1e-9)
    assert f["reference_value"] == pytest.approx(mass / MassFault.factor, rel=1e-9)
    assert set(f) == {"kind", "link", "joint", "parameter", "engine_value", "reference_value", "size", "explained",
                      "message"}


def test_drake_on_icub_as_loaded_is_its_urdf_damping_and_nothing_left(capsys, tmp_path):
    """icub's URDF damping drives Drake's q̈ along M's stiff direction (3.1e8 rad/s², cond(M) 9.1e9): with
    the damping named, Drake's forward dynamics was 1.45e-8 from the reference's by ‖M Δq̈‖ / ‖M q̈‖
    (its own rounding: "disagree" at 1e-9), and is 1.4e-17 by the normwise backward error."""
    from harness.engines import available
    from harness.diagnosis.parameters import urdf_joint_dynamics
    from models import catalog

    if not available().get("drake"):
        pytest.skip("drake is not installed")
    urdf = catalog.get("icub").path
    code, out, _ = check(capsys, tmp_path, urdf, "drake", "--floating-base", "--modes", "as_loaded",
                         "--samples", "20", "--json", tmp_path / "v.json")
    d = json.loads((tmp_path / "v.json").read_text())["verdicts"]["as_loaded"]["drake"]
    assert code == 0 and d["verdict"] == "explained" and d["expected"], out
    damped = {j for j, v in urdf_joint_dynamics(urdf).items() if v["damping"]}
    assert {f["kind"] for f in d["findings"]} == {"damping"} and {f["joint"] for f in d["findings"]} == damped
    fd = d["quantities"]["forward_dynamics"]
    assert fd["error"] > fd["tolerance"] >= d["residual"]["forward_dynamics"]


def test_known_trait_exit_0_and_1_with_strict(capsys, tmp_path, tree_urdf, plugins):
    code, out, _ = check(capsys, tmp_path, tree_urdf, "fault_mass_known")
    assert code == 0, out
    assert "fault_mass_known differs only by named, expected importer behaviour" in out
    code, out, _ = check(capsys, tmp_path, tree_urdf, "fault_mass_known", "--strict")
    assert code == 1 and "--strict" in out.splitlines()[-1]


def test_unexplained_difference_exit_1_in_json_on_stdout(capsys, tmp_path, tree_urdf, plugins):
    code, out, _ = check(capsys, tmp_path, tree_urdf, "offset", "--json")
    data = json.loads(out)  # nothing but the JSON on stdout
    d = data["verdicts"]["aligned"]["offset"]
    assert code == 1 and data["exit_code"] == 1 and d["verdict"] == "disagree"
    assert d["quantities"]["bias"]["verdict"] == "disagree" and d["quantities"]["mass_matrix"]["verdict"] == "agree"
    assert any(f["kind"] == "unknown" and not f["explained"] and f["parameter"] == "bias" for f in d["findings"])


@pytest.mark.parametrize("options, why", [
    (("--engines", "reference"), "harness check: nothing compared: no engine besides the reference"),
    (("--engines", "pinocchio", "--modes", ""), "no mode given"),  # refused when the options are parsed
])
def test_nothing_compared_exit_2_one_line(capsys, tmp_path, tree_urdf, options, why):
    code, out, err = run(capsys, "check", tree_urdf, "--cache", tmp_path / "c", *options)
    assert code == 2 and out == ""
    assert why in err and len(err.strip().splitlines()) == 1, err


def test_robot_without_moving_joints_compares_what_exists(capsys, tmp_path):
    from pathlib import Path

    urdf = Path(__file__).parent / "data" / "all_fixed.urdf"
    code, out, err = run(capsys, "check", urdf, "--engines", "pinocchio,pybullet", "--samples", "2",
                         "--cache", tmp_path / "c")
    # the poses are compared (no exception on the empty Jacobians and matrices); the centre of mass of a
    # robot whose every link is welded is 0/0 (Pinocchio's NaN): refused for every engine with the reason,
    # as is PyBullet's inverse dynamics (calculateInverseDynamics answers None): no row fails
    assert code == 0 and "Traceback" not in err, out + err
    assert any(line.split()[:1] == ["link_position"] and "agree" in line for line in out.splitlines()), out
    assert ("not compared: reference, pinocchio, pybullet (aligned) center_of_mass: not defined for all_fixed.urdf: "
            "no moving link has mass (links welded to the world are left out), so the centre of mass is 0/0") in out
    assert ("not compared: pybullet (aligned) bias: calculateInverseDynamics returns None on a fixed body without "
            "moving joints") in out


def test_report_opens_with_verdict_and_exits_1_on_unexplained(capsys, tmp_path, plugins):
    out_dir = tmp_path / "r"
    code, out, _ = run(capsys, "report", "--robots", "double_pendulum", "--engines", "pinocchio,offset", "--modes",
                       "aligned", "--samples", "3", "--no-timing", "--skip", "identities,simulate,loops",
                       "--out", out_dir, "--cache", tmp_path / "c")
    assert code == 1
    last = out.splitlines()[-1]
    assert last.startswith("FAIL: aligned: 1 agree, 1 disagree"), last
    md = (out_dir / "report.md").read_text()
    assert md.split("\n\n")[1].startswith("**Verdict: FAIL**")
    html = (out_dir / "report.html").read_text()
    assert html.index("Verdict: FAIL") < html.index("<h2>")  # above the heatmaps and figures
    assert "**offset** differs UNEXPLAINED: double_pendulum (aligned)" in md
    # the matrix: robot × engine, one mark per mode; the lines only for what does not agree
    row = next(line for line in md.splitlines() if line.startswith("| double_pendulum"))
    assert [c.strip() for c in row.strip("|").split("|")] == ["double_pendulum", "✓", "✗"], row
    assert "**pinocchio** agrees" not in md
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["verdict"]["exit_code"] == 1
    assert summary["verdicts"]["double_pendulum"]["aligned"]["offset"]["verdict"] == "disagree"


def test_headline_names_each_robot_once_and_cuts_paths():
    """Two modes of one robot are one entry; all of them "every robot"; a refusal's file path is cut to
    the file's name (the reason in full stays in the JSON)."""

    def verdict(engine, robot, mode, kind, reason=None):
        return verdicts.Verdict(robot, mode, EngineDiagnosis(engine, kind, reason=reason))

    judged = [verdict("a", r, m, "agree") for r in ("r1", "r2") for m in ("aligned", "as_loaded")]
    judged += [verdict("b", "r1", m, "refused", "b: r1: cannot load: /x/site-packages/y/r1.urdf:5: bad")
               for m in ("aligned", "as_loaded")] + [verdict("b", "r2", "aligned", "agree")]
    lines = verdicts.headline(judged)
    assert lines[0] == "- **a** agrees: every robot, both modes"
    assert "- **b** agrees: r2 (aligned)" in lines
    assert "- **b** refused: r1 (aligned, as_loaded) — b: r1: cannot load: r1.urdf:5: bad" in lines


@pytest.mark.slow
def test_default_catalog_aligned_has_no_unexplained_difference(tmp_path):
    """Every real engine on every default robot, aligned: agree, or differ only by proven causes."""
    from harness import engines
    from harness.runner import RunConfig, run_tasks
    from harness.verdicts import judge
    from models import catalog

    installed = [e for e, v in engines.available().items() if v]
    cfg = RunConfig(robots=[catalog.get(n) for n in catalog.DEFAULT_ROBOTS], engines=installed, samples=4,
                    timing=False, cache_dir=tmp_path / "c", jobs=2)
    judged = judge(run_tasks(cfg))
    assert len(judged) == len(catalog.DEFAULT_ROBOTS) * (len(installed) - 1)
    bad = [(v.robot, v.engine, v.verdict, v.diagnosis.reason, [f.message for f in v.diagnosis.findings if not f.explained])
           for v in judged if v.verdict not in ("agree", "explained", "refused")]
    assert not bad, bad
    assert sum(v.verdict == "agree" for v in judged) > len(judged) // 2


def test_simulate_orders_judged_against_the_integrators(capsys, tmp_path):
    """The reference's Euler, RK4 and Störmer–Verlet reach their orders (exit 0); an order documented
    wrongly (Euler said to be 2) is a failure naming the curve (exit 1)."""
    from harness.verdicts import order_verdict, simulation_code

    code, out, _ = run(capsys, "simulate", "--robots", "double_pendulum", "--engines", "reference", "--dt", "2,4,8",
                       "--duration", "0.2", "--out", tmp_path / "s")
    assert code == 0, out
    assert out.splitlines()[-1].startswith("PASS: ")
    orders = json.loads((tmp_path / "s" / "simulation.json").read_text())["orders"]
    assert {o["integrator"] for o in orders if order_verdict(o)} >= {"explicit_euler", "rk4", "stormer_verlet"}
    wrong = [dict(o, expected=2) if o["integrator"] == "explicit_euler" else o for o in orders]
    code, line = simulation_code(wrong)
    assert code == 1 and "double_pendulum/reference/explicit_euler" in line and "(expected 2)" in line


def test_loops_held_to_their_stated_bounds(capsys, tmp_path):
    """The exact KKT solvers keep the loops within the stated bounds (exit 0); a drift past its bound
    fails naming the row (exit 1)."""
    import pandas as pd

    from harness.verdicts import EXACT_DRIFT, loops_code

    code, out, _ = run(capsys, "loops", "--engines", "pinocchio", "--out", tmp_path / "l")
    assert code == 0, out
    assert out.splitlines()[-1].startswith("PASS: ")
    rows = pd.read_csv(tmp_path / "l" / "loops.csv")
    assert loops_code(rows)[0] == 0
    drift = (rows["engine"] == "pinocchio") & (rows["quantity"] == "drift_1s") & (rows["model"] == "four_bar")
    rows.loc[drift, "value"] = 10 * EXACT_DRIFT
    code, line = loops_code(rows)
    assert code == 1 and "four_bar/pinocchio drift_1s 1.00e-05 > 1e-06" in line


@pytest.mark.parametrize("failure, verdict", [
    ("URDFError: robot.urdf: <joint name='j'>: mimic names a joint that does not exist", "refused"),
    ("the worker process crashed (signal 11)", "failed")])
def test_engines_are_not_compared_where_the_reference_has_nothing(failure, verdict):
    """A URDF the reference refuses (bad input, with its reason) refuses every engine's row; a
    reference that crashed fails them."""
    from harness.results import TaskResult
    from harness.verdicts import judge

    task = {"robot": "r", "mode": "aligned", "urdf": "robot.urdf", "floating_base": False}
    ref, other = TaskResult(dict(task, engine="reference")), TaskResult(dict(task, engine="pinocchio"))
    ref.failure = failure
    [v] = judge([ref, other])
    assert (v.engine, v.diagnosis.verdict) == ("pinocchio", verdict)
    assert failure in v.diagnosis.reason
