"""Engine versions side by side from the CLI (issue 10): ``--engines mujoco==4.1.0,mujoco`` runs the
pinned version's workers in its own environment (built here, in a fresh cache folder), labels its rows
with the version, and refuses a version outside the adapter's range before any work."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from harness import engines, envs

PINNED = "4.1.0"  # the cheapest pin: one wheel besides the worker's dependencies


def _harness(*args, cache):
    env = dict(os.environ, **{envs.CACHE_VAR: str(cache)})
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True,
                          env=env, timeout=1800)


@pytest.mark.parametrize("pin, reason", [
    ("mujoco==2.3.7", str(envs.supported_versions("mujoco"))),  # outside the adapter's range: the range
    ("mujoco>=4", "only an exact version can be pinned"),
    ("mujoco==four", "is not a version"),
])
def test_a_bad_pin_exits_2_in_one_line_with_the_reason_before_any_work(pin, reason, tmp_path):
    proc = _harness("compare", "--robots", "double_pendulum", "--engines", f"{pin},mujoco", "--samples", "3",
                    "--cache", str(tmp_path / "runs"), cache=tmp_path / "envs")
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert pin in proc.stderr and reason in proc.stderr
    assert not (tmp_path / "envs").exists() and not (tmp_path / "runs").exists()  # refused before any work


@pytest.mark.slow
def test_compare_runs_a_pinned_version_beside_the_installed_one_with_labelled_rows(tmp_path):
    if engines.available().get("mujoco") is None:
        pytest.skip("mujoco is not installed here")
    label = f"mujoco=={PINNED}"
    runs = tmp_path / "runs"
    proc = _harness("compare", "--robots", "double_pendulum", "--engines", f"{label},mujoco", "--samples", "3",
                    "--cache", str(runs), cache=tmp_path / "envs")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{label}: building its environment" in proc.stderr and f"{label}: built in" in proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines() if line.startswith("double_pendulum")]
    pairs = {row[3] for row in rows}
    assert {f"reference/{label}", "reference/mujoco", f"{label}/mujoco"} <= pairs
    assert all(row[-1] == "✓" for row in rows if label in row[3])
    # the pinned task's worker ran in its environment: the version it really loaded is the pin's
    [result] = [p for p in runs.glob(f"double_pendulum__{label}__aligned__*.json") if ".task." not in p.name]
    assert json.loads(result.read_text())["version"] == PINNED
    assert envs.read_marker(envs.env_dir(envs.parse_spec(label), tmp_path / "envs"))["engine_version"] == PINNED


@pytest.mark.slow
def test_a_version_that_cannot_be_installed_fails_its_own_rows_only(tmp_path):
    if engines.available().get("mujoco") is None:
        pytest.skip("mujoco is not installed here")
    proc = _harness("compare", "--robots", "double_pendulum", "--engines", "mujoco==3.99.0,mujoco", "--samples", "3",
                    "--cache", str(tmp_path / "runs"), cache=tmp_path / "envs")
    assert proc.returncode == 1, proc.stdout + proc.stderr  # asked for and not run: a failure, not a pass
    assert "Traceback" not in proc.stderr
    failed = [line for line in proc.stdout.splitlines() if line.startswith("not compared:")]
    assert len(failed) == 1 and "mujoco==3.99.0" in failed[0] and "install failed" in failed[0]
    assert "reference/mujoco " in proc.stdout  # the installed engine's rows are still there
