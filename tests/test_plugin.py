"""The pytest plugin from a project that is not this one: a temporary folder outside the repository,
no conftest.py, ``python -m pytest`` (the plugin comes in through its ``pytest11`` entry point).
Pinocchio agrees on ur5; a fault engine (Pinocchio with 'wrist_1_link' 1 % heavier) fails with the
diagnosis's finding as its message; the generated ids are ``[<urdf stem>-<engine>-<quantity>]``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from harness.quantities import QUANTITIES
from models.catalog import get

ROOT = Path(__file__).resolve().parent.parent
TESTS = '''
from harness.testing import assert_engines_agree

def test_agree():
    assert_engines_agree("my_robot.urdf", engines=["pinocchio"], samples=5)

def test_disagree():
    assert_engines_agree("my_robot.urdf", engines=["fault_mass"], samples=5)
'''


def pytest_in(folder: Path, *args, env=None):
    env = {**os.environ, "RBD_HARNESS_ENGINES": "fault_mass=tests.fault_engines:MassFault", "PYTHONPATH": str(ROOT),
           **(env or {})}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *map(str, args)], cwd=folder,
                          capture_output=True, text=True, env=env)


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    folder = tmp_path_factory.mktemp("team_project")
    assert ROOT not in folder.parents
    shutil.copy(get("ur5").path, folder / "my_robot.urdf")
    (folder / "test_robot.py").write_text(TESTS)
    (folder / "tmp").mkdir()
    p = pytest_in(folder, "--rbd-urdf", "my_robot.urdf", "--rbd-engines", "pinocchio,fault_mass", "--rbd-samples", "5",
                  "-k", "test_agree or test_disagree or mass_matrix or link_position", "--junitxml", "junit.xml",
                  env={"TMPDIR": str(folder / "tmp")})
    cases = {c.get("name"): c for c in ET.parse(folder / "junit.xml").getroot().iter("testcase")}
    return folder, p, cases


def test_assert_engines_agree_passes_on_an_agreeing_urdf(project):
    _, p, cases = project
    assert p.returncode == 1  # test_disagree fails
    assert cases["test_agree"].find("failure") is None and cases["test_agree"].find("skipped") is None


def test_the_runs_leave_nothing_in_the_temporary_folder(project):
    """Three runs (two ``assert_engines_agree``, one ``--rbd-urdf``), each with its own runs folder in
    ``$TMPDIR``: all removed when the session's process ends."""
    folder, p, _ = project
    assert p.returncode == 1 and "engines_agree" in p.stdout
    left = [f.name for f in (folder / "tmp").iterdir()]
    assert not [name for name in left if name.startswith(("rbd-harness-runs-", "rbd-harness-report-"))], left


def test_assert_engines_agree_fails_with_the_findings(project):
    _, _, cases = project
    failure = cases["test_disagree"].find("failure")
    assert failure is not None
    text = failure.text + failure.get("message", "")
    assert "fault_mass explained" in text and "mass: body 'wrist_1_link' mass 1.23119 kg vs URDF 1.21900 kg" in text


def test_generated_tests_per_engine_and_quantity(project):
    _, _, cases = project
    ok, bad = cases["engines_agree[my_robot-pinocchio-mass_matrix]"], cases["engines_agree[my_robot-fault_mass-mass_matrix]"]
    assert ok.find("failure") is None
    assert "mass_matrix: error" in bad.find("failure").text and "wrist_1_link" in bad.find("failure").text
    assert cases["engines_agree[my_robot-fault_mass-link_position]"].find("failure") is None  # kinematics agree


def test_generated_ids(project):
    folder, _, _ = project
    p = pytest_in(folder, "--collect-only", "-q", "--rbd-urdf", "my_robot.urdf", "--rbd-engines", "pinocchio,mujoco")
    ids = [line for line in p.stdout.splitlines() if "engines_agree[" in line]
    assert ids == [f"my_robot.urdf::engines_agree[my_robot-{e}-{q}]" for e in ("pinocchio", "mujoco") for q in QUANTITIES]


@pytest.mark.parametrize("case", ["missing", "unreadable", "engine"])
def test_bad_options_are_one_line_usage_errors(project, case):
    folder, _, _ = project
    (folder / "bad.urdf").write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute">'
                                     '<parent link="a"/><child link="ghost"/></joint></robot>')
    args, expect = {"missing": (["--rbd-urdf", "nowhere.urdf"], "--rbd-urdf nowhere.urdf: no such file"),
                    "unreadable": (["--rbd-urdf", "bad.urdf"], "joint 'j': child link 'ghost' is not defined"),
                    "engine": (["--rbd-urdf", "my_robot.urdf", "--rbd-engines", "mujocoo"],
                               "--rbd-engines: unknown engine 'mujocoo'; valid:")}[case]
    p = pytest_in(folder, "--collect-only", *args)
    assert p.returncode == 4 and expect in p.stderr and "Traceback" not in p.stderr


def test_baseline_written_by_rbd_report_then_a_change_since_it_fails(project, tmp_path):
    folder, _, _ = project
    common = ["my_robot.urdf", "--rbd-engines", "candidate", "--rbd-samples", "5", "-k", "candidate-mass_matrix"]
    env = {"RBD_HARNESS_ENGINES": "candidate=harness.engines.pinocchio:PinocchioEngine"}
    first = pytest_in(folder, "--rbd-urdf", *common, "--rbd-report", tmp_path / "base", env=env)
    assert first.returncode == 0, first.stdout
    assert (tmp_path / "base" / "summary.json").is_file()
    env = {"RBD_HARNESS_ENGINES": "candidate=tests.fault_engines:MassFault"}
    second = pytest_in(folder, "--rbd-urdf", *common, "--rbd-baseline", tmp_path / "base", env=env)
    assert second.returncode == 1
    assert f"since the baseline {tmp_path / 'base'}: agree → disagree" in second.stdout
