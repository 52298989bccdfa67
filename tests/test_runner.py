"""The runner's process management, cache and prepared URDFs: long-lived workers that a crash or a
hang costs only one task, cache entries that are checked before use, signals that end every worker,
and prepared URDF copies that are verified, not trusted."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from harness import engines, urdf_prep
from harness.runner import RunConfig, run_tasks
from models import synthetic

from .fault_engines import PLUGINS


@pytest.fixture
def tree_urdf(tmp_path):
    tree = synthetic.random_tree_urdf(np.random.default_rng(11), 5, p_massless=0.0)
    return synthetic.write(tree, tmp_path / "tree.urdf")


def robot(path, name="tree"):
    return SimpleNamespace(name=name, path=Path(path), floating_base=False, source="test")


def config(tmp_path, robots, engine_names, **kw):
    return RunConfig(robots=robots, engines=engine_names, modes=kw.pop("modes", ["aligned", "as_loaded"]),
                     samples=3, timing=False, timeout=kw.pop("timeout", 60), cache_dir=tmp_path / "cache", **kw)


def children(pid: int) -> set[int]:
    """The live processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(entry.name))
    return out


def descendants(pid: int) -> set[int]:
    """The live processes below ``pid``: its children, theirs, ... (the workers forked by the fork server)."""
    out, todo = set(), [pid]
    while todo:
        found = children(todo.pop())
        todo += found - out
        out |= found
    return out


def alive(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) != "Z"
    except OSError:
        return False


def test_one_worker_per_engine_serves_task_after_task(tmp_path, tree_urdf, monkeypatch):
    """Three robots × two modes of one engine run in one worker process: the worker's stderr log
    (one per process started) exists once, and every result is there."""
    spawned = []
    from harness import executor

    real = executor.LocalExecutor._spawn

    def spy(self, job):
        worker = real(self, job)
        spawned.append((job.key, worker.proc.pid))
        return worker

    monkeypatch.setattr(executor.LocalExecutor, "_spawn", spy)
    robots = [robot(tree_urdf, f"tree{i}") for i in range(3)]
    results = run_tasks(config(tmp_path, robots, ["reference", "pinocchio"]))
    assert len(results) == 12 and not any(r.failure for r in results)
    assert sorted(k for k, _ in spawned) == ["pinocchio", "reference"]


