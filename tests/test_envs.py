"""Engine versions in their own environments (harness.envs): specs, refusals, one real pinned
environment created once, reused, rebuilt after an interrupted build, and giving the same results as
the running environment's engine of that version."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from packaging.specifiers import SpecifierSet

from benchmarks.version_matrix import run_worker, worker_task
from harness import engines, envs
from harness.quantities import QUANTITIES, errors
from models.catalog import get

PINNABLE = ["pinocchio", "mujoco", "pybullet", "dart"]


@pytest.mark.parametrize("text, engine, version, label", [
    ("mujoco==4.0.1", "mujoco", "4.0.1", "mujoco==4.0.1"),
    (" pinocchio == 3.9.0 ", "pinocchio", "3.9.0", "pinocchio==3.9.0"),
    ("mujoco", "mujoco", None, "mujoco"),
])
def test_spec_parsing_gives_engine_version_and_label(text, engine, version, label):
    spec = envs.parse_spec(text)
    assert (spec.engine, spec.version, spec.label) == (engine, version, label)


@pytest.mark.parametrize("text, reason", [
    ("mujoco>=4.0", "only an exact version"),
    ("mujoco==4.0,<5", "only an exact version"),
    ("bullet==3.2.7", "unknown engine 'bullet'"),
    ("mujoco==four", "not a version"),
])
def test_bad_spec_is_refused_in_one_line_with_the_reason(text, reason):
    with pytest.raises(envs.EnvError) as info:
        envs.parse_spec(text)
    assert reason in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("engine", PINNABLE)
def test_supported_versions_read_from_source_is_the_adapter_attribute(engine):
    if engines.available().get(engine) is None:
        pytest.skip(f"{engine} is not installed here")
    assert envs.supported_versions(engine) == SpecifierSet(engines.engine_class(engine).supported_versions)


@pytest.mark.parametrize("engine", PINNABLE)
def test_version_outside_the_supported_range_is_refused_with_the_range(engine, tmp_path):
    supported = envs.supported_versions(engine)
    with pytest.raises(envs.EnvError) as info:
        envs.ensure_env(engine, "0.1", cache_dir=tmp_path)
    message = str(info.value)
    assert f"{engine}==0.1" in message and "outside" in message and str(supported) in message
    assert list(tmp_path.iterdir()) == []  # refused before anything is created


def test_the_reference_has_no_versions_to_pin(tmp_path):
    with pytest.raises(envs.EnvError, match="no supported_versions"):
        envs.ensure_env("reference", "1.0", cache_dir=tmp_path)


def test_requirements_pin_the_engine_and_take_the_project_ranges():
    reqs = envs.requirements(envs.parse_spec("pinocchio==3.9.0"))
    assert reqs[0] == "pin==3.9.0"
    assert "cmeel-urdfdom>=4,<5" in reqs  # pin 3.x's install constraint, from the adapter
    assert "cmeel-urdfdom>=4,<5" not in envs.requirements(envs.parse_spec("pinocchio==4.1.0"))
    project = {r.name: str(r) for r in envs._project_requirements() if not r.marker}
    assert reqs[-len(envs.WORKER_DEPS):] == [project[name] for name in envs.WORKER_DEPS]


def test_default_cache_folder_follows_the_environment_variable(monkeypatch, tmp_path):
    monkeypatch.setenv(envs.CACHE_VAR, str(tmp_path / "envs"))
    assert envs.env_dir(envs.parse_spec("mujoco==4.1.0")).parent == tmp_path / "envs"


@pytest.mark.slow
def test_a_version_the_installer_cannot_install_says_its_reason(tmp_path):
    with pytest.raises(envs.EnvError) as info:
        envs.ensure_env("mujoco", "3.99.0", cache_dir=tmp_path, timeout=600)
    message = str(info.value)
    assert message.startswith("mujoco==3.99.0: ") and "install failed" in message and "\n" not in message
    assert "3.99.0" in message.split("failed:", 1)[1]  # the installer's own words name the version
    assert not envs.env_dir(envs.parse_spec("mujoco==3.99.0"), tmp_path).exists()


@pytest.mark.slow
def test_pinned_env_is_built_once_reused_and_matches_the_running_engine(tmp_path, monkeypatch):
    version = engines.available().get("mujoco")
    if version is None:
        pytest.skip("mujoco is not installed here")
    spec = envs.EngineSpec("mujoco", version)
    env = envs.env_dir(spec, tmp_path)
    env.mkdir(parents=True)
    (env / "half-written").write_text("a build killed before its marker")
    installs = []
    real_install = envs.install
    monkeypatch.setattr(envs, "install", lambda *a, **k: installs.append(a) or real_install(*a, **k))

    assert envs.ensure_env("mujoco", version, cache_dir=tmp_path, timeout=600) == env
    assert len(installs) == 1 and not (env / "half-written").exists()  # the interrupted build was redone
    marker = (env / envs.MARKER).read_text()
    assert envs.read_marker(env)["engine_version"] == version

    pth = Path(envs.read_marker(env)["pth"])
    pth.write_text("/another/checkout\n")  # the cache was last used by another checkout
    assert envs.python_for("mujoco", version, cache_dir=tmp_path) == env / "bin" / "python"
    assert len(installs) == 1 and (env / envs.MARKER).read_text() == marker  # reused, not reinstalled
    assert pth.read_text().strip() == str(envs.ROOT)

    robot = get("panda")
    task = worker_task(robot, "mujoco", "aligned", samples=3)
    pinned = run_worker(env / "bin" / "python", task, tmp_path / "runs" / "pinned", timeout=300)
    here = run_worker(sys.executable, task, tmp_path / "runs" / "here", timeout=300)
    assert pinned.get("version") == here.get("version") == version, pinned.get("failure")
    assert set(pinned["arrays"]) == set(here["arrays"]) == set(QUANTITIES)
    for name, quantity in QUANTITIES.items():
        _, rel = errors(name, pinned["arrays"][name], here["arrays"][name])
        assert np.max(rel) <= quantity.tolerance, name
