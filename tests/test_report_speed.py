"""What makes the report fast keeps its content (issue 12): the physics sections computed in parts
give the rows of one run, a stored diagnosis reads back as the one computed, and the robots left
untimed are the ones the report names."""

from __future__ import annotations

import json
import types

import numpy as np
import pandas as pd
import pytest

from harness import cli, loops, report, simulate
from harness.diagnosis import diagnose_engine

from . import fault_engines as fe
from .test_diagnosis import arrays, robot_setup, seeded

MEASURED = ["trajectory_error", "energy_drift"]  # wall_us_per_sim_s is a timing: measured anew each run


def test_simulation_in_parts_is_the_simulation_of_all():
    args = dict(engines=["reference", "pinocchio"], dts=[4e-3, 8e-3], duration=0.04)
    whole = simulate.run_simulation(["double_pendulum", "panda"], **args)
    parts = simulate.combine([simulate.run_simulation([r], **args) for r in ("double_pendulum", "panda")])
    keys = ["robot", "engine", "integrator", "dt_ms", "steps", "status"]
    pd.testing.assert_frame_equal(parts[keys + MEASURED], whole[keys + MEASURED])
    assert parts.attrs["orders"] == whole.attrs["orders"]
    assert parts.attrs["config"] == whole.attrs["config"]
    assert list(parts.attrs["robots"]) == ["double_pendulum", "panda"]
    for robot, info in whole.attrs["robots"].items():
        assert {k: v for k, v in parts.attrs["robots"][robot].items() if k != "seconds"} == \
            {k: v for k, v in info.items() if k != "seconds"}


def test_loops_in_parts_are_the_loops_of_all(monkeypatch):
    monkeypatch.setattr(loops, "STEPS", 20)
    whole = loops.run_loops(["reference", "pinocchio"])
    parts = loops.combine([loops.run_loops(["reference", "pinocchio"], names=[loop.name]) for loop in loops.LOOPS])
    pd.testing.assert_frame_equal(parts, whole)
    assert parts.attrs["series"] == whole.attrs["series"] and parts.attrs["start"] == whole.attrs["start"]
    assert set(parts.attrs["seconds"]) == set(whole.attrs["seconds"])


def _diagnose(tmp_path):
    robot, model, listed, states, ref = robot_setup("panda")
    engine = seeded(fe.MassFault, "panda")
    return diagnose_engine(model, robot.path, engine.name, states, ref, arrays(engine, model, listed),
                           body_parameters=engine.body_parameters(), notes=engine.notes, cache_dir=tmp_path)


def test_a_stored_diagnosis_reads_back_as_computed_and_a_garbled_one_is_computed_again(tmp_path, capsys):
    first = _diagnose(tmp_path)
    assert first.verdict == "explained" and [f.kind for f in first.findings] == ["mass"]
    stored = list((tmp_path / "diagnosis").iterdir())
    assert len(stored) == 1
    again = _diagnose(tmp_path)
    assert again.to_json() == json.loads(json.dumps(first.to_json()))
    assert again.findings[0].apply is None  # read back, not searched again
    stored[0].write_text(stored[0].read_text()[:40])
    third = _diagnose(tmp_path)
    assert "unreadable" in capsys.readouterr().err and third.findings[0].apply is not None
    assert third.to_json() == first.to_json()


def test_a_stored_diagnosis_is_named_by_every_number_of_the_imported_parameters():
    """The cache key hashes a nested list of numbers as its array: one number of one body's tensor
    changed, or the list's shape, is another key; the same inputs are the same key."""
    from harness.diagnosis import _cache_path

    robot, model, listed, states, ref = robot_setup("panda")
    engine = seeded(fe.MassFault, "panda")
    eng, body = arrays(engine, model, listed), engine.body_parameters()
    link = next(iter(body))
    key = lambda parameters: _cache_path("c", model, robot.path, engine.name, states, ref, eng, parameters,  # noqa: E731
                                         engine.notes, {})
    tensor = [list(map(float, row)) for row in body[link]["inertia"]]
    nudged = [row[:] for row in tensor]
    nudged[1][2] = np.nextafter(nudged[1][2], np.inf)
    flat = [x for row in tensor for x in row]
    keys = [key({**body, link: dict(body[link], inertia=t)}) for t in (tensor, tensor, nudged, flat)]
    assert keys[0] == keys[1] and len(set(keys)) == 3


