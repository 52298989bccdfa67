"""Native engine calls (``Engine.native_calls``) and the two timing paths: the closures compute the
quantity at their own state, the worker times them next to the adapter, the report keeps both."""

from __future__ import annotations

import time

import numpy as np
import pytest

from harness import engines
from harness.report import BASELINE, timing_rows
from harness.results import TaskResult
from harness.sampling import sample_states
from harness.timing import median_ci, time_rounds
from harness.worker import TIMED, run_timing
from models.catalog import get

ENGINES = ["pinocchio", "mujoco"]
# the native call may not be slower than the adapter's (which makes it plus conversions); the margin
# absorbs a noisy machine: the native time is the best block, the adapter's the median block
NOISE = 1.5


def engine_side_shapes(engine) -> dict[str, list[tuple]]:
    """The arrays each native closure returns, in the engine's own layout (see :func:`as_arrays`)."""
    nv, n_links = engine.nv, len(engine.link_names)
    vector = [(nv,)]
    shapes = {"mass_matrix": [(nv, nv)], "bias": vector, "gravity": vector, "inverse_dynamics": vector,
              "forward_dynamics": vector}
    if engine.name == "pinocchio":
        return shapes | {"link_poses": [(n_links, 4, 4)], "jacobian": [(6, nv)]}
    return shapes | {"link_poses": [(n_links, 3), (n_links, 9)], "jacobian": [(3, nv), (3, nv)]}  # MuJoCo


def as_arrays(engine, name: str, out) -> list[np.ndarray]:
    """Copies of a native result (it may be a view into the engine's data) as arrays."""
    if engine.name == "pinocchio" and name == "link_poses":  # a list of SE3
        return [np.array([T.homogeneous for T in out])]
    return [np.array(x) for x in (out if isinstance(out, tuple) else (out,))]


@pytest.fixture(scope="module", params=ENGINES)
def panda(request):
    robot = get("panda")
    return engines.load(request.param, robot.path, robot.floating_base)


@pytest.fixture(scope="module")
def timed_panda() -> list[TaskResult]:
    """The worker's timings for panda, the engines of :data:`ENGINES` interleaved in rounds, as one
    result per engine (what the runner puts on each engine's aligned result)."""
    robot = get("panda")
    task = {"kind": "timing", "robot": "panda", "urdf": str(robot.path), "floating_base": robot.floating_base,
            "engine": "timing", "mode": "aligned", "seed": 0, "engines": ENGINES, "budget_seconds": 5}
    timed = run_timing(task)
    return [TaskResult(task | {"engine": name}, **timed.timings[name]) for name in ENGINES]


# the adapter's value of each vector quantity: the native result, in the engine's dof order, before
# conversion (panda: a fixed base, so the conversion is the permutation v_perm alone)
ADAPTER_VECTORS = {"bias": lambda e, s: e.bias(s.q, s.v), "gravity": lambda e, s: e.gravity(s.q),
                   "inverse_dynamics": lambda e, s: e.inverse_dynamics(s.q, s.v, s.a),
                   "forward_dynamics": lambda e, s: e.forward_dynamics(s.q, s.v, s.tau)}


def test_native_calls_compute_each_quantity_at_their_own_state(panda):
    states = sample_states(panda.model, 2, 3)
    first, second = (panda.native_calls(s.q, s.v, s.a, s.tau) for s in states)
    assert set(first) == set(TIMED)
    for name, shapes in engine_side_shapes(panda).items():
        out = as_arrays(panda, name, first[name]())
        assert [x.shape for x in out] == shapes, name
        if name in ADAPTER_VECTORS:
            np.testing.assert_allclose(out[0][panda.v_perm], ADAPTER_VECTORS[name](panda, states[0]), rtol=1e-12,
                                       atol=1e-12, err_msg=name)
        other = as_arrays(panda, name, second[name]())
        again = as_arrays(panda, name, first[name]())  # after the other state: set again, not cached
        assert all(np.array_equal(x, y) for x, y in zip(out, again)), name
        assert not all(np.array_equal(x, y) for x, y in zip(out, other)), name


