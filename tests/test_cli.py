"""The command line end to end: real engines in worker processes, exit codes, the report files,
and survival of engines that crash, hang or fail one quantity."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import pty
import struct
import sys
import termios
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from models import synthetic

from .fault_engines import PLUGINS


@pytest.fixture
def tree_urdf(tmp_path):
    return synthetic.write(synthetic.random_tree_urdf(np.random.default_rng(11), 6, p_massless=0.0), tmp_path / "tree.urdf")


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_engines_and_robots_list(capsys):
    code, out, _ = run(capsys, "engines")
    assert code == 0 and "pinocchio" in out and "reference" in out
    code, out, _ = run(capsys, "robots")
    assert code == 0 and "panda" in out and "talos_reduced" in out and "refused by the reference" in out


def test_check_agreeing_engines_exit_0(capsys, tmp_path, tree_urdf):
    code, out, err = run(capsys, "check", str(tree_urdf), "--engines", "pinocchio,mujoco", "--samples", "3",
                         "--cache", str(tmp_path / "c"))
    assert code == 0, out
    assert "mass_matrix" in out and "DISAGREE" not in out
    assert err == ""  # no progress bar when stderr is not a terminal


def test_check_bad_urdf_exit_2_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
                   '<child link="ghost"/></joint></robot>')
    code, out, err = run(capsys, "check", str(bad))
    assert code == 2
    assert err.strip() == f"harness check: {bad}: joint 'j': child link 'ghost' is not defined"


def test_check_disagreement_exit_1_and_failures_kept(capsys, tmp_path, tree_urdf, monkeypatch):
    monkeypatch.setenv("RBD_HARNESS_ENGINES", PLUGINS)
    code, out, _ = run(capsys, "check", str(tree_urdf), "--engines", "pinocchio,biased", "--samples", "2",
                       "--cache", str(tmp_path / "c"))
    assert code == 1
    assert any(line.startswith("bias") and "DISAGREE" in line for line in out.splitlines())
    assert "not compared: biased (aligned) gravity: RuntimeError: gravity exploded" in out


def test_crashing_and_hanging_engines_cost_only_their_row(capsys, tmp_path, tree_urdf, monkeypatch):
    monkeypatch.setenv("RBD_HARNESS_ENGINES", PLUGINS)
    code, out, _ = run(capsys, "check", str(tree_urdf), "--engines", "crashing,hanging,noisy,pinocchio", "--samples", "2",
                       "--timeout", "6", "--cache", str(tmp_path / "c"))
    assert code == 1  # the engines that ran agree, but two failed: not a clean verdict
    assert "reference/pinocchio" in out
    assert "not compared: noisy" not in out  # 600 kB on stderr does not block the worker
    assert "not compared: crashing (aligned) *: the worker process crashed (killed by signal 6)" in out
    assert "not compared: hanging (aligned) *: timed out after 6 s" in out


def test_report_files_and_resume(capsys, tmp_path):
    out_dir, cache = tmp_path / "report", tmp_path / "cache"
    args = ["report", "--robots", "double_pendulum", "--engines", "pinocchio,mujoco", "--samples", "4",
            "--modes", "aligned", "--out", str(out_dir), "--cache", str(cache), "--skip", "simulate,loops"]
    code, out, err = run(capsys, *args)
    assert code == 0
    for name in ("report.md", "report.html", "results.csv", "timings.csv", "failures.csv", "summary.json"):
        assert (out_dir / name).is_file(), name
    summary = json.loads((out_dir / "summary.json").read_text())
    assert set(summary["meta"]["engine_versions"]) == {"reference", "pinocchio", "mujoco"}
    with (out_dir / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == summary["pairs_compared"] > 0
    assert all(r["passed"] == "True" for r in rows), [r for r in rows if r["passed"] != "True"]
    md = (out_dir / "report.md").read_text()
    assert "## Agreement (aligned)" in md and "### mass_matrix" in md and summary["meta"]["command"] in md
    assert "## Physics identities" in md and (out_dir / "identities.csv").is_file()
    assert "## Simulation" not in md  # --skip
    html = (out_dir / "report.html").read_text()
    assert "data:image/png;base64," in html and "http" not in html.split("<style>")[0]
    with (out_dir / "timings.csv").open() as fh:
        timings = list(csv.DictReader(fh))
    assert {t["engine"] for t in timings} >= {"pinocchio", "mujoco", "reference", "reference (batch 256)"}
    assert {t["path"] for t in timings} == {"native", "adapter", "batch"}
    assert all(float(t["median_us"]) > 0 for t in timings)
    accuracy = lambda: {p: p.stat().st_mtime_ns for p in cache.iterdir() if "__timing__" not in p.name}  # noqa: E731
    written = accuracy()
    code, _, _ = run(capsys, *args)  # a second run resumes from the cache: no accuracy task runs again
    assert code == 0 and accuracy() == written  # (the timings are measured again: test_runner.py)
    assert (out_dir / "results.csv").read_text().splitlines()[1:] == [
        ",".join(r.values()) for r in rows]


@pytest.mark.parametrize("argv, message", [
    (["compare", "--engines", "pinocchio,nope"], "unknown engine 'nope'; valid: reference, pinocchio"),
    (["compare", "--quantities", "mass"], "unknown quantity 'mass'; valid: link_position"),
    (["report", "--modes", "aligned,loose"], "unknown mode 'loose'; valid: aligned, as_loaded"),
    (["report", "--skip", "simulate,timings"], "unknown section 'timings'; valid: identities, simulate, loops"),
    (["identities", "--robots", "panda,no_such_robot"], "`harness robots` lists the valid names"),
])
def test_list_options_are_checked_when_parsed(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_help_lists_the_choices(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "from: reference, pinocchio, mujoco, pybullet, dart" in out and "from: aligned, as_loaded" in out
    assert "from: link_position, link_orientation, jacobian" in out


def _on_a_terminal(argv: list[str]) -> str:
    """What ``harness argv`` writes to a 120-column pseudo-terminal (stdout and stderr together)."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: a terminal of a real size (a 0-column one gets an empty bar)
        fcntl.ioctl(0, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
        os.execv(sys.executable, [sys.executable, "-m", "harness.cli", *argv])
    out = b""
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    os.waitpid(pid, 0)
    return out.decode(errors="replace").replace("\r", "\n")


def test_progress_bar_on_a_terminal_unless_quiet(tmp_path):
    argv = ["compare", "--robots", "double_pendulum", "--engines", "pinocchio", "--samples", "2",
            "--cache", str(tmp_path / "c")]
    shown = _on_a_terminal(argv)
    assert "tasks: 100%" in shown and "2/2" in shown and "reference/pinocchio" in shown
    quiet = _on_a_terminal(argv + ["--quiet"])
    assert "tasks:" not in quiet and "reference/pinocchio" in quiet


DATA = Path(__file__).parent / "data"


def _not_compared(out: str, quantity: str) -> str:
    """check's "not compared: <engines> (<mode>) <quantity>: <reason>" line for ``quantity``."""
    return next(line for line in out.splitlines() if line.startswith("not compared:") and f") {quantity}: " in line)


def test_forward_dynamics_is_refused_for_every_engine_where_M_is_singular_at_every_q(capsys, tmp_path):
    # romeo.urdf's class: a hand whose links state mass 0 and a zero tensor (Pinocchio answers NaN, Drake,
    # iDynTree and the reference raise, DART answers something): refused with the reason, not failed
    code, out, err = run(capsys, "check", str(DATA / "massless_hand.urdf"), "--engines",
                         "pinocchio,pybullet,dart,drake,idyntree", "--samples", "2", "--cache", str(tmp_path / "c"))
    assert code == 0, out + err
    line = _not_compared(out, "forward_dynamics")
    assert all(e in line.split(")")[0] for e in ("reference", "pinocchio", "pybullet", "dart", "drake", "idyntree"))
    assert ("forward_dynamics: not defined for massless_hand.urdf: M(q) is singular at every q, 3 joints moving no "
            "inertia ('elbow', 'wrist', 'finger'") in line, line  # the line is cut at 240 characters
    assert "FAILED" not in out and any(line.startswith("mass_matrix") and "agree" in line for line in out.splitlines())


def test_pybullet_on_a_floating_body_without_moving_joints_compares_what_exists(capsys, tmp_path):
    # iris_simple's and quadrotor_base's class: PyBullet's calculateJacobian raises on a body without DoF
    code, out, err = run(capsys, "check", str(DATA / "one_link.urdf"), "--floating-base", "--engines", "pybullet",
                         "--samples", "2", "--cache", str(tmp_path / "c"))
    assert code == 0, out + err
    assert _not_compared(out, "jacobian") == (
        "not compared: pybullet (aligned) jacobian: calculateJacobian refuses a body without moving joints "
        "(\"[numDof] needs to be positive\": its count of DoF leaves out a floating base's six)")
    compared = {line.split()[0] for line in out.splitlines() if "reference/pybullet" in line and "agree" in line}
    assert {"mass_matrix", "bias", "forward_dynamics", "link_position", "center_of_mass"} <= compared, out


def test_report_on_romeo_refuses_its_forward_dynamics_in_one_line_and_passes(capsys, tmp_path):
    # romeo.urdf's 24 finger joints move links of mass 0 and a zero tensor: before, 4 engines' rows failed
    out_dir = tmp_path / "r"
    code, out, _ = run(capsys, "report", "--robots", "romeo", "--engines", "pinocchio", "--modes", "aligned",
                       "--samples", "2", "--no-timing", "--skip", "identities,simulate,loops", "--out", str(out_dir),
                       "--cache", str(tmp_path / "c"))
    assert code == 0 and out.splitlines()[-1].startswith("PASS: aligned: 1 agree"), out
    md = (out_dir / "report.md").read_text()
    assert ("- forward_dynamics is not compared on any engine (not defined for romeo.urdf: M(q) is singular at every "
            "q, 24 joints moving no inertia ('LHand', 'LFinger12', 'LFinger13' and 21 more: ") in md
    assert "does not provide forward_dynamics" not in md
