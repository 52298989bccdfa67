"""Deep trees (issue 9.4): a 5000-link serial chain checked end to end, each engine that cannot take it
refusing with the engine's own reason, and the pieces that make that fit: fewer states where a state's
values are hundreds of MB, the worker's deep stack, its peak memory in the result."""

from __future__ import annotations

import subprocess
import sys

import pytest

import reference as rd
from harness import engines, sampling, worker
from models import synthetic

pytestmark = pytest.mark.filterwarnings("ignore")
GB = 1024  # MB


def _chain(tmp_path, links: int):
    return synthetic.write(synthetic.serial_chain_urdf(links), tmp_path / f"chain{links}.urdf")


def test_a_robot_whose_states_do_not_fit_is_sampled_on_fewer_and_says_why(tmp_path):
    model = rd.load_urdf(_chain(tmp_path, 2000))
    per = sampling.bytes_per_state(model)
    assert per >= 8 * model.nv**2  # the mass matrix alone
    n, why = sampling.states_within(model, 20)
    assert n == sampling.SAMPLE_BYTES // per < 20
    assert why.startswith(f"{n} of the 20 requested states") and "2000²" in why


def test_a_small_robot_keeps_every_requested_state(tmp_path):
    model = rd.load_urdf(_chain(tmp_path, 7))
    assert sampling.states_within(model, 100) == (100, None)


@pytest.mark.skipif("mujoco" not in engines.available(), reason="MuJoCo is not installed")
def test_mujoco_refuses_a_tree_one_body_deeper_than_its_compiler_takes(tmp_path):
    """MuJoCo's compiler stops at the 1024th body on a path (the root link counts): a chain of 1022 joints
    loads, one of 1023 is refused with MuJoCo's own message, asked of a bare chain as deep."""
    assert engines.load("mujoco", _chain(tmp_path, 1022)).nv == 1022
    with pytest.raises(Exception, match="1024 bodies deep.*depth limit exceeded"):
        engines.load("mujoco", _chain(tmp_path, 1023))


@pytest.mark.skipif("pinocchio" not in engines.available(), reason="Pinocchio is not installed")
def test_pinocchio_refuses_a_model_whose_data_cannot_fit_before_allocating_it(tmp_path):
    with pytest.raises(Exception, match=r"Pinocchio's Data at nv = 5000 would need about [\d,]+ GB"):
        engines.load("pinocchio", _chain(tmp_path, 5000))


_BUILD = ("import sys, pinocchio; from harness import worker; build = lambda: pinocchio.buildModelFromUrdf(sys.argv[1]).nv; "
          "print(worker.on_deep_stack(build) if sys.argv[2] == 'deep' else build())")


@pytest.mark.skipif("pinocchio" not in engines.available(), reason="Pinocchio is not installed")
def test_the_task_thread_has_the_stack_pinocchios_urdf_reader_needs_on_a_5000_link_chain(tmp_path):
    path = _chain(tmp_path, 5000)
    run = [subprocess.run([sys.executable, "-c", _BUILD, str(path), how], capture_output=True, text=True)
           for how in ("main", "deep")]
    assert run[0].returncode == -11  # the main thread's 8 MB: a segfault (the reason the thread exists)
    assert run[1].returncode == 0 and run[1].stdout.strip() == "5000", run[1].stderr[-300:]


def test_a_task_result_carries_its_workers_peak_memory_and_time(tmp_path):
    task = {"robot": "chain", "urdf": str(_chain(tmp_path, 3)), "floating_base": False, "engine": "reference",
            "mode": "aligned", "samples": 2, "seed": 0, "quantities": ["mass_matrix"]}
    result = worker.run(task)
    assert result.failure is None and result.arrays["mass_matrix"].shape == (2, 3, 3)
    assert 10 < result.peak_rss_mb < 4 * GB and result.seconds > 0


# -- the 5000-link chain, end to end (benchmarks/deep_chain.py states its time)


@pytest.fixture(scope="module")
def chain5000():
    from benchmarks import deep_chain

    missing = {"pinocchio", "mujoco", "idyntree"} - set(engines.available())
    if missing:
        pytest.skip(f"needs {', '.join(sorted(missing))}")
    return deep_chain.run(5000, deep_chain.ENGINES)


@pytest.mark.slow
def test_harness_check_compares_two_engines_on_a_5000_link_chain(chain5000):
    verdicts = chain5000["verdicts"]["aligned"]
    compared = [e for e, d in verdicts.items() if d["quantities"]]
    assert compared == ["idyntree"] and verdicts["idyntree"]["verdict"] == "agree"  # and the reference: two
    assert {"mass_matrix", "forward_dynamics", "link_position"} <= set(verdicts["idyntree"]["quantities"])
    assert chain5000["exit_code"] == 0
    assert chain5000["samples"] == 1  # one state's values are 192 MB: said in the output
    assert verdicts["pinocchio"]["verdict"] == verdicts["mujoco"]["verdict"] == "refused"
    assert "depth limit exceeded" in verdicts["mujoco"]["reason"]


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["reference", "pinocchio", "mujoco"])
def test_each_worker_stays_under_1_gb_on_a_5000_link_chain(chain5000, engine):
    assert chain5000["workers"][engine]["peak_rss_mb"] < GB


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="iDynTree's KinDynComputations alone allocates 574 MB at nv = 5000 (measured), "
                                       "its model 114 MB, the adapter's mass-matrix buffer 191 MB: 1.8 GB peak")
def test_the_idyntree_worker_stays_under_1_gb_on_a_5000_link_chain(chain5000):
    assert chain5000["workers"]["idyntree"]["peak_rss_mb"] < GB


@pytest.mark.skipif("pybullet" not in engines.available(), reason="PyBullet is not installed")
def test_pybullet_refuses_a_body_whose_state_it_cannot_report(tmp_path):
    """PyBullet loads a chain of 128 joints but fails getBasePositionAndOrientation on it (127: fine): a
    refusal at load with PyBullet's message, not a failure per quantity."""
    assert engines.load("pybullet", _chain(tmp_path, 127)).nv == 127
    with pytest.raises(Exception, match="PyBullet loads its 128 joints but cannot report.*GetBasePositionAndOrientation failed"):
        engines.load("pybullet", _chain(tmp_path, 128))


@pytest.mark.skipif("dart" not in engines.available(), reason="DART is not installed")
def test_dart_refuses_a_tree_deeper_than_it_was_measured_to_load_in_seconds(tmp_path):
    from harness.engines.dart import DartEngine

    with pytest.raises(Exception, match=f"{DartEngine.MAX_DEPTH + 1} bodies deep; DART's URDF loader was measured"):
        engines.load("dart", _chain(tmp_path, DartEngine.MAX_DEPTH + 1))


def test_the_report_says_which_robots_were_compared_on_fewer_states():
    from harness.report import _fewer
    from harness.results import TaskResult

    big = TaskResult({"robot": "chain5000", "engine": "reference", "mode": "aligned",
                      "fewer_states": "1 of the 20 requested states: one state's values take 192 MB"})
    small = TaskResult({"robot": "panda", "engine": "reference", "mode": "aligned"})
    assert _fewer([big, small]) == "; chain5000: 1 of the 20 requested states: one state's values take 192 MB"
    assert _fewer([small]) == ""