def test_native_mass_matrix_is_the_adapters_before_conversion(panda):
    s = sample_states(panda.model, 1, 4)[0]
    (M,) = as_arrays(panda, "mass_matrix", panda.native_calls(s.q, s.v, s.a, s.tau)["mass_matrix"]())
    if panda.name == "pinocchio":  # crba fills the upper triangle
        M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_array_equal(M[np.ix_(panda.v_perm, panda.v_perm)], panda.mass_matrix(s.q))


def test_worker_times_native_calls_next_to_the_adapter(timed_panda):
    for result in timed_panda:
        native, adapter = result.timings_native, result.timings
        assert set(native) == set(TIMED) and set(adapter) >= set(TIMED)
        engine = result.engine
        for name in TIMED:  # block statistics of real measurements: ordered quantiles
            for t in (native[name], adapter[name]):
                assert t["min"] <= t["q1"] <= t["median"] <= t["q3"], (engine, name, t)
        assert native["mass_matrix"]["min"] <= NOISE * adapter["mass_matrix"]["median"], engine


def test_timing_rows_keep_both_paths_with_ratios_within_each(timed_panda):
    batch = TaskResult({"robot": "panda", "engine": "reference", "mode": "aligned"},
                       timings_batch={"mass_matrix": {"median": 2e-6, "q1": 1e-6, "q3": 3e-6, "min": 1e-6}})
    rows = timing_rows(timed_panda + [batch])
    key = {(r["engine"], r["path"], r["quantity"]): r for r in rows}
    assert {r["path"] for r in rows} == {"native", "adapter", "batch"}
    ratio = "ratio_to_" + BASELINE
    mujoco = next(r for r in timed_panda if r.engine == "mujoco")
    for path, field in (("native", "timings_native"), ("adapter", "timings")):
        for name in TIMED:
            base, other = key[BASELINE, path, name], key["mujoco", path, name]
            assert base[ratio] == 1.0
            # the rounds' median of per-round ratios and its interval, as the worker measured them (the
            # ratio of the two medians is another statistic: under load the two part by 50 % in 9 rounds)
            measured = getattr(mujoco, field)[name]
            assert (other[ratio], other["ratio_lo"], other["ratio_hi"]) == (
                measured["ratio"], measured["ratio_lo"], measured["ratio_hi"])
            assert other["ratio_lo"] <= other[ratio] <= other["ratio_hi"]
            assert other["median_us"] == pytest.approx(measured["median"] * 1e6)
    batch_row = key["reference (batch 256)", "batch", "mass_matrix"]
    assert batch_row[ratio] == pytest.approx(2.0 / key[BASELINE, "native", "mass_matrix"]["median_us"])


def test_median_interval_is_the_order_statistics_of_the_binomial():
    """n = 30: the 95 % interval of the median runs from the 10th to the 21st smallest value (the
    binomial table's ranks), whatever the values' order."""
    x = np.random.default_rng(1).permutation(np.arange(1.0, 31.0))
    assert median_ci(x) == (15.5, 10.0, 21.0)


@pytest.fixture
def synthetic_clock(monkeypatch):
    """Blocks timed on a synthetic clock: each call returns the CPU seconds it stands for, a block's
    time is their sum. The rounds' logic (interleaving, intervals, who leaves when) is then tested
    exactly, whatever else loads the machine; real timings are the benchmarks' (benchmarks/repeatability.py)."""
    from harness import timing

    def block(fn, args, n, start):
        return sum(fn(*args[i % len(args)]) for i in range(start, start + n))

    monkeypatch.setattr(timing, "_block", block)


def cost(seconds: float, spread: float = 0.0, seed: int = 0):
    """A call that costs ``seconds`` times a factor drawn uniformly in [1, 1 + spread] at every call."""
    draw = np.random.default_rng(seed)
    return lambda: seconds * draw.uniform(1.0, 1.0 + spread)