def _robots(*names):
    return [types.SimpleNamespace(name=n) for n in names]


@pytest.mark.parametrize("choice, names, timed", [
    ("auto", [f"r{i}" for i in range(cli.TIMED_AT_MOST)], None),
    ("auto", ["panda", *[f"r{i}" for i in range(cli.TIMED_AT_MOST)], "ur5"], ["panda", "ur5"]),
    ("all", ["panda", *[f"r{i}" for i in range(cli.TIMED_AT_MOST)]], None),
    ("default", ["panda", "r1"], ["panda"]),
    (["r1"], ["panda", "r1"], ["r1"]),
])
def test_the_robots_timed(choice, names, timed):
    assert cli._timed_robots(choice, _robots(*names)) == timed


def test_a_timed_robot_that_is_not_run_is_a_usage_error(capsys, tmp_path):
    assert cli.main(["report", "--robots", "panda", "--timed", "ur5", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--timed ur5" in err


def test_the_report_names_the_robots_it_did_not_time_and_its_budget():
    cfg = types.SimpleNamespace(timing=True, modes=["aligned"], timed=["panda"], samples=2, seed=0, timing_budget=1.5)
    timed = report._timed(cfg, ["panda", "ur5"])
    assert timed == ["panda"]
    row = {"robot": "panda", "mode": "aligned", "quantity": "mass_matrix", "median_us": 2.0, "rounds": 9}
    timings = [dict(row, engine="pinocchio", path="native", ratio_to_pinocchio=1.0, ratio_lo=1.0, ratio_hi=1.0),
               dict(row, engine="mujoco", path="native", ratio_to_pinocchio=2.0, ratio_lo=1.9, ratio_hi=2.2)]
    meta = {"machine": report.machine(), "date": "today", "command": "harness report", "seconds": 1.0,
            "engine_versions": {}, "accuracy_on": "this machine", "timings_on": "this machine",
            "phases": {"simulate": {"seconds": 3.0, "cpu_seconds": 2.5}, "accuracy tasks": {"seconds": 1.0, "cpu_seconds": 1.5},
                       "timing": {"seconds": 2.0, "cpu_seconds": 0.0}}, "timed": timed, "timing_budget_s": 1.5}
    md = report._markdown(meta, cfg, {}, [], [], timings, ["panda", "ur5"], [])
    assert "Not timed, to keep a run of 2 robots within minutes: ur5 (1 of 2; `--timed all`" in md
    assert f"or 1.5 CPU s of rounds per robot (less than the {cli.TIMING_BUDGET:g} s by default: fewer rounds" in md
    assert "Where the time went (s): accuracy tasks 1 (CPU 1.5), timing 2. Beside the accuracy tasks" in md
    assert "two at a time (each section's parts together): simulate 3 (CPU 2.5);" in md
    everything = report._markdown(dict(meta, timed=["panda", "ur5"]), cfg, {}, [], [], timings, ["panda", "ur5"], [])
    assert "Not timed" not in everything


def test_the_simulation_section_lists_its_robots_in_their_order_whichever_part_ended_first(tmp_path):
    robots = list(simulate.DEFAULT_ROBOTS)[:2]
    parts = [simulate.run_simulation([r], engines=["pinocchio"], dts=[8e-3], duration=0.016) for r in reversed(robots)]
    for part in parts:  # as each part's process draws its robot's figure
        report.draw_simulation(part, tmp_path)
    cli._section("simulate", parts, tmp_path)
    assert list(pd.read_csv(tmp_path / "simulation.csv")["robot"].unique()) == robots
    assert list(json.loads((tmp_path / "simulation.json").read_text())["robots"]) == robots
