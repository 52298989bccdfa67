"""Deep trees (issue 9.4): a 5000-link serial chain checked end to end, each engine that cannot take it
refusing with the engine's own reason, and the pieces that make that fit: fewer states where a state's
values are hundreds of MB, the worker's deep stack, its peak memory in the result."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import reference as rd
from harness import engines, sampling, worker
from harness.results import ArrayFile, TaskResult
from reference.dynamics import dense_cholesky_is_faster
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


def test_a_worker_writes_each_quantitys_values_as_they_come_and_keeps_none(tmp_path):
    """With an ArrayFile the worker holds one quantity's values at a time (a 5000-link chain's M is 200 MB):
    the result keeps no arrays, and the file it writes reads back as the in-memory run's."""
    task = {"robot": "chain", "urdf": str(_chain(tmp_path, 4)), "floating_base": False, "engine": "reference",
            "mode": "aligned", "samples": 3, "seed": 0, "quantities": ["mass_matrix", "link_position", "bias"]}
    arrays = ArrayFile(tmp_path / "r")
    streamed = worker.run(task, arrays)
    assert streamed.arrays == {} and streamed.quantities["mass_matrix"] == {"status": "ok"}
    streamed.write(tmp_path / "r", arrays)
    read, held = TaskResult.read(tmp_path / "r").arrays, worker.run(task).arrays
    assert read.keys() == held.keys() == set(task["quantities"])
    assert all(np.array_equal(read[k], held[k]) for k in held)


@pytest.mark.parametrize("layout", ["C", "F"])
def test_two_engines_values_are_compared_without_an_array_of_their_size(layout):
    """The CLI compares each pair's mass matrices (200 MB each at nv = 5000) block by block: the error
    measures (absolute, relative; per sample) are those of the whole a - b, and what is allocated at
    once is one block's difference (8 MB), not one of the array's size (that was 200 MB of the CLI's
    peak on the 5000-link chain)."""
    import tracemalloc

    from harness.errors import BLOCK, abs_max, abs_max_difference
    from harness.quantities import QUANTITIES

    rng = np.random.default_rng(0)
    a = np.asarray(rng.normal(size=(2, 1200, 1200)), order=layout)
    b = a + rng.normal(size=a.shape) * 1e-12
    b[1, 1199, 3] += 1.0  # in the last block of the second sample
    assert a[0].size > BLOCK  # more than one block a sample
    want = abs_max(a - b, (1, 2))
    tracemalloc.start()
    try:
        abs_err, rel_err = QUANTITIES["mass_matrix"].errors(a, b)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert np.array_equal(abs_err, want) and abs_err[1] == pytest.approx(1.0)
    assert np.allclose(rel_err, want / np.maximum(abs_max(a, (1, 2)), abs_max(b, (1, 2))), rtol=1e-15)
    assert abs_max_difference(a, b) == want.max()
    assert peak <= 1.05 * 8 * BLOCK < a.nbytes / 2, peak


def test_a_results_large_arrays_are_read_from_its_file_at_each_access_and_not_kept(tmp_path, monkeypatch):
    """A result read back holds its small arrays and reads each one stored uncompressed (over
    ``ArrayFile.STORED_BYTES``: a 5000-link chain's mass matrix) from its file when asked, keeping none:
    the CLI, comparing three engines' 200 MB mass matrices, holds the pair it compares (with every engine
    on that chain its peak went 1077 -> 887 MB, measured, where it had held all three)."""
    from harness.results import ArrayFile, StoredArrays

    monkeypatch.setattr(ArrayFile, "STORED_BYTES", 1024)
    task = {"robot": "chain", "urdf": str(_chain(tmp_path, 20)), "floating_base": False, "engine": "reference",
            "mode": "aligned", "samples": 2, "seed": 0, "quantities": ["mass_matrix", "bias"]}
    held = worker.run(task)
    held.write(tmp_path / "r")
    read = TaskResult.read(tmp_path / "r").arrays
    assert isinstance(read, StoredArrays) and set(read) == {"mass_matrix", "bias"} and len(read) == 2
    assert "mass_matrix" not in read._held and "bias" in read._held  # 6400 bytes: read at each access
    first, again = read["mass_matrix"], read["mass_matrix"]
    assert first is not again and np.array_equal(first, held.arrays["mass_matrix"]) and np.array_equal(first, again)
    assert read["bias"] is read["bias"]
    with pytest.raises(KeyError):
        read["jacobian"]