def test_rounds_interleave_and_stop_once_every_interval_is_within_target(synthetic_clock):
    """Two calls, the second twice the first's cost, each within 1 %: each round times both, their
    ratio comes out at 2 with an interval within ±3 %, and the rounds stop at the first check."""
    calls = {"one": (cost(1e-3, 0.01, 1), [()]), "two": (cost(2e-3, 0.01, 2), [()])}
    out = time_rounds(calls, {"one": None, "two": "one"}, {"one": "q", "two": "q"}, max_rounds=41, budget_seconds=30)
    two = out["two"]
    assert two["converged"] and two["blocks"] == 9
    assert two["ratio_lo"] <= two["ratio"] <= two["ratio_hi"] and two["ratio"] == pytest.approx(2, rel=0.02)
    assert max(two["ratio"] - two["ratio_lo"], two["ratio_hi"] - two["ratio"]) <= 0.03 * two["ratio"]
    assert out["one"]["blocks"] == two["blocks"]  # the same rounds


def test_a_call_leaves_the_rounds_once_its_interval_is_within_target(synthetic_clock):
    """A steady call (twice the baseline's cost) and an erratic one (1 to 4 times it at every call): the
    steady one's interval closes and it leaves the rounds, the erratic one goes on to the cap, and the
    baseline is timed as long as a call is still taken to it."""
    calls = {"one": (cost(1e-3, 0.01, 1), [()]), "two": (cost(2e-3, 0.01, 2), [()]),
             "erratic": (cost(1e-3, 3.0, 3), [()])}
    out = time_rounds(calls, {"one": None, "two": "one", "erratic": "one"}, dict.fromkeys(calls, "q"),
                      max_rounds=25, budget_seconds=30)
    assert out["two"]["converged"] and out["two"]["blocks"] == 9
    assert not out["erratic"]["converged"] and out["erratic"]["blocks"] == 25
    assert out["one"]["blocks"] == 25


def test_blocks_go_on_through_the_states_never_repeating_one():
    """A call slower than a block is one call a block: the blocks still go through the prepared states in
    turn, so an engine that skips work on unchanged input (DART's mass matrix) computes at every call."""
    seen = []

    def slow(i):
        seen.append(i)
        time.sleep(0.002)

    calls = {"base": (slow, [(i,) for i in range(8)]), "other": (lambda i: slow(100 + i), [(i,) for i in range(8)])}
    time_rounds(calls, {"base": None, "other": "base"}, {"base": "q", "other": "q"}, min_rounds=3, max_rounds=3)
    for offset in (0, 100):
        mine = [i for i in seen if offset <= i < offset + 8]
        assert all(a != b for a, b in zip(mine, mine[1:])), mine
        assert set(mine) == set(range(offset, offset + 8))


def test_a_brief_call_is_timed_in_the_first_rounds_only(synthetic_clock):
    """A call in ``brief`` (an adapter's path: its time is wanted, not a ratio to ±3 %) leaves after
    ``min_rounds`` though its interval is wide, with its ratio over those rounds; its baseline, taken
    to by no other open call, leaves with it, while an erratic call and its own baseline go on."""
    calls = {"base": (cost(1e-3, 0.01, 1), [()]), "erratic": (cost(1e-3, 3.0, 2), [()]),
             "adapter_base": (cost(1e-3, 0.01, 3), [()]), "adapter": (cost(1e-3, 3.0, 4), [()])}
    baseline = {"base": None, "erratic": "base", "adapter_base": None, "adapter": "adapter_base"}
    groups = {"base": "q", "erratic": "q", "adapter_base": "a", "adapter": "a"}
    out = time_rounds(calls, baseline, groups, brief={"adapter_base", "adapter"}, min_rounds=9, max_rounds=20,
                      budget_seconds=30)
    assert out["adapter"]["blocks"] == out["adapter_base"]["blocks"] == 9
    assert not out["adapter"]["converged"] and out["adapter"]["ratio_lo"] <= out["adapter"]["ratio"]
    assert out["erratic"]["blocks"] == out["base"]["blocks"] == 20