def test_workers_are_forked_from_one_server_that_counts_their_cpu(tmp_path, tree_urdf, monkeypatch):
    """In this environment every worker is forked by one fork server (so the worker's imports and the
    reference's compiled loops are loaded once, in the server): each worker's parent is the server, not
    this process, and the CPU the workers spent is still counted (the report's phases show it)."""
    from harness import executor

    parents = []
    real = executor.LocalExecutor._spawn

    def spy(self, job):
        worker = real(self, job)
        parents.append(int(Path(f"/proc/{worker.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()[1]))
        return worker

    monkeypatch.setattr(executor.LocalExecutor, "_spawn", spy)
    before = executor.children_cpu_seconds()
    results = run_tasks(config(tmp_path, [robot(tree_urdf)], ["reference", "pinocchio"], modes=["aligned"]))
    assert not any(r.failure for r in results)
    server = executor.ForkServer._current
    assert server is not None and parents == [server.proc.pid] * 2
    assert server.workers_cpu > 0 and server.own_cpu > 0
    assert executor.children_cpu_seconds() - before >= server.workers_cpu


def test_a_worker_starts_on_its_own_when_the_fork_server_fails(tmp_path, tree_urdf, monkeypatch, capfd):
    from harness import executor

    def broken(self, log):
        self.proc.kill()
        return self._answer()

    monkeypatch.setattr(executor.ForkServer, "fork", broken)
    results = run_tasks(config(tmp_path, [robot(tree_urdf)], ["reference"], modes=["aligned"]))
    assert not any(r.failure for r in results) and results[0].arrays
    assert "harness: the fork server failed (it ended with exit code -9; its log: " in capfd.readouterr().err


def test_the_reference_runs_once_for_both_modes(tmp_path, monkeypatch):
    """The reference has one URDF reader and no import modes: its quantities on panda are bitwise the
    same loaded aligned or as loaded, so the runner runs its task once and gives the result to both
    modes (each under its own task), while every engine still runs once per mode."""
    from harness import executor
    from harness.quantities import QUANTITIES, evaluate
    from harness.sampling import sample_states
    from models.catalog import get

    panda = get("panda")
    aligned, as_loaded = (engines.load("reference", panda.path, False, mode) for mode in ("aligned", "as_loaded"))
    for state in sample_states(aligned.model, 2, 0):
        for name in QUANTITIES:
            try:
                ours = evaluate(aligned, name, state, aligned.model.leaf_links)
            except engines.Unsupported:
                continue
            assert np.array_equal(ours, evaluate(as_loaded, name, state, as_loaded.model.leaf_links)), name
    ran = []
    real = executor.LocalExecutor.run
    monkeypatch.setattr(executor.LocalExecutor, "run", lambda self, jobs, done: (ran.extend(j.task for j in jobs),
                                                                                  real(self, jobs, done)))
    results = run_tasks(config(tmp_path, [robot(panda.path, "panda")], ["reference", "pinocchio"]))
    assert sorted((t["engine"], t["mode"]) for t in ran) == [("pinocchio", "aligned"), ("pinocchio", "as_loaded"),
                                                             ("reference", "aligned")]
    by = {(r.engine, r.task["mode"]): r for r in results}
    assert set(by) == {(e, m) for e in ("reference", "pinocchio") for m in ("aligned", "as_loaded")}
    one, other = by["reference", "aligned"], by["reference", "as_loaded"]
    assert other.task["mode"] == "as_loaded" and other.arrays.keys() == one.arrays.keys() and one.arrays


def test_a_crash_costs_one_task_and_the_next_gets_a_new_worker(tmp_path, tree_urdf, monkeypatch):
    monkeypatch.setenv("RBD_HARNESS_ENGINES", PLUGINS)
    robots = [robot(tree_urdf, "a"), robot(tree_urdf, "b")]
    cfg = config(tmp_path, robots, ["crashing", "reference"], modes=["aligned"])
    results = run_tasks(cfg)
    by = {(r.task["robot"], r.engine): r for r in results}
    for name in ("a", "b"):  # each crash is its own task's, not the next one's
        assert by[name, "crashing"].failure.startswith("the worker process crashed (killed by signal 6)")
        assert by[name, "reference"].failure is None
    assert not list(cfg.cache_dir.glob(".tmp-*"))  # what the crashed workers had begun to write is removed


def test_corrupt_cache_entries_are_named_discarded_and_recomputed(tmp_path, tree_urdf, capfd):
    cfg = config(tmp_path, [robot(tree_urdf, "a"), robot(tree_urdf, "b")], ["reference", "pinocchio"], modes=["aligned"])
    first = run_tasks(cfg)
    stems = sorted(str(p)[:-5] for p in cfg.cache_dir.glob("*.json") if not p.name.endswith(".task.json"))
    assert len(stems) == 4
    truncated, garbled, altered, intact = stems
    data = Path(f"{truncated}.json").read_bytes()
    Path(f"{truncated}.json").write_bytes(data[: len(data) // 2])
    Path(f"{garbled}.npz").write_bytes(os.urandom(200))
    body = json.loads(Path(f"{altered}.json").read_text())
    body["load_seconds"] = (body["load_seconds"] or 0) + 1.0  # a valid-looking number, the checksum not updated
    Path(f"{altered}.json").write_text(json.dumps(body))
    capfd.readouterr()
    again = run_tasks(cfg)
    err = capfd.readouterr().err
    for stem in (truncated, garbled, altered):
        assert f"warning: {stem}.json:" in err and "discarded, computing it again" in err
    assert f"{intact}.json" not in err
    cached = {r.task["robot"] + r.task["engine"]: r.cached for r in again}
    assert sum(cached.values()) == 1  # only the intact entry was used
    for a, b in zip(first, again):
        assert a.arrays.keys() == b.arrays.keys()
        assert all(np.array_equal(a.arrays[k], b.arrays[k]) for k in a.arrays)


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_or_ctrl_c_ends_every_worker_one_line_exit_143_or_130(tmp_path, tree_urdf, signum, code):
    env = dict(os.environ, RBD_HARNESS_ENGINES=PLUGINS)
    proc = subprocess.Popen([sys.executable, "-m", "harness.cli", "check", str(tree_urdf), "--engines",
                             "hanging,reference", "--cache", str(tmp_path / "c"), "--quiet", "--samples", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    deadline, workers = time.monotonic() + 60, set()
    while time.monotonic() < deadline and len(workers) < 3:  # the fork server and both engines' workers
        time.sleep(0.2)
        workers = descendants(proc.pid)
    assert len(workers) == 3, f"not every worker started: {workers}"
    time.sleep(1.0)
    workers |= descendants(proc.pid)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == code
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"harness: stopped by {signum.name}") and "Traceback" not in err
    time.sleep(0.2)
    assert not [pid for pid in workers if alive(pid)], "a worker outlived the runner"


def test_as_loaded_keeps_relative_mesh_paths(tmp_path):
    """A URDF whose collision mesh is a path relative to its own folder: PyBullet's as_loaded mode
    (geometry kept, the URDF copied elsewhere) still finds the mesh, and the copy names it absolutely."""
    pytest.importorskip("pybullet")
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "box.obj").write_text(
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    urdf = tmp_path / "arm.urdf"
    inertial = ('<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'
                '</inertial>')
    urdf.write_text(f'''<robot name="arm">
  <link name="base">{inertial}</link>
  <link name="tip">{inertial}<collision><geometry><mesh filename="meshes/box.obj"/></geometry></collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="tip"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>''')
    prepared = urdf_prep.prepare_urdf(urdf, strip_geometry=False)
    assert f'filename="{tmp_path / "meshes" / "box.obj"}"' in prepared.read_text()
    engine = engines.load("pybullet", urdf, False, "as_loaded")
    try:
        assert np.all(np.isfinite(engine.mass_matrix(np.zeros(1))))
    finally:
        engine.close()


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(urdf_prep, "CACHE", tmp_path / "urdf-cache")
    monkeypatch.setenv("RBD_HARNESS_URDF_CACHE", str(tmp_path / "urdf-cache"))  # the workers' too
    return tmp_path / "urdf-cache"


def test_prepared_copies_live_in_a_private_folder_named_by_content(private_cache, tree_urdf):
    a = urdf_prep.prepare_urdf(tree_urdf)
    assert a.is_relative_to(private_cache) and (private_cache.stat().st_mode & 0o777) == 0o700
    assert urdf_prep.prepare_urdf(tree_urdf) == a  # the same content, the same copy
    tree_urdf.write_text(tree_urdf.read_text().replace('value="', 'value="1', 1))  # another source
    assert urdf_prep.prepare_urdf(tree_urdf) != a


def test_an_edited_or_planted_prepared_copy_is_detected_and_not_used(private_cache, tree_urdf):
    good = urdf_prep.prepare_urdf(tree_urdf)
    expected = good.read_bytes()
    good.write_bytes(expected.replace(b"<robot", b"<robot edited='1'", 1))  # an edited copy
    with pytest.warns(UserWarning, match="does not match its content hash"):
        assert urdf_prep.prepare_urdf(tree_urdf).read_bytes() == expected
    good.unlink()
    good.mkdir()  # a planted directory where the copy goes
    with pytest.warns(UserWarning, match=str(good)):
        assert urdf_prep.prepare_urdf(tree_urdf).read_bytes() == expected
    good.unlink()
    good.symlink_to(tree_urdf)  # a link to another file
    with pytest.warns(UserWarning):
        path = urdf_prep.prepare_urdf(tree_urdf)
    assert not path.is_symlink() and path.read_bytes() == expected


def test_a_shared_or_foreign_cache_folder_is_refused(private_cache, tree_urdf):
    private_cache.mkdir(mode=0o777)
    private_cache.chmod(0o777)
    with pytest.raises(PermissionError, match="not a private folder"):
        urdf_prep.prepare_urdf(tree_urdf)


def test_fresh_rewrites_the_prepared_copies_and_deletes_none_in_use(private_cache, tree_urdf, tmp_path, monkeypatch):
    """--fresh writes each copy again (a new file renamed over the old: a run reading it beside this
    one sees one or the other, never none) and removes only copy folders unused for a week."""
    monkeypatch.delenv(urdf_prep.REWRITE_VAR, raising=False)  # and restored after the test
    copy = urdf_prep.prepare_urdf(tree_urdf)  # the copy the Pinocchio adapter reads in aligned mode
    before, content = os.stat(copy).st_ino, copy.read_bytes()
    unused, recent = private_cache / ("0" * 24), private_cache / ("1" * 24)
    unused.mkdir()
    recent.mkdir()
    week_ago = time.time() - urdf_prep.UNUSED_SECONDS - 60
    os.utime(unused, (week_ago, week_ago))
    run_tasks(config(tmp_path, [robot(tree_urdf)], ["pinocchio"], modes=["aligned"], resume=False))
    assert copy.read_bytes() == content and os.stat(copy).st_ino != before  # written again, in place
    assert not unused.exists() and recent.exists()


@pytest.mark.parametrize("option, value, message", [
    ("--timeout", "0", "not a positive number of seconds"), ("--timeout", "-1", "not a positive number of seconds"),
    ("--timeout", "nan", "not a positive number of seconds"), ("--jobs", "0", "not a whole number of 1 or more"),
    ("--cache", "FILE", "exists and is not a folder")])
def test_run_options_are_checked_before_any_work(capsys, tmp_path, tree_urdf, option, value, message):
    from harness.cli import main

    if value == "FILE":
        value = str(tree_urdf)
    with pytest.raises(SystemExit) as exc:
        main(["check", str(tree_urdf), option, value, "--cache" if option != "--cache" else "--quiet",
              *([str(tmp_path / "c")] if option != "--cache" else [])])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_dask_without_a_scheduler_is_refused_with_one_line(capsys, tmp_path, tree_urdf):
    from harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["check", str(tree_urdf), "--executor", "dask", "--cache", str(tmp_path / "c")])
    assert exc.value.code == 2
    assert capsys.readouterr().err.strip() == \
        "harness check: --executor dask needs --scheduler ADDRESS (the Dask scheduler, e.g. tcp://host:8786)"
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())  # no work started


def test_a_resumed_run_measures_its_timings_again(private_cache, tree_urdf, tmp_path):
    """Accuracy results come back from the cache on a resumed run; timings never do (every number of a
    report is measured in that run)."""
    cfg = config(tmp_path, [robot(tree_urdf)], ["reference", "pinocchio"], modes=["aligned"])
    cfg = dataclasses.replace(cfg, timing=True, timing_budget=0.2)
    first = run_tasks(cfg)
    again = run_tasks(cfg)
    assert all(r.cached for r in again)  # the accuracy tasks
    timed = lambda rs: [r.timings for r in rs if r.engine == "pinocchio"][0]  # noqa: E731
    assert timed(again) and timed(again) != timed(first)  # measured again: other numbers


def test_a_worker_reads_a_rewritten_urdf_again(tmp_path, tree_urdf):
    """A worker keeps the last task's reference model and states for the next task drawing the same (a
    robot's other mode gets them as they were); a URDF rewritten at the same path is read again."""
    import reference as rd
    from harness.sampling import sample_states, stacked
    from harness.worker import run_task

    task = {"robot": "tree", "urdf": str(tree_urdf), "floating_base": False, "engine": "reference",
            "mode": "aligned", "samples": 3, "seed": 0, "quantities": ["mass_matrix"]}
    first = run_task(task)
    np.testing.assert_array_equal(run_task(dict(task, mode="as_loaded")).arrays["mass_matrix"],
                                  first.arrays["mass_matrix"])
    synthetic.write(synthetic.random_tree_urdf(np.random.default_rng(12), 5, p_massless=0.0), tree_urdf)
    model = rd.load_urdf(tree_urdf)
    expected = rd.crba(model, stacked(sample_states(model, 3, 0)).q)
    np.testing.assert_array_equal(run_task(task).arrays["mass_matrix"], expected)
    assert expected.shape != first.arrays["mass_matrix"].shape or not np.allclose(expected, first.arrays["mass_matrix"])