def test_the_reference_mass_matrix_and_forward_dynamics_build_no_table_of_every_entry(tmp_path):
    """CRBA's M and the dense forward dynamics of a chain (M full) walk the tree: the packed pattern's
    row and col of every entry (12.5 million each at 5000 links) are never built."""
    model = rd.load_urdf(_chain(tmp_path, 200))
    state = sampling.sample_states(model, 1, 0)[0]
    assert dense_cholesky_is_faster(model)  # a chain: M is full
    M, qdd = rd.crba(model, state.q), rd.forward_dynamics(model, state.q, state.v, state.tau)
    assert "packed" not in vars(model.tree)  # the cached property was never computed
    assert np.allclose(M @ qdd, state.tau - rd.bias(model, state.q, state.v), rtol=1e-9, atol=1e-9)


def _largest_array(obj, seen=None) -> int:
    """The most numbers in one numpy array ``obj`` holds, through the attributes of the project's objects."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return obj.size
    if isinstance(obj, dict):
        obj = list(obj.values())
    if isinstance(obj, (list, tuple)):
        return max((_largest_array(x, seen) for x in obj), default=0)
    if type(obj).__module__.startswith("harness") and hasattr(obj, "__dict__"):
        return max((_largest_array(x, seen) for k, x in vars(obj).items() if k != "model"), default=0)
    return 0


@pytest.mark.parametrize("name", ["drake", "dart", "idyntree"])
def test_an_adapter_holds_no_nv_by_nv_table(tmp_path, name):
    """The velocity maps are applied by indexing (harness.engines.base.CoordinateMap): no adapter keeps
    an nv × nv matrix (it was 200 MB at nv = 5000, and T.T @ M @ T two nv³ products)."""
    if name not in engines.available() or engines.available()[name] is None:
        pytest.skip(f"{name} is not installed")
    for floating in (False, True):
        engine = engines.load(name, _chain(tmp_path, 60), floating)
        engine.mass_matrix(rd.neutral_configuration(engine.model))
        assert _largest_array(engine) < engine.nv ** 2, (name, floating)


def test_a_urdf_is_read_once_while_it_is_unchanged(tmp_path):
    path = _chain(tmp_path, 3)
    first = sampling.read_model(path)
    assert sampling.read_model(str(path)) is first and sampling.read_model(path, True) is not first
    path.write_text(path.read_text() + " ")  # another size: read again
    assert sampling.read_model(path) is not first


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
@pytest.mark.parametrize("engine", ["reference", "pinocchio", "mujoco", "idyntree"])
def test_each_worker_stays_under_1_gb_on_a_5000_link_chain(chain5000, engine):
    """iDynTree's among them since its adapter calls iDynTree's algorithms without KinDynComputations
    (whose three (6 + n)² buffers made its worker 1313 MB): 726-740 MB measured."""
    assert chain5000["workers"][engine]["peak_rss_mb"] < GB


@pytest.mark.slow
def test_the_cli_stays_under_1_gb_on_a_5000_link_chain(chain5000):
    """The CLI holds the reference's and iDynTree's results, reads each 200 MB mass matrix from its file
    when it compares it and takes a - b block by block: 783 MB measured (914 MB holding both and the
    whole difference)."""
    assert chain5000["cli_peak_mb"] < GB


@pytest.mark.skipif("drake" not in engines.available(), reason="Drake is not installed")
def test_drake_says_what_its_system_jacobian_holds_where_it_is_large(tmp_path, monkeypatch):
    """Drake's plant declares a 6·bodies × nv "system Jacobian" cache entry whatever is asked (1144 MB,
    twice, at 5000 links): the adapter says so in ``memory`` (``harness check`` prints it beside the
    worker's peak) where the entry is over ``LARGE_BYTES``, with what Finalize and the context took."""
    from harness.engines import drake

    path = _chain(tmp_path, 200)
    assert engines.load("drake", path).memory is None  # 1.8 MB: not said (201 bodies: the root link welded to the world too)
    monkeypatch.setattr(drake, "LARGE_BYTES", 1024**2)
    said = engines.load("drake", path).memory
    assert "6 × 201 × 200 doubles (2 MB)" in said and "held by the plant and again by its context" in said
    assert "Finalize and the context took" in said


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
