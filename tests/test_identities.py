"""The ground-truth-free identities (harness.identities, seed slides 12-13) on every installed
engine, and the checker's own sensitivity: engines with an injected fault must be flagged."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from benchmarks import mutations
from harness import engines
from harness.engines.reference import ReferenceEngine
from harness.cli import main
from harness.identities import BLIND_SPOTS, identity_residuals, run_identities
from harness.report import identities_summary
from harness.sampling import sample_states
from models import catalog

from . import fault_engines

ROBOTS = ["double_pendulum", "solo12"]
ENGINES = ["reference", "pinocchio", "mujoco", "dart", "pybullet"]
# what an adapter may legitimately lack (no kinetic or potential energy): (engine, identity)
UNSUPPORTED = {("pybullet", "kinetic_energy"), ("pybullet", "gravity_potential")}


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    return run_identities(ROBOTS, ENGINES, samples=2, seed=0).to_dict("records")


@pytest.mark.parametrize("engine", ENGINES)
def test_every_identity_holds(rows, engine):
    if not engines.available().get(engine):
        pytest.skip(f"{engine} is not installed")
    mine = [r for r in rows if r["engine"] == engine]
    assert {r["robot"] for r in mine} == set(ROBOTS)
    for r in mine:
        where = f"{r['robot']} {r['identity']}: {r['detail']}"
        if r["passed"] is None:
            assert (engine, r["identity"]) in UNSUPPORTED and r["detail"].startswith("unsupported:"), where
        else:
            assert r["passed"] is True, where
    # and the checks are sharp on both robots: bounds below 1e-4 relative, but power_balance's, whose
    # trapezoid work over 50 ms is good to ~2e-5 where gravity's power is integrated too (pybullet: no PE)
    loose = [(r["robot"], r["identity"], r["bound"]) for r in mine
             if r["passed"] and r["bound"] > (1e-3 if r["identity"] == "power_balance" else 1e-4)]
    assert not loose
    assert "momentum" in {r["identity"] for r in mine if r["robot"] == "solo12"}  # floating base only
    assert "momentum" not in {r["identity"] for r in mine if r["robot"] == "double_pendulum"}


class BiasOffByConstant(ReferenceEngine):
    """The reference with 1e-3 N·m added to every bias component: c + ∂P/∂q no longer equals b."""

    def bias(self, q, v):
        return super().bias(q, v) + 1e-3


class DampedForwardDynamics(ReferenceEngine):
    """The reference whose forward dynamics applies a damping -0.01 q̇ (every coordinate, the base's too)."""

    def forward_dynamics(self, q, v, tau):
        return super().forward_dynamics(q, v, np.asarray(tau) - 0.01 * np.asarray(v))


@pytest.mark.parametrize("cls, flagged", [
    (BiasOffByConstant, {"christoffel_bias"}),
    (DampedForwardDynamics, {"inverse_forward", "power_balance", "momentum"}),
])
def test_faults_are_flagged(cls, flagged):
    robot = catalog.get("solo12")
    engine = cls(robot.path, robot.floating_base, robot="solo12")
    rows = identity_residuals(engine, sample_states(engine.model, 2, 0))
    assert {r["identity"] for r in rows if r["passed"] is False} == flagged
    assert all(r["passed"] for r in rows if r["identity"] not in flagged)


# consistent wrong models: (adapter class, its name for RBD_HARNESS_ENGINES, the plugins that register it)
CONSISTENTLY_WRONG = [(cls, mutations.engine_name(cls), mutations.PLUGINS)
                      for cls in (mutations.HeavierLink, mutations.SwappedJoints)]
CONSISTENTLY_WRONG += [(cls, cls.name, fault_engines.PLUGINS) for cls in (fault_engines.MassFault, fault_engines.SwapFault)]


@pytest.mark.parametrize("cls, name, plugins", CONSISTENTLY_WRONG, ids=[c[1] for c in CONSISTENTLY_WRONG])
def test_what_the_identities_cannot_see(cls, name, plugins, tmp_path, capsys, monkeypatch):
    """One link's inertia ×1.01, or two joints swapped in the joint map (MuJoCo's adapter changed in
    benchmarks/mutations.py, Pinocchio's URDF or map in tests/fault_engines.py), is a consistent
    model of another robot: it passes every identity, and only ``harness check`` (against the
    reference) catches it (harness.identities.BLIND_SPOTS)."""
    assert mutations.identities_failed(cls) == set()
    monkeypatch.setenv("RBD_HARNESS_ENGINES", plugins)
    code = main(["check", str(mutations.check_urdf()), "--engines", name, "--samples", "2",
                 "--modes", "aligned", "--cache", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert code == 1
    assert any(line.startswith("mass_matrix") and "DISAGREE" in line for line in out.splitlines()), out


def test_the_report_states_the_blind_spots(rows):
    assert BLIND_SPOTS in identities_summary(pd.DataFrame(rows))


def test_a_failing_engine_or_robot_is_a_row_and_the_others_remain():
    rows = run_identities(["double_pendulum", "no_such_robot"], ["reference", "no_such_engine"], samples=1).to_dict("records")
    errors = [(r["robot"], r["engine"]) for r in rows if r["identity"] == "load"]
    assert errors == [("double_pendulum", "no_such_engine"), ("no_such_robot", "reference"),
                      ("no_such_robot", "no_such_engine")]
    assert all(r["detail"].startswith("error:") and r["passed"] is None for r in rows if r["identity"] == "load")
    assert all(r["passed"] for r in rows if r["identity"] != "load")


def test_summary_and_command(rows, tmp_path, capsys):
    text = identities_summary(pd.DataFrame([r for r in rows if r["engine"] in ("reference", "pybullet")]))
    assert "| reference " in text and "✗" not in text and "`christoffel_bias`" in text
    assert main(["identities", "--robots", "double_pendulum", "--engines", "reference",
                 "--samples", "1", "--out", str(tmp_path), "--quiet"]) == 0
    assert "christoffel_bias" in capsys.readouterr().out
    assert len(json.loads((tmp_path / "identities.json").read_text())) == 7
    assert (tmp_path / "identities.csv").read_text().startswith("robot,engine,identity,residual,bound,passed,detail")


def test_power_balance_sensitivity_is_what_its_docs_state():
    """harness.identities states it: on panda a damping of 1e-4 and a Coriolis error of 1e-3 are
    flagged, 1e-5 and 1e-4 are not (a tighter bound must update the docs and BLIND_SPOTS)."""
    assert mutations.power_balance_sensitivity() == {"damping": 1e-4, "dropped": 1e-3}
